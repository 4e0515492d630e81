"""Inline arctangent and sine for the kernels (Taichi ``ti.func``): f32 in, f32 out, evaluated in
f64 and rounded once, so each is as accurate as a correctly rounded f32 function up to ~1e-12
relative (tests/test_approx.py checks them against NumPy).

Why: Taichi lowers ``ti.atan2`` and ``ti.sin`` to C-library calls, one per lane of a lane group
(``bitshox_ti.physics.lanes``), each spilling the caller's vector registers; the sim model evaluates the
Magic Formula three times per wheel and step, two arctangents and a sine each, and those calls
took a quarter of its lane kernel's time (by ablation). These are branch-free polynomials that
LLVM inlines and vectorises with the rest. f64 because an f32 polynomial (the Cephes ``atanf``,
2.7 ulp) was not accurate enough where the Magic Formula crosses zero (docs/benchmarks.md).

- atan: the argument reduced to |t| <= tan(π/8) (atan x = π/2 + atan(−1/x) above tan(3π/8),
  π/4 + atan((x − 1)/(x + 1)) above tan(π/8), as Cephes does), then t + t·z·P(z), z = t², P of
  degree 7 fitted here to atan on that range (relative error 3e-14 in exact arithmetic).
- sin: reduced by the nearest multiple j of π/2 in f64 (exact enough for the kernels' |x| of a few
  π), then sin r = r + r·z·S(z) or cos r = 1 − z/2 + z²·K(z) on |r| <= π/4, S and K of degree 5
  (relative error 5e-16); j mod 4 picks the sign and the function.
Every constant is written ``ti.f64(...)``: a bare Python float in a Taichi kernel is an f32
constant, even beside an f64 operand.
"""

# No `from __future__ import annotations`: Taichi reads the annotations as objects.
import taichi as ti

_ATAN = (-0.33333333331857606, 0.1999999970564863, -0.1428569448345214, 0.11110469174528292,
         -0.09079363907050324, 0.0757002688917899, -0.05896173712917732, 0.030966547520113116)
_SIN = (-0.16666666666666596, 0.00833333333332326, -0.00019841269830273706, 2.7557313838395813e-06,
        -2.505077930134549e-08, 1.589797385653044e-10)
_COS = (0.04166666666666702, -0.0013888888888925123, 2.4801587313664768e-05, -2.755732000448104e-07,
        2.0876375507302893e-09, -1.1389374893598402e-11)
_HALF_PI = 1.5707963267948966
_QUARTER_PI = 0.7853981633974483
_TAN_3PI_8 = 2.414213562373095
_TAN_PI_8 = 0.41421356237309503
_TWO_OVER_PI = 0.6366197723675814


@ti.func
def _poly(z, coefficients: ti.template()):
    """Σ c_k·z^k (Horner), f64."""
    p = z * 0.0 + ti.f64(coefficients[ti.static(len(coefficients) - 1)])
    for k in ti.static(range(len(coefficients) - 2, -1, -1)):
        p = p * z + ti.f64(coefficients[k])
    return p


@ti.func
def atan(x):
    """atan(x) [rad] of an f32 (one value or a lane group's W-vector), in (−π/2, π/2)."""
    a = ti.abs(ti.cast(x, ti.f64))
    big = a > ti.f64(_TAN_3PI_8)
    mid = (a > ti.f64(_TAN_PI_8)) & (big == 0)
    num = ti.select(big, -1.0, ti.select(mid, a - 1.0, a))
    den = ti.select(big, a, ti.select(mid, a + 1.0, 1.0))
    t = num / den
    base = ti.select(big, ti.f64(_HALF_PI), ti.select(mid, ti.f64(_QUARTER_PI), ti.f64(0.0)))
    z = t * t
    y = base + (t + t * z * _poly(z, _ATAN))
    return ti.cast(ti.select(x < 0.0, -y, y), ti.f32)


@ti.func
def sin(x):
    """sin(x) of an f32 (one value or a lane group's W-vector), for |x| up to a few π."""
    v = ti.cast(x, ti.f64)
    j = ti.round(v * ti.f64(_TWO_OVER_PI))
    r = v - j * ti.f64(_HALF_PI)
    z = r * r
    s = r + r * z * _poly(z, _SIN)
    c = 1.0 - 0.5 * z + z * z * _poly(z, _COS)
    q = ti.cast(j, ti.i32) & 3
    y = ti.select((q & 1) != 0, c, s)
    return ti.cast(ti.select(q >= 2, -y, y), ti.f32)
