"""The whole step kernel against the plain NumPy step (reference.step) on the same cars."""

import numpy as np
import pytest
from fleets import mixed_fleet

import bitshox_ti as bs
from bitshox_ti import fleet as fleet_module
from bitshox_ti import reference as ref
from bitshox_ti.model.surfaces import FRICTION
from bitshox_ti.physics import layout as L
from bitshox_ti.physics.lanes import LANE_CHOICES


def _reference_step(fleet, steps):
    buffers = {k: getattr(fleet, k).copy() for k in ("body", "wheel_s", "flags", "wheel_o")}
    ref.step(fleet.car_p, fleet.wheel_p, buffers["body"], buffers["wheel_s"], fleet.ctrl, buffers["flags"],
             buffers["wheel_o"], fleet.terrain, FRICTION.astype(np.float64), fleet.dt, steps)
    return buffers


@pytest.mark.parametrize("stage", ["rock_garden", "gravel_forest"])
def test_one_step_matches_numpy(stage):
    # From the same state, one step of the f32 kernel and of the f64 NumPy step agree to f32
    # rounding: coordinates of ~300 m carry ~3e-5 m of it, which reaches ray lengths and
    # compressions.
    fleet = mixed_fleet(stage, 600, seed=3)
    fleet.step(2)  # leave the placed state: the damper's L_{t−1} and the contacts are live
    expected = _reference_step(fleet, 1)
    fleet.step(1)
    np.testing.assert_array_equal(fleet.flags, expected["flags"])
    b, e = fleet.body, expected["body"]
    np.testing.assert_allclose(b[:, L.POS:L.POS + 3], e[:, L.POS:L.POS + 3], atol=1e-4)
    np.testing.assert_allclose(b[:, L.QUAT:L.QUAT + 4], e[:, L.QUAT:L.QUAT + 4], atol=1e-5)
    np.testing.assert_allclose(b[:, L.VEL:L.VEL + 3], e[:, L.VEL:L.VEL + 3], atol=2e-3)
    np.testing.assert_allclose(b[:, L.OMEGA:L.OMEGA + 3], e[:, L.OMEGA:L.OMEGA + 3], atol=2e-3)
    wo, we = fleet.wheel_o, expected["wheel_o"]
    np.testing.assert_array_equal(wo[..., L.CONTACT], we[..., L.CONTACT])
    np.testing.assert_array_equal(wo[..., L.SURFACE], we[..., L.SURFACE])
    np.testing.assert_allclose(wo[..., L.COMPRESSION], we[..., L.COMPRESSION], atol=1e-4)
    # A length off by δL = 3e-5 m moves the damper force by s_d·δL/Δt (~30 N at s_d = 5000 N·s/m)
    # and every load-proportional force with it.
    np.testing.assert_allclose(wo[..., L.F_SUSPENSION:L.F_BRAKE + 3], we[..., L.F_SUSPENSION:L.F_BRAKE + 3],
                               rtol=2e-3, atol=50.0)
    np.testing.assert_allclose(wo[..., L.CENTER:L.NORMAL + 3], we[..., L.CENTER:L.NORMAL + 3], atol=1e-4)
    np.testing.assert_allclose(fleet.wheel_s, expected["wheel_s"], atol=1e-3)
    # The sample exercises every stage: contacts, misses, brakes, box contacts.
    assert 0 < wo[..., L.CONTACT].mean() < 1
    assert np.abs(wo[..., L.F_BRAKE:L.F_BRAKE + 3]).max() > 0
    assert ((fleet.flags & L.ROLLED) != 0).sum() >= 600 // 10


def test_short_run_tracks_numpy():
    # 0.5 s of driving on the smooth proving ground: the two stay within a millimetre.
    fleet = mixed_fleet("proving_ground", 200, seed=5)
    fleet.step(2)
    expected = _reference_step(fleet, 100)
    fleet.step(100)
    np.testing.assert_array_equal(fleet.flags, expected["flags"])
    np.testing.assert_allclose(fleet.body[:, L.POS:L.POS + 3], expected["body"][:, L.POS:L.POS + 3], atol=1e-3)
    np.testing.assert_allclose(fleet.body[:, L.VEL:L.VEL + 3], expected["body"][:, L.VEL:L.VEL + 3], atol=1e-2)


def test_lane_groups_compute_exactly_what_the_scalar_path_computes(monkeypatch):
    # Both kernels step lane groups of W cars (bitshox_ti.physics.lanes); W = 1 is one car per loop
    # iteration. Every W gives the same bits, and the serial loops small fleets use (both kernels;
    # the last run makes both parallel) the parallel ones': a fleet that is no multiple of W (a last,
    # partial group), sim cars interleaved (skipped lanes), parked cars, cars placed on their roof
    # (body contact), and cars that leave the terrain mid-launch (lanes that stop while the group
    # goes on).
    t = bs.Stage.load("rock_garden").terrain
    n = 203
    names = ["family", "rally_sim", "sports", "crawler", "rally", "family_sim"]
    rng = np.random.default_rng(21)
    (x0, x1), (y0, y1) = t.extent
    x, y = rng.uniform(x0 + 5, x1 - 5, n), rng.uniform(y0 + 5, y1 - 5, n)
    x[:6] = x1 - 1.0  # heading out of the grid at speed
    results = []
    for lanes, serial in [(w, True) for w in LANE_CHOICES] + [(8, False)]:
        for name in ("CLASSIC_SERIAL_BELOW", "SIM_SERIAL_BELOW"):  # serial loops, then both parallel
            monkeypatch.setattr(fleet_module, name, n + 1 if serial else 0)
        fleet = bs.Fleet(t, [bs.CarSpec.preset(names[i % len(names)]) for i in range(n)])
        fleet.lanes = lanes
        yaw = np.where(np.arange(n) < 6, 0.0, np.linspace(-np.pi, np.pi, n))
        fleet.place(x, y, yaw, speed=np.where(np.arange(n) < 6, 30.0, 10.0))
        roof = np.arange(10, n, 17)
        fleet.place(x[roof], y[roof], 0.0, height=0.4, roll=np.pi, cars=roof)
        fleet.park(np.arange(7, n, 23))
        controls = np.random.default_rng(5)
        for _ in range(6):
            fleet.set_controls(throttle=controls.uniform(0, 1, n),
                               brake=controls.uniform(0, 1, n) * (controls.random(n) < 0.3),
                               steer=controls.uniform(-1, 1, n))
            fleet.step(13)
        results.append({k: getattr(fleet, k).copy() for k in ("body", "wheel_s", "wheel_o", "flags", "sim_s",
                                                               "sim_o", "simw_o")})
    flags = results[0]["flags"]
    assert (flags & L.OFF_TERRAIN).any() and (flags & L.PARKED).any()
    for other in results[1:]:
        for name, a in results[0].items():
            np.testing.assert_array_equal(other[name], a, err_msg=name)
