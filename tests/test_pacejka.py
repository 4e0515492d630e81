"""The sim model's tire laws (bitshox_ti.physics.pacejka) against plain NumPy written from the module's
docstrings, on seeded random inputs evaluated through a small test kernel, and the Magic Formula
curves of every surface (surfaces.MAGIC_FORMULA) against their analytic peak."""

import math

import numpy as np
import pytest
import taichi as ti

from bitshox_ti.model import surfaces
from bitshox_ti.physics import layout as L
from bitshox_ti.physics import pacejka as pj

F2 = ti.types.ndarray(dtype=ti.f32, ndim=2)

# Input columns of the test kernel.
X, B, C, D, E, KAPPA, TAN_A, MU_FZ, OMEGA, INERTIA, RADIUS, V_X, V_Y, DRIVE, RESIST, SECANT, DT, F_Z, F_Z0, EPS, \
    KPEAK, S, M_S = range(23)
N_IN = 23
N_OUT = 18


@ti.kernel
def _eval(inp: F2, out: F2):
    for i in range(inp.shape[0]):
        a = inp[i, X]
        b, c, d, e = inp[i, B], inp[i, C], inp[i, D], inp[i, E]
        out[i, 0] = pj.magic_formula(a, b, c, d, e)
        out[i, 1] = pj.slip_speed(inp[i, V_X])
        out[i, 2] = pj.slip_ratio(inp[i, OMEGA], inp[i, RADIUS], inp[i, V_X])
        out[i, 3] = pj.slip_angle_tan(inp[i, V_Y], inp[i, V_X])
        out[i, 4] = pj.load_mu(d, inp[i, F_Z], inp[i, F_Z0], inp[i, EPS])
        fx, fy = pj.combined_force(inp[i, KAPPA], inp[i, TAN_A], b, c, e, inp[i, MU_FZ])
        out[i, 5] = fx
        out[i, 6] = fy
        out[i, 7] = pj.slip_secant(inp[i, S], b, c, e, inp[i, MU_FZ])
        # SECANT holds wheel_step's k [N·s/m] here.
        args = (inp[i, OMEGA], inp[i, INERTIA], inp[i, RADIUS], inp[i, V_X], inp[i, DRIVE])
        w, f, applied = pj.wheel_step(*args, inp[i, RESIST], inp[i, SECANT], inp[i, M_S], inp[i, DT])
        out[i, 8] = w
        out[i, 9] = applied
        out[i, 11] = f
        out[i, 10] = pj.abs_limit(*args, inp[i, RESIST], inp[i, SECANT], inp[i, M_S], inp[i, KPEAK], inp[i, DT])
        w, f, applied = pj.tire_step(*args, inp[i, RESIST], inp[i, SECANT], inp[i, M_S], inp[i, MU_FZ], inp[i, DT])
        out[i, 12] = w
        out[i, 13] = f
        out[i, 14] = applied
        out[i, 15] = pj.added_inertia(inp[i, RADIUS], inp[i, SECANT], inp[i, M_S], inp[i, DT])


def run(inp):
    inp = np.ascontiguousarray(inp, dtype=np.float32)
    out = np.zeros((len(inp), N_OUT), np.float32)
    _eval(inp, out)
    return out


def _batch(rng, n=5000):
    x = np.zeros((n, N_IN))
    x[:, X] = rng.normal(0, 0.6, n) * rng.choice([0.1, 1.0, 5.0], n)  # small, peak-range and sliding slips
    x[:, B] = rng.uniform(3, 15, n)
    x[:, C] = rng.uniform(1.1, 2.4, n)
    x[:, D] = rng.uniform(0.05, 1.3, n)
    x[:, E] = rng.uniform(-1.0, 1.0, n)
    x[:, KAPPA] = np.where(rng.random(n) < 0.1, 0.0, rng.normal(0, 0.5, n))
    x[:, TAN_A] = np.where(rng.random(n) < 0.1, 0.0, rng.normal(0, 0.3, n))
    x[:, MU_FZ] = rng.uniform(0, 8000, n)
    x[:, OMEGA] = rng.normal(0, 40, n)
    x[:, INERTIA] = rng.uniform(0.5, 2.0, n)
    x[:, RADIUS] = rng.uniform(0.25, 0.4, n)
    # Speeds across the low-speed floor V_LOW, some exactly 0.
    x[:, V_X] = rng.normal(0, 1, n) * rng.choice([0.0, 0.01, 0.1, 10.0], n)
    x[:, V_Y] = rng.normal(0, 1, n) * rng.choice([0.01, 0.1, 3.0], n)
    x[:, DRIVE] = rng.normal(0, 800, n)
    x[:, RESIST] = np.where(rng.random(n) < 0.2, 0.0, rng.uniform(0, 4000, n))
    x[:, SECANT] = rng.uniform(0, 8000, n) * rng.uniform(0, 20, n) * rng.choice([1.0, 1.0, 100.0], n)
    x[:, M_S] = rng.uniform(50, 800, n)
    x[:, DT] = rng.uniform(1e-3, 1e-2, n)
    x[:, F_Z] = rng.uniform(0, 2e4, n)
    x[:, F_Z0] = rng.uniform(1e3, 6e3, n)
    x[:, EPS] = rng.uniform(0, 0.5, n)
    x[:, KPEAK] = rng.uniform(0.05, 0.25, n)
    x[:, S] = np.where(rng.random(n) < 0.2, rng.uniform(0, 1e-6, n), np.abs(rng.normal(0, 0.5, n)))
    return x.astype(np.float32)


def close(actual, desired, rtol=0.0, atol=0.0):
    """|actual − desired| <= atol + rtol·|desired| elementwise (atol may be an array); the message
    names the worst element."""
    actual = np.asarray(actual, np.float64)
    desired = np.asarray(desired, np.float64)
    excess = np.abs(actual - desired) - (atol + rtol * np.abs(desired))
    k = int(np.argmax(excess))
    assert excess.flat[k] <= 0, (f"element {k}: {actual.flat[k]!r} vs {desired.flat[k]!r}, "
                                 f"{int((excess > 0).sum())} of {excess.size} out of tolerance")


# --- NumPy from the docstrings (float64) ---

def mf(x, b, c, d, e):
    """Pacejka 2012 eq. 4.49: y = D·sin(C·atan(B·x − E·(B·x − atan(B·x))))."""
    bx = b * x
    return d * np.sin(c * np.arctan(bx - e * (bx - np.arctan(bx))))


def combined(kappa, tan_a, b, c, e, mu_fz):
    """Similarity method: s = √(κ² + tan²α), F = μF_z·y(min(s, 1))/D along (κ, −tan α)/s; 0 at s = 0."""
    s = np.hypot(kappa, tan_a)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(s > 0, mu_fz * mf(np.minimum(s, 1.0), b, c, 1.0, e) / s, 0.0)
    return f * kappa, -f * tan_a


def balance(x, w, f, t):
    """wheel_step's docstring, as residuals [N·m, N]: the wheel I·(ω' − ω)/Δt − (T_d − r·F − T),
    and the tire F − k·(ω'·r − v_x'), v_x' = v_x + Δt·F/m_s (k: the SECANT column)."""
    wheel = x[:, INERTIA] * (w - x[:, OMEGA]) / x[:, DT] - (x[:, DRIVE] - x[:, RADIUS] * f - t)
    tire = f - x[:, SECANT] * (w * x[:, RADIUS] - (x[:, V_X] + x[:, DT] * f / x[:, M_S]))
    return wheel, tire


def test_pure_laws_match_numpy():
    inp = _batch(np.random.default_rng(11))
    out = run(inp)
    x = inp.astype(np.float64)
    b, c, d, e = x[:, B], x[:, C], x[:, D], x[:, E]
    close(out[:, 0], mf(x[:, X], b, c, d, e), rtol=0, atol=2e-6 * (1 + np.abs(b * x[:, X])))
    speed = np.maximum(np.abs(x[:, V_X]), 0.03)
    close(out[:, 1], speed, rtol=1e-7)
    close(out[:, 2], (x[:, OMEGA] * x[:, RADIUS] - x[:, V_X]) / speed, rtol=1e-5,
                               atol=1e-6 * (np.abs(x[:, OMEGA] * x[:, RADIUS]) + np.abs(x[:, V_X])) / speed)
    close(out[:, 3], x[:, V_Y] / speed, rtol=1e-6)
    load = d * np.maximum(1 - x[:, EPS] * (x[:, F_Z] - x[:, F_Z0]) / x[:, F_Z0], 0.1)
    close(out[:, 4], load, rtol=1e-5, atol=1e-7)
    assert (out[:, 4] >= 0.1 * inp[:, D] * (1 - 1e-6)).all() and (out[:, 4] == 0.1 * inp[:, D]).any()
    fx, fy = combined(x[:, KAPPA], x[:, TAN_A], b, c, e, x[:, MU_FZ])
    close(out[:, 5], fx, rtol=1e-4, atol=2e-6 * x[:, MU_FZ] + 1e-6)
    close(out[:, 6], fy, rtol=1e-4, atol=2e-6 * x[:, MU_FZ] + 1e-6)
    # The secant F(s)/s, and its limit B·C·μF_z at s -> 0 (the curve's slope at 0: d/dx of
    # sin(C·atan(B·x − E·(B·x − atan B·x))) at 0 is C·(B − E·(B − B)) = B·C).
    s = x[:, S]
    with np.errstate(invalid="ignore", divide="ignore"):
        secant = np.where(s > 1e-6, x[:, MU_FZ] * mf(np.minimum(s, 1.0), b, c, 1.0, e) / s,
                          x[:, MU_FZ] * b * c)
    close(out[:, 7], secant, rtol=1e-4, atol=1e-3)
    tiny = (s > 1e-7) & (s < 1e-6)
    assert tiny.sum() > 50  # both branches run: the secant is continuous across the switch
    close(out[tiny, 7], x[tiny, MU_FZ] * mf(s[tiny], b[tiny], c[tiny], 1.0, e[tiny]) / s[tiny],
                               rtol=1e-3)


def _scales(x):
    """Typical magnitudes of wheel_step's torque and force terms (f32 rounding is relative to them)."""
    k, r = x[:, SECANT], x[:, RADIUS]
    torque = (np.abs(x[:, INERTIA] * x[:, OMEGA] / x[:, DT]) + np.abs(x[:, DRIVE]) + x[:, RESIST]
              + r * x[:, M_S] * (np.abs(x[:, OMEGA] * r) + np.abs(x[:, V_X])) / x[:, DT])
    force = k * (np.abs(x[:, OMEGA] * r) + np.abs(x[:, V_X])) + torque / r
    return torque, force


def test_wheel_step_solves_the_two_body_balance_with_coulomb_resistance():
    inp = _batch(np.random.default_rng(12))
    out = run(inp)
    x, o = inp.astype(np.float64), out.astype(np.float64)
    w, t, f = o[:, 8], o[:, 9], o[:, 11]
    torque, force = _scales(x)
    wheel, tire = balance(x, w, f, t)
    assert (np.abs(wheel) <= 1e-3 + 2e-5 * torque).all(), np.abs(wheel / (1e-3 + torque)).max()
    assert (np.abs(tire) <= 1e-3 + 2e-5 * force).all(), np.abs(tire / (1e-3 + force)).max()
    # Coulomb: never more than T_r; where the wheel turns, the full T_r against its spin; held
    # exactly still otherwise (no creep), and both regimes occur in the sample.
    assert (np.abs(t) <= x[:, RESIST] * (1 + 1e-6) + 1e-6).all()
    turning = w != 0
    close(t[turning], np.sign(w[turning]) * x[turning, RESIST], rtol=1e-6, atol=1e-6)
    assert 0.05 * len(w) < (~turning).sum() < 0.95 * len(w)


def test_added_inertia_is_the_tires_implicit_term():
    """Δt·r²·k/(1 + k·Δt/m_s): with no drive or resistance, wheel_step's ω' is the rolling speed
    pulled toward v_x/r as a wheel of inertia I + this term would be: (I·ω + A·v_x/r)/(I + A)."""
    inp = _batch(np.random.default_rng(14))
    inp[:, DRIVE] = inp[:, RESIST] = 0.0
    out = run(inp)
    x = inp.astype(np.float64)
    a = x[:, DT] * x[:, RADIUS] ** 2 * x[:, SECANT] / (1 + x[:, SECANT] * x[:, DT] / x[:, M_S])
    close(out[:, 15], a, rtol=1e-5, atol=1e-9)
    free = (x[:, INERTIA] * x[:, OMEGA] + a * x[:, V_X] / x[:, RADIUS]) / (x[:, INERTIA] + a)
    close(out[:, 8], free, rtol=1e-4, atol=1e-4 * (np.abs(x[:, OMEGA]) + np.abs(x[:, V_X] / x[:, RADIUS])))


def test_tire_step_sticks_below_v_stick_within_its_grip():
    """Static friction: where |v_x| < V_STICK and the stuck tire's force (wheel_step with k =
    K_STICK) is within μ·F_z, tire_step is that stuck step (the slip velocity ω'·r − v_x' ~ 0);
    elsewhere it is wheel_step with the tire's own k."""
    rng = np.random.default_rng(15)
    inp = _batch(rng)
    inp[:, V_X] = (rng.normal(0, 1, len(inp)) * rng.choice([0.02, 0.05, 3.0], len(inp))).astype(np.float32)
    out = run(inp)
    stuck_in = inp.copy()
    stuck_in[:, SECANT] = pj.K_STICK
    stuck = run(stuck_in)
    x = inp.astype(np.float64)
    stick = (np.abs(x[:, V_X]) < pj.V_STICK) & (np.abs(stuck[:, 11].astype(np.float64)) <= x[:, MU_FZ])
    assert 0.1 * len(x) < stick.sum() < 0.9 * len(x)
    for col_out, col_step in ((12, 8), (13, 11), (14, 9)):
        np.testing.assert_array_equal(out[stick, col_out], stuck[stick, col_step])
        np.testing.assert_array_equal(out[~stick, col_out], out[~stick, col_step])
    o = stuck.astype(np.float64)
    slip = o[:, 8] * x[:, RADIUS] - (x[:, V_X] + x[:, DT] * o[:, 11] / x[:, M_S])
    assert (np.abs(slip[stick]) < 1e-3).all()


def test_abs_limit_holds_the_peak_slip():
    rng = np.random.default_rng(13)
    inp = _batch(rng)
    inp[:, V_X] = rng.normal(0, 15, len(inp)).astype(np.float32)  # a moving car (ABS acts on the move)
    inp[:, OMEGA] = (inp[:, V_X] / inp[:, RADIUS] * rng.uniform(0.5, 1.2, len(inp))).astype(np.float32)
    out = run(inp)
    x = inp.astype(np.float64)
    t = out[:, 10].astype(np.float64)
    assert ((t >= 0) & (t <= x[:, RESIST] * (1 + 1e-6))).all()
    # Where it brakes partly, wheel_step with that resistance ends the step at the peak slip:
    # ω'·r = v_x·(1 − κ_peak) (κ = −κ_peak forward, +κ_peak in reverse).
    part = (t > 1.0) & (t < x[:, RESIST] - 1.0)
    assert part.sum() > 0.05 * len(t)
    check = inp[part].copy()
    check[:, RESIST] = out[part, 10]
    w = run(check)[:, 8].astype(np.float64)
    close(w * x[part, RADIUS], x[part, V_X] * (1 - x[part, KPEAK]), atol=1e-3 + 2e-5 * np.abs(x[part, V_X]))


# --- the curves of every surface ---

def _curve_inputs(xs, coeffs, mu_fz):
    inp = np.zeros((len(xs), N_IN), np.float32)
    inp[:, B], inp[:, C], inp[:, D], inp[:, E] = coeffs
    inp[:, X] = xs
    inp[:, MU_FZ] = mu_fz
    inp[:, F_Z] = inp[:, F_Z0] = 4000.0
    inp[:, EPS] = 0.3  # load sensitivity does not move the peak at the static load
    return inp


@pytest.mark.parametrize("surface", list(surfaces.Surface), ids=lambda s: s.name.lower())
def test_each_curve_peaks_at_d_fz_at_the_predicted_slip(surface):
    """y(x) = D·sin(C·atan(u)), u(x) = B·x − E·(B·x − atan(B·x)). u' = B·((1 − E) + E/(1 + B²x²)) > 0
    for E <= 1 (both terms >= 0 for E in [0, 1]; >= 1 for E < 0), so u rises from 0 and C·atan(u)
    rises from 0 toward C·π/2. With C > 1 it crosses π/2, where sin peaks: the curve's maximum is
    D, at the slip x* solving C·atan(u(x*)) = π/2, i.e. u(x*) = tan(π/(2C)) (what
    surfaces.magic_formula_peak solves and the tire table gives ABS). The tire's force is μ(F_z)·F_z·y/D
    with μ(F_z0) = D at the static load F_z0 (load_mu), so the force peaks at D·F_z, at slip x*, in
    both directions (κ for F_x, tan α for −F_y)."""
    b, c, d, e = surfaces.MAGIC_FORMULA[surface]
    assert e <= 1 and c > 1  # the derivation's conditions hold for every coefficient set
    peak = surfaces.magic_formula_peak(b, c, e)
    u = b * peak - e * (b * peak - math.atan(b * peak))
    assert c * math.atan(u) == pytest.approx(math.pi / 2, abs=1e-12)
    assert surfaces.tire_table()[surface, L.MF_PEAK] == pytest.approx(peak, rel=1e-6)
    f_z = 4000.0
    xs = np.linspace(0.0, 1.0, 200001)
    # μ·F_z as the kernel forms it (load_mu at the static load), then the pure curves via the
    # combined law with the other slip 0.
    mu = run(_curve_inputs(np.zeros(1), (b, c, d, e), 0.0))[0, 4]
    assert mu == pytest.approx(d, rel=1e-6)
    inp = _curve_inputs(xs, (b, c, d, e), mu * f_z)
    inp[:, KAPPA] = xs
    out = run(inp)
    inp[:, KAPPA], inp[:, TAN_A] = 0.0, xs
    out_lat = run(inp)
    dx = xs[1] - xs[0]
    for force in (out[:, 5], -out_lat[:, 6]):
        k = int(np.argmax(force))
        assert force[k] == pytest.approx(d * f_z, rel=2e-6)
        assert force.max() <= d * f_z * (1 + 2e-6)
        # The f32 curve is flat within rounding over a small plateau around x*; its argmax lies in it.
        assert abs(xs[k] - peak) < 0.01 * peak + dx
        # And it really turns down on both sides: 20% either side of x* it is clearly below D·F_z.
        for side in (0.8, 1.2):
            j = int(round(side * peak / dx))
            assert force[j] < d * f_z * (1 - 1e-4)
    # The kernel's curve itself equals the analytic value at x* (magic_formula with D).
    at_peak = run(_curve_inputs(np.array([peak]), (b, c, d, e), 0.0))[0, 0]
    assert at_peak == pytest.approx(d, rel=1e-6)


def test_combined_force_reduces_to_the_pure_curves_and_stays_in_the_circle():
    rng = np.random.default_rng(14)
    n = 20000
    table = surfaces.MAGIC_FORMULA[rng.integers(0, len(surfaces.MAGIC_FORMULA), n)]
    inp = np.zeros((n, N_IN), np.float32)
    inp[:, B], inp[:, C], inp[:, D], inp[:, E] = table.T
    inp[:, MU_FZ] = rng.uniform(0, 1e4, n)
    slip = rng.normal(0, 0.4, n) * rng.choice([0.05, 1.0, 4.0], n)
    inp[:, X] = slip
    which = rng.integers(0, 3, n)  # 0: κ only, 1: tan α only, 2: both
    inp[:, KAPPA] = np.where(which != 1, slip, 0.0)
    inp[:, TAN_A] = np.where(which == 1, slip, np.where(which == 2, rng.normal(0, 0.4, n), 0.0))
    out = run(inp)
    # The pure curve of this slip, through the same kernel: μF_z·y(x)/D with D = 1, held at its
    # full-slip value beyond |x| = 1 (pacejka.sliding_curve; y is odd).
    pure_in = inp.copy()
    pure_in[:, D] = 1.0
    pure_in[:, X] = np.clip(slip, -1.0, 1.0)
    pure = run(pure_in)[:, 0].astype(np.float64) * inp[:, MU_FZ]
    only_k, only_a = which == 0, which == 1
    close(out[only_k, 5], pure[only_k], rtol=1e-6, atol=1e-6 * inp[only_k, MU_FZ] + 1e-30)
    assert (out[only_k, 6] == 0).all()
    close(-out[only_a, 6], pure[only_a], rtol=1e-6, atol=1e-6 * inp[only_a, MU_FZ] + 1e-30)
    assert (out[only_a, 5] == 0).all()
    # Never beyond the friction circle μ·F_z, and opposing the slip in both directions.
    magnitude = np.hypot(out[:, 5].astype(np.float64), out[:, 6])
    assert (magnitude <= inp[:, MU_FZ] * (1 + 1e-6)).all()
    both = which == 2
    assert (out[both, 5] * inp[both, KAPPA] >= 0).all() and (out[both, 6] * inp[both, TAN_A] <= 0).all()
    # The circle's edge is reached (at the combined peak slip) so the bound is not loose.
    assert (magnitude / np.maximum(inp[:, MU_FZ], 1e-30)).max() > 0.999
