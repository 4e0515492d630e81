"""Drivers: each one's controls, and the autopilot completing the proving ground with every preset."""

import math

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.physics import layout as L
from bitshox_ti.runs import drivers


def _state(n):
    fleet = bs.Fleet(bs.Terrain.flat(size=(50.0, 50.0), cell=2.0), bs.CarSpec.preset("family"), count=n)
    fleet.place(np.linspace(10, 40, n), 25.0, 0.0)
    return fleet, fleet.state()


def test_constant_driver():
    fleet, state = _state(3)
    d = drivers.ConstantDriver(0.3, 0.1, [-0.5, 0.0, 0.5])
    d.reset(fleet)
    thr, brk, steer = d.controls(1.0, state)
    np.testing.assert_array_equal(thr, [0.3] * 3)
    np.testing.assert_array_equal(brk, [0.1] * 3)
    np.testing.assert_array_equal(steer, [-0.5, 0.0, 0.5])


def test_broadcast_driver_gives_every_car_the_same_input():
    fleet, state = _state(4)
    d = drivers.BroadcastDriver()
    d.reset(fleet)
    d.set(throttle=0.8, steer=-0.2)
    thr, brk, steer = d.controls(0.0, state)
    assert (thr == 0.8).all() and (brk == 0.0).all() and (steer == -0.2).all()


def test_script_driver_interpolates_its_timeline(tmp_path):
    path = tmp_path / "lane_change.csv"
    path.write_text("# lane change\nt,throttle,steer\n0,0.5,0\n1,0.5,0.4\n2,0.2,-0.4\n3,0.2,0\n")
    d = drivers.ScriptDriver.load(path)
    fleet, state = _state(2)
    d.reset(fleet)
    for t, thr_expected, steer_expected in [(-1.0, 0.5, 0.0), (0.5, 0.5, 0.2), (1.5, 0.35, 0.0), (2.75, 0.2, -0.1), (9.0, 0.2, 0.0)]:
        thr, brk, steer = d.controls(t, state)
        np.testing.assert_allclose(thr, thr_expected)
        np.testing.assert_allclose(steer, steer_expected, atol=1e-12)
        assert (brk == 0.0).all()


@pytest.mark.parametrize("text, pattern", [
    ("t,throttle\n0,0.5\n1,x\n", r"line 3: throttle='x': must be a number"),
    ("t,throttle,gear\n0,1,2\n", r"line 1: header .*columns must be among"),
    ("t,throttle\n0,0.5\n0,0.6\n", r"keyframe 2 t=0.0: times must increase strictly"),
    ("t,throttle\n0,0.5,1\n", r"line 2: 3 values for 2 columns"),
    ("# nothing\n", r"empty script"),
])
def test_script_errors_name_file_and_line(tmp_path, text, pattern):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"bad\.csv: " + pattern):
        drivers.ScriptDriver.load(path)
    with pytest.raises(ValueError, match=r"missing\.csv: script file not found"):
        drivers.ScriptDriver.load(tmp_path / "missing.csv")


def test_control_log_replays_exactly(tmp_path):
    fleet, state = _state(3)
    log = drivers.ControlLog()
    rng = np.random.default_rng(0)
    rows = rng.uniform(0, 1, (5, 3, 3))
    for k in range(5):
        log.append(0.02 * k, rows[k, :, 0], rows[k, :, 1], rows[k, :, 2])
    log.save(tmp_path / "c.npz")
    d = drivers.ReplayDriver.load(tmp_path / "c.npz")
    d.reset(fleet)
    for k in range(5):
        out = d.controls(0.02 * k, state)
        np.testing.assert_array_equal(np.stack(out, 1), rows[k].astype(np.float32))
    np.testing.assert_array_equal(np.stack(d.controls(0.03, state), 1), rows[1].astype(np.float32))
    fleet4, _ = _state(4)
    with pytest.raises(ValueError, match=r"the log is for 3 cars, the fleet has 4"):
        d.reset(fleet4)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"junk\.npz: not a Bit Shox control log"):
        drivers.ReplayDriver.load(tmp_path / "junk.npz")


def test_control_rate_is_validated():
    with pytest.raises(ValueError, match=r"control_hz=0: must be in \[1, 1000\] Hz"):
        drivers.ConstantDriver(control_hz=0)


def test_autopilot_completes_the_proving_ground_with_every_preset():
    """One car of each preset, autopiloted down the proving ground's straight, all finish, none
    rolls, none leaves the road; each stops before the road's end."""
    from bitshox_ti.runs.run import run

    stage = bs.Stage.load("proving_ground")
    names = bs.presets()
    result = run(stage, [bs.CarSpec.preset(n) for n in names], names=names, seconds=120.0,
                 driver=drivers.AutopilotDriver(seed=1))
    for car in result["car_results"]:
        assert car["finished"], car
        assert not car["rolled"] and not car["off_terrain"]
        assert car["time_off_road_s"] == 0.0
        assert 5.0 < car["max_speed_mps"] <= 30.0 + 0.5
    assert result["sim_seconds"] < 120.0  # ended when every car had finished


def test_autopilot_keeps_its_distance_in_a_queue():
    """A queue on the straight: before the finish nobody closes within the standstill gap of the
    car ahead in its lane (cars cannot collide here, so only the driver keeps them apart; past the
    finish, cars are out of the race and others ignore them)."""
    stage = bs.Stage.load("proving_ground")
    spec = bs.CarSpec.preset("family")
    n = 6
    fleet = bs.Fleet(stage.terrain, spec, count=n)
    x, y, yaw = stage.spawn(n, seed=0)
    fleet.place(x, y, yaw)
    d = drivers.AutopilotDriver(seed=0)
    d.reset(fleet, stage)
    min_gap = np.inf
    for _ in range(1500):  # 30 s at 50 Hz
        state = fleet.state()
        fleet.set_controls(*d.controls(fleet.time, state))
        fleet.step(4)
        s, lat, _ = stage.route.project(state.position[:, 0], state.position[:, 1])
        racing = s < stage.finish_s
        s, lat = s[racing], lat[racing]
        order = np.argsort(s)
        same_lane = np.abs(np.diff(lat[order])) < spec.body_width
        gaps = np.diff(s[order])[same_lane] - spec.body_length
        if len(gaps):
            min_gap = min(min_gap, gaps.min())
    assert min_gap > 1.0


def test_autopilot_holds_cars_it_does_not_drive_and_ignores_them():
    """Parked, off-terrain and diverged cars get throttle 0, brake 1, steer 0; the controls of the
    others do not depend on where those cars stand (they neither block nor are driven)."""
    stage = bs.Stage.load("proving_ground")
    n = 8
    controls = []
    for shuffle in (False, True):
        fleet = bs.Fleet(stage.terrain, bs.CarSpec.preset("family"), count=n)
        x, y, yaw = stage.spawn(n, seed=0)
        fleet.place(x, y, yaw)
        d = drivers.AutopilotDriver(seed=0)
        d.reset(fleet, stage)
        fleet.step(20)
        held = np.array([1, 4, 6])
        if shuffle:  # the held cars elsewhere on the road
            fleet.place(x[held] + 30.0, y[held], yaw[held], cars=held)
        fleet.park(held)
        controls.append(np.stack(d.controls(fleet.time, fleet.state())))
    driven = np.setdiff1d(np.arange(n), held)
    for c in controls:
        np.testing.assert_array_equal(c[:, held], [[0.0] * 3, [1.0] * 3, [0.0] * 3])
        assert (c[0, driven] > 0).any()
    np.testing.assert_array_equal(controls[0][:, driven], controls[1][:, driven])


def test_route_tracker_keeps_still_cars_and_projects_the_rest():
    stage = bs.Stage.load("tarmac_circuit")  # closed: progress unwraps across laps
    route = stage.route
    rng = np.random.default_rng(2)
    s0 = rng.uniform(0, route.length, 50)
    p0, heading, _ = route.at(s0)
    full, partial = stage_tracker(route), stage_tracker(route)
    for t, shift in ((0.0, 0.0), (1.0, 3.0), (2.0, 7.0)):
        p, _, _ = route.at(s0 + shift)
        still = np.arange(50) % 3 == 0
        x = np.where(still, p0[:, 0], p[:, 0])
        y = np.where(still, p0[:, 1], p[:, 1])
        a = full.update(t, x, y)
        b = partial.update(t, x, y, still=still if t > 0 else None)
        np.testing.assert_allclose(b[0], a[0], atol=1e-9)
        np.testing.assert_allclose(b[1], a[1], atol=1e-9)
    off = (partial.progress - (s0 + 7.0) + route.length / 2) % route.length - route.length / 2  # laps unwrapped
    assert np.abs(off[~still]).max() < 0.05


def stage_tracker(route):
    from bitshox_ti.world.route import RouteTracker

    return RouteTracker(route, 0.0)


def _mud_run(specs, seconds, traction_control=True):
    """The autopilot on the proving ground's route laid over flat mud; (fleet, driver, states)."""
    stage = bs.Stage.load("proving_ground")
    terrain = bs.Terrain.flat(size=(820.0, 260.0), cell=2.0, surface="mud")
    fleet = bs.Fleet(terrain, specs)
    x, y, yaw = stage.spawn(len(specs), seed=0)
    fleet.place(x, y, yaw)
    d = drivers.AutopilotDriver(seed=0)
    d.reset(fleet, stage)
    states = []
    with pytest.MonkeyPatch.context() as mp:
        if not traction_control:  # no slip is ever past an infinite peak
            mp.setattr(drivers, "PEAK_SLIP", np.full_like(drivers.PEAK_SLIP, np.inf))
        for _ in range(int(seconds * 50)):
            state = fleet.state()
            fleet.set_controls(*d.controls(fleet.time, state))
            fleet.step(4)
            states.append(fleet.state())
    return fleet, d, states


def test_autopilot_traction_control_keeps_a_sim_cars_wheels_from_spinning_up():
    """Full throttle from rest on mud spins a sim car's wheels far past the Magic Formula peak
    (slip ratio ≫ 1; the automatic gearbox then shifts up on the racing engine); the autopilot's
    traction control holds the driven wheels near the peak slip and the car gets further."""
    from simcar import sim_spec

    sim = sim_spec(diff_centre="open")
    peak = drivers.PEAK_SLIP[bs.Surface.MUD]
    runs = {tc: _mud_run([sim], 6.0, traction_control=tc) for tc in (False, True)}
    moving = {tc: [s for s in states if np.linalg.norm(s.velocity[0]) > 3.0] for tc, (_, _, states) in runs.items()}
    spin = {tc: max(np.nanmax(s.slip_ratio[0]) for s in m) for tc, m in moving.items()}
    assert spin[False] > 2.0  # without it: spinning
    assert spin[True] < 2.5 * peak  # with it: near the peak (full throttle up to 0.8 × peak, none from 1.2 ×)
    distance = {tc: np.linalg.norm(states[-1].position[0, :2] - states[0].position[0, :2])
                for tc, (_, _, states) in runs.items()}
    assert distance[True] > distance[False] + 5.0


def test_autopilot_traction_control_leaves_classic_cars_controls_alone():
    """In a mixed fleet the traction control changes only the sim cars' throttle: the classic cars'
    controls are bit-identical with and without it."""
    from simcar import sim_spec

    specs = [bs.CarSpec.preset("rally"), sim_spec(diff_centre="open"), bs.CarSpec.preset("sports")]
    fleet, d, states = _mud_run(specs, 1.5, traction_control=False)  # the sim car's wheels spinning now
    state = fleet.state()
    with_tc = np.stack(d.controls(fleet.time, state))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(drivers, "PEAK_SLIP", np.full_like(drivers.PEAK_SLIP, np.inf))
        without = np.stack(d.controls(fleet.time, state))
    np.testing.assert_array_equal(with_tc[:, [0, 2]], without[:, [0, 2]])
    np.testing.assert_array_equal(with_tc[1:, 1], without[1:, 1])  # brake and steer as they were
    assert with_tc[0, 1] < without[0, 1]  # the spinning sim car's throttle is cut


def test_autopilot_stability_control_countersteers_a_sliding_sim_car():
    """A sim car moving at 15 m/s with its velocity 0.2 rad (4·SLIDE_ANGLE) to the right of its
    heading slides: the autopilot gives it no throttle and points its front wheels along the
    velocity, road-wheel angle β = −0.2 rad (steer β/max_steer); at 0.02 rad (inside SLIDE_ANGLE),
    and for a classic car sliding the same, the controls are those of the autopilot without it."""
    from bitshox_ti.base import quat

    stage = bs.Stage.load("proving_ground")
    specs = [bs.CarSpec.preset("sports_sim"), bs.CarSpec.preset("sports_sim"), bs.CarSpec.preset("sports")]
    fleet = bs.Fleet(stage.terrain, specs)
    x, y, yaw = stage.spawn(3, seed=0)
    fleet.place(x, y, yaw, speed=15.0)
    d = drivers.AutopilotDriver(seed=0)
    d.reset(fleet, stage)
    for car, beta in ((0, -0.2), (1, -0.02), (2, -0.2)):  # velocity turned right of the heading by |β|
        v = fleet.body[car, L.VEL:L.VEL + 3].astype(np.float64)
        fleet.body[car, L.VEL:L.VEL + 3] = quat.rotate(quat.about_axis(2, beta), v)
    state = fleet.state()
    throttle, brake, steer = d.controls(fleet.time, state)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(drivers, "SLIDE_ANGLE", 1e9)  # never sliding
        plain = np.stack(d.controls(fleet.time, state))
    assert throttle[0] == 0.0
    assert steer[0] == pytest.approx(-0.2 / math.radians(specs[0].max_steer_deg), rel=0.02)
    np.testing.assert_array_equal(np.stack([throttle, brake, steer])[:, 1:], plain[:, 1:])
