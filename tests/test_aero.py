"""The sim model's resistances (bitshox_ti.physics.aero) against plain NumPy written from the module's
docstrings, on seeded random inputs through a small test kernel, and the packed coefficients."""

import numpy as np
import taichi as ti

import bitshox_ti as bs
from bitshox_ti.kernels.packing import pack_sim_params
from bitshox_ti.physics import aero
from bitshox_ti.physics import layout as L

F2 = ti.types.ndarray(dtype=ti.f32, ndim=2)


@ti.kernel
def _eval(inp: F2, out: F2):
    for i in range(inp.shape[0]):
        v = ti.Vector([inp[i, 0], inp[i, 1], inp[i, 2]])
        f = aero.drag_force(v, inp[i, 3])
        for j in ti.static(range(3)):
            out[i, j] = f[j]
        out[i, 3] = aero.downforce(inp[i, 4], inp[i, 5])
        out[i, 4] = aero.rolling_torque(inp[i, 6], inp[i, 7], inp[i, 8])


def test_drag_downforce_and_rolling_resistance_match_numpy():
    rng = np.random.default_rng(31)
    n = 5000
    vel = rng.normal(0, 1, (n, 3)) * rng.choice([0.0, 0.1, 10.0, 60.0], (n, 1))
    cols = [vel[:, 0], vel[:, 1], vel[:, 2],
            0.5 * aero.AIR_DENSITY * rng.uniform(0, 1.2, n),  # ½·ρ·C_d·A [kg/m]
            rng.normal(0, 40, n), 0.5 * aero.AIR_DENSITY * rng.uniform(0, 3, n),  # v_x, ½·ρ·C_L·A
            rng.uniform(0, 0.06, n), rng.uniform(0, 2e4, n), rng.uniform(0.2, 0.45, n)]  # c_rr, F_z, r
    inp = np.stack(cols, 1).astype(np.float32)
    out = np.zeros((n, 5), np.float32)
    _eval(inp, out)
    x = inp.astype(np.float64)
    v = x[:, :3]
    speed = np.linalg.norm(v, axis=1)
    drag = -x[:, 3:4] * speed[:, None] * v  # −½·ρ·C_d·A·|v|·v
    np.testing.assert_allclose(out[:, :3], drag, rtol=1e-5, atol=1e-4)
    # |F| = ½·ρ·C_d·A·v², against the motion.
    moving = speed > 1.0
    np.testing.assert_allclose(np.linalg.norm(out[moving, :3], axis=1), x[moving, 3] * speed[moving] ** 2, rtol=1e-5)
    assert (np.sum(out[moving, :3] * v[moving], axis=1) <= 0).all()
    np.testing.assert_allclose(out[:, 3], x[:, 5] * x[:, 4] ** 2, rtol=1e-5, atol=1e-5)  # even in v_x, >= 0
    np.testing.assert_allclose(out[:, 4], x[:, 6] * x[:, 7] * x[:, 8], rtol=1e-5, atol=1e-6)


def test_packed_coefficients_are_half_rho_times_the_areas():
    """½·ρ·C_d·A and ½·ρ·C_L·A with ρ = 1.225 kg/m³ (ISA sea level), as the kernel reads them."""
    assert aero.AIR_DENSITY == 1.225
    rally = bs.CarSpec.preset("rally")
    sim = dict(model="sim", throttle_force=None, wheel_inertia_front=1.2, wheel_inertia_rear=1.2,
               engine_rpm=(1000, 4000, 7000), engine_torque=(250, 440, 320), idle_rpm=1000, redline_rpm=7000,
               clutch_torque=650.0, launch_rpm=3000, gear_ratios=(2.92, 2.05, 1.56), reverse_ratio=3.0,
               final_drive=4.4, shift_up_rpm=6800, shift_down_rpm=3500)
    spec = rally.replace(**sim, drag_area=0.75, downforce_area=0.2, downforce_front=0.45)
    sim_p, _ = pack_sim_params([spec])
    np.testing.assert_allclose(sim_p[0, L.DRAG], 0.5 * 1.225 * 0.75, rtol=1e-6)
    np.testing.assert_allclose(sim_p[0, L.DOWNFORCE], 0.5 * 1.225 * 0.2, rtol=1e-6)
    np.testing.assert_allclose(sim_p[0, L.DOWNFORCE_FRONT], 0.45, rtol=1e-6)
