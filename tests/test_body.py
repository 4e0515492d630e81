"""Rigid-body step and body-box contact against the plain NumPy reference."""

import numpy as np
import taichi as ti

import bitshox_ti as bs
from bitshox_ti import reference as ref
from bitshox_ti.kernels.classic import vec3_of as vec3
from bitshox_ti.physics import body

F1 = ti.types.ndarray(dtype=ti.f32, ndim=1)
F2 = ti.types.ndarray(dtype=ti.f32, ndim=2)
I2 = ti.types.ndarray(dtype=ti.i32, ndim=2)


@ti.kernel
def _integrate(inp: F2, out: F2):
    for i in range(inp.shape[0]):
        q = ti.Vector([inp[i, 3], inp[i, 4], inp[i, 5], inp[i, 6]])
        r = body.quat_to_matrix(q)
        pos, q2, vel, omega = body.integrate(vec3(inp, i, 0), q, r, vec3(inp, i, 7), vec3(inp, i, 10),
                                             vec3(inp, i, 13), vec3(inp, i, 16), inp[i, 19], vec3(inp, i, 20),
                                             vec3(inp, i, 23), inp[i, 26])
        for k in ti.static(range(3)):
            out[i, k] = pos[k]
            out[i, 7 + k] = vel[k]
            out[i, 10 + k] = omega[k]
            for j in ti.static(range(3)):
                out[i, 13 + 3 * k + j] = r[k, j]
        for k in ti.static(range(4)):
            out[i, 3 + k] = q2[k]


def _random_bodies(rng, n=2000):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    inertia = rng.uniform(300, 4000, size=(n, 3))
    cols = [rng.uniform(-50, 50, (n, 3)), q, rng.normal(0, 10, (n, 3)), rng.normal(0, 2, (n, 3)),
            rng.normal(0, 2e4, (n, 3)), rng.normal(0, 5e3, (n, 3)), 1.0 / rng.uniform(500, 3000, (n, 1)),
            inertia, 1.0 / inertia, rng.uniform(1e-3, 1e-2, (n, 1))]
    return np.concatenate(cols, axis=1).astype(np.float32)


def test_rigid_body_step_matches_numpy_reference():
    inp = _random_bodies(np.random.default_rng(11))
    out = np.zeros((len(inp), 22), np.float32)
    _integrate(inp, out)
    x = inp.astype(np.float64)
    pos, q, vel, omega = ref.integrate(x[:, 0:3], x[:, 3:7], x[:, 7:10], x[:, 10:13], x[:, 13:16], x[:, 16:19],
                                       x[:, 19], x[:, 20:23], x[:, 23:26], x[:, 26:27])
    np.testing.assert_allclose(out[:, 0:3], pos, atol=1e-4)
    np.testing.assert_allclose(out[:, 3:7], q, atol=1e-5)
    np.testing.assert_allclose(out[:, 7:10], vel, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(out[:, 10:13], omega, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(out[:, 13:22].reshape(-1, 3, 3), ref.quat_to_matrix(x[:, 3:7]), atol=1e-6)
    # The rotation matrix is orthonormal and agrees with rotating vectors by the quaternion.
    r = out[:, 13:22].reshape(-1, 3, 3).astype(np.float64)
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-5)
    v = np.random.default_rng(0).normal(size=(len(inp), 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", r, v), bs.quat.rotate(x[:, 3:7], v), atol=1e-5)


def test_free_body_keeps_angular_momentum_direction_and_falls_with_gravity():
    """Torque-free: the angular momentum R·I·ω_b is conserved to first order; gravity gives
    v_z = −g·t exactly (semi-implicit Euler)."""
    n, steps, dt = 1, 400, 1e-3
    inp = _random_bodies(np.random.default_rng(3), n)
    inp[:, 13:19] = 0.0  # no force, no torque
    inp[:, 26] = dt
    inertia = inp[0, 20:23].astype(np.float64)

    def momentum(row):
        r = ref.quat_to_matrix(row[3:7].astype(np.float64))
        return r @ (inertia * (r.T @ row[10:13].astype(np.float64)))

    l0 = momentum(inp[0])
    vz0 = float(inp[0, 9])
    out = np.zeros((n, 22), np.float32)
    for _ in range(steps):
        _integrate(inp, out)
        inp[:, 0:13] = out[:, 0:13]
    np.testing.assert_allclose(momentum(inp[0]), l0, rtol=0.02, atol=1e-2 * np.linalg.norm(l0))
    np.testing.assert_allclose(inp[0, 9], vz0 - 9.81 * steps * dt, rtol=1e-4)


@ti.kernel
def _box(heights: F2, surfaces: I2, mu: F1, inp: F2, out: F2):
    for i in range(inp.shape[0]):
        pos = ti.Vector([inp[i, 0], inp[i, 1], inp[i, 2]])
        q = ti.Vector([inp[i, 3], inp[i, 4], inp[i, 5], inp[i, 6]])
        vel = ti.Vector([inp[i, 7], inp[i, 8], inp[i, 9]])
        r = body.quat_to_matrix(q)
        f, t = body.box_contact(heights, surfaces, mu, 1.0, 0.0, 0.0, pos, r, vel, ti.Vector([0.0, 0.0, 0.0]),
                                ti.Vector([0.0, 0.0, 0.0]), ti.Vector([2.0, 0.9, 0.7]), 1.0 / 1500.0,
                                ti.Vector([1.0 / 600.0, 1.0 / 2500.0, 1.0 / 2800.0]), 1e6, 1e4, 0.005)
        for k in ti.static(range(3)):
            out[i, k] = f[k]
            out[i, 3 + k] = t[k]


def test_box_contact_pushes_out_of_the_ground_only_when_below_it():
    terrain = bs.Terrain.flat(size=(20.0, 20.0), cell=1.0)
    h = np.ascontiguousarray(terrain.heights)
    s = np.ascontiguousarray(terrain.surfaces)
    mu = bs.surfaces.FRICTION.copy()
    level = [0.0, 0.0, 0.0, 1.0]
    rows = np.array([
        [10, 10, 0.80, *level, 0, 0, 0],  # bottom face 0.1 m above ground: no contact
        [10, 10, 0.65, *level, 0, 0, 0],  # 5 cm into the ground, at rest
        [10, 10, 0.65, *level, 2, 0, 0],  # same, sliding along +x
        [10, 10, 0.65, *level, 0, 0, 3],  # same, rising fast: the damper may not pull
    ], np.float32)
    out = np.zeros((len(rows), 6), np.float32)
    _box(h, s, mu, rows, out)
    np.testing.assert_array_equal(out[0], 0.0)
    # 4 bottom corners × k·depth = 4·1e6·0.05, straight up, no torque (symmetric).
    np.testing.assert_allclose(out[1, :3], [0, 0, 4 * 1e6 * 0.05], rtol=1e-4, atol=1e-2)
    np.testing.assert_allclose(out[1, 3:], 0.0, atol=1.0)
    # Sliding: friction opposes the motion, at most body friction × normal force.
    assert out[2, 0] < 0 and abs(out[2, 0]) <= body.BODY_FRICTION * out[2, 2] * 1.0001
    assert out[3, 2] >= 0.0  # push-only


def test_quat_cross_is_numpys_cross_to_the_bit():
    # quat.cross (the run loop's rotations) replaces np.cross for speed; it must not change a bit.
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(50, 4, 3)), rng.normal(size=(50, 4, 3))
    assert np.array_equal(bs.quat.cross(a, b), np.cross(a, b))
    assert np.array_equal(bs.quat.cross(a[:, 0], np.array([0.0, 1.0, 0.0])), np.cross(a[:, 0], [0.0, 1.0, 0.0]))
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = np.array([1.0, 0.0, 0.0])
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    assert np.array_equal(bs.quat.rotate(q, v), v + w * t + np.cross(u, t))
