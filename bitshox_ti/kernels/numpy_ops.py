"""NumPy's arithmetic where Taichi's differs, as ``ti.func``s of float64 that give NumPy's results to
the bit: the kernels that replace NumPy code of the drivers (``preview``, ``queues``) use them, so a
run's results do not change when a step moves from NumPy into a kernel."""

import taichi as ti


@ti.func
def fmod_positive(a: ti.f64, b: ti.f64) -> ti.f64:
    """C fmod(a, b) for finite a ≥ 0, b > 0, exactly: the largest b·2^k ≤ a taken off while a ≥ b
    (b·2^k is exact, and so is each subtraction, by Sterbenz's lemma: a/2 < b·2^k ≤ a)."""
    while a >= b:
        m = b
        while m * 2.0 <= a:
            m *= 2.0
        a -= m
    return a


@ti.func
def np_mod(a: ti.f64, b: ti.f64) -> ti.f64:
    """NumPy's float np.mod(a, b) for finite a and b > 0: fmod, then + b where it is negative
    (as NumPy's npy_divmod computes it), +0 for a zero."""
    m = ti.f64(0.0)
    if a >= 0.0:
        m = fmod_positive(a, b)
    else:
        m = -fmod_positive(-a, b)
        if m != 0.0:
            m += b
    if m == 0.0:
        m = 0.0
    return m


@ti.func
def floor_mod(a: ti.i64, b: ti.i64) -> ti.i64:
    """Python's and NumPy's integer a % b for b > 0 (in [0, b), whatever a's sign)."""
    r = ti.raw_mod(a, b)
    if r < 0:
        r += b
    return r


@ti.func
def is_finite(x: ti.f64) -> ti.i32:
    """np.isfinite: neither infinite nor NaN."""
    return ti.abs(x) < ti.f64(float("inf"))
