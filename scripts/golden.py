"""Golden runs: fingerprints of a classic and a sim-model run, to compare a change against.

    python scripts/golden.py --write golden.json   # before the change
    python scripts/golden.py --check golden.json   # after it: exit 1 on any difference

Each run is a real ``bitshox run`` (CLI, autopilot, a recording and a summary) on a bundled stage,
plus a fleet stepped directly with random controls; the fingerprint is a SHA-256 of every number
that is not wall-clock: the summary (less its timings and file names), each recording chunk's
columns (less Rerun's row ids, log_time and start time), and the fleet's whole state after the steps.
A refactoring that is bit-identical leaves every fingerprint unchanged.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

RUNS = {
    "classic": ["run", "gravel_forest", "--cars", "12", "--mix", "rally=0.5,sports=0.25,family=0.25",
                "--seconds", "12", "--track", "0,5"],
    "sim": ["run", "proving_ground", "--cars", "6", "--mix", "rally_sim=0.5,family_sim=0.5",
            "--seconds", "8", "--track", "0,1"],
}
VOLATILE_COLUMNS = {"rerun.controls.RowId", "RecordingInfo:start_time"}  # ids and the wall clock
WALL_KEYS = {"wall_seconds", "car_steps_per_second", "real_time_factor", "recording", "recording_id"}


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def _recording_digest(path: Path) -> str:
    import rerun.chunk as rc

    h = hashlib.sha256()
    chunks = []
    for chunk in rc.RrdReader(path).store().stream():
        batch = chunk.to_record_batch()
        keep = [n for n in batch.schema.names if n not in VOLATILE_COLUMNS and "log_time" not in n]
        chunks.append((chunk.entity_path, tuple(keep), batch.select(keep)))
    for entity, names, batch in sorted(chunks, key=lambda c: (c[0], c[1], str(c[2].to_pylist())[:2000])):
        h.update(entity.encode())
        for name in names:
            h.update(name.encode())
            h.update(str(batch.column(name).to_pylist()).encode())
    return h.hexdigest()


def _cli_run(name: str, argv: list[str], tmp: Path) -> dict:
    from bitshox_ti.commands.cli import main

    rrd, summary = tmp / f"{name}.rrd", tmp / f"{name}.json"
    code = main([*argv, "--record", str(rrd), "--summary", str(summary), "--quiet"])
    if code != 0:
        raise SystemExit(f"golden: {name} run exited {code}")
    data = {k: v for k, v in json.loads(summary.read_text()).items() if k not in WALL_KEYS}
    return {"summary": _digest(data), "recording": _recording_digest(rrd)}


def _fleet_state(preset: str) -> str:
    import bitshox_ti as bs

    stage = bs.Stage.load("rock_garden")
    fleet = bs.Fleet(stage.terrain, bs.CarSpec.preset(preset), count=16)
    x, y, yaw = stage.spawn(16)
    fleet.place(x, y, yaw)
    rng = np.random.default_rng(7)
    h = hashlib.sha256()
    for _ in range(5):
        fleet.set_controls(throttle=rng.uniform(0, 1, 16), brake=rng.uniform(0, 0.3, 16),
                           steer=rng.uniform(-0.5, 0.5, 16))
        fleet.step(40)
    state = fleet.state()
    for name in sorted(n for n in dir(type(state)) if not n.startswith("_")):
        value = getattr(state, name)
        if isinstance(value, np.ndarray):
            h.update(name.encode())
            h.update(np.ascontiguousarray(value).tobytes())
    return h.hexdigest()


def fingerprints() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = {name: _cli_run(name, argv, Path(tmp)) for name, argv in RUNS.items()}
    out["fleet_classic"] = _fleet_state("rally")
    out["fleet_sim"] = _fleet_state("rally_sim")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", type=Path, help="write the fingerprints to this JSON file")
    group.add_argument("--check", type=Path, help="compare with the fingerprints in this JSON file")
    args = parser.parse_args()
    now = fingerprints()
    if args.write:
        args.write.write_text(json.dumps(now, indent=2) + "\n")
        print(f"golden: wrote {args.write}")
        return 0
    before = json.loads(args.check.read_text())
    diff = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
    print("golden: identical" if not diff else f"golden: DIFFERENT: {diff}\n{json.dumps(now, indent=2)}")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
