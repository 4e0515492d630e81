"""Suspension force laws (spec §4.2) against the plain NumPy reference on seeded random batches."""

import numpy as np
import taichi as ti

from bitshox_ti import reference as ref
from bitshox_ti.physics import suspension as sus

F2 = ti.types.ndarray(dtype=ti.f32, ndim=2)


@ti.kernel
def _eval(inp: F2, out: F2):
    for i in range(inp.shape[0]):
        rest, length, prev, dt = inp[i, 0], inp[i, 1], inp[i, 2], inp[i, 3]
        s_k, s_d, k_bump, travel = inp[i, 4], inp[i, 5], inp[i, 6], inp[i, 7]
        n = ti.Vector([inp[i, 8], inp[i, 9], inp[i, 10]])
        c = sus.compression(rest, length)
        v_s = sus.spring_speed(prev, length, dt)
        f = sus.suspension_force(n, s_k, s_d, c, v_s, k_bump, travel)
        fs = sus.spring_force(n, s_k, c)
        fd = sus.damping_force(n, s_d, v_s)
        out[i, 0] = c
        out[i, 1] = v_s
        for k in ti.static(range(3)):
            out[i, 2 + k] = f[k]
            out[i, 5 + k] = fs[k]
            out[i, 8 + k] = fd[k]
        out[i, 11] = sus.spring_length(ti.cast(inp[i, 11], ti.i32), inp[i, 12], inp[i, 13], rest)


def _batch(rng, n=4000):
    rest = rng.uniform(0.1, 0.6, n)
    length = rng.uniform(-0.1, 0.8, n)  # includes L < 0 and L > L_rest: the clamp's both ends
    prev = length + rng.normal(0, 0.01, n)
    dt = rng.uniform(1e-3, 1e-2, n)
    s_k = rng.uniform(1e4, 2e5, n)
    s_d = rng.uniform(0.0, 1e4, n)
    k_bump = rng.uniform(1e5, 1e6, n)
    travel = rest * rng.uniform(0.2, 1.0, n)
    nrm = rng.normal(size=(n, 3))
    nrm[:, 2] = np.abs(nrm[:, 2]) + 0.5
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    hit = rng.integers(0, 2, n)
    t = rng.uniform(0, 1, n)
    radius = rng.uniform(0.2, 0.5, n)
    cols = [rest, length, prev, dt, s_k, s_d, k_bump, travel, nrm[:, 0], nrm[:, 1], nrm[:, 2], hit, t, radius]
    return np.stack(cols, 1).astype(np.float32)


def test_suspension_laws_match_numpy_reference():
    inp = _batch(np.random.default_rng(1))
    out = np.zeros((len(inp), 12), np.float32)
    _eval(inp, out)
    x = inp.astype(np.float64)
    rest, length, prev, dt, s_k, s_d, k_bump, travel = x[:, :8].T
    n = x[:, 8:11]
    c = ref.compression(rest, length)
    v_s = ref.spring_speed(prev, length, dt)
    np.testing.assert_allclose(out[:, 0], c, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out[:, 1], v_s, rtol=1e-3, atol=1e-3)
    f = ref.suspension_force(n, s_k, s_d, c, out[:, 1].astype(np.float64), k_bump, travel)
    scale = np.abs(f).max(axis=1, keepdims=True) + 1.0
    np.testing.assert_allclose(out[:, 2:5] / scale, f / scale, atol=1e-5)
    # F_spring = n·s_k·C and F_damping = n·s_d·v_s exactly as spec §4.2 writes them.
    np.testing.assert_allclose(out[:, 5:8], n * (s_k * c)[:, None], rtol=1e-4, atol=1e-2)
    np.testing.assert_allclose(out[:, 8:11], n * (s_d * out[:, 1])[:, None], rtol=1e-4, atol=1e-2)
    # L_t = hit distance − radius on a hit, L_rest (full droop) on a miss.
    hit, t, radius = x[:, 11], x[:, 12], x[:, 13]
    np.testing.assert_allclose(out[:, 11], np.where(hit > 0, t - radius, rest), rtol=1e-6, atol=1e-6)


def test_tire_pushes_but_never_pulls():
    inp = _batch(np.random.default_rng(2))
    inp[:, 2] = inp[:, 1] - 0.5  # spring extending fast: the damper pulls
    out = np.zeros((len(inp), 12), np.float32)
    _eval(inp, out)
    n = inp[:, 8:11]
    along = np.sum(out[:, 2:5] * n, axis=1)
    assert (along >= 0).all()
    assert (along == 0).sum() > len(inp) // 4  # the clamp is actually exercised


def test_bump_stop_engages_only_past_travel():
    inp = _batch(np.random.default_rng(3), n=200)
    inp[:, 5] = 0.0  # no damping
    inp[:, 2] = inp[:, 1]  # v_s = 0
    out = np.zeros((len(inp), 12), np.float32)
    _eval(inp, out)
    c = out[:, 0]
    mag = np.sum(out[:, 2:5] * inp[:, 8:11], axis=1)
    below = c <= inp[:, 7]
    np.testing.assert_allclose(mag[below], inp[below, 4] * c[below], rtol=1e-4)
    assert (mag[~below] > inp[~below, 4] * c[~below] * 1.0001).all()
