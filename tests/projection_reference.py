"""Paths.project_within in plain NumPy, vectorised over cars and their candidate segments: the
reference that kernels/projection.py is tested against (it was Paths' own code before the kernel)."""

import numpy as np

CHUNK = 1 << 16  # candidate (car, segment) pairs per batch


def project_within(self, route, x, y, hint, window):
    """Paths.project_within (``self``: the Paths), around the hints only."""
    first, segments = self.first[route][:, None], self.segments[route][:, None]
    local = (hint - self.first[route]).astype(np.int64)[:, None] + np.arange(-window, window + 1)
    local = np.where(self.closed[route][:, None], np.mod(local, segments), np.clip(local, 0, segments - 1))
    candidates = first + local
    step = max(1, CHUNK // candidates.shape[1])
    index, t, lateral = np.zeros(len(x), dtype=np.int64), np.zeros(len(x)), np.zeros(len(x))
    start, vec, seg_len = self.points, self.seg_vec, self.seg_len
    for i in range(0, len(x), step):
        part = slice(i, i + step)
        cand = candidates[part]
        rx, ry = x[part, None] - start[cand, 0], y[part, None] - start[cand, 1]
        vx, vy = vec[cand, 0], vec[cand, 1]
        f = np.clip((rx * vx + ry * vy) / seg_len[cand] ** 2, 0.0, 1.0)
        ox, oy = rx - f * vx, ry - f * vy
        best = (ox * ox + oy * oy).argmin(axis=1)[:, None]
        seg = np.take_along_axis(cand, best, 1)[:, 0]
        ox, oy = np.take_along_axis(ox, best, 1)[:, 0], np.take_along_axis(oy, best, 1)[:, 0]
        side = vec[seg, 0] * oy - vec[seg, 1] * ox
        index[part], t[part] = seg, np.take_along_axis(f, best, 1)[:, 0]
        lateral[part] = np.where(side >= 0.0, 1.0, -1.0) * np.hypot(ox, oy)
    s = self.s[index] + t * seg_len[index]
    length = self.length[route]
    s = np.where(self.closed[route] & (s >= length), s - length, s)
    return s, lateral, index


