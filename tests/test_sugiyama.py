"""The ring-road experiment of Sugiyama et al. (New J. Phys. 10, 033001, 2008) with the traffic
driver: 22 cars on the 230 m ring, asked for 30 km/h, form a stop-and-go wave with no bottleneck.

Why a wave must form (derived here, checked in the first test). Linearise a car-following law
a = f(s, v, Δv) (s gap, v speed, Δv = v − v_ahead) about the uniform flow: a perturbation y_n of
car n obeys ÿ_n = f_s·(y_{n−1} − y_n) + f_v·ẏ_n + f_Δv·(ẏ_n − ẏ_{n−1}); with y ∝ e^{iωt} the gain
from car n−1 to car n is G(iω) = (f_s − iω·f_Δv) / (f_s − ω² − iω·(f_v + f_Δv)), and
|G|² ≤ 1 at small ω (long waves, the ring's) iff f_s ≤ f_v²/2 + f_v·f_Δv (string stability;
Treiber & Kesting, Traffic Flow Dynamics, 2013, ch. 15). At the ring's density the IDM with its
published parameters breaks it: the flow is string-unstable, marginally, and the real car (its
pedals, its lag) less stable still; the driver noise (σ = 0.2 m/s², τ = 2 s) seeds the wave.

How fast the wave travels. In the congested uniform flows of the IDM (v ≪ v0) each car keeps the
gap s0 + v·T, so a car of length ℓ takes d = ℓ + s0 + v·T of road: the flow is
Q(k) = v·k = (1 − (ℓ + s0)·k)/T at density k = 1/d, and disturbances travel at its slope
dQ/dk = −(ℓ + s0)/T = −(4.53 + 2)/1.5 m/s ≈ −15.7 km/h: backward, whatever the speeds. The
experiment measured about −20 km/h; the issue asks for 12–28 km/h backward.
"""

import numpy as np
import pyarrow.parquet as pq
import pytest

import bitshox_ti as bs
from bitshox_ti.outputs import waves
from bitshox_ti.runs.idm import IDMParams, equilibrium_gap, idm_acceleration
from bitshox_ti.runs.run import run
from bitshox_ti.runs.traffic import TrafficDriver

RING = bs.Stage.load("ring_road")
CARS, V0 = 22, 30 / 3.6
FAMILY = bs.CarSpec.preset("family")


def string_stability(cars: int) -> tuple[float, float, float]:
    """(v_e, f_s, f_v²/2 + f_v·f_Δv) of the IDM's uniform flow of ``cars`` family cars on the ring
    (v_e from CARS·(s_e(v) + ℓ) = L by bisection; the partial derivatives by central differences)."""
    p, ell, L = IDMParams(), FAMILY.body_length, RING.route.length
    lo, hi = 0.0, V0 * (1 - 1e-9)
    for _ in range(100):
        v = 0.5 * (lo + hi)
        lo, hi = (lo, v) if cars * (equilibrium_gap(np.array([v]), np.array([V0]), p)[0] + ell) > L else (v, hi)
    gap, h = L / cars - ell, 1e-5

    def f(s, v, dv):
        return idm_acceleration(np.array([v]), np.array([V0]), np.array([s]), np.array([dv]), p)[0]

    f_s = (f(gap + h, v, 0) - f(gap - h, v, 0)) / (2 * h)
    f_v = (f(gap, v + h, 0) - f(gap, v - h, 0)) / (2 * h)
    f_dv = (f(gap, v, h) - f(gap, v, -h)) / (2 * h)
    return v, f_s, f_v**2 / 2 + f_v * f_dv


def test_the_idm_is_string_unstable_at_the_rings_density():
    v, f_s, bound = string_stability(CARS)
    assert 2.0 < v < 3.5  # ~9 km/h: the ring is congested at 22 cars
    assert f_s > bound  # unstable (0.334 > 0.319)
    _, f_s, bound = string_stability(16)  # longer gaps: stable, so the criterion can go both ways
    assert f_s < bound


def test_the_wave_estimator_finds_a_known_wave():
    """A dip of speed moving backward at 4 m/s through 22 cars: jam_position follows it."""
    L, c = RING.route.length, -4.0
    t = np.arange(0.0, 120.0, 0.5)
    s = np.mod(np.linspace(0, L, CARS, endpoint=False)[None, :] + 3.0 * t[:, None], L)
    centre = np.mod(50.0 + c * t, L)[:, None]
    d = np.mod(s - centre + L / 2, L) - L / 2
    speed = 5.0 - 4.5 * np.exp(-(d / 20.0) ** 2)
    assert waves.wave_speed(t, s, speed, L, since=0.0) == pytest.approx(c, abs=0.05)
    _, coherence = waves.jam_position(s, speed, L)
    assert coherence.min() > 0.5
    assert waves.formed_at(t, speed) == 0.0 and waves.formed_at(t, np.full_like(speed, 3.0)) is None


def test_22_cars_on_the_ring_form_a_backward_stop_and_go_wave(tmp_path):
    """Free flow breaks down within a few minutes; the wave's speed from the trajectories is
    12–28 km/h backward; cars come to a near stop inside it; nobody hits anybody."""
    path = tmp_path / "ring.parquet"
    driver = TrafficDriver(desired_speed=V0, noise=0.2, noise_time=2.0, control_hz=10.0)
    result = run(RING, [FAMILY] * CARS, seconds=300.0, driver=driver, laps=1000, trajectory=path, trajectory_hz=2.0)
    t = pq.read_table(path, columns=["time", "s", "speed", "in_contact"]).to_pydict()
    time = np.array(t["time"]).reshape(-1, CARS)[:, 0]
    s, speed = np.array(t["s"]).reshape(-1, CARS), np.array(t["speed"]).reshape(-1, CARS)
    formed = waves.formed_at(time, speed)
    assert formed is not None and formed < 180.0  # measured: 61.5 s
    c = waves.wave_speed(time, s, speed, RING.route.length, since=formed)
    assert -28 / 3.6 < c < -12 / 3.6  # measured: −14.3 km/h
    late = time >= formed + 60.0
    assert speed[late].min() < 0.5  # cars stop in the jam ...
    assert speed[late].max() > 4.0  # ... and drive off again: stop and go
    assert not any(t["in_contact"]) and result["aggregates"]["collisions"] == 0
