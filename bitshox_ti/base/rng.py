"""Counter-based randomness: a value is a pure function of (seed, stream, index), never of
thread-local or global generator state, so runs are reproducible whatever the thread count."""

from __future__ import annotations

import numpy as np

# SplitMix64's finaliser (Steele, Lea & Flood 2014, "Fast splittable pseudorandom number generators").
GOLDEN = np.uint64(0x9E3779B97F4A7C15)
MIX1 = np.uint64(0xBF58476D1CE4E5B9)
MIX2 = np.uint64(0x94D049BB133111EB)


def splitmix(h: np.ndarray) -> np.ndarray:
    """SplitMix64 of each uint64 in ``h`` (wrapping arithmetic): a well-mixed hash of a counter."""
    h = h + GOLDEN
    h = (h ^ (h >> np.uint64(30))) * MIX1
    h = (h ^ (h >> np.uint64(27))) * MIX2
    return h ^ (h >> np.uint64(31))


def uniform(seed: int, stream: int, index, low: float = 0.0, high: float = 1.0) -> np.ndarray:
    """Uniform floats in [low, high) for each integer in ``index`` (e.g. car indices)."""
    # uint64 arrays wrap silently (scalars would warn on the intended overflow).
    key = splitmix(np.array([seed % 2**64], np.uint64) ^ splitmix(np.array([stream], np.uint64)))
    h = splitmix(np.asarray(index, dtype=np.uint64) ^ key[0])
    u = (h >> np.uint64(11)).astype(np.float64) * (1.0 / 2**53)
    return low + (high - low) * u


def normal(seed: int, stream: int, index) -> np.ndarray:
    """Standard normal floats for each integer in ``index``: Box–Muller of two uniforms of the
    streams 2·stream and 2·stream + 1 (so distinct streams never share draws)."""
    u1 = uniform(seed, 2 * stream, index)
    u2 = uniform(seed, 2 * stream + 1, index)
    return np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)
