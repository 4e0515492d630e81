"""Each car's nearest point on its route's centreline, as one Taichi kernel: the search of
``world.paths.Paths.project_within`` (the route tracker's, every control step).

For each car, the segments within ``window`` of its hint (wrapping round a closed route, clamped to
an open one's ends): the point of each segment nearest the car, f = clip((r·v) / |v|², 0, 1) along
it, and the offset o = r − f·v from it; the segment of least |o|² (the first of equal ones, as
np.argmin). The kernel returns the segment, f and o; the caller takes the signed distance |o|
(np.hypot, which Taichi has not) and the arc length. The arithmetic is NumPy's, in float64 and in
the same order, so the result is the vectorised search's to the bit (tests/test_projection.py);
each car is searched alone, whatever the thread count.
"""

import numpy as np
import taichi as ti

from .launch import kernel_once, launch
from .numpy_ops import floor_mod

D1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
L1 = ti.types.ndarray(dtype=ti.i64, ndim=1)


def _nearest_kernel():
    @ti.kernel
    def nearest(first: L1, segments: L1, closed: L1, px: D1, py: D1, vx: D1, vy: D1, seg_len: D1,
                route: L1, x: D1, y: D1, hint: L1, window: ti.i32, index: L1, t: D1, ox: D1, oy: D1):
        for i in range(route.shape[0]):
            r = route[i]
            best, best_d2 = ti.i64(0), ti.f64(0.0)
            best_f, best_ox, best_oy = ti.f64(0.0), ti.f64(0.0), ti.f64(0.0)
            for j in range(2 * window + 1):
                local = hint[i] - first[r] - window + j
                if closed[r] != 0:
                    local = floor_mod(local, segments[r])
                else:
                    local = ti.min(ti.max(local, 0), segments[r] - 1)
                c = first[r] + local
                rx, ry = x[i] - px[c], y[i] - py[c]
                f = ti.min(ti.max((rx * vx[c] + ry * vy[c]) / (seg_len[c] * seg_len[c]), 0.0), 1.0)
                dx, dy = rx - f * vx[c], ry - f * vy[c]
                d2 = dx * dx + dy * dy
                # np.argmin: the first least value, or the first NaN if there is one
                take = j == 0 or (d2 < best_d2 and best_d2 == best_d2) or (d2 != d2 and best_d2 == best_d2)
                if take:
                    best, best_d2, best_f, best_ox, best_oy = c, d2, f, dx, dy
            index[i], t[i], ox[i], oy[i] = best, best_f, best_ox, best_oy

    return nearest


def nearest_segments(tables: tuple, route: np.ndarray, x: np.ndarray, y: np.ndarray, hint: np.ndarray,
                     window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(segment (n,) global index, f (n,), ox (n,), oy (n,) [m]) of each car at (x, y) on its route
    ``route``, searched ±``window`` segments around its ``hint`` (global indices). ``tables``:
    ``world.paths.Paths.projection_tables``."""
    f64 = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
    n = len(route)
    index, t, ox, oy = np.zeros(n, np.int64), np.zeros(n), np.zeros(n), np.zeros(n)
    if n:
        launch(kernel_once(_nearest_kernel), *tables, np.ascontiguousarray(route, np.int64), f64(x), f64(y),
               np.ascontiguousarray(hint, np.int64), int(window), index, t, ox, oy)
    return index, t, ox, oy
