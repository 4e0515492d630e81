"""Stop-and-go waves on a closed road, from trajectories: where the jam is and how fast it moves.

A ring road with one jam (the Sugiyama experiment) has a slow stretch that travels backward
through the cars. Its position at each sample time is the circular mean of the cars' positions
weighted by how much slower each is than the fastest car then, w = (v_max − v)²: on a ring the
plain mean of positions is meaningless, the angle of Σ w·exp(2πi·s/L) is not. Unwrapped over time,
its slope is the wave's speed in the road's frame (negative: backward, against the traffic).
"""

from __future__ import annotations

import numpy as np

FORMED_SPREAD = 1.0  # [m/s] speeds whose standard deviation exceeds this: a wave has formed


def jam_position(s: np.ndarray, speed: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """(position (T,) [m] in [0, length), coherence (T,) in [0, 1]) of the jam at each of T sample
    times, from the cars' road positions ``s`` (T, n) [m] and speeds (T, n) [m/s]. Coherence is
    |Σ w·e^{iθ}| / Σ w: 1 when all the slowness is at one place, near 0 for no single jam (or no
    slowness at all: uniform flow)."""
    w = (speed.max(axis=1, keepdims=True) - speed) ** 2
    z = (w * np.exp(2j * np.pi * s / length)).sum(axis=1)
    total = w.sum(axis=1)
    coherence = np.where(total > 0, np.abs(z) / np.where(total > 0, total, 1.0), 0.0)
    return np.mod(np.angle(z) * length / (2 * np.pi), length), coherence


def formed_at(time: np.ndarray, speed: np.ndarray) -> float | None:
    """[s] the first sample time at which the speeds' spread exceeds FORMED_SPREAD (None: never)."""
    formed = speed.std(axis=1) > FORMED_SPREAD
    return float(time[np.argmax(formed)]) if formed.any() else None


def wave_speed(time: np.ndarray, s: np.ndarray, speed: np.ndarray, length: float, since: float) -> float:
    """[m/s] the jam's speed along the road from time ``since`` on: the least-squares slope of its
    unwrapped position (``jam_position``) against time. time (T,), s and speed (T, n)."""
    keep = time >= since
    if keep.sum() < 2:
        raise ValueError(f"since={since:g} s: fewer than two samples after it")
    position, _ = jam_position(s[keep], speed[keep], length)
    unwrapped = np.unwrap(position * 2 * np.pi / length) * length / (2 * np.pi)
    return float(np.polyfit(time[keep], unwrapped, 1)[0])
