"""The traffic driver's fundamental diagram on the 3.1 km single-lane oval (tests/stages/oval.toml):
uniform fields from 5 to 120 cars/km started spread, each run 150 s, the flow from the trajectories
(Σ speeds / road length over the samples after 60 s), against the IDM's equilibrium flow
q_e(k) = k·v_e(k) (s_e(v_e) = 1/k − ℓ). tests/test_fundamental.py checks three of these densities.

    python scripts/fundamental_diagram.py [--figure docs/figures/fundamental_diagram.png]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

import bitshox_ti as bs
from bitshox_ti.runs.idm import IDMParams, equilibrium_speed
from bitshox_ti.runs.run import run
from bitshox_ti.runs.traffic import TrafficDriver

OVAL = Path(__file__).resolve().parent.parent / "tests" / "stages" / "oval.toml"
DENSITIES = (5, 10, 15, 20, 25, 28, 32, 40, 50, 60, 75, 90, 105, 120)  # [cars/km]


def measured(stage, k: float, folder: Path) -> float:
    n = int(round(k * stage.route.length / 1000.0))
    path = folder / f"k{k:g}.parquet"
    run(stage, [bs.CarSpec.preset("family")] * n, seconds=150.0, laps=100, trajectory=path, trajectory_hz=1.0,
        driver=TrafficDriver(desired_speed=33.3, control_hz=10.0))
    t = pq.read_table(path, columns=["time", "speed"]).to_pydict()
    time, speed = np.array(t["time"]), np.array(t["speed"])
    late = time >= 60.0
    return speed[late].sum() / len(np.unique(time[late])) / stage.route.length * 3600.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--figure", help="write the diagram here (a PNG; needs matplotlib)")
    args = p.parse_args()
    stage = bs.Stage.load(OVAL)
    ell = bs.CarSpec.preset("family").body_length
    with tempfile.TemporaryDirectory() as tmp:
        q = [measured(stage, k, Path(tmp)) for k in DENSITIES]
    k = np.linspace(2.0, 1000.0 / (ell + 2.0) - 1.0, 200)
    q_e = k * equilibrium_speed(1000.0 / k - ell, 33.3 * 0.925, IDMParams()) * 3.6
    for d, f in zip(DENSITIES, q):
        print(f"{d:5.0f} cars/km  {f:6.0f} cars/h")
    print(f"capacity: {max(q):.0f} cars/h at {DENSITIES[int(np.argmax(q))]} cars/km")
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4.2), dpi=100)
        ax.plot(k, q_e, color="0.5", label="IDM equilibrium, v0 = 120 km/h × 0.925 (no curves)")
        ax.plot(DENSITIES, q, "o-", color="tab:blue", label="simulated (family cars, traffic driver)")
        ax.axhspan(1800, 2400, color="tab:green", alpha=0.12, label="capacity asked: 1,800–2,400 cars/h/lane")
        ax.set_xlabel("density [cars/km/lane]")
        ax.set_ylabel("flow [cars/h/lane]")
        ax.set_title("fundamental diagram: 3.1 km single-lane oval")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.figure)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
