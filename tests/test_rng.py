"""Counter-based randomness (bitshox_ti.base.rng): SplitMix64 against its published definition, and
uniform() a pure function of (seed, stream, index)."""

import numpy as np
import pytest

from bitshox_ti.base import rng

M64 = (1 << 64) - 1


def splitmix64_next(state: int) -> int:
    """SplitMix64's output for a state (Steele, Lea & Flood 2014; Vigna's splitmix64.c), in Python
    integers: z = state + γ; z = (z ⊕ z≫30)·m1; z = (z ⊕ z≫27)·m2; z ⊕ z≫31, all mod 2⁶⁴."""
    z = (state + 0x9E3779B97F4A7C15) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def test_splitmix_is_splitmix64():
    states = np.random.default_rng(1).integers(0, 2**63, 200, dtype=np.uint64)
    got = rng.splitmix(states)
    assert [int(g) for g in got] == [splitmix64_next(int(s)) for s in states]
    assert int(rng.splitmix(np.array([0], np.uint64))[0]) == 0xE220A8397B1DCDAF  # splitmix64.c seeded with 0


def test_uniform_is_a_pure_function_of_seed_stream_and_index():
    idx = np.arange(1000)
    a = rng.uniform(7, 3, idx)
    assert np.array_equal(a, rng.uniform(7, 3, idx))
    assert np.array_equal(a[500:510], rng.uniform(7, 3, idx[500:510]))  # any chunking, any order
    assert np.array_equal(a[::-1], rng.uniform(7, 3, idx[::-1]))
    assert not np.array_equal(a, rng.uniform(8, 3, idx)) and not np.array_equal(a, rng.uniform(7, 4, idx))


def test_uniform_range_and_moments():
    u = rng.uniform(2026, 0, np.arange(200_000), low=-2.0, high=3.0)
    assert u.min() >= -2.0 and u.max() < 3.0
    # Mean of U(−2, 3) is 0.5 and its variance 25/12; the sample mean's σ is sqrt(25/12/n) ≈ 0.0032.
    assert u.mean() == pytest.approx(0.5, abs=5 * np.sqrt(25 / 12 / len(u)))
    assert u.var() == pytest.approx(25 / 12, rel=0.02)
    counts = np.histogram(u, bins=10, range=(-2.0, 3.0))[0]
    assert counts.min() > 0.95 * len(u) / 10  # no bin far below its share


def test_negative_and_huge_seeds_wrap():
    idx = np.arange(10)
    assert np.array_equal(rng.uniform(-1, 0, idx), rng.uniform(2**64 - 1, 0, idx))


def test_normal_is_standard_normal_and_a_pure_function():
    idx = np.arange(200_000)
    z = rng.normal(3, 2, idx)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    assert abs((z > 1.959964).mean() - 0.025) < 0.002  # the normal's upper 2.5 % tail
    np.testing.assert_array_equal(rng.normal(3, 2, idx[::-7]), z[::-7])
    assert not np.array_equal(rng.normal(3, 3, idx[:10]), z[:10])
