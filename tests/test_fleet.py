"""The Fleet API: construction, placing, controls, stepping, state, and its errors."""

import math
import subprocess
import sys

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.physics import figures
from bitshox_ti.physics.figures import static_compression


@pytest.fixture
def terrain():
    return bs.Terrain.flat(size=(100.0, 60.0), cell=2.0)


@pytest.fixture
def rally():
    return bs.CarSpec.preset("rally")


def test_construction_errors(terrain, rally):
    with pytest.raises(ValueError, match="terrain: expected a bitshox_ti.Terrain"):
        bs.Fleet("flat", rally)
    with pytest.raises(ValueError, match="count=0: must be a positive integer"):
        bs.Fleet(terrain, rally, count=0)
    with pytest.raises(ValueError, match=r"count=3: must be None or len\(specs\)=2"):
        bs.Fleet(terrain, [rally, rally], count=3)
    with pytest.raises(ValueError, match="specs: the fleet needs at least one car"):
        bs.Fleet(terrain, [])
    with pytest.raises(ValueError, match=r"specs\[1\]: expected a CarSpec, got str"):
        bs.Fleet(terrain, [rally, "rally"])
    for dt in (0.0, -1e-3, 0.05, float("nan")):
        with pytest.raises(ValueError, match=r"dt=.*: must be a physics step in \(0, 0.02\] seconds"):
            bs.Fleet(terrain, rally, dt=dt)
    fleet = bs.Fleet(terrain, rally, count=3, dt=0.004)
    assert fleet.n_cars == 3 and fleet.dt == 0.004 and fleet.time == 0.0


def test_step_requires_placing_and_a_valid_count(terrain, rally):
    fleet = bs.Fleet(terrain, rally, count=2)
    with pytest.raises(RuntimeError, match=r"car 0 has not been placed"):
        fleet.step()
    fleet.place(20.0, 30.0, 0.0, cars=[0])
    with pytest.raises(RuntimeError, match=r"car 1 has not been placed"):
        fleet.step()
    fleet.place(40.0, 30.0, 0.0, cars=[1])
    for n in (-1, 1.5, True, 2**32 + 1):
        with pytest.raises(ValueError, match=r"n=.*: must be an integer number of steps in \[0, 2147483647\]"):
            fleet.step(n)
    fleet.step(3)
    assert fleet.steps == 3 and fleet.time == pytest.approx(3 * fleet.dt)


def test_controls_validated_and_clamped(terrain, rally):
    fleet = bs.Fleet(terrain, rally, count=3)
    fleet.set_controls(throttle=[2.0, 0.5, -1.0], brake=7.0, steer=[-3.0, 0.25, 1.5])
    np.testing.assert_array_equal(fleet.ctrl[:, 0], [1.0, 0.5, 0.0])
    np.testing.assert_array_equal(fleet.ctrl[:, 1], [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(fleet.ctrl[:, 2], [-1.0, 0.25, 1.0])
    with pytest.raises(ValueError, match=r"throttle\[1\]=nan: must be finite"):
        fleet.set_controls(throttle=[0.0, float("nan"), 0.0])
    with pytest.raises(ValueError, match=r"steer: shape \(2,\) does not match the 3 cars"):
        fleet.set_controls(steer=[0.0, 0.1])
    with pytest.raises(ValueError, match=r"brake=inf|brake\[0\]=inf: must be finite"):
        fleet.set_controls(brake=float("inf"))
    with pytest.raises(ValueError, match=r"throttle='full': must be a real number or an array of 3 real numbers"):
        fleet.set_controls(throttle="full")
    for bad in ("0.3", 0.5 + 2j, None, 10**400, np.array(["1", "2", "3"])):
        with pytest.raises(ValueError, match=r"throttle=.*: must be a real number"):
            fleet.set_controls(throttle=bad)
    with pytest.raises(ValueError, match=r"steer\[0\]=1e\+31: must be finite and within ±1e\+30"):
        fleet.set_controls(steer=1e31)
    with pytest.raises(ValueError, match=r"steer: shape \(3, 1\)"):
        fleet.set_controls(steer=np.zeros((3, 1)))


def test_place_errors_name_the_car(terrain, rally):
    fleet = bs.Fleet(terrain, rally, count=2)
    with pytest.raises(ValueError, match=r"car 1 at x=150.0, y=30.0 is outside the terrain \(x in \[0.0, 100.0\]"):
        fleet.place([20.0, 150.0], 30.0, 0.0)
    with pytest.raises(ValueError, match=r"yaw\[0\]=nan: must be finite"):
        fleet.place(20.0, 30.0, [float("nan"), 0.0])
    with pytest.raises(ValueError, match=r"cars: index out of range for 2 cars: 5"):
        fleet.place(20.0, 30.0, 0.0, cars=[5])
    with pytest.raises(ValueError, match=r"speed\[0\]=1e\+300: must be finite and within ±75"):
        fleet.place(20.0, 30.0, 0.0, speed=1e300)
    with pytest.raises(ValueError, match=r"height\[1\]=-1.0: must be > 0"):
        fleet.place(20.0, 30.0, 0.0, height=[1.0, -1.0])
    fleet.place([], [], [], cars=[])  # placing nobody is a no-op


def test_place_at_rest_on_a_tilted_terrain_starts_at_static_sag():
    """Standing on a 10° slope the car is tilted to the ground under its wheels (its pitch on level
    ground plus the slope) and each spring starts at its level-ground static compression."""
    def pitch_on(heights):
        fleet = bs.Fleet(bs.Terrain.from_heights(heights, 2.0), bs.CarSpec.preset("family"))
        fleet.set_controls(brake=1.0)
        fleet.place(40.0, 40.0, 0.0)
        fleet.step(1)
        s = fleet.state()
        return -math.asin(bs.quat.rotate(s.orientation[0], np.array([1.0, 0, 0]))[2]), fleet, s

    h = np.repeat((np.arange(40) * 2.0 * math.tan(math.radians(10)))[:, None], 40, axis=1)
    level, _, _ = pitch_on(np.zeros_like(h))
    pitch, fleet, s = pitch_on(h)
    assert pitch == pytest.approx(level - math.radians(10), abs=1e-4)  # nose up the slope
    assert s.wheel_contact[0].all()
    np.testing.assert_allclose(s.wheel_compression[0], static_compression([fleet.specs[0]])[0], atol=0.01)


def test_wheel_outputs_for_visuals(terrain):
    """Wheel centre at the spring's end, one tire radius above the contact; steer angle on the
    front wheels only; a rolling wheel spins at v/r."""
    spec = bs.CarSpec.preset("sports")
    fleet = bs.Fleet(terrain, spec)
    fleet.place(20.0, 30.0, 0.0, speed=5.0)
    fleet.set_controls(steer=0.5)
    fleet.step(2)
    s = fleet.state()
    dist = np.linalg.norm(s.wheel_center[0] - s.contact_point[0], axis=1)
    np.testing.assert_allclose(dist, [spec.tire_radius_front] * 2 + [spec.tire_radius_rear] * 2, rtol=1e-4)
    np.testing.assert_allclose(s.wheel_steer[0], [0.5 * math.radians(spec.max_steer_deg)] * 2 + [0, 0], rtol=1e-6)
    np.testing.assert_allclose(s.contact_normal[0], [[0, 0, 1]] * 4, atol=1e-6)
    assert (s.wheel_surface[0] == bs.Surface.TARMAC).all()
    assert s.wheel_spin_rate[0, 2] == pytest.approx(5.0 / spec.tire_radius_rear, rel=0.01)
    assert ((s.wheel_spin[0] >= 0) & (s.wheel_spin[0] < 2 * math.pi)).all()


def test_car_leaving_the_grid_is_flagged_and_frozen(terrain, rally):
    fleet = bs.Fleet(terrain, rally, count=2)
    fleet.place([90.0, 20.0], [30.0, 30.0], 0.0, speed=[15.0, 0.0])
    fleet.step(400)
    s = fleet.state()
    assert s.off_terrain.tolist() == [True, False]
    assert np.isfinite(s.position).all() and np.isfinite(s.velocity).all()
    frozen = s.position[0].copy()
    fleet.step(100)
    np.testing.assert_array_equal(fleet.state().position[0], frozen)


def test_state_is_a_copy(terrain, rally):
    fleet = bs.Fleet(terrain, rally)
    fleet.place(20.0, 30.0, 0.0)
    s = fleet.state()
    s.position[0, 0] = 1e6
    assert fleet.state().position[0, 0] == pytest.approx(20.0, abs=0.5)


def test_host_float_maths_keeps_subnormals_after_init(terrain, rally):
    """Taichi's init sets flush-to-zero on the calling thread; the runtime restores it."""
    fleet = bs.Fleet(terrain, rally)
    fleet.place(20.0, 30.0, 0.0)
    fleet.step(2)
    assert float("2.2e-309") > 0.0
    assert 5e-324 / 2 == 0.0 and 1e-308 / 10 > 0.0


def test_init_arguments():
    with pytest.raises(ValueError, match=r"threads=0: must be a positive integer or None"):
        bs.init(threads=0)
    bs.init()  # idempotent


def _run(code):
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)


def test_import_and_first_use_print_nothing():
    r = _run("import bitshox_ti as bs\n"
             "f = bs.Fleet(bs.Terrain.flat(size=(20.0, 20.0)), bs.CarSpec.preset('family'))\n"
             "f.place(10.0, 10.0, 0.0); f.step(2)")
    assert r.returncode == 0, r.stderr
    assert r.stdout == "" and r.stderr == ""


def test_results_identical_for_one_and_two_threads():
    code = ("import sys, hashlib, numpy as np, bitshox_ti as bs\n"
            "bs.init(threads=int(sys.argv[1]))\n"
            "t = bs.Terrain.procedural(size=(200.0, 200.0), cell=1.0, seed=5, hill_amplitude=1.0)\n"
            "specs = [bs.CarSpec.preset(n) for n in bs.presets()] * 16\n"
            "f = bs.Fleet(t, specs)\n"
            "n = len(specs)\n"
            "f.place(np.linspace(30, 170, n), 100.0, np.linspace(0, 6, n))\n"
            "f.set_controls(throttle=np.linspace(0, 1, n), steer=np.linspace(-0.3, 0.3, n))\n"
            "f.step(400)\n"
            "print(hashlib.sha256(f.body.tobytes() + f.wheel_o.tobytes()).hexdigest())\n")
    out = [subprocess.run([sys.executable, "-c", code, str(k)], capture_output=True, text=True, timeout=600)
           for k in (1, 2)]
    for r in out:
        assert r.returncode == 0, r.stderr
    assert out[0].stdout == out[1].stdout


def test_a_diverging_car_is_frozen_and_never_poisons_the_fleet():
    """A car whose spring is far too stiff for the step (ω·Δt ≫ 2), dropped onto the ground,
    blows up: it is flagged diverged and frozen at its last good (finite) state, and every other
    car's trajectory is the same, to the bit, as without it."""
    terrain = bs.Terrain.procedural(size=(200.0, 100.0), cell=1.0, seed=2, hill_amplitude=0.5)
    good = [bs.CarSpec.preset(n) for n in ("family", "rally", "sports")]
    bad = bs.CarSpec.preset("rally").replace(spring_front=5e8, spring_rear=5e8, damper_front=0.0, damper_rear=0.0)
    x = np.array([40.0, 80.0, 120.0, 160.0])

    def run(specs, xs):
        fleet = bs.Fleet(terrain, specs, allow_unstable=True)
        fleet.place(xs, 50.0, 0.0, height=1.5)
        fleet.set_controls(throttle=0.5, steer=0.2)
        fleet.step(300)
        return fleet.state()

    mixed = run(good[:2] + [bad] + good[2:], x)
    clean = run(good, x[[0, 1, 3]])
    assert mixed.diverged.tolist() == [False, False, True, False]
    assert not clean.diverged.any()
    for field in ("position", "orientation", "velocity", "angular_velocity", "suspension_force", "wheel_center"):
        arr = getattr(mixed, field)
        assert np.isfinite(arr).all(), field
        assert np.array_equal(arr[[0, 1, 3]], getattr(clean, field)), field


def test_specs_unstable_at_the_step_are_refused_with_number_and_bound(terrain, rally):
    """Semi-implicit Euler on a corner (ω² = k/m, γ = c/m) is stable iff (ω·dt)² + 2·γ·dt < 4."""
    stiff = rally.replace(spring_front=5e8)
    with pytest.raises(ValueError, match=r"car 1 \(rally\): the front suspension \(spring_front=5e\+08 N/m.*"
                                         r"stability number \(ω·dt\)² \+ 2·γ·dt = [0-9.]+; the integrator is stable "
                                         r"only below 4"):
        bs.Fleet(terrain, [rally, stiff])
    m_front = figures.axle_loads(rally)[0] / 9.81
    # Just inside the bound at the largest step: a warning that names the margin.
    k = 3.0 * m_front / 0.02**2 - rally.mass / 4 * 40.0**2
    edgy = rally.replace(spring_front=k, damper_front=0.0)
    with pytest.warns(RuntimeWarning, match=r"within a factor 1.3 of the stability bound 4"):
        bs.Fleet(terrain, edgy, dt=0.02)
    number, axle = figures.stability_number(edgy, 0.02)
    assert number == pytest.approx(3.0) and axle == "front"
    for name in bs.presets():  # every preset is far inside the bound at the default step
        assert figures.stability_number(bs.CarSpec.preset(name), bs.DEFAULT_DT)[0] < 0.25


def test_checkpoint_continues_bit_identically(tmp_path):
    """A fleet saved mid-run and loaded continues exactly as one that never stopped."""
    terrain = bs.Terrain.procedural(size=(150.0, 100.0), cell=1.0, seed=4, hill_amplitude=1.0, surface="gravel")
    specs = [bs.CarSpec.preset(n) for n in bs.presets()] * 2
    n = len(specs)

    def start():
        fleet = bs.Fleet(terrain, specs)
        fleet.place(np.linspace(20, 130, n), 50.0, np.linspace(0, 3, n))
        fleet.set_controls(throttle=np.linspace(0.2, 1.0, n), steer=np.linspace(-0.5, 0.5, n))
        return fleet

    straight = start()
    straight.step(500)
    fleet = start()
    fleet.step(200)
    fleet.save(tmp_path / "fleet.npz")
    again = bs.Fleet.load(tmp_path / "fleet.npz")
    assert again.steps == 200 and again.specs == fleet.specs and again.dt == fleet.dt
    again.step(300)
    for name in ("body", "wheel_s", "wheel_o", "flags", "ctrl"):
        assert np.array_equal(getattr(again, name), getattr(straight, name)), name
    assert again.time == straight.time
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match=r"junk\.npz: not a Bit Shox fleet checkpoint \(\.npz\)"):
        bs.Fleet.load(tmp_path / "junk.npz")
    with pytest.raises(ValueError, match=r"nope\.npz: fleet checkpoint not found"):
        bs.Fleet.load(tmp_path / "nope.npz")


def test_state_is_a_snapshot_whatever_is_read_when():
    # Fields are converted on first read, from copies taken when the snapshot was made.
    fleet = bs.Fleet(bs.Terrain.flat(size=(60.0, 60.0), cell=2.0), bs.CarSpec.preset("rally"), count=2)
    fleet.place([20.0, 30.0], 30.0, 0.0)
    fleet.set_controls(throttle=1.0)
    fleet.step(10)
    early = fleet.state()
    position_then = early.position.copy()
    expected = {k: getattr(fleet.state(), k) for k in bs.FleetState.field_names()}
    fleet.step(400)
    late = fleet.state()
    assert late.position[0, 0] > position_then[0, 0] + 1.0  # the fleet moved on
    for k, v in expected.items():  # early's other fields, read only now, are still those of then
        np.testing.assert_array_equal(getattr(early, k), v)
    with pytest.raises(AttributeError, match="read-only"):
        early.position = None
