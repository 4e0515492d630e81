"""Tire force laws (spec §4.1, §4.3, our brake law) against the plain NumPy reference."""

import numpy as np
import taichi as ti

from bitshox_ti import reference as ref
from bitshox_ti.physics import tires

F2 = ti.types.ndarray(dtype=ti.f32, ndim=2)


@ti.kernel
def _eval(inp: F2, out: F2):
    for i in range(inp.shape[0]):
        fwd = ti.Vector([inp[i, 0], inp[i, 1], inp[i, 2]])
        n = ti.Vector([inp[i, 3], inp[i, 4], inp[i, 5]])
        x, k, v_lat, mu, load = inp[i, 6], inp[i, 7], inp[i, 8], inp[i, 9], inp[i, 10]
        v_pred, share, dt, limit = inp[i, 11], inp[i, 12], inp[i, 13], inp[i, 14]
        p = tires.contact_forward(fwd, n)
        z = tires.contact_lateral(n, p)
        ft = tires.throttle_force(p, x, k)
        fl = tires.lateral_force(z, v_lat, mu, load)
        fb = tires.brake_force(p, v_pred, share, dt, limit)
        for j in ti.static(range(3)):
            out[i, j] = p[j]
            out[i, 3 + j] = z[j]
            out[i, 6 + j] = ft[j]
            out[i, 9 + j] = fl[j]
            out[i, 12 + j] = fb[j]
        out[i, 15] = tires.stop_limit(inp[i, 15], v_lat, share, dt)


def _batch(rng, n=4000):
    fwd = rng.normal(size=(n, 3))
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    nrm = rng.normal(size=(n, 3))
    nrm[:, 2] = np.abs(nrm[:, 2]) + 0.5
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    cols = [
        fwd[:, 0], fwd[:, 1], fwd[:, 2], nrm[:, 0], nrm[:, 1], nrm[:, 2],
        rng.uniform(0, 1, n), rng.uniform(0, 8000, n), rng.normal(0, 3, n), rng.uniform(0.05, 1.5, n),
        rng.uniform(0, 2e4, n), rng.normal(0, 2, n), rng.uniform(100, 600, n), rng.uniform(1e-3, 1e-2, n),
        rng.uniform(0, 5000, n), rng.normal(0, 5e5, n),
    ]
    return np.stack(cols, 1).astype(np.float32)


def test_tire_laws_match_numpy_reference():
    inp = _batch(np.random.default_rng(4))
    out = np.zeros((len(inp), 16), np.float32)
    _eval(inp, out)
    x = inp.astype(np.float64)
    fwd, n = x[:, 0:3], x[:, 3:6]
    p = ref.contact_forward(fwd, n)
    z = np.cross(n, p)
    np.testing.assert_allclose(out[:, 0:3], p, atol=2e-5)
    np.testing.assert_allclose(out[:, 3:6], z, atol=2e-5)
    # p lies in the contact plane; z is perpendicular to p and n (the contact frame).
    assert np.abs(np.sum(out[:, 0:3] * n, axis=1)).max() < 1e-5
    np.testing.assert_allclose(out[:, 6:9], ref.throttle_force(p, x[:, 6], x[:, 7]), rtol=1e-4, atol=0.05)
    fl = ref.lateral_force(z, x[:, 8], x[:, 9], x[:, 10])
    np.testing.assert_allclose(out[:, 9:12], fl, rtol=1e-4, atol=0.5)
    fb = ref.brake_force(p, x[:, 11], x[:, 12], x[:, 13], x[:, 14])
    np.testing.assert_allclose(out[:, 12:15], fb, rtol=1e-4, atol=0.05)
    cap = x[:, 12] * np.abs(x[:, 8]) / x[:, 13]
    np.testing.assert_allclose(out[:, 15], np.clip(x[:, 15], -cap, cap), rtol=1e-5, atol=1e-3)


def test_lateral_force_opposes_lateral_slip():
    inp = _batch(np.random.default_rng(5))
    out = np.zeros((len(inp), 16), np.float32)
    _eval(inp, out)
    along_z = np.sum(out[:, 9:12] * out[:, 3:6], axis=1)
    assert (np.sign(along_z) == -np.sign(inp[:, 8]))[np.abs(inp[:, 8] * inp[:, 10]) > 1].all()


def test_brake_never_exceeds_limit_nor_reverses_motion():
    inp = _batch(np.random.default_rng(6))
    out = np.zeros((len(inp), 16), np.float32)
    _eval(inp, out)
    fb_along_p = np.sum(out[:, 12:15] * out[:, 0:3], axis=1)
    v_pred, share, dt, limit = inp[:, 11], inp[:, 12], inp[:, 13], inp[:, 14]
    assert (np.abs(fb_along_p) <= limit * (1 + 1e-5) + 1e-3).all()
    # The velocity change it causes within the step never carries v_pred past zero.
    v_after = v_pred + fb_along_p / share * dt
    assert (v_after * v_pred >= -1e-4).all()
