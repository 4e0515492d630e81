"""The drivers' leader search in plain NumPy: the reference that kernels/queues.py is tested against
(it was the drivers' own code before the kernel). Same arguments as ``kernels.queues.leaders`` but
the blocking mask instead of the sorted queues."""

import numpy as np

from bitshox_ti.kernels.queues import OVERLAP


def alongside(mode, margin, lateral, target, width, cand, query):
    """(q, k) bool: whether each candidate overlaps its query car sideways (kernels.queues)."""
    if mode == OVERLAP:
        return np.abs(lateral[cand] - lateral[query, None]) < 0.5 * (width[cand] + width[query, None]) + margin
    lo = np.minimum(lateral, target)[cand] - 0.5 * width[cand]
    hi = np.maximum(lateral, target)[cand] + 0.5 * width[cand]
    q = lateral[query, None]
    half = 0.5 * width[query, None] + margin
    return (q + half > lo) & (q - half < hi)


def leaders(blocking, key, pos, period, lateral, target, width, length, query, mode, margin, candidates):
    idx = np.flatnonzero(blocking)
    if len(idx) == 0:
        return np.zeros(len(query), int), np.full(len(query), np.inf)
    idx = idx[np.lexsort((pos[idx], key[idx]))]  # by queue, then along it (stable)
    # One sorted array of queue·span + position: each query's first car ahead in its own queue.
    span = float(np.max(pos[idx], initial=0.0)) + float(np.max(pos[query], initial=0.0)) + 1.0
    order = key[idx] * span + pos[idx]
    first = np.searchsorted(key[idx], key[query], side="left")
    size = np.searchsorted(key[idx], key[query], side="right") - first
    k = np.searchsorted(order, key[query] * span + pos[query], side="right")[:, None] + np.arange(candidates)[None, :]
    wrap = np.isfinite(period[query])[:, None]
    slot = np.where(wrap, first[:, None] + (k - first[:, None]) % np.maximum(size, 1)[:, None],
                    np.minimum(k, first[:, None] + size[:, None] - 1))
    cand = idx[np.clip(slot, 0, len(idx) - 1)]
    ahead_open = (k < (first + size)[:, None]) & (size > 0)[:, None]
    with np.errstate(invalid="ignore"):  # inf periods of open queues: their np.mod is not used
        gap = np.where(wrap, np.mod(pos[cand] - pos[query, None], period[query, None]),
                       np.where(ahead_open, pos[cand] - pos[query, None], np.inf))
    gap = np.where((key[cand] == key[query, None]) & (size > 0)[:, None], gap, np.inf)
    gap = np.where(alongside(mode, margin, lateral, target, width, cand, query) & (cand != query[:, None]), gap, np.inf)
    j = np.argmin(gap, axis=1)
    rows = np.arange(len(query))
    ahead = cand[rows, j]
    return ahead, gap[rows, j] - 0.5 * (length[query] + length[ahead])
