"""Whole-car behaviour against analytic results, for every preset and drive type.

Each test derives its expected figure in its docstring; g = 9.81 m/s².
"""

import math

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.physics.figures import axle_loads

G = 9.81
PRESETS = ["family", "sports", "rally", "crawler"]
DRIVES = ["fwd", "rwd", "awd"]


def flat(size=400.0, surface="tarmac"):
    return bs.Terrain.flat(size=(size, size), cell=2.0, surface=surface)


def settle(fleet, seconds):
    fleet.step(int(round(seconds / fleet.dt)))


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("drive", DRIVES)
def test_static_compression_at_rest(name, drive):
    """At rest on level ground each spring carries its static wheel load (v_s = 0, spec §4.2):
    s_k·C = m·g·(b/L)/2 at the front, m·g·(a/L)/2 at the rear, a and b the distances from the
    centre of mass to the front and rear axles (moment balance about the centre of mass)."""
    spec = bs.CarSpec.preset(name).replace(drive=drive)
    fleet = bs.Fleet(flat(), spec)
    fleet.place(200.0, 200.0, 0.3)
    settle(fleet, 6.0)
    s = fleet.state()
    front, rear = axle_loads(spec)
    expected = np.array([front / spec.spring_front] * 2 + [rear / spec.spring_rear] * 2)
    np.testing.assert_allclose(s.wheel_compression[0], expected, rtol=2e-3)
    assert s.wheel_contact.all()
    np.testing.assert_allclose(np.linalg.norm(s.suspension_force[0], axis=1).sum(), spec.mass * G, rtol=1e-3)
    assert np.abs(s.velocity).max() < 1e-3
    assert not s.rolled[0] and not s.off_terrain[0]


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("drive", DRIVES)
def test_straight_line_acceleration(name, drive):
    """Spec §4.1 on level ground: each powered wheel in contact pushes p·x·k with p horizontal and
    the suspension and lateral forces vertical/zero, so a = n_powered·x·k/m exactly; after t the
    speed is a·t and the distance a·t²/2 (+ a·t·Δt/2 for the semi-implicit Euler step)."""
    spec = bs.CarSpec.preset(name).replace(drive=drive)
    fleet = bs.Fleet(flat(), spec)
    fleet.place(50.0, 200.0, 0.0)
    settle(fleet, 3.0)
    x0 = fleet.state().position[0].copy()
    throttle = 0.6
    fleet.set_controls(throttle=throttle)
    t = 4.0
    settle(fleet, t)
    s = fleet.state()
    n_powered = sum(spec.drive.powered)
    a = n_powered * throttle * spec.throttle_force / spec.mass
    assert s.velocity[0, 0] == pytest.approx(a * t, rel=2e-3)
    assert s.position[0, 0] - x0[0] == pytest.approx(a * t * t / 2 + a * t * fleet.dt / 2, rel=2e-3)
    assert abs(s.position[0, 1] - x0[1]) < 1e-3  # straight: no yaw, no drift
    powered = np.array(spec.drive.powered)
    thr = np.linalg.norm(s.throttle_force[0], axis=1)
    np.testing.assert_allclose(thr[powered], throttle * spec.throttle_force, rtol=1e-5)
    assert (thr[~powered] == 0).all()


def _symmetric(spec):
    """The preset with centre of mass mid-wheelbase and the rear axle equal to the front, so heave
    decouples from pitch."""
    changes = {f"{f}_rear": spec.axle(f, "front") for f in
               ("rest_length", "travel", "strut_angle_deg", "spring", "damper", "tire_radius", "tire_width", "friction")}
    return spec.replace(com_offset=0.0, track_rear=spec.track_front, **changes)


@pytest.mark.parametrize("name", PRESETS)
def test_heave_frequency_and_damping(name):
    """Heave of a car with four equal corners: m·z̈ = −4·(s_k/cosθ)·z − 4·(s_d/cosθ)·ż (the spring
    compresses along the strut tilted by θ, so a vertical move dz changes L by dz/cosθ; the force
    acts along the vertical normal). So ω_n = √(4·s_k/(m·cosθ)), ζ = c/(2√(k·m)) = s_d/√(s_k·m·cosθ),
    damped ω_d = ω_n·√(1−ζ²), log decrement per period δ = 2πζ/√(1−ζ²)."""
    spec = _symmetric(bs.CarSpec.preset(name))
    fleet = bs.Fleet(flat(), spec)
    fleet.place(200.0, 200.0, 0.0)
    settle(fleet, 8.0)
    z_eq = fleet.state().position[0, 2]
    fleet.place(200.0, 200.0, 0.0, height=z_eq + 0.02)  # ground is at z = 0
    zs = []
    for _ in range(int(4.0 / fleet.dt)):
        fleet.step(1)
        zs.append(fleet.state().position[0, 2] - z_eq)
    zs = np.array(zs)
    cos_t = math.cos(math.radians(spec.strut_angle_deg_front))
    k_eff, c_eff = 4 * spec.spring_front / cos_t, 4 * spec.damper_front / cos_t
    wn = math.sqrt(k_eff / spec.mass)
    zeta = c_eff / (2 * math.sqrt(k_eff * spec.mass))
    wd = wn * math.sqrt(1 - zeta**2)
    # Period from the times of downward zero crossings (linear interpolation).
    t = (np.arange(len(zs)) + 1) * fleet.dt
    down = np.flatnonzero((zs[:-1] > 0) & (zs[1:] <= 0))
    t_cross = t[down] + zs[down] / (zs[down] - zs[down + 1]) * fleet.dt
    assert len(t_cross) >= 2
    period = np.mean(np.diff(t_cross[:3])) if len(t_cross) >= 3 else t_cross[1] - t_cross[0]
    assert 2 * math.pi / period == pytest.approx(wd, rel=0.03)
    # Damping from successive positive peaks: ln(z_k / z_{k+1}) = δ.
    peaks = [i for i in range(1, len(zs) - 1) if zs[i] > zs[i - 1] and zs[i] >= zs[i + 1] and zs[i] > 0]
    assert len(peaks) >= 2
    delta = math.log(zs[peaks[0]] / zs[peaks[1]])
    assert delta == pytest.approx(2 * math.pi * zeta / math.sqrt(1 - zeta**2), rel=0.08)


def steady_turn_yaw_rate(spec, u, delta):
    """Yaw rate [rad/s] of the steady turn at forward speed u [m/s] and front steer δ under the
    spec's laws, from the planar balance of the four wheels (body frame, static loads N_i, flat
    tarmac). Wheel i at (x_i, y_i) with steer δ_i has rolling axis e_i = (cos δ_i, sin δ_i),
    lateral axis z_i = (−sin δ_i, cos δ_i) and lateral velocity v_lat,i = z_i·(u − r·y_i, v + r·x_i);
    its force is F_i = −z_i·μ_i·N_i·v_lat,i (spec §4.3) + e_i·T·P_i (spec §4.1, P_i powered).
    Steady state: ΣF_x = −m·v·r, ΣF_y = m·u·r, Σ(x_i·F_y,i − y_i·F_x,i) = 0, three equations for
    the lateral velocity v, the yaw rate r and the throttle force T, solved by Newton's method."""
    front, rear = axle_loads(spec)
    xf, xr = spec.wheelbase / 2 - spec.com_offset, -spec.wheelbase / 2 - spec.com_offset
    x = np.array([xf, xf, xr, xr])
    y = np.array([spec.track_front, -spec.track_front, spec.track_rear, -spec.track_rear]) / 2
    k = np.array([front * spec.friction_front] * 2 + [rear * spec.friction_rear] * 2)
    d = np.array([delta, delta, 0.0, 0.0])
    powered = np.array(spec.drive.powered, float)
    e = np.stack([np.cos(d), np.sin(d)], 1)
    z = np.stack([-np.sin(d), np.cos(d)], 1)

    def residual(q):
        v, r, t = q
        v_lat = z[:, 0] * (u - r * y) + z[:, 1] * (v + r * x)
        f = -z * (k * v_lat)[:, None] + e * (t * powered)[:, None]
        return np.array([f[:, 0].sum() + spec.mass * v * r, f[:, 1].sum() - spec.mass * u * r,
                         (x * f[:, 1] - y * f[:, 0]).sum()])

    q = np.array([0.0, u * math.tan(delta) / spec.wheelbase, 0.0])
    for _ in range(20):
        jac = np.stack([(residual(q + h) - residual(q)) / 1e-6 for h in np.eye(3) * 1e-6], 1)
        q = q - np.linalg.solve(jac, residual(q))
    return q[1]


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("drive", DRIVES)
def test_low_speed_turning_radius(name, drive):
    """At low speed the car turns on the kinematic radius: with no lateral slip at either axle
    (bicycle model) the rear axle moves on a circle R = L/tan δ, δ = steer·max angle, so
    yaw rate / rear-axle speed = tan δ/L. The spec's lateral law F = −z·v_lat·μ·|F_s| needs a
    little slip to carry the cornering force, and parallel-steered front wheels scrub, so the real
    curvature is a few % under that; ``steady_turn_yaw_rate`` derives it exactly."""
    spec = bs.CarSpec.preset(name).replace(drive=drive)
    fleet = bs.Fleet(flat(), spec)
    fleet.place(200.0, 200.0, 0.0)
    settle(fleet, 3.0)
    steer = 0.6
    delta = steer * math.radians(spec.max_steer_deg)
    target = 1.5
    for _ in range(300):  # 15 s of a proportional speed controller at 20 Hz
        v = np.linalg.norm(fleet.state().velocity[0])
        fleet.set_controls(throttle=np.clip(2.0 * (target - v), 0, 1), steer=steer)
        fleet.step(10)
    s = fleet.state()
    r = bs.quat.rotate(s.orientation[0], np.array([-spec.wheelbase / 2 - spec.com_offset, 0.0, 0.0]))
    v_rear = s.velocity[0] + np.cross(s.angular_velocity[0], r)
    curvature = s.angular_velocity[0, 2] / np.linalg.norm(v_rear[:2])
    assert np.linalg.norm(v_rear[:2]) == pytest.approx(target, rel=0.1)
    assert curvature == pytest.approx(math.tan(delta) / spec.wheelbase, rel=0.06)
    u = bs.quat.rotate(s.orientation[0] * np.array([-1, -1, -1, 1]), s.velocity[0])[0]  # body-frame forward speed
    assert s.angular_velocity[0, 2] == pytest.approx(steady_turn_yaw_rate(spec, u, delta), rel=0.005)


@pytest.mark.parametrize("name", PRESETS)
def test_braking_distance(name):
    """Our brake law on level ground: each wheel pushes back with b·brake_force while below its
    grip μ·N, so the car decelerates at a = 4·b·B/m and stops after v0²/(2a); then it stays
    stopped (brakes never push backwards)."""
    spec = bs.CarSpec.preset(name)
    b = 0.5
    a = 4 * b * spec.brake_force / spec.mass
    assert b * spec.brake_force < 0.7 * spec.friction_rear * min(axle_loads(spec))  # grip never limits
    fleet = bs.Fleet(flat(), spec)
    v0 = 15.0
    fleet.place(50.0, 200.0, 0.0)
    settle(fleet, 2.0)
    fleet.place(50.0, 200.0, 0.0, speed=v0)
    fleet.set_controls(brake=b)
    x0 = fleet.state().position[0, 0]
    settle(fleet, v0 / a + 2.0)
    s = fleet.state()
    assert s.position[0, 0] - x0 == pytest.approx(v0**2 / (2 * a), rel=0.02)
    assert abs(s.velocity[0, 0]) < 1e-3
    x_stop = s.position[0, 0]
    settle(fleet, 3.0)
    assert abs(fleet.state().position[0, 0] - x_stop) < 1e-3


def slope(angle_deg, surface="tarmac", n=60, cell=2.0):
    x = np.arange(n) * cell
    h = np.repeat((x * math.tan(math.radians(angle_deg)))[:, None], n, axis=1)
    return bs.Terrain.from_heights(h, cell, surfaces=surface)


@pytest.mark.parametrize("name", PRESETS)
def test_braked_car_holds_on_a_slope(name):
    """On a 15° slope the braked wheels must carry m·g·sin15° = 0.26·m·g along the slope; the brakes
    give up to 4·B ≥ 0.8·m·g and the grip μ·m·g·cos15° ≈ 0.97·m·g, so the car holds: after it
    settles it neither creeps nor jitters."""
    spec = bs.CarSpec.preset(name)
    fleet = bs.Fleet(slope(15.0), spec)
    fleet.set_controls(brake=1.0)
    fleet.place(60.0, 60.0, 0.0)  # nose uphill (+x)
    settle(fleet, 3.0)
    p0 = fleet.state().position[0].copy()
    settle(fleet, 5.0)
    s = fleet.state()
    assert np.linalg.norm(s.position[0] - p0) < 1e-3
    assert np.linalg.norm(s.velocity[0]) < 1e-3


def test_braked_car_slides_down_ice_at_the_friction_limit():
    """On ice (μ = tire μ × 0.1) a 15° slope exceeds the grip (tan15° = 0.27 > μ): all four braked
    wheels slide at their grip limit μ·N, so the car accelerates down the slope at
    g·(sinθ − μ·cosθ)."""
    spec = bs.CarSpec.preset("rally")
    mu = spec.friction_front * 0.1
    fleet = bs.Fleet(slope(15.0, surface="ice"), spec)
    fleet.set_controls(brake=1.0)
    fleet.place(80.0, 60.0, 0.0)
    settle(fleet, 1.0)
    v1 = fleet.state().velocity[0].copy()
    settle(fleet, 1.0)
    v2 = fleet.state().velocity[0]
    th = math.radians(15.0)
    a = np.linalg.norm(v2 - v1) / 1.0
    assert v2[0] < 0  # downhill
    assert a == pytest.approx(G * (math.sin(th) - mu * math.cos(th)), rel=0.05)


@pytest.mark.parametrize("name", PRESETS)
def test_upside_down_car_rests_on_its_roof(name):
    """Dropped on its roof, the car comes to rest with the roof on the ground: the centre of mass
    body_height − com_height above it (minus the contact sag g/ω_c² ≈ 3 mm), flagged rolled."""
    spec = bs.CarSpec.preset(name)
    fleet = bs.Fleet(flat(), spec)
    fleet.place(200.0, 200.0, 0.0, height=spec.body_height + 1.0, roll=math.pi)
    settle(fleet, 6.0)
    s = fleet.state()
    assert s.rolled[0]
    assert np.isfinite(s.position).all()
    assert s.position[0, 2] == pytest.approx(spec.body_height - spec.com_height, abs=0.01)
    assert np.linalg.norm(s.velocity[0]) < 0.01
    assert not s.wheel_contact[0].any()


def test_mixed_fleet_car_moves_exactly_as_alone():
    """Cars never touch each other's data: car i of a mixed fleet follows, to the bit, the same car
    simulated alone with the same controls."""
    specs = [bs.CarSpec.preset(n) for n in PRESETS] + [bs.CarSpec.preset("rally").replace(spring_front=50000.0)]
    n = len(specs)
    terrain = bs.Terrain.procedural(size=(300.0, 300.0), cell=1.0, seed=7, hill_amplitude=1.5, bump_amplitude=0.08)
    x = 100.0 + 20.0 * np.arange(n)
    y = np.full(n, 150.0)
    yaw = np.linspace(-0.5, 0.5, n)
    thr = np.linspace(0.3, 1.0, n)
    steer = np.linspace(-0.8, 0.8, n)
    fleet = bs.Fleet(terrain, specs)
    fleet.place(x, y, yaw)
    fleet.set_controls(throttle=thr, steer=steer)
    fleet.step(600)
    mixed = fleet.state()
    for i, spec in enumerate(specs):
        alone = bs.Fleet(terrain, spec)
        alone.place(x[i], y[i], yaw[i])
        alone.set_controls(throttle=thr[i], steer=steer[i])
        alone.step(600)
        s = alone.state()
        for field in ("position", "orientation", "velocity", "angular_velocity", "wheel_compression", "suspension_force"):
            assert np.array_equal(getattr(mixed, field)[i], getattr(s, field)[0]), (i, field)


def hilly_terrain(size: float, seed: int = 2026) -> bs.Terrain:
    """Rolling seeded hills (±3 m over 120 m, 8 cm bumps) with an 80 m tarmac strip along x, grass
    around (the terrain of the old bitshox-demo)."""
    hills = bs.Terrain.procedural(size=(size, size), cell=1.0, seed=seed, hill_amplitude=3.0,
                                  hill_wavelength=120.0, bump_amplitude=0.08, bump_wavelength=3.0)
    y = hills.origin[1] + np.arange(hills.shape[1]) * hills.cell
    road = np.abs(y - size / 2) < 40.0
    surfaces = np.where(road[None, :], bs.Surface.TARMAC, bs.Surface.GRASS).repeat(hills.shape[0], 0)
    return bs.Terrain.from_heights(hills.heights, hills.cell, surfaces=surfaces)


@pytest.mark.parametrize("name", PRESETS)
def test_stable_on_the_bundled_terrain_at_the_default_step(name):
    """Every preset, dropped from 0.5 m onto seeded hills and driven hard for 10 s (full
    throttle, steering and braking changes) at the default 5 ms step, stays finite and bounded: no
    speed above what the throttle alone can give (a·t), no spin above 20 rad/s, never launched."""
    terrain = hilly_terrain(size=300.0)
    spec = bs.CarSpec.preset(name)
    n = 6
    fleet = bs.Fleet(terrain, spec, count=n)
    x = np.linspace(60.0, 240.0, n)
    fleet.place(x, 150.0, np.linspace(0, 3, n), height=spec.com_height + 0.8)
    t = 0.0
    v_bound = 4 * spec.throttle_force / spec.mass * 10.0 + 5.0
    for k in range(100):
        phase = k // 20
        fleet.set_controls(throttle=1.0 if phase % 2 == 0 else 0.0, brake=1.0 if phase == 3 else 0.0,
                           steer=np.sin(0.7 * t + np.arange(n)) * 0.5)
        fleet.step(20)
        t += 20 * fleet.dt
        s = fleet.state()
        assert np.isfinite(s.position).all() and np.isfinite(s.angular_velocity).all()
        assert np.linalg.norm(s.velocity, axis=1).max() < v_bound
        assert np.linalg.norm(s.angular_velocity, axis=1).max() < 20.0
        ground = terrain.height(s.position[:, 0], s.position[:, 1])
        assert (s.position[:, 2] - ground < 3.0).all()
