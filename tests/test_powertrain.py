"""The sim model's powertrain laws (bitshox_ti.physics.powertrain) against plain NumPy written from the
module's docstrings, on seeded random inputs evaluated through a small test kernel."""

import numpy as np
import taichi as ti

from bitshox_ti.physics import powertrain as pt

F2 = ti.types.ndarray(dtype=ti.f32, ndim=2)
MAX_POINTS = 16
COL_N, COL_X, COL_Y = 0, 1, 1 + MAX_POINTS  # the curve table's columns, as layout's CURVE_*
TABLE = 1 + 2 * MAX_POINTS

# Input columns of the law kernel.
THROTTLE, OMEGA_E, IDLE, REDLINE, FULL, BRAKE_T, LAUNCH, SHIFTING, DIFF, INV_J, LIMIT, DT, KIND, PRELOAD, \
    LOCK_K, T_IN = range(16)
N_IN = 16


@ti.kernel
def _curve(p: F2, rows: F2, out: F2):
    for i in range(rows.shape[0]):
        out[i, 0] = pt.curve_torque(p, ti.cast(rows[i, 0], ti.i32), COL_N, COL_X, COL_Y, rows[i, 1])


@ti.kernel
def _laws(inp: F2, out: F2):
    for i in range(inp.shape[0]):
        x = pt.effective_throttle(inp[i, THROTTLE], inp[i, OMEGA_E], inp[i, IDLE], inp[i, REDLINE])
        out[i, 0] = x
        out[i, 1] = pt.engine_torque(x, inp[i, FULL], inp[i, OMEGA_E], inp[i, BRAKE_T], inp[i, REDLINE])
        out[i, 2] = pt.clutch_engagement(inp[i, OMEGA_E], inp[i, IDLE], inp[i, LAUNCH], inp[i, SHIFTING] != 0.0)
        out[i, 3] = pt.sync_torque(inp[i, DIFF], inp[i, INV_J], inp[i, LIMIT], inp[i, DT])
        out[i, 4] = pt.lock_limit(ti.cast(inp[i, KIND], ti.i32), inp[i, PRELOAD], inp[i, LOCK_K], inp[i, T_IN])


def test_torque_curve_is_piecewise_linear_and_flat_beyond_its_ends():
    """T_curve: linear between the table's points, held flat beyond them: np.interp's definition."""
    rng = np.random.default_rng(21)
    n_curves = 40
    p = np.zeros((n_curves, TABLE), np.float32)
    counts = rng.integers(2, MAX_POINTS + 1, n_curves)
    for r, n in enumerate(counts):
        p[r, COL_N] = n
        p[r, COL_X:COL_X + n] = np.cumsum(rng.uniform(20, 150, n)) + rng.uniform(50, 150)  # rad/s, increasing
        p[r, COL_Y:COL_Y + n] = rng.uniform(0, 600, n)
        p[r, COL_X + n:COL_X + MAX_POINTS] = rng.uniform(-1e3, 1e3, MAX_POINTS - n)  # unused columns: noise
        p[r, COL_Y + n:COL_Y + MAX_POINTS] = rng.uniform(-1e3, 1e3, MAX_POINTS - n)
    per = 300
    row = np.repeat(np.arange(n_curves), per)
    lo = p[row, COL_X] - 50
    hi = p[row, COL_X + counts[row] - 1] + 50
    speed = rng.uniform(lo, hi)
    # The table's own points exactly, too.
    knots = [(r, p[r, COL_X + k]) for r in range(n_curves) for k in range(counts[r])]
    row = np.concatenate([row, [r for r, _ in knots]])
    speed = np.concatenate([speed, [s for _, s in knots]])
    rows = np.stack([row, speed], 1).astype(np.float32)
    out = np.zeros((len(rows), 1), np.float32)
    _curve(p, rows, out)
    x = rows[:, 1].astype(np.float64)
    want = np.array([np.interp(s, p[r, COL_X:COL_X + counts[r]].astype(np.float64),
                               p[r, COL_Y:COL_Y + counts[r]].astype(np.float64)) for r, s in zip(row, x)])
    np.testing.assert_allclose(out[:, 0], want, rtol=1e-5, atol=1e-3)
    assert (x < p[row, COL_X]).sum() > 100 and (x > p[row, COL_X + counts[row] - 1]).sum() > 100  # both ends


def _batch(rng, n=5000):
    x = np.zeros((n, N_IN))
    x[:, IDLE] = rng.uniform(70, 120, n)  # rad/s (~700-1150 rpm)
    x[:, REDLINE] = rng.uniform(500, 900, n)
    x[:, LAUNCH] = x[:, IDLE] + rng.uniform(50, 300, n)
    # Engine speeds from stalled through the governor's band to past the redline.
    x[:, OMEGA_E] = np.where(rng.random(n) < 0.3, x[:, IDLE] * rng.uniform(0.8, 1.05, n), rng.uniform(-10, 1000, n))
    x[:, THROTTLE] = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0, 1, n))
    x[:, FULL] = rng.uniform(0, 600, n)
    x[:, BRAKE_T] = rng.uniform(0, 100, n)
    x[:, SHIFTING] = rng.random(n) < 0.2
    x[:, DIFF] = rng.normal(0, 30, n)
    x[:, INV_J] = rng.uniform(0.1, 20, n)
    x[:, LIMIT] = np.where(rng.random(n) < 0.1, 0.0, rng.uniform(0, 3000, n))
    x[:, DT] = rng.uniform(1e-3, 1e-2, n)
    x[:, KIND] = rng.integers(0, 3, n)
    x[:, PRELOAD] = rng.uniform(0, 200, n)
    x[:, LOCK_K] = rng.uniform(0, 0.8, n)
    x[:, T_IN] = rng.normal(0, 2000, n)
    return x.astype(np.float32)


def test_engine_clutch_and_differential_laws_match_numpy():
    inp = _batch(np.random.default_rng(22))
    out = np.zeros((len(inp), 5), np.float32)
    _laws(inp, out)
    x = inp.astype(np.float64)
    w, idle, red = x[:, OMEGA_E], x[:, IDLE], x[:, REDLINE]
    # Idle governor: the throttle opens linearly over the band IDLE_BAND·ω_idle below idle; the
    # limiter cuts the fuel above the redline.
    governor = np.clip((idle - w) / (pt.IDLE_BAND * idle), 0.0, 1.0)
    throttle = np.where(w > red, 0.0, np.maximum(x[:, THROTTLE], governor))
    np.testing.assert_allclose(out[:, 0], throttle, rtol=1e-5, atol=2e-5)
    assert ((governor > 0) & (governor < 1) & (x[:, THROTTLE] < governor)).sum() > 50  # inside the band
    assert ((w > red) & (x[:, THROTTLE] > 0)).sum() > 50  # the limiter
    xe = out[:, 0].astype(np.float64)
    torque = xe * x[:, FULL] - (1 - xe) * x[:, BRAKE_T] * np.maximum(w, 0.0) / red
    np.testing.assert_allclose(out[:, 1], torque, rtol=1e-5, atol=1e-3)
    clutch = np.where(x[:, SHIFTING] != 0, 0.0, np.clip((w - idle) / (x[:, LAUNCH] - idle), 0.0, 1.0))
    np.testing.assert_allclose(out[:, 2], clutch, rtol=1e-5, atol=1e-6)
    sync = np.clip(x[:, DIFF] / (x[:, DT] * x[:, INV_J]), -x[:, LIMIT], x[:, LIMIT])
    np.testing.assert_allclose(out[:, 3], sync, rtol=1e-5, atol=1e-3)
    lock = np.select([x[:, KIND] == pt.DIFF_OPEN, x[:, KIND] == pt.DIFF_LOCKED],
                     [0.0, pt.LOCKED_LIMIT], x[:, PRELOAD] + x[:, LOCK_K] * np.abs(x[:, T_IN]))
    np.testing.assert_allclose(out[:, 4], lock, rtol=1e-6, atol=1e-3)


def test_sync_torque_equalises_two_inertias_within_a_step():
    """The torque τ = Δω/(Δt·(1/J_a + 1/J_b)), applied +τ to the slower and −τ to the faster
    inertia for one step, leaves them at the same speed (when within the limit); at the limit the
    gap only shrinks."""
    rng = np.random.default_rng(23)
    n = 2000
    inp = _batch(rng, n)
    j_a, j_b = rng.uniform(0.2, 3, n), rng.uniform(0.2, 3, n)
    inp[:, INV_J] = 1 / j_a + 1 / j_b
    out = np.zeros((n, 5), np.float32)
    _laws(inp, out)
    x = inp.astype(np.float64)
    w_a = rng.normal(0, 50, n)
    w_b = w_a - x[:, DIFF]  # Δω = ω_a − ω_b
    tau = out[:, 3].astype(np.float64)
    a_after = w_a - x[:, DT] * tau / j_a
    b_after = w_b + x[:, DT] * tau / j_b
    free = np.abs(x[:, DIFF] / (x[:, DT] * x[:, INV_J])) < x[:, LIMIT]
    assert 0.05 * n < free.sum() < 0.95 * n
    assert (np.abs(a_after - b_after)[free] <= 1e-3 * (1 + np.abs(w_a[free]))).all()
    gap_before, gap_after = np.abs(w_a - w_b), np.abs(a_after - b_after)
    assert (gap_after[~free] <= gap_before[~free] + 1e-6).all()
    assert (np.sign(a_after - b_after)[~free] * np.sign(x[~free, DIFF]) >= 0).all()  # never past each other
