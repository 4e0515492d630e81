"""Specs into the kernels' parameter buffers (bitshox_ti.kernels.packing): each column holds what
the spec says, derived here from the spec's own fields."""

import math

import numpy as np
import pytest
from simcar import sim_spec

import bitshox_ti as bs
from bitshox_ti.kernels.packing import DIFF_CODE, pack_params, pack_sim_params
from bitshox_ti.physics import layout as L
from bitshox_ti.physics.body import CONTACT_OMEGA, CONTACT_ZETA
from bitshox_ti.physics.figures import BUMP_OMEGA, axle_loads

F32 = dict(rtol=1e-6, atol=1e-6)


def test_car_and_wheel_columns():
    s = bs.CarSpec.preset("rally")
    car_p, wheel_p = pack_params([s])
    c, w = car_p[0], wheel_p[0]
    assert car_p.dtype == np.float32 and car_p.shape == (1, L.CAR_P) and wheel_p.shape == (1, 4, L.WHEEL_P)
    np.testing.assert_allclose(c[L.MASS] * c[L.INV_MASS], 1.0, **F32)
    np.testing.assert_allclose(c[L.INERTIA:L.INERTIA + 3] * c[L.INV_INERTIA:L.INV_INERTIA + 3], 1.0, **F32)
    np.testing.assert_allclose(2 * c[L.BOX_HALF:L.BOX_HALF + 3], (s.body_length, s.body_width, s.body_height), **F32)
    np.testing.assert_allclose(c[L.MAX_STEER], math.radians(s.max_steer_deg), **F32)
    # A quarter of the car on each corner's contact spring at CONTACT_OMEGA, damped at CONTACT_ZETA.
    k = c[L.CONTACT_K]
    np.testing.assert_allclose(k, s.mass / 4 * CONTACT_OMEGA**2, rtol=1e-6)
    np.testing.assert_allclose(c[L.CONTACT_C], 2 * CONTACT_ZETA * math.sqrt(k * s.mass / 4), rtol=1e-6)
    # FL, FR, RL, RR: front ahead of the centre of mass by wheelbase/2 − com_offset, left at +y.
    x = w[:, L.MOUNT]
    assert x[0] == x[1] > 0 > x[2] == x[3]
    np.testing.assert_allclose(x[0] - x[2], s.wheelbase, **F32)
    np.testing.assert_allclose(w[:, L.MOUNT + 1], np.array([1, -1, 1, -1]) * np.repeat([s.track_front, s.track_rear], 2) / 2,
                               **F32)
    axis = w[:, L.AXIS:L.AXIS + 3]
    np.testing.assert_allclose(np.linalg.norm(axis, axis=1), 1.0, **F32)  # unit, pointing down
    assert (axis[:, 2] < 0).all() and (axis[:, 0] == 0).all()
    assert w[:, L.STEERED].tolist() == [1, 1, 0, 0]
    assert w[:, L.POWERED].tolist() == [float(p) for p in s.drive.powered]
    np.testing.assert_allclose(w[:, L.SPRING], np.repeat([s.spring_front, s.spring_rear], 2), **F32)
    np.testing.assert_allclose(w[:, L.BUMP_K], s.mass / 4 * BUMP_OMEGA**2, rtol=1e-6)


def test_cars_that_share_a_spec_share_its_packing():
    a, b = bs.CarSpec.preset("rally"), bs.CarSpec.preset("family")
    car_p, wheel_p = pack_params([a, b, a, a, b])
    assert np.array_equal(car_p[0], car_p[2]) and np.array_equal(car_p[1], car_p[4])
    assert np.array_equal(pack_params([b])[1][0], wheel_p[1])


@pytest.mark.parametrize("drive", ["fwd", "rwd", "awd"])
def test_sim_columns(drive):
    s = sim_spec(drive=drive)
    sim_p, simw_p = pack_sim_params([s])
    p, w = sim_p[0], simw_p[0]
    n = int(p[L.CURVE_N])
    assert n == len(s.engine_rpm) and int(p[L.N_GEARS]) == len(s.gear_ratios)
    np.testing.assert_allclose(p[L.CURVE_SPEED:L.CURVE_SPEED + n] * 60 / (2 * math.pi), s.engine_rpm, rtol=1e-6)
    np.testing.assert_allclose(p[L.REDLINE] * 60 / (2 * math.pi), s.redline_rpm, rtol=1e-6)
    # The driveline's torque goes all to the driven wheels, half to each of an axle's two.
    np.testing.assert_allclose(w[:, L.DRIVE_SHARE].sum(), 1.0, **F32)
    powered = np.array(s.drive.powered)
    assert (w[~powered, L.DRIVE_SHARE] == 0).all()
    # An undriven axle has no differential: its three columns stay zero.
    front, rear = powered[0], powered[2]
    for col, axle, driven in ((L.DIFF_FRONT, "front", front), (L.DIFF_REAR, "rear", rear),
                              (L.DIFF_CENTRE, "centre", front and rear)):
        if driven:
            bias = getattr(s, f"diff_{axle}_bias")
            np.testing.assert_allclose(p[col:col + 3], (DIFF_CODE[getattr(s, f"diff_{axle}")],
                                                        getattr(s, f"diff_{axle}_preload"), (bias - 1) / (bias + 1)),
                                       rtol=1e-6)
        else:
            assert (p[col:col + 3] == 0).all(), axle
    # Brakes: the front share of 2·brake_force·r split over the two front wheels, the rest behind.
    r = np.repeat([s.tire_radius_front, s.tire_radius_rear], 2)
    np.testing.assert_allclose((w[:, L.BRAKE_TORQUE] / r).sum(), 4 * s.brake_force, rtol=1e-6)
    np.testing.assert_allclose(w[:2, L.BRAKE_TORQUE] / r[:2], 2 * s.brake_bias_front * s.brake_force, rtol=1e-6)
    assert w[:2, L.HANDBRAKE_TORQUE].tolist() == [0, 0] and (w[2:, L.HANDBRAKE_TORQUE] == s.handbrake_torque).all()
    np.testing.assert_allclose(w[:, L.NOMINAL_LOAD], np.repeat(axle_loads(s), 2), rtol=1e-6)
