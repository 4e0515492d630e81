"""Soak test: a large fleet for a long time on every bundled stage, with a recording.

    python scripts/soak.py                       # 10,000 cars, 10 simulated minutes, every stage
    python scripts/soak.py --cars 200 --minutes 0.5 --stages proving_ground rock_garden

Reports per stage: cars started, finished, rolled, off the terrain, diverged (none may: the
presets are stable at the default step), that no car is lost (each started or still waiting for
its start slot), resident memory after warm-up and at the end (it must stay flat: the recording
streams to disk), and whether `rerun rrd verify` accepts the file.
Exit code 0 when every check passes. Long: at ~1 M car-steps/s here, the full soak takes hours.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import psutil

import bitshox_ti as bs
from bitshox_ti.runs.run import run

MEMORY_GROWTH_LIMIT = 1.25  # end-of-run RSS may be at most this × the RSS after warm-up


def soak_stage(name: str, cars: int, seconds: float, out: Path) -> dict:
    stage = bs.Stage.load(name)
    names = bs.presets()
    specs = [bs.CarSpec.preset(names[i % len(names)]) for i in range(cars)]
    process = psutil.Process()
    rss: list[float] = []

    def progress(p: dict) -> None:
        rss.append(process.memory_info().rss / 2**20)

    record = out / f"{name}.rrd"
    result = run(stage, specs, names=[s.name for s in specs], seconds=seconds, driver=bs.AutopilotDriver(seed=1),
                 record=record, summary=out / f"{name}.json", progress=progress, stop_when_finished=False)
    verify = subprocess.run([str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(record)],
                            capture_output=True, text=True)
    warm = rss[len(rss) // 5] if rss else float("nan")  # after the first fifth of the run
    agg = result["aggregates"]
    checks = {
        "recording valid": verify.returncode == 0,
        "memory flat": bool(rss) and rss[-1] <= MEMORY_GROWTH_LIMIT * warm,
        # Every car is accounted for: started, or still waiting for its slot.
        "no car lost": len(result["car_results"]) == cars
        and agg["started"] + sum(c["start_time_s"] is None for c in result["car_results"]) == cars,
        # The presets are stable at the default step: a diverged car would be a bug, not a reason.
        "none diverged": agg["diverged"] == 0,
        "outcomes finite": all(np.isfinite(c["distance_m"]) for c in result["car_results"]),
    }
    return {"stage": name, "cars": cars, "sim_seconds": result["sim_seconds"], "wall_seconds": result["wall_seconds"],
            "started": agg["started"], "finished": agg["finished"], "rolled": agg["rolled"],
            "off_terrain": agg["off_terrain"], "diverged": agg["diverged"],
            "rss_after_warmup_mib": round(warm, 1), "rss_end_mib": round(rss[-1], 1) if rss else None,
            "recording_mib": round(record.stat().st_size / 2**20, 1), "checks": checks, "ok": all(checks.values())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cars", type=int, default=10_000)
    parser.add_argument("--minutes", type=float, default=10.0, help="simulated minutes per stage")
    parser.add_argument("--stages", nargs="*", default=None, help="default: every bundled stage")
    parser.add_argument("--out", type=Path, default=None, help="folder for recordings and summaries (default: a temp dir)")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="bitshox-soak-"))
    out.mkdir(parents=True, exist_ok=True)
    reports = []
    for name in args.stages or bs.stages():
        report = soak_stage(name, args.cars, 60.0 * args.minutes, out)
        reports.append(report)
        print(json.dumps(report), flush=True)
    ok = all(r["ok"] for r in reports)
    print(f"soak {'passed' if ok else 'FAILED'}: {len(reports)} stages, {args.cars} cars, {args.minutes:g} min each; "
          f"outputs in {out}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
