"""The autopilot's look down the road as one Taichi kernel: the highest speed from which each car
can still slow to every corner ahead (``allowed_speed``), over the routes of ``world.paths.Paths``.

Per car and preview point k (distance d_k ahead along its route): the road's curvature κ and speed
limit there, interpolated between the route's samples as ``Paths.sample`` does, the corner speed
v_c = min(√(a_lat / max(|κ|, 10⁻⁶)), limit), and the speed from which braking at a_brake reaches
v_c in d_k, √(v_c² + 2·a_brake·d_k); the car's allowed speed is the least of them. NumPy's version
(``Paths.sample`` at each point and the driver's arithmetic) gathers each of the preview's points from the
fleet-wide arrays ~20 times; here one thread walks each car's points, in float64 with the same
operations in the same order (no fast math), so the result is NumPy's to the bit
(tests/test_preview.py). Each car is computed alone: the same whatever the thread count.
"""


import numpy as np
import taichi as ti

from .launch import kernel_once, launch
from .numpy_ops import np_mod

D1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
L1 = ti.types.ndarray(dtype=ti.i64, ndim=1)
MIN_CURVATURE = 1e-6  # [1/m] below this a road counts as straight (the corner speed's denominator)


@ti.func
def segment_of(first: ti.i64, last: ti.i64, base: ti.f64, per_metre: ti.f64, s: ti.f64, global_s: ti.template()
               ) -> ti.i64:
    """``Paths.segment_of`` for one finite s in [0, length]: from the spacing's guess, stepped to
    the last sample at or before base + s, within [first, last]."""
    q = base + s
    i = ti.min(ti.max(first + ti.cast(s * per_metre, ti.i64), first), last)
    moving = True
    while moving:
        moving = False
        if i > first and global_s[i] > q:
            i -= 1
            moving = True
        elif i < last and global_s[i + 1] <= q:
            i += 1
            moving = True
    return i


@ti.func
def locate(lo: ti.i64, hi: ti.i64, closed: ti.i64, length: ti.f64, base: ti.f64, per_metre: ti.f64, at: ti.f64,
           global_s: ti.template(), sample_s: ti.template(), seg_len: ti.template()):
    """``Paths.locate`` for one car: (segment, fraction along it) of position ``at`` on its route
    (segments lo..hi), wrapped on a closed route, clamped on an open one."""
    if closed != 0:
        at = np_mod(at, length)
    else:
        at = ti.min(ti.max(at, 0.0), length)
    j = segment_of(lo, hi, base, per_metre, at, global_s)
    return j, ti.min(ti.max((at - sample_s[j]) / seg_len[j], 0.0), 1.0)


@ti.func
def wrap_angle(a: ti.f64, pi: ti.f64, two_pi: ti.f64) -> ti.f64:
    """The drivers' angle wrap (a + π) mod 2π − π, as NumPy computes it."""
    return np_mod(a + pi, two_pi) - pi


@ti.func
def interpolate(f0: ti.f64, f1: ti.f64, t: ti.f64) -> ti.f64:
    """``world.paths.interpolate``: linear, a sample's value exactly at t = 0 or 1 or where both
    are equal (an infinite limit stays infinite)."""
    out = (1.0 - t) * f0 + t * f1
    if f0 == f1 or t <= 0.0:
        out = f0
    elif t >= 1.0:
        out = f1
    return out


def _allowed_kernel():
    @ti.kernel
    def allowed(first: L1, segments: L1, length: D1, closed: L1, per_metre: D1, base: D1,
                global_s: D1, sample_s: D1, seg_len: D1, nxt: L1, curvature: D1, limit: D1,
                route: L1, s: D1, preview: D1, a_lat: D1, a_brake: D1, fractions: D1, min_curvature: ti.f64,
                out: D1):
        for i in range(route.shape[0]):
            r = route[i]
            lo, hi = first[r], first[r] + segments[r] - 1
            best = ti.f64(np.inf)
            for k in range(fractions.shape[0]):
                d = preview[i] * fractions[k]
                j, t = locate(lo, hi, closed[r], length[r], base[r], per_metre[r], s[i] + d, global_s, sample_s,
                              seg_len)
                kappa = ti.abs(interpolate(curvature[j], curvature[nxt[j]], t))
                cap = interpolate(limit[j], limit[nxt[j]], t)
                v_corner = ti.min(ti.sqrt(a_lat[i] / ti.max(kappa, min_curvature)), cap)
                best = ti.min(best, ti.sqrt(v_corner * v_corner + 2.0 * a_brake[i] * d))
            out[i] = best

    return allowed


def _points_kernel():
    @ti.kernel
    def points(first: L1, segments: L1, length: D1, closed: L1, per_metre: D1, base: D1, global_s: D1,
               sample_s: D1, seg_len: D1, nxt: L1, px: D1, py: D1, vx: D1, vy: D1, heading: D1,
               route: L1, s: D1, pi: ti.f64, two_pi: ti.f64, out_x: D1, out_y: D1, out_heading: D1):
        for i in range(route.shape[0]):
            r = route[i]
            j, t = locate(first[r], first[r] + segments[r] - 1, closed[r], length[r], base[r], per_metre[r], s[i],
                          global_s, sample_s, seg_len)
            out_x[i] = px[j] + t * vx[j]
            out_y[i] = py[j] + t * vy[j]
            h0 = heading[j]
            out_heading[i] = wrap_angle(h0 + t * wrap_angle(heading[nxt[j]] - h0, pi, two_pi), pi, two_pi)

    return points


def route_points(tables: tuple, point_tables: tuple, route: np.ndarray, s: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 2) [m], heading (n,) [rad]) at positions s (finite) along each car's route, as
    ``Paths.at`` gives them. ``tables``, ``point_tables``: ``Paths.kernel_tables``, ``Paths.point_tables``."""
    n = len(route)
    x, y, heading = np.empty(n), np.empty(n), np.empty(n)
    if n:
        launch(kernel_once(_points_kernel), *tables[:10], *point_tables, np.ascontiguousarray(route, np.int64),
               np.ascontiguousarray(s, np.float64), np.pi, 2 * np.pi, x, y, heading)
    return np.stack([x, y], axis=1), heading


def allowed_speed(tables: tuple, route: np.ndarray, s: np.ndarray, preview: np.ndarray, a_lat: np.ndarray,
                  a_brake: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """(n,) [m/s] each car's allowed speed (module docstring): cars on routes ``route`` at
    positions s [m] (finite), looking ``preview`` [m] ahead at the points preview × ``fractions``
    (k,), cornering at a_lat and braking at a_brake [m/s²]. ``tables``: the routes' arrays
    (``world.paths.Paths.kernel_tables``)."""
    f64 = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
    out = np.empty(len(route))
    if len(route):
        launch(kernel_once(_allowed_kernel), *tables, np.ascontiguousarray(route, np.int64), f64(s), f64(preview),
               f64(a_lat), f64(a_brake), f64(fractions), MIN_CURVATURE, out)
    return out
