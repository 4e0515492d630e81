"""The kernels' inline arctangent and sine (bitshox_ti.physics.approx) against NumPy in float64."""

import numpy as np
import taichi as ti

from bitshox_ti.physics import approx

F1 = ti.types.ndarray(dtype=ti.f32, ndim=1)


@ti.kernel
def _eval(x: F1, atan_out: F1, sin_out: F1):
    for i in range(x.shape[0]):
        atan_out[i] = approx.atan(x[i])
        sin_out[i] = approx.sin(x[i])


def _run(x):
    x = np.ascontiguousarray(x, dtype=np.float32)
    a, s = np.zeros_like(x), np.zeros_like(x)
    _eval(x, a, s)
    return x.astype(np.float64), a.astype(np.float64), s.astype(np.float64)


def _ulps(actual, exact):
    """|actual − exact| in units of the f32 spacing at the exact value."""
    spacing = np.spacing(np.abs(exact).astype(np.float32)).astype(np.float64)
    return np.abs(actual - exact) / np.maximum(spacing, np.finfo(np.float32).tiny)


def _inputs(rng, n, scale):
    """Uniform, log-uniform over many decades, both signs, and the reduction boundaries."""
    edges = np.array([0.0, np.tan(np.pi / 8), np.tan(3 * np.pi / 8), 1.0, np.pi / 4, np.pi / 2, np.pi,
                      3 * np.pi / 4, 2 * np.pi, 1e-30])
    edges = edges[np.abs(edges) <= scale]
    mags = 10.0 ** rng.uniform(-8, np.log10(scale), n)
    return np.concatenate([rng.uniform(-scale, scale, n), mags * rng.choice([-1, 1], n), edges, -edges,
                           np.nextafter(edges.astype(np.float32), np.float32(np.inf))])


def test_atan_is_within_half_an_ulp_and_a_hair_everywhere():
    x, a, _s = _run(np.concatenate([_inputs(np.random.default_rng(3), 100_000, 1e30), [3.4e38, -3.4e38]]))
    assert _ulps(a, np.arctan(x)).max() <= 0.501
    assert np.all(np.abs(a) <= np.float32(np.pi / 2))
    normal = np.abs(x) > 1e-37  # subnormal inputs flush to zero in the kernels
    assert np.all(np.sign(a[normal]) == np.sign(x[normal]))  # odd, and exact zero at zero


def test_sin_is_within_half_an_ulp_and_a_hair_for_arguments_up_to_four_pi():
    """Including near multiples of π, where sin x is small: the error stays relative to it."""
    rng = np.random.default_rng(4)
    near = np.concatenate([np.pi * k + rng.uniform(-1e-3, 1e-3, 10_000) for k in (-2, -1, 1, 2, 3)])
    x, _a, s = _run(np.concatenate([_inputs(rng, 100_000, 4 * np.pi), near]))
    assert _ulps(s, np.sin(x)).max() <= 0.501
    assert np.all(np.abs(s) <= 1.0)
