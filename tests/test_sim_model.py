"""The sim model (issue #7) as a whole car: its low-speed behaviour (§1: at rest, on slopes,
pulling away, reversing), the anti-roll bar law, and the fleet's guarantees with sim cars in it
(classic cars unchanged to the bit, diverged cars isolated, checkpoints continued exactly).

Each whole-car test derives its expectation in its docstring; g = 9.81 m/s²."""

import math

import numpy as np
import pytest
import taichi as ti

import bitshox_ti as bs
from bitshox_ti.model import surfaces
from bitshox_ti.physics import layout as L
from bitshox_ti.physics.figures import axle_loads
from bitshox_ti.physics.suspension import anti_roll_force

G = 9.81
F2 = ti.types.ndarray(dtype=ti.f32, ndim=2)

# A sim car: the rally preset (1390 kg, AWD, tires r = 0.324 m, friction 1.0) with an engine,
# gearbox and Magic Formula tires (figures of a Rally2 car, rounded).
SIM = dict(model="sim", throttle_force=None, wheel_inertia_front=1.2, wheel_inertia_rear=1.2,
           tire_load_sensitivity=0.1, handbrake_torque=2500.0,
           engine_rpm=(1000, 2000, 3000, 4000, 5000, 6000, 7000), engine_torque=(250, 380, 430, 440, 420, 380, 320),
           idle_rpm=1000, redline_rpm=7000, engine_brake_torque=60.0, clutch_torque=650.0, launch_rpm=3000,
           gear_ratios=(2.92, 2.05, 1.56, 1.24, 1.0), reverse_ratio=3.0, final_drive=4.4, shift_up_rpm=6800,
           shift_down_rpm=3500, shift_time=0.1, diff_front="lsd", diff_front_preload=50.0, diff_front_bias=2.5,
           diff_rear="lsd", diff_rear_preload=50.0, diff_rear_bias=2.5, anti_roll_front=10000.0,
           anti_roll_rear=8000.0, drag_area=0.75, downforce_area=0.2, downforce_front=0.45, contact_samples=1)


def sim_spec(**changes):
    return bs.CarSpec.preset("rally").replace(**{"name": "rally_sim_test", **SIM, **changes})


def settle(fleet, seconds):
    fleet.step(int(round(seconds / fleet.dt)))


def slope(tan_theta, surface="tarmac", n=40, cell=2.0):
    """A plane rising along +x at tan θ."""
    x = np.arange(n) * cell
    return bs.Terrain.from_heights(np.repeat((x * tan_theta)[:, None], n, axis=1), cell, surfaces=surface)


# --- the anti-roll bar law ---

@ti.kernel
def _arb(inp: F2, out: F2):
    for i in range(inp.shape[0]):
        out[i, 0] = anti_roll_force(inp[i, 0], inp[i, 1], inp[i, 2])


def test_anti_roll_force_matches_numpy():
    """F = k_arb·(C_left − C_right): added to the left wheel, taken from the right."""
    rng = np.random.default_rng(41)
    n = 5000
    inp = np.stack([rng.uniform(0, 1e5, n), rng.uniform(0, 0.3, n), rng.uniform(0, 0.3, n)], 1).astype(np.float32)
    out = np.zeros((n, 1), np.float32)
    _arb(inp, out)
    x = inp.astype(np.float64)
    np.testing.assert_allclose(out[:, 0], x[:, 0] * (x[:, 1] - x[:, 2]), rtol=1e-5, atol=1e-3)
    assert (np.sign(out[:, 0]) == np.sign(inp[:, 1] - inp[:, 2]))[np.abs(inp[:, 1] - inp[:, 2]) > 1e-4].all()


# --- low speed (issue #7 §1) ---

def test_at_rest_on_flat_ground_it_neither_jitters_nor_creeps():
    """No input, engine idling in first gear: the automatic clutch is open at idle (engagement 0
    up to idle_rpm), so no drive torque; nothing pushes along the ground, so the tires' forces,
    capped at what stops the slip within a step, are 0: the car stays where it settled, to
    well under a millimetre, with every velocity ~0 and the wheels still."""
    fleet = bs.Fleet(bs.Terrain.flat(size=(60.0, 60.0), cell=2.0), sim_spec())
    fleet.place(30.0, 30.0, 0.3)
    settle(fleet, 1.0)
    p0 = fleet.state().position[0].copy()
    worst = dict(v=0.0, w=0.0, spin=0.0)
    for _ in range(8):  # 4 s, sampled every 0.5 s
        settle(fleet, 0.5)
        s = fleet.state()
        for key, value in (("v", s.velocity[0]), ("w", s.angular_velocity[0]), ("spin", s.wheel_spin_rate[0])):
            worst[key] = max(worst[key], float(np.abs(value).max()))
    s = fleet.state()
    assert np.linalg.norm(s.position[0] - p0) < 1e-4
    assert worst["v"] < 1e-4 and worst["w"] < 1e-4 and worst["spin"] < 1e-4, worst
    assert s.gear[0] == 1 and s.clutch[0] == 0.0
    assert s.engine_rpm[0] == pytest.approx(SIM["idle_rpm"], rel=0.01)  # the idle governor holds it
    assert np.abs(s.tire_force_long[0]).max() < 1.0 and np.abs(s.tire_force_lat[0]).max() < 1.0


def peak_mu(surface, f_z, f_z0, spec):
    """μ(F_z) = D·friction·(1 − ε·(F_z − F_z0)/F_z0) (pacejka.load_mu; friction 1.0 front and rear)."""
    d = surfaces.MAGIC_FORMULA[surface][2]
    return d * spec.friction_rear * max(1 - spec.tire_load_sensitivity * (f_z - f_z0) / f_z0, 0.1)


def handbrake_limit(spec, surface=surfaces.Surface.TARMAC):
    """The steepest slope (tan θ) the rear wheels alone hold, nose uphill.

    Along the slope the locked rear tires must carry m·g·sinθ; their grip is μ_r·N_r. Moments about
    the rear contact (the weight's slope component acts at the COM, h above the ground): the
    front's normal load N_f = m·g·(b_r·cosθ − h·sinθ)/l, so N_r = m·g·(b_f·cosθ + h·sinθ)/l (b_f, b_r:
    COM to front and rear axle, l the wheelbase). Holding needs μ_r·N_r >= m·g·sinθ, i.e.
        tan θ <= μ_r·(share on the braked wheels) = μ_r·(b_f + h·tanθ)/l,
    μ_r the rear tires' peak (load sensitivity at N_r/2 per wheel against the static rear load).
    Solved for tan θ by bisection. The brake torque is no limit: 2·T_handbrake/r = 15 kN > m·g."""
    l = spec.wheelbase
    b_f = l / 2 - spec.com_offset
    h = spec.com_height + 0.2  # the rally preset's 0.20 m ride height (its TOML's derivation)
    m = spec.mass
    static_rear = axle_loads(spec)[1]  # F_z0 of a rear wheel (axle_loads: per wheel)

    def holds(tan):
        th = math.atan(tan)
        n_r = m * G * (b_f * math.cos(th) + h * math.sin(th)) / l
        return peak_mu(surface, n_r / 2, static_rear, spec) * n_r >= m * G * math.sin(th)

    lo, hi = 0.0, 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    assert 2 * spec.handbrake_torque / spec.tire_radius_rear > m * G
    return lo


def hold(fleet):
    """(displacement [m], largest speed [m/s]) over 5 s after 3 s of settling."""
    settle(fleet, 3.0)
    p0 = fleet.state().position[0].copy()
    speed = 0.0
    for _ in range(10):
        settle(fleet, 0.5)
        speed = max(speed, float(np.linalg.norm(fleet.state().velocity[0])))
    return float(np.linalg.norm(fleet.state().position[0] - p0)), speed


def test_braked_car_holds_on_a_slope():
    """Nose uphill on 20° tarmac with full brakes: the four tires must carry m·g·sin20° = 0.34·m·g
    along the slope; their grip is Σ μ_i·N_i ≈ 1.0·m·g·cos20° = 0.94·m·g (tan 20° = 0.36 < μ ≈ 1,
    for any share of the load: all four wheels are braked), and the brakes' 4·brake_force =
    12.3 kN = 0.90·m·g at the ground exceeds it: the car holds, neither creeping nor jittering."""
    tan = math.tan(math.radians(20.0))
    spec = sim_spec()
    assert 4 * spec.brake_force > spec.mass * G * math.sin(math.radians(20.0))
    fleet = bs.Fleet(slope(tan), spec)
    fleet.set_controls(brake=1.0)
    fleet.place(40.0, 40.0, 0.0)
    moved, speed = hold(fleet)
    assert moved < 1e-3 and speed < 1e-3, (moved, speed)


def test_handbrake_alone_holds_on_a_slope_its_grip_can_hold():
    """At tan θ = 0.8 × the handbrake limit (handbrake_limit: tan θ ≈ 0.56, 29° on tarmac for this
    car), nose uphill, handbrake only: the rear wheels hold the car (the fronts roll free; the
    automatic clutch is open at idle). The margin covers the start: placed with the level-ground
    sag, the rear load (and grip) builds up to its slope value within ~0.2 s."""
    spec = sim_spec()
    tan = 0.8 * handbrake_limit(spec)
    assert tan == pytest.approx(0.8 * 0.557, abs=0.005)
    fleet = bs.Fleet(slope(tan), spec)
    fleet.set_controls(handbrake=1.0)
    fleet.place(40.0, 40.0, 0.0)
    moved, speed = hold(fleet)
    assert moved < 1e-3 and speed < 1e-3, (moved, speed)
    # The free front wheels stand with the car (they once turned at g·sinθ·Δt/r ≈ 0.06 rad/s,
    # toward where gravity alone would have taken their contacts).
    assert np.abs(fleet.state().wheel_spin_rate[0, :2]).max() < 0.005


def test_handbrake_alone_slides_beyond_its_limit():
    """At tan θ = 1.15 × the handbrake limit the rear grip cannot carry the slope: the car slides
    down (the locked tires then slide at less than their peak, so it keeps accelerating), far
    more than a creep: > 2 m within 4 s, downhill, rear wheels still locked."""
    spec = sim_spec()
    tan = 1.15 * handbrake_limit(spec)
    fleet = bs.Fleet(slope(tan), spec)
    fleet.set_controls(handbrake=1.0)
    fleet.place(40.0, 40.0, 0.0)
    settle(fleet, 1.0)
    x0 = fleet.state().position[0, 0]
    settle(fleet, 4.0)
    s = fleet.state()
    assert x0 - s.position[0, 0] > 2.0 and s.velocity[0, 0] < -0.5
    assert (s.wheel_spin_rate[0, 2:] == 0).all()  # the handbrake keeps the rear wheels locked


def test_pulls_away_uphill_from_the_brakes():
    """On a 15° slope (needs m·g·sin15° = 3.5 kN; AWD grip ≈ μ·m·g·cos15° = 13 kN; the clutch's
    650 N·m through first gear, 2.92 × 4.4 × 0.9 / 0.324 m, gives up to 23 kN at the ground) the car,
    held on the brakes, then given full throttle, pulls away uphill: it rolls back little while
    the clutch closes (it is open at idle) and climbs > 10 m within 4 s."""
    tan = math.tan(math.radians(15.0))
    fleet = bs.Fleet(slope(tan), sim_spec())
    fleet.set_controls(brake=1.0)
    fleet.place(30.0, 40.0, 0.0)
    settle(fleet, 2.0)
    x0 = fleet.state().position[0, 0]
    fleet.set_controls(throttle=1.0)
    lowest = x0
    for _ in range(40):  # 4 s in steps of 0.1 s
        settle(fleet, 0.1)
        lowest = min(lowest, fleet.state().position[0, 0])
    s = fleet.state()
    assert x0 - lowest < 0.1  # rolled back less than 10 cm
    assert s.position[0, 0] - x0 > 10.0 and s.velocity[0, 0] > 3.0
    assert s.position[0, 2] > 30.0 * tan + 2.0  # it really climbed


def test_reverse_gear_backs_up():
    """gear = −1 (reverse ratio 3.0 × final drive 4.4) and throttle: the driveline's ratio is
    negative, so the wheels turn backward and the car backs up along its −X, straight."""
    fleet = bs.Fleet(bs.Terrain.flat(size=(60.0, 60.0), cell=2.0), sim_spec())
    yaw = 0.7
    fleet.place(30.0, 30.0, yaw)
    settle(fleet, 0.5)
    p0 = fleet.state().position[0].copy()
    fleet.set_controls(throttle=0.5, gear=-1)
    settle(fleet, 3.0)
    s = fleet.state()
    heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    moved = s.position[0] - p0
    assert s.gear[0] == -1
    assert moved @ heading < -3.0 and s.velocity[0] @ heading < -1.0
    assert abs(moved @ np.array([-heading[1], heading[0], 0.0])) < 0.05  # straight back
    assert (s.wheel_spin_rate[0] < 0).all() and (s.drive_torque[0] < 0).all()


# --- the fleet with sim cars ---

def _terrain():
    return bs.Terrain.procedural(size=(200.0, 100.0), cell=1.0, seed=5, hill_amplitude=0.8, surface="gravel")


def test_classic_cars_are_bit_identical_beside_sim_cars():
    """Sim cars are stepped by their own kernel and flagged SIM for the classic one: the classic
    cars of a mixed fleet follow, to the bit, the same cars in a fleet of their own."""
    classic = [bs.CarSpec.preset(n) for n in ("family", "sports", "rally", "crawler")]
    sims = [sim_spec(), sim_spec(drive="rwd", abs=True, contact_samples=3)]
    x = np.array([20.0, 50.0, 80.0, 110.0])
    thr, steer, brake = np.array([0.6, 1.0, 0.4, 0.8]), np.array([0.3, -0.2, 0.5, 0.0]), np.array([0.0, 0.0, 0.2, 0.0])
    alone = bs.Fleet(_terrain(), classic)
    alone.place(x, 50.0, np.linspace(0, 1, 4))
    alone.set_controls(throttle=thr, steer=steer, brake=brake)
    order = [0, 4, 1, 2, 5, 3]  # sim cars interleaved
    mixed = bs.Fleet(_terrain(), [(classic + sims)[i] for i in order])
    xs = np.concatenate([x, [35.0, 95.0]])[order]
    mixed.place(xs, 50.0, np.concatenate([np.linspace(0, 1, 4), [2.0, -1.0]])[order])
    mixed.set_controls(throttle=np.concatenate([thr, [1.0, 0.7]])[order],
                       steer=np.concatenate([steer, [0.4, -0.6]])[order],
                       brake=np.concatenate([brake, [0.0, 0.0]])[order],
                       handbrake=np.concatenate([np.zeros(4), [0.2, 0.0]])[order])
    for n in (1, 250, 350):  # a few launches
        alone.step(n)
        mixed.step(n)
    rows = [order.index(i) for i in range(4)]
    for name in ("body", "wheel_s", "wheel_o", "flags"):
        assert np.array_equal(getattr(mixed, name)[rows], getattr(alone, name)), name
    s = mixed.state()
    assert s.sim.tolist() == [False, True, False, False, True, False]
    assert np.isnan(s.engine_rpm[rows]).all() and np.isfinite(s.engine_rpm[[1, 4]]).all()
    assert (np.linalg.norm(s.velocity[[1, 4]], axis=1) > 2.0).all()  # the sim cars drove


def test_a_diverging_sim_car_is_frozen_and_never_poisons_the_fleet():
    """Two sim cars blow up: one by physics (springs far too stiff for the step, ω·Δt ≫ 2,
    dropped onto the ground), one by an absurd state (a NaN wheel spin). Both are flagged
    diverged and frozen at their last good (finite) body state; every other car, sim or classic,
    is the same to the bit as without them, and the stiff car's outputs hold no NaN."""
    terrain = bs.Terrain.procedural(size=(200.0, 100.0), cell=1.0, seed=2, hill_amplitude=0.5)
    good = [sim_spec(), bs.CarSpec.preset("rally"), sim_spec(drive="rwd")]
    stiff = sim_spec(spring_front=5e8, spring_rear=5e8, damper_front=0.0, damper_rear=0.0)
    x = np.array([30.0, 60.0, 90.0, 120.0, 150.0])

    def run(specs, xs, poison=None):
        fleet = bs.Fleet(terrain, specs, allow_unstable=True)
        fleet.place(xs, 50.0, 0.0, height=1.0)
        if poison is not None:
            fleet.wheel_s[poison, 0, L.SPIN_RATE] = np.nan
        fleet.set_controls(throttle=0.5, steer=0.2)
        fleet.step(300)
        return fleet

    mixed = run([good[0], stiff, good[1], good[2], good[0]], x, poison=4)
    clean = run(good, x[[0, 2, 3]])
    s, c = mixed.state(), clean.state()
    assert s.diverged.tolist() == [False, True, False, False, True]
    assert not c.diverged.any()
    frozen = mixed.body[[1, 4]].copy()
    mixed.step(50)
    assert np.array_equal(mixed.body[[1, 4]], frozen)  # frozen
    assert np.isfinite(frozen).all()
    ok = [0, 2, 3]
    for name in bs.FleetState.field_names():
        value = getattr(s, name)
        if name == "time":
            continue
        if value.dtype.kind == "f":  # no NaN from the stiff car (classic cars' sim fields are NaN by design)
            assert np.isfinite(value[1]).all(), name
        assert np.array_equal(value[ok], getattr(c, name), equal_nan=value.dtype.kind == "f"), name


def test_checkpoint_with_sim_cars_continues_bit_identically(tmp_path):
    """A mixed fleet saved mid-run (mid-shift, clutch slipping, wheels spinning) and loaded
    continues exactly as one that never stopped, the sim buffers included."""
    specs = [sim_spec(), bs.CarSpec.preset("rally"), sim_spec(drive="fwd", abs=True), bs.CarSpec.preset("family"),
             sim_spec(drive="rwd", diff_rear="locked", contact_samples=2)]
    n = len(specs)

    def start():
        fleet = bs.Fleet(_terrain(), specs)
        fleet.place(np.linspace(20, 160, n), 50.0, np.linspace(0, 2, n))
        fleet.set_controls(throttle=np.linspace(0.4, 1.0, n), steer=np.linspace(-0.4, 0.4, n),
                           handbrake=[0.0, 0.0, 0.0, 0.0, 0.3], gear=[0, 0, 2, 0, 0])
        return fleet

    straight = start()
    straight.step(500)
    fleet = start()
    fleet.step(230)
    fleet.save(tmp_path / "fleet.npz")
    again = bs.Fleet.load(tmp_path / "fleet.npz")
    assert again.steps == 230 and again.specs == fleet.specs
    for name in ("sim_idx", "sim_p", "simw_p", "sim_s", "sim_o", "simw_o"):
        assert np.array_equal(getattr(again, name), getattr(fleet, name)), name
    again.step(270)
    for name in ("body", "wheel_s", "wheel_o", "flags", "ctrl", "sim_s", "sim_o", "simw_o"):
        assert np.array_equal(getattr(again, name), getattr(straight, name)), name
    assert (straight.state().gear[[0, 2, 4]] >= 1).all() and straight.state().gear[2] == 2
