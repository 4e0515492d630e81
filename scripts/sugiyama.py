"""The ring-road experiment of Sugiyama et al. (New J. Phys. 10, 033001, 2008) with the traffic driver.

22 family cars on ring_road (230 m, one lane) asked for 30 km/h, the IDM's published parameters and
a seeded driver noise (σ = 0.2 m/s², τ = 2 s), 10 Hz control: free flow breaks down into a
stop-and-go wave travelling backward. Writes the trajectories, the traffic report (time–space
diagram, detectors, travel times) and prints when the wave formed, its speed and how slow the cars
get in it. tests/test_sugiyama.py checks the same run (300 s) against the paper's figures.

    python scripts/sugiyama.py [--seconds 600] [--seed 0] [--out sugiyama] [--figure docs/figures/sugiyama.png]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from PIL import Image

import bitshox_ti as bs
from bitshox_ti.outputs import waves
from bitshox_ti.outputs.traffic_report import write_report
from bitshox_ti.runs.run import run
from bitshox_ti.runs.traffic import TrafficDriver

CARS = 22
DESIRED = 30 / 3.6  # [m/s]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=600.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="sugiyama", help="folder for the trajectories and the report")
    p.add_argument("--figure", help="also copy the time–space diagram here (a PNG)")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ring = bs.Stage.load("ring_road")
    driver = TrafficDriver(desired_speed=DESIRED, noise=0.2, noise_time=2.0, control_hz=10.0, seed=args.seed)
    path = out / "trajectory.parquet"
    wall = time.perf_counter()
    run(ring, [bs.CarSpec.preset("family")] * CARS, seconds=args.seconds, driver=driver, seed=args.seed, laps=10_000,
        trajectory=path, trajectory_hz=2.0)
    wall = time.perf_counter() - wall
    t = pq.read_table(path, columns=["time", "s", "speed"]).to_pydict()
    times = np.array(t["time"]).reshape(-1, CARS)[:, 0]
    s, speed = np.array(t["s"]).reshape(-1, CARS), np.array(t["speed"]).reshape(-1, CARS)
    formed = waves.formed_at(times, speed)
    print(f"{CARS} cars on ring_road for {args.seconds:g} s simulated in {wall:.1f} s")
    if formed is None:
        print("no wave formed (the speeds' spread stayed under "
              f"{waves.FORMED_SPREAD:g} m/s)")
    else:
        c = waves.wave_speed(times, s, speed, ring.route.length, since=formed)
        late = speed[times >= formed]
        print(f"the wave formed at t = {formed:.1f} s and travels at {3.6 * c:+.1f} km/h (negative: backward); "
              f"speeds in it from {3.6 * late.min():.1f} to {3.6 * late.max():.1f} km/h")
    report = write_report(path, out / "report")
    figure = out / "report" / "time_space_road0.png"
    print(f"report: {out / 'report'} ({len(report['files'])} files)")
    if args.figure:  # a palette of 128 colours: a quarter of the size, for the repository
        Image.open(figure).convert("RGB").quantize(128).save(args.figure, optimize=True)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
