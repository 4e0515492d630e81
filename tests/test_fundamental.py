"""The fundamental diagram of the traffic driver (issue #19 §5): on a 3.1 km single-lane oval with a
120 km/h limit (tests/stages/oval.toml), uniform fields at densities k [cars/km] started spread, the
flow q = k·v̄ measured from the trajectories (Edie: Σ speeds / road length, averaged over the samples
after 60 s) rises with density to a capacity of 1,800–2,400 cars/h/lane and falls beyond it.

The congested branch against the IDM (derived). In a uniform flow each car keeps the equilibrium gap
s_e(v) = (s0 + v·T)/√(1 − (v/v0)^δ), so at density k (a car every 1/k metres, of length ℓ) the
speed is v_e with s_e(v_e) = 1/k − ℓ and the flow q_e = k·v_e. Where v ≪ v0 (dense traffic) v0
hardly matters: q_e ≈ (1 − k·(ℓ + s0))/T, a straight line falling with k. At 60 cars/km, ℓ = 4.53 m:
s_e = 12.1 m, v_e = 6.7 m/s, q_e = 1,450 cars/h; the simulated cars must come within 5 % of it.
"""

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

import bitshox_ti as bs
from bitshox_ti.runs.idm import IDMParams, equilibrium_speed
from bitshox_ti.runs.run import run
from bitshox_ti.runs.traffic import TrafficDriver

OVAL = bs.Stage.load(Path(__file__).parent / "stages" / "oval.toml")
FAMILY = bs.CarSpec.preset("family")


def flow(k: float, tmp_path) -> float:
    """[cars/h] the measured flow of a uniform field at density k [cars/km] (module docstring)."""
    n = int(round(k * OVAL.route.length / 1000.0))
    path = tmp_path / f"k{k:g}.parquet"
    run(OVAL, [FAMILY] * n, seconds=150.0, driver=TrafficDriver(desired_speed=33.3, control_hz=10.0), laps=100,
        trajectory=path, trajectory_hz=1.0)
    t = pq.read_table(path, columns=["time", "speed", "in_contact"]).to_pydict()
    time, speed = np.array(t["time"]), np.array(t["speed"])
    assert not any(t["in_contact"])
    late = time >= 60.0
    return speed[late].sum() / len(np.unique(time[late])) / OVAL.route.length * 3600.0


def test_flow_rises_to_a_capacity_then_falls(tmp_path):
    q = {k: flow(k, tmp_path) for k in (15.0, 28.0, 60.0)}  # measured: 1,424, 1,830, 1,470
    assert q[15.0] < q[28.0] > q[60.0]
    assert 1800.0 <= q[28.0] <= 2400.0
    k = 60.0
    v_e = equilibrium_speed(1000.0 / k - FAMILY.body_length, 33.3 * 0.925, IDMParams())  # mean pace 0.925
    q_e = k * float(v_e) * 3.6
    assert abs(q[k] - q_e) < 0.05 * q_e
