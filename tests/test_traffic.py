"""The traffic driver (runs/traffic.py): whole cars on ring_road against the IDM's equilibrium,
derived here; its parameters per car and from TOML."""

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.commands import args as cli_args
from bitshox_ti.runs.idm import IDMParams, MOBILParams, equilibrium_gap
from bitshox_ti.runs.traffic import TrafficDriver

RING = bs.Stage.load("ring_road")


def drive(driver, n: int, seconds: float, preset: str = "family"):
    """n cars of ``preset`` spread around ring_road from rest, driven by ``driver`` at its control
    rate (4 physics steps per control step); returns (driver, fleet, speeds (steps, n) [m/s])."""
    fleet = bs.Fleet(RING.terrain, [bs.CarSpec.preset(preset)] * n)
    x, y, yaw = RING.spawn(n, seed=0)
    fleet.place(x, y, yaw)
    driver.reset(fleet, RING)
    speeds = []
    per_control = round(1.0 / (driver.control_hz * fleet.dt))
    for _ in range(round(seconds * driver.control_hz)):
        state = fleet.state()
        throttle, brake, steer = driver.controls(fleet.time, state)
        fleet.set_controls(throttle=throttle, brake=brake, steer=steer)
        fleet.step(per_control)
        speeds.append(np.linalg.norm(fleet.view.velocity[:, :2], axis=1))
    return driver, fleet, np.array(speeds)


def ring_equilibrium(v0: np.ndarray, lengths: np.ndarray, circumference: float, p: IDMParams) -> float:
    """The speed of a uniform flow on the ring: every car at the same speed v (none accelerates),
    so each keeps its own equilibrium gap s_e(v; v0_i), and the gaps and bodies fill the ring:
    Σ_i (s_e(v; v0_i) + ℓ_i) = C. s_e grows with v (to ∞ at the slowest v0), so bisection finds v."""
    lo, hi = 0.0, float(v0.min()) * (1 - 1e-9)
    for _ in range(100):
        v = 0.5 * (lo + hi)
        if (equilibrium_gap(v, v0, p) + lengths).sum() > circumference:
            hi = v
        else:
            lo = v
    return 0.5 * (lo + hi)


def test_a_platoon_on_the_ring_settles_at_the_idm_equilibrium_speed():
    # 10 cars on 230 m (one per 23 m, ~18.5 m gaps): a density where the IDM's uniform flow is
    # stable, so the cars converge to it. Desired speed 30 km/h × each car's pace; the ring's curve
    # (R = 36.6 m) allows more, so v0 is the desired speed.
    driver, fleet, speeds = drive(TrafficDriver(desired_speed=8.33, seed=3), 10, 90.0)
    lengths = np.array([s.body_length for s in fleet.specs])
    v_eq = ring_equilibrium(8.33 * driver.pace, lengths, RING.route.length, IDMParams())
    assert 5.0 < v_eq < 8.0
    late = speeds[-20 * 50:]  # the last 20 s
    assert abs(late.mean() - v_eq) < 0.03 * v_eq  # measured: 6.76 m/s against 6.81
    assert late.std(axis=0).max() < 0.1 * v_eq  # each car steady: no stop-and-go at this density
    assert (fleet.contact[:, 0:3] == 0).all()  # nobody hit anybody


def test_parameters_per_car_from_python_and_toml(tmp_path):
    n = 4
    d = TrafficDriver(idm=IDMParams(time_headway=np.array([1.0, 1.5, 2.0, 2.5])), desired_speed=10.0)
    fleet = bs.Fleet(RING.terrain, [bs.CarSpec.preset("family")] * n)
    fleet.place(*RING.spawn(n, seed=0))
    d.reset(fleet, RING)
    np.testing.assert_array_equal(d.per_car["time_headway"], [1.0, 1.5, 2.0, 2.5])
    assert (d.per_car["min_gap"] == 2.0).all()
    with pytest.raises(ValueError, match="time_headway: 4 values for 3 cars"):
        d.reset(bs.Fleet(RING.terrain, [bs.CarSpec.preset("family")] * 3), RING)
    with pytest.raises(ValueError, match="IDM max_accel"):
        TrafficDriver(idm=IDMParams(max_accel=np.array([1.0, -2.0])))
    good = tmp_path / "idm.toml"
    good.write_text("time_headway = 1.2\nmin_gap = [2.0, 3.0, 4.0, 5.0]\ndesired_speed = 12.0\n")
    t = TrafficDriver.load(good, seed=1)
    assert t.top_speed == 12.0 and t.idm.time_headway == 1.2
    np.testing.assert_array_equal(t.idm.min_gap, [2.0, 3.0, 4.0, 5.0])
    mobil = tmp_path / "mobil.toml"
    mobil.write_text("politeness = [0.0, 0.1, 0.2, 0.3]\nsafe_decel = 3.0\n")
    m = TrafficDriver.load(mobil)
    np.testing.assert_array_equal(m.mobil.politeness, [0.0, 0.1, 0.2, 0.3])
    assert m.mobil.safe_decel == 3.0 and m.mobil.threshold == 0.2
    with pytest.raises(ValueError, match="MOBIL safe_decel"):
        TrafficDriver(mobil=MOBILParams(safe_decel=np.array([4.0, 0.0])))
    m.reset(fleet, RING)
    np.testing.assert_array_equal(m.mobil_per_car["politeness"], [0.0, 0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="MOBIL politeness: 4 values for 3 cars"):
        m.reset(bs.Fleet(RING.terrain, [bs.CarSpec.preset("family")] * 3), RING)
    bad = tmp_path / "bad.toml"
    bad.write_text("headway = 1.2\n")
    with pytest.raises(ValueError, match="unknown key 'headway'"):
        TrafficDriver.load(bad)

    class Args:
        seed, control_hz = 0, 50.0

    assert isinstance(cli_args.make_driver("traffic", Args), TrafficDriver)
    assert cli_args.make_driver(f"traffic:{good}", Args).top_speed == 12.0
    with pytest.raises(cli_args.UsageError, match="unknown key"):
        cli_args.make_driver(f"traffic:{bad}", Args)


def test_driver_noise_is_an_ornstein_uhlenbeck_process_of_each_car():
    """ξ ← ρ·ξ + σ·√(1 − ρ²)·η keeps the stationary standard deviation σ and the lag-k
    autocorrelation ρ^k, ρ = exp(−Δt/τ); each car's draws depend on (seed, car, step) only, so a
    shard's cars get the noise they get in the whole field."""
    n, sigma, tau, hz = 24, 0.3, 1.0, 10.0
    fleet = bs.Fleet(RING.terrain, [bs.CarSpec.preset("family")] * n)
    fleet.place(*RING.spawn(n, seed=0))
    whole = TrafficDriver(noise=sigma, noise_time=tau, control_hz=hz, seed=5)
    whole.reset(fleet, RING)
    part = whole.for_cars(range(12, 22), n)
    part.reset(bs.Fleet(RING.terrain, [bs.CarSpec.preset("family")] * 10), RING)
    xi = []
    for k in range(3000):
        whole.advance_noise(k / hz)
        part.advance_noise(k / hz)
        np.testing.assert_array_equal(part.xi, whole.xi[12:22])
        xi.append(whole.xi.copy())
    xi = np.array(xi)
    first, xi = xi[0], xi[100:]  # past the start from ξ = 0
    rho = np.exp(-1.0 / (hz * tau))
    assert xi.std() == pytest.approx(sigma, rel=0.05)
    lag = 5
    corr = (xi[lag:] * xi[:-lag]).mean() / xi.var()
    assert corr == pytest.approx(rho**lag, abs=0.05)
    other = TrafficDriver(noise=sigma, noise_time=tau, control_hz=hz, seed=6)
    other.reset(fleet, RING)
    other.advance_noise(0.0)
    assert not np.allclose(other.xi, first)  # another seed, other draws
    with pytest.raises(ValueError, match="noise=-1"):
        TrafficDriver(noise=-1.0)
