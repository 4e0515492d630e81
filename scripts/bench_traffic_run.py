"""Where the time of a whole traffic run goes: ``run()`` on a stage under cProfile, the end-to-end
rate (the summary's car_steps_per_second, after the compile) and the cumulative time of each phase of
the loop (the kernels, the driver, the outcomes and start, the state copies), for docs/benchmarks.md.

    python scripts/bench_traffic_run.py hill_town --cars 100000 --seconds 10 [--driver traffic] [--control-hz 10]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import bitshox_ti as bs
from bitshox_ti.commands.args import fleet_specs
from bitshox_ti.runs.drivers import AutopilotDriver
from bitshox_ti.runs.run import run
from bitshox_ti.runs.traffic import TrafficDriver

PHASES = {  # label: (file suffix, function name) of the loop's phases, as cProfile names them
    "physics (Fleet.step: the kernels)": ("fleet.py", "step"),
    "driver (controls)": ("drivers.py", "controls"),
    "outcomes (update)": ("outcomes.py", "update"),
    "start (after_control_step)": ("start.py", "after_control_step"),
    "state copies (Fleet.state)": ("fleet.py", "state"),
    "trajectories (sample)": ("trajectory.py", "sample"),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("stage")
    p.add_argument("--cars", type=int, default=20000)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--driver", choices=("traffic", "autopilot"), default="traffic")
    p.add_argument("--control-hz", type=float, default=10.0)
    p.add_argument("--car", default="rally")
    p.add_argument("--mix", default=None, help="as bitshox run --mix")
    args = p.parse_args()
    t0 = time.perf_counter()
    stage = bs.Stage.load(args.stage)
    loaded = time.perf_counter() - t0
    specs, names = fleet_specs(args.cars, [args.car], args.mix)
    driver = (TrafficDriver if args.driver == "traffic" else AutopilotDriver)(control_hz=args.control_hz)
    profile = cProfile.Profile()
    t1 = time.perf_counter()
    result = profile.runcall(run, stage, specs, names=names, seconds=args.seconds, driver=driver, laps=1000)
    wall = time.perf_counter() - t1
    stats = pstats.Stats(profile)
    print(f"{args.stage}: {args.cars} cars, {args.seconds:g} s simulated, {args.driver} driver at "
          f"{args.control_hz:g} Hz; stage loaded in {loaded:.1f} s, run {wall:.1f} s of wall time")
    print(f"  end to end after the compile: {result['car_steps_per_second'] / 1e6:.2f} M car-steps/s; "
          f"collisions {result['aggregates']['collisions']}, rolled {result['aggregates']['rolled']}")
    for label, (suffix, name) in PHASES.items():
        cum = sum(v[3] for k, v in stats.stats.items() if k[0].endswith(suffix) and k[2] == name)
        print(f"  {label:38s} {cum:8.1f} s  {100 * cum / wall:5.1f} %")


if __name__ == "__main__":
    main()
