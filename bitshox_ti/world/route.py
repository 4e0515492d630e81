"""The route geometry: ``Route``, a road's centreline through a stage's waypoints (a centripetal
Catmull-Rom spline resampled every ~2 m, with its arc length, heading, curvature, speed limits and
road surfaces per sample, and the projection of points onto it), and ``RouteTracker``, which follows
a fleet along a route from one control step to the next. The conventions (arc length s, the sign of
lateral offsets and curvatures) are those of the stage files, in ``bitshox_ti.world.stage``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np

from ..model.surfaces import Surface
from . import checks

SAMPLE_SPACING = 2.0  # [m] route samples
SPLINE_STEP = 0.25  # [m] dense spline evaluation before resampling (chord error ~1 mm at R = 8 m)
CURVATURE_SMOOTHING = 10.0  # [m] moving average: the spline's curvature jumps at waypoints
PROJECT_WINDOW = 60  # [samples] searched either side of a hint by Route.project
TRACK_WINDOW = 6  # [samples] searched first by RouteTracker, called every control step
CHUNK = 1 << 20  # candidate (point, segment) pairs per vectorised batch (~50 MB of float64)
MAX_ROUTE_LENGTH = 200_000.0  # [m] the waypoints' polyline: ~1e6 spline points, ~0.2 GB to build


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles to [−π, π)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def moving_average(values: np.ndarray, window: float, spacing: float, closed: bool) -> np.ndarray:
    """Centred moving average over ~window [m] of samples `spacing` apart (wrapping if closed)."""
    half = int(round(window / (2 * spacing)))
    if half == 0:
        return values.copy()
    padded = np.pad(values, half, mode="wrap" if closed else "edge")
    return np.convolve(padded, np.full(2 * half + 1, 1.0 / (2 * half + 1)), mode="valid")


def _catmull_rom(waypoints: np.ndarray, closed: bool) -> np.ndarray:
    """Dense points ~SPLINE_STEP apart on the centripetal Catmull-Rom spline through `waypoints`
    (Barry-Goldman pyramid; Yuksel, Schaefer & Keyser 2011: alpha = 1/2 has no cusps or
    self-intersections within a segment). Closed: back to the first point; open: mirrored ends."""
    p = waypoints
    if closed:
        ext = np.vstack([p[-1], p, p[0], p[1]])
    else:
        ext = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    p0, p1, p2, p3 = ext[:-3], ext[1:-2], ext[2:-1], ext[3:]  # one row per segment p1 → p2
    t1 = np.linalg.norm(p1 - p0, axis=1) ** 0.5
    t2 = t1 + np.linalg.norm(p2 - p1, axis=1) ** 0.5
    t3 = t2 + np.linalg.norm(p3 - p2, axis=1) ** 0.5
    counts = np.maximum(2, np.ceil(np.linalg.norm(p2 - p1, axis=1) / SPLINE_STEP).astype(int))
    seg = np.repeat(np.arange(len(p1)), counts)
    u = np.arange(len(seg)) - np.repeat(np.cumsum(counts) - counts, counts)  # 0 .. count-1
    t = t1[seg] + (t2 - t1)[seg] * (u / counts[seg])
    t, t1, t2, t3 = t[:, None], t1[seg, None], t2[seg, None], t3[seg, None]
    p0, p1, p2, p3 = p0[seg], p1[seg], p2[seg], p3[seg]
    a1 = (t1 - t) / t1 * p0 + t / t1 * p1
    a2 = (t2 - t) / (t2 - t1) * p1 + (t - t1) / (t2 - t1) * p2
    a3 = (t3 - t) / (t3 - t2) * p2 + (t - t2) / (t3 - t2) * p3
    b1 = (t2 - t) / t2 * a1 + t / t2 * a2
    b2 = (t3 - t) / (t3 - t1) * a2 + (t - t1) / (t3 - t1) * a3
    curve = (t2 - t) / (t2 - t1) * b1 + (t - t1) / (t2 - t1) * b2
    return np.vstack([curve, p[:1] if closed else p[-1:]])


def _resample(dense: np.ndarray, closed: bool, spacing: float) -> np.ndarray:
    """Points evenly spaced along the polyline `dense` (closed: its last point is its first)."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    segments = max(3 if closed else 1, int(round(arc[-1] / spacing)))
    s = np.linspace(0.0, arc[-1], segments + 1)
    points = np.stack([np.interp(s, arc, dense[:, 0]), np.interp(s, arc, dense[:, 1])], axis=1)
    return points[:-1] if closed else points


def _curvature(points: np.ndarray, closed: bool) -> np.ndarray:
    """Signed curvature [1/m] at each sample: the turn between its two segments over their mean
    length (open ends copy their neighbour)."""
    seg = np.roll(points, -1, axis=0) - points if closed else np.diff(points, axis=0)
    phi = np.arctan2(seg[:, 1], seg[:, 0])
    length = np.hypot(seg[:, 0], seg[:, 1])
    if closed:
        return _wrap(phi - np.roll(phi, 1)) / (0.5 * (length + np.roll(length, 1)))
    if len(seg) < 2:
        return np.zeros(len(points))
    inner = _wrap(np.diff(phi)) / (0.5 * (length[1:] + length[:-1]))
    return np.concatenate([inner[:1], inner, inner[-1:]])


@dataclasses.dataclass(frozen=True, eq=False)
class Route:
    """A road's centreline, sampled ~2 m apart (see ``bitshox_ti.world.stage`` for the conventions).
    Build one with :meth:`from_waypoints`; the arrays are read-only."""

    points: np.ndarray  # (M, 2) [m] centreline samples; closed routes do not repeat the first
    s: np.ndarray  # (M,) [m] arc length of each sample from the start, s[0] = 0
    length: float  # [m] total; closed routes include the closing segment
    closed: bool
    width: float  # [m] road width
    heading: np.ndarray  # (M,) [rad] direction of travel, atan2(dy, dx)
    curvature: np.ndarray  # (M,) [1/m] signed, + = turning left, smoothed over ~10 m
    speed_limit: np.ndarray  # (M,) [m/s], inf where there is none
    surface: np.ndarray  # (M,) int32 Surface id of the road

    def __post_init__(self) -> None:
        for f in ("points", "s", "heading", "curvature", "speed_limit", "surface"):
            getattr(self, f).setflags(write=False)

    @classmethod
    def from_waypoints(
        cls,
        waypoints: Any,
        *,
        width: float,
        closed: bool = False,
        surface: Surface | str | int = "tarmac",
        speed_limits: Any = (),
        patches: Any = (),
    ) -> "Route":
        """The route through `waypoints` [[x, y], ...] [m] (see ``bitshox_ti.world.stage``);
        speed_limits [[s_from, s_to, limit_mps], ...] and patches [[s_from, s_to, surface], ...]
        apply over arc-length ranges. ValueError names the offending argument."""
        width = checks.number(gt=0)("width", width)
        road = Surface.parse(surface, field="surface")
        if isinstance(waypoints, np.ndarray) and waypoints.dtype.kind == "f" and waypoints.ndim == 2 \
                and waypoints.shape[1] == 2 and np.isfinite(waypoints).all():  # a computed path: checked at once
            pts = waypoints.astype(np.float64)
        else:
            pts = np.array(checks.rows("waypoints", waypoints, (("x", checks.number()), ("y", checks.number()))),
                           dtype=np.float64)
        if len(pts) < (3 if closed else 2):
            kind, least = ("a closed", 3) if closed else ("an open", 2)
            raise ValueError(f"waypoints: {len(pts)} given; {kind} route needs at least {least}")
        with np.errstate(over="ignore", invalid="ignore"):  # far-apart points: inf, refused below
            gaps = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]) if closed else pts, axis=0), axis=1)
        if not gaps.sum() <= MAX_ROUTE_LENGTH:
            raise ValueError(f"waypoints: the polyline through them is {gaps.sum():.6g} m long; "
                             f"at most {MAX_ROUTE_LENGTH:g} m allowed")
        if gaps.min() < 1.0:
            k = int(gaps.argmin())
            nxt = (k + 1) % len(pts)
            hint = "; a closed route joins its last waypoint to the first itself" if closed and nxt == 0 else ""
            raise ValueError(f"waypoints[{k}] and waypoints[{nxt}] are {gaps[k]:.3g} m apart: must be >= 1 m{hint}")
        points = _resample(_catmull_rom(pts, closed), closed, SAMPLE_SPACING)
        chords = np.linalg.norm(np.diff(np.vstack([points, points[:1]]) if closed else points, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(chords)])
        length = float(s[-1])
        s = s[: len(points)]
        tangent = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0) if closed else np.gradient(points, axis=0)
        spacing = length / len(chords)
        curvature = moving_average(_curvature(points, closed), CURVATURE_SMOOTHING, spacing, closed)
        limits = checks.rows("speed_limits", speed_limits,
                             (("s_from", checks.number()), ("s_to", checks.number()), ("limit", checks.number(gt=0))))
        checks.arc_ranges("speed_limits", limits, length)
        patch_rows = checks.rows("patches", patches,
                                 (("s_from", checks.number()), ("s_to", checks.number()), ("surface", checks.surface)))
        checks.arc_ranges("patches", patch_rows, length)
        speed = np.full(len(points), np.inf)
        for s_from, s_to, limit in limits:  # overlapping limits: the lowest
            inside = (s >= s_from) & (s <= s_to)
            speed[inside] = np.minimum(speed[inside], limit)
        surfaces = np.full(len(points), road, dtype=np.int32)
        for s_from, s_to, patch in patch_rows:  # later patches win
            surfaces[(s >= s_from) & (s <= s_to)] = patch
        heading = np.arctan2(tangent[:, 1], tangent[:, 0])
        return cls(points, s, length, bool(closed), width, heading, curvature, speed, surfaces)

    # --- segments: sample i to sample i + 1 (closed: the last one back to sample 0) ---

    @functools.cached_property
    def _segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(start (K, 2), vector (K, 2), length (K,)) of the K segments."""
        ends = np.roll(self.points, -1, axis=0) if self.closed else self.points[1:]
        start = self.points if self.closed else self.points[:-1]
        vec = ends - start
        return start, vec, np.hypot(vec[:, 0], vec[:, 1])

    def locate(self, s: Any) -> tuple[np.ndarray, np.ndarray]:
        """(segment index, fraction along it) of arc lengths s (n,), wrapped or clamped."""
        s = np.asarray(s, dtype=np.float64).ravel()
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)
        _, _, seg_len = self._segments
        index = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(seg_len) - 1)
        return index, np.clip((s - self.s[index]) / seg_len[index], 0.0, 1.0)

    def at(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (n, 2), heading (n,), index (n,)) at arc lengths s (n,), interpolated; s wraps
        modulo length on closed routes and clamps to [0, length] on open ones. index: the sample
        starting the segment s lies on."""
        index, t = self.locate(s)
        start, vec, _ = self._segments
        h0 = self.heading[index]
        h1 = self.heading[(index + 1) % len(self.points)]
        return start[index] + t[:, None] * vec[index], _wrap(h0 + t * _wrap(h1 - h0)), index

    def sample(self, field: Any, s: Any) -> np.ndarray:
        """Linear interpolation of a per-sample array (curvature, speed_limit, ...) at arc lengths
        s, wrapped or clamped as in :meth:`at`; inf stays inf up to the next finite sample.
        ``field`` (M,) gives (n,); several fields stacked as (M, k) give (n, k) with one lookup."""
        values = np.asarray(field, dtype=np.float64)
        if values.ndim not in (1, 2) or values.shape[0] != len(self.points):
            raise ValueError(f"field: shape {values.shape} must be ({len(self.points)},) or ({len(self.points)}, k), "
                             "one value per sample")
        index, t = self.locate(s)
        if values.ndim == 2:
            t = t[:, None]
        f0, f1 = values[index], values[(index + 1) % len(values)]
        with np.errstate(invalid="ignore"):  # 0·inf at t = 0 or 1; those take f0, f1 below
            mid = (1.0 - t) * f0 + t * f1
        return np.where((f0 == f1) | (t <= 0.0), f0, np.where(t >= 1.0, f1, mid))

    def project(self, x: Any, y: Any, hint: Any = None,
                window: int = PROJECT_WINDOW) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest point of the centreline polyline for each (x, y) (arrays (n,)).

        Returns (s (n,) [m] arc length of the foot point, lateral (n,) [m] signed distance to it,
        + = left of the direction of travel, index (n,) int sample starting the foot's segment).
        Past the ends of an open route the foot is the end point. ``hint``: (n,) int previous
        indices; then only ±window samples around each are searched (wrapping on closed routes,
        clamped on open ones), O(n·window) — points whose nearest segment lands on the window's
        edge are searched again over ±PROJECT_WINDOW; hint=None searches all segments, in chunks.
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64).ravel(), np.asarray(y, dtype=np.float64).ravel())
        if hint is not None:
            hint = np.asarray(hint)
            if hint.shape != x.shape or hint.dtype.kind not in "iu":
                raise ValueError(f"hint: must be {len(x)} integer sample indices, got dtype {hint.dtype} shape {hint.shape}")
        s, lateral, index = self.project_within(x, y, hint, window)
        if hint is not None and window < PROJECT_WINDOW:
            off = np.abs(index - hint)
            if self.closed:
                off = np.minimum(off, len(self.points) - off)
            edge = np.flatnonzero(off >= window)
            if len(edge):  # moved further than the small window: search wider
                s[edge], lateral[edge], index[edge] = self.project_within(x[edge], y[edge], hint[edge], PROJECT_WINDOW)
        return s, lateral, index

    def project_within(
        self, x: np.ndarray, y: np.ndarray, hint: np.ndarray | None, window: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """project() for (n,) float arrays, searching ±window segments around the hints (hint=None:
        all), without project()'s checks and wider second search (public for building the road)."""
        start, vec, seg_len = self._segments
        n_seg = len(seg_len)
        if hint is None:
            candidates = np.arange(n_seg)[None, :]
        else:
            candidates = hint.astype(np.int64)[:, None] + np.arange(-window, window + 1)
            candidates = candidates % n_seg if self.closed else np.clip(candidates, 0, n_seg - 1)
        step = max(1, CHUNK // candidates.shape[1])
        index, t, lateral = np.zeros(len(x), dtype=np.int64), np.zeros(len(x)), np.zeros(len(x))
        for i in range(0, len(x), step):
            part = slice(i, i + step)
            cand = candidates if hint is None else candidates[part]
            # Foot of each point on each candidate segment, then the nearest one.
            rx, ry = x[part, None] - start[cand, 0], y[part, None] - start[cand, 1]
            vx, vy = vec[cand, 0], vec[cand, 1]
            f = np.clip((rx * vx + ry * vy) / seg_len[cand] ** 2, 0.0, 1.0)
            ox, oy = rx - f * vx, ry - f * vy
            dist2 = ox * ox + oy * oy
            best = dist2.argmin(axis=1)[:, None]
            seg = np.take_along_axis(np.broadcast_to(cand, dist2.shape), best, 1)[:, 0]
            ox, oy = np.take_along_axis(ox, best, 1)[:, 0], np.take_along_axis(oy, best, 1)[:, 0]
            side = vec[seg, 0] * oy - vec[seg, 1] * ox
            index[part], t[part] = seg, np.take_along_axis(f, best, 1)[:, 0]
            lateral[part] = np.where(side >= 0.0, 1.0, -1.0) * np.hypot(ox, oy)
        s = self.s[index] + t * seg_len[index]
        if self.closed:  # the closing segment's end is the start: s in [0, length)
            s = np.where(s >= self.length, s - self.length, s)
        return s, lateral, index


class RouteTracker:
    """Follows a fleet along a route from one update to the next: a hinted projection (cheap,
    ±TRACK_WINDOW samples around each car's last position) and, on closed routes, the position
    unwrapped across laps. Cached per time, so a driver and the outcomes can share one."""

    def __init__(self, route: Route, start_s: float = 0.0):
        self.route = route
        self.start_s = float(start_s)
        self.time: float | None = None
        self.progress: np.ndarray | None = None  # [m] route position (closed: + laps·length)
        self.lateral: np.ndarray | None = None  # [m] signed offset, + = left
        self._hint: np.ndarray | None = None

    def state_dict(self) -> dict:
        return {"time": self.time, "progress": self.progress, "lateral": self.lateral, "hint": self._hint}

    def load_state_dict(self, d: dict) -> None:
        self.time, self.progress, self.lateral, self._hint = d["time"], d["progress"], d["lateral"], d["hint"]

    def update(self, t: float, x: np.ndarray, y: np.ndarray, still: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """(progress, lateral) of every car at time t (computed once per t). ``still``: cars known
        not to have moved since the last update (parked ones), whose values are kept."""
        if t == self.time:
            return self.progress, self.lateral
        if still is None or self.progress is None:
            moved = slice(None)
            s, lateral, hint = self.route.project(x, y, self._hint, window=TRACK_WINDOW)
            progress = self.progress
        else:
            moved = np.flatnonzero(~still)
            hints = None if self._hint is None else self._hint[moved]
            s, lateral, hint = self.route.project(x[moved], y[moved], hints, window=TRACK_WINDOW)
            progress = self.progress[moved]
        if self.route.closed:
            L = self.route.length
            # First update: cars behind the start line sit just below start_s.
            ref = np.full(len(s), self.start_s) if progress is None else progress
            s = ref + (s - np.mod(ref, L) + L / 2) % L - L / 2
        if isinstance(moved, slice):
            self.progress, self.lateral, self._hint = s, lateral, hint
        else:  # new arrays, so results handed out earlier stay as they were
            self.progress, self.lateral, self._hint = self.progress.copy(), self.lateral.copy(), self._hint.copy()
            self.progress[moved], self.lateral[moved], self._hint[moved] = s, lateral, hint
        self.time = t
        return self.progress, self.lateral

