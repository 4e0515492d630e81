"""Per-launch cost of Fleet.step for small fleets, where Taichi's launch overhead dominates.

    python scripts/launch_cost.py 100 1000

The benchmark's fleet (bitshox_ti.commands.bench: the classic presets mixed on rock_garden at random spots),
constant controls; 400 launches of 4 physics steps, best of 5 repetitions; prints microseconds per
launch and car-steps per second.
The figures in docs/benchmarks.md ("A kept launch context") are this script's.
"""

import argparse
import time

from bitshox_ti.commands.bench import _fleet


def measure(n: int, launches: int = 400, repeats: int = 5) -> tuple[float, float]:
    fleet = _fleet(n, seed=0)
    fleet.set_controls(throttle=0.5, steer=0.1)
    fleet.step(8)  # compiles
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(launches):
            fleet.step(4)
        best = min(best, time.perf_counter() - t0)
    return best / launches, n * 4 * launches / best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cars", type=int, nargs="+", help="fleet sizes")
    for n in p.parse_args().cars:
        per_launch, rate = measure(n)
        print(f"{n} cars: {per_launch * 1e6:.0f} µs per launch of 4 steps, {rate / 1e6:.2f} M car-steps/s")


if __name__ == "__main__":
    main()
