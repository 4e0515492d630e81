"""Rally stages: a terrain, a road over it, a spawn layout and a description, read from a TOML file.

A stage file is data only: nothing in it is evaluated. ``Stage.load(path)`` reads any stage file,
``Stage.load(name)`` a bundled one (``stages()`` lists them). A file a stage refers to (a heightmap)
is named relative to the stage file's folder and must lie inside it. Every error is a
``ValueError`` naming the file, the table and the key, e.g.
``stages/x.toml: [route] road_width=-3.0: must be > 0``; unknown keys are errors too (with the
closest allowed key suggested), so a typo is never silently ignored.

Schema (SI units; positions [x, y] in metres in the terrain's frame, grid point (0, 0) at the
origin)::

    name = "gravel_forest"        # required
    description = "..."           # optional
    [terrain]                     # required
    kind = "procedural"           # required: "flat" | "procedural" | "heightmap"
    cell = 1.0                    # required: grid spacing [m], at most MAX_CELL (1000 m)
    surface = "grass"             # required: the off-road surface (a Surface name)
    slope = [0.0, 0.0]            # optional: a plane dz/dx, dz/dy added to the heights (climbs)
    size = [1200.0, 900.0]        # flat, procedural: required [m]
    height = 0.0                  # flat: optional [m]
    seed = 11                     # procedural: required; hill_amplitude, hill_wavelength,
                                  #   bump_amplitude, bump_wavelength optional (Terrain.procedural)
    file = "snow_pass.png"        # heightmap: required, 8/16-bit greyscale PNG (Terrain.from_image)
    height_scale = 120.0          # heightmap: required, height [m] at full scale
    [route]                       # required
    waypoints = [[x, y], ...]     # required [m]: >= 2 (open) or >= 3 (closed), >= 1 m apart
    road_width = 8.0              # required [m], at most MAX_ROAD_WIDTH (100 m)
    surface = "gravel"            # required: the road surface
    closed = false                # optional: a circuit; its last waypoint joins the first
    grade = true                  # optional: flatten the road's cross-section (a graded road)
    shoulder = 4.0                # optional [m]: where a graded road fades into the terrain (<= 100 m)
    speed_limits = [[s_from, s_to, limit], ...]   # optional [m, m, m/s]; overlaps: the lowest
    patches = [[s_from, s_to, "tarmac"], ...]     # optional road-surface patches, later ones win
    jumps = [[s, height, length], ...]            # optional [m]: a cos² bump (crest) in the road
    [[paint]]                     # optional, any number: shapes painted after the road, in order
    shape = "circle"              # center, radius, surface; optional width: a ring (else a disc)
    shape = "rect"                # center, size = [sx, sy], surface; optional angle [deg] (ccw)
    [spawn]                       # required
    layout = "grid"               # required: "grid" | "queue" | "spread"
    spacing = 9.0                 # optional [m]: between grid rows / queued cars
    lanes = 2                     # optional, grid and spread only; each lane >= 2.5 m wide

Route: the waypoints are joined by a centripetal Catmull-Rom spline (through every waypoint, no
cusps or self-intersections within a segment; open ends extended by mirrored waypoints) and
resampled every ~2 m. ``s`` is the arc length along the polyline of those samples from the first
waypoint; a closed route does not repeat its first sample and its length includes the closing
segment. Positive lateral offsets and curvatures are to the left of the direction of travel.

Start and finish (``Stage.start_s(n)``, ``Stage.finish_s``):

* closed route: the start/finish line is at s = 0; the field lines up behind it (wrapping to the
  end of the lap) and a lap is complete each time a car crosses s = 0 going forward;
* open route: the field stands on the road's first stretch and the start line is at
  s = rows·spacing + 10 m, just ahead of the front row; the finish is a flying finish 100 m (or
  15% of a shorter road) before the road's end, leaving room to stop;
* ``spread`` (traffic rather than a race): start_s = 0, cars evenly along the whole route.

Layouts: ``grid`` is a staggered grid, car k in row k // lanes and lane k % lanes (lane 0 on the
left, in front), at s = start − spacing·(row + (lane + 0.5)/lanes) in the middle of its lane;
``queue`` is single file on the centreline, s = start − spacing·(k + 0.5); ``spread`` puts car k
at an even share of the route (closed: from s = 0; open: between 10 m from either end), lanes
taken in turn. Every car faces along the route and gets a small seeded jitter. A grid or queue
holds at most ``start_slots`` cars (a quarter of the route's length); a larger field starts in
waves on the same slots (``Stage.waves``): the run releases each waiting car once the car before
it on its slot has crossed the start line, as cars leave the start of a real rally stage.

Terrain building (NumPy, vectorised, deterministic):

1. The base terrain: ``Terrain.flat``, ``Terrain.procedural`` or ``Terrain.from_image``, plus the
   ``slope`` plane; the off-road surface everywhere.
2. The grid points near the road: for each route sample, the grid points in a small window
   around it (broadcast over window offsets), each keeping its nearest sample as a hint for an
   exact ``Route.project`` (O(road area · window), never O(grid · route)).
3. Grading (``grade = true``): the centreline height is the base height along the route smoothed
   by a ~20 m moving average along s (crests stay, small bumps go); points within road_width/2
   take it, and across the shoulder the blend fades linearly to the base height.
4. Jumps: height·cos²(π·(s − s_jump)/length) within length/2 of s_jump, faded across the shoulder
   like the grading.
5. Surfaces, per cell (a cell takes the surface of its lower-left grid point, so the test uses
   the cell centre): the road surface (with its patches) within road_width/2 of the centreline,
   then the ``[[paint]]`` shapes.

The route must keep >= 20 m from the terrain's edge. Limits, so that no file can make loading run
out of memory or take hours: the waypoints' polyline is at most ``MAX_ROUTE_LENGTH`` (200 km) long;
the road and its shoulders cover at most ``MAX_ROAD_CELLS`` grid-point visits while being built
(route samples × the window of cells around each, ~(2·(road_width/2 + shoulder)/cell)²), which a
road of normal width on any terrain up to the largest grid stays far below.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import functools
import math
import numbers
from pathlib import Path, PurePath
from typing import Any, Callable

import numpy as np

from ..base.files import read_toml
from ..model.surfaces import Surface, surface_names
from ..model.terrain import Terrain

SAMPLE_SPACING = 2.0  # [m] route samples
SPLINE_STEP = 0.25  # [m] dense spline evaluation before resampling (chord error ~1 mm at R = 8 m)
CURVATURE_SMOOTHING = 10.0  # [m] moving average: the spline's curvature jumps at waypoints
CENTRELINE_SMOOTHING = 20.0  # [m] moving average of the graded road's height: keeps crests
EDGE_MARGIN = 20.0  # [m] the route's least distance from the terrain edge
FINISH_RUNOFF = 100.0  # [m] road after an open route's flying finish, to stop in
START_FIELD_SHARE = 0.25  # the start field takes at most this share of the route
START_MARGIN = 10.0  # [m] road kept behind the back of the field / at the ends for traffic
MIN_LANE_WIDTH = 2.5  # [m] a car (~1.8 m wide) with room on both sides
PROJECT_WINDOW = 60  # [samples] searched either side of a hint by Route.project
TRACK_WINDOW = 6  # [samples] searched first by RouteTracker, called every control step
NEAR_WINDOW = 10  # [samples] the same when building the road, whose hints are the nearest samples
SPAWN_JITTER = (0.25, 0.1)  # [m] along, across the road: small next to any spacing or lane
_CHUNK = 1 << 20  # candidate (point, segment) pairs per vectorised batch (~50 MB of float64)
MAX_ROUTE_LENGTH = 200_000.0  # [m] the waypoints' polyline: ~1e6 spline points, ~0.2 GB to build
MAX_ROAD_WIDTH = 100.0  # [m] road_width
MAX_CELL = 1000.0  # [m] terrain cell: keeps every coordinate and distance² far inside float range
MAX_SHOULDER = 100.0  # [m] shoulder
MAX_ROAD_CELLS = 200_000_000  # grid-point visits building the road (~10 s here); see _check_road_cells


# --- checkers: (key, value) → value; errors say "key=value: what is allowed" -----------------------

_REQUIRED = object()


def _number(*, gt: float | None = None, ge: float | None = None,
            le: float | None = None) -> Callable[[str, Any], float]:
    def check(key: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"{key}={_show(value)}: must be a finite number")
        try:
            finite = math.isfinite(value)
        except OverflowError:  # an integer beyond float range
            finite = False
        if not finite:
            raise ValueError(f"{key}={_show(value)}: must be a finite number")
        if gt is not None and not value > gt:
            raise ValueError(f"{key}={value!r}: must be > {gt:g}")
        if ge is not None and not value >= ge:
            raise ValueError(f"{key}={value!r}: must be >= {ge:g}")
        if le is not None and not value <= le:
            raise ValueError(f"{key}={value!r}: must be <= {le:g}")
        return float(value)

    return check


def _show(value: Any) -> str:
    """repr() of a value for an error message; an integer too long to print is summarised."""
    try:
        return repr(value)
    except ValueError:  # int beyond sys.get_int_max_str_digits()
        return f"<an integer of {value.bit_length()} bits>"


def _integer(*, ge: int) -> Callable[[str, Any], int]:
    def check(key: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < ge:
            raise ValueError(f"{key}={_show(value)}: must be an integer >= {ge}")
        return value

    return check


def _pair(*, gt: float | None = None) -> Callable[[str, Any], tuple[float, float]]:
    number = _number(gt=gt)

    def check(key: str, value: Any) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise ValueError(f"{key}={value!r}: must be a pair [x, y]")
        return number(f"{key}[0]", value[0]), number(f"{key}[1]", value[1])

    return check


def _choice(*options: str) -> Callable[[str, Any], str]:
    def check(key: str, value: Any) -> str:
        if value not in options:
            raise ValueError(f"{key}={value!r}: must be one of {', '.join(map(repr, options))}")
        return value

    return check


def _boolean(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{key}={value!r}: must be true or false")
    return value


def _text(key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{key}={value!r}: must be a string")
    return value


def _surface(key: str, value: Any) -> Surface:
    if not isinstance(value, str):
        raise ValueError(f"{key}={value!r}: must be a surface name, one of {surface_names()}")
    return Surface.parse(value, field=key)


def _as_is(key: str, value: Any) -> Any:
    return value  # validated where it is used (Route.from_waypoints, _jumps)


def _rows(field: str, value: Any, columns: tuple[tuple[str, Callable[[str, Any], Any]], ...]) -> list[list]:
    """A list of rows [c1, c2, ...], each column checked by its checker; ValueError names the row."""
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise ValueError(f"{field}={value!r}: must be a list of [{', '.join(n for n, _ in columns)}] rows")
    rows = []
    for k, row in enumerate(value):
        if not isinstance(row, (list, tuple, np.ndarray)) or len(row) != len(columns):
            raise ValueError(f"{field}[{k}]={row!r}: must be [{', '.join(n for n, _ in columns)}]")
        rows.append([check(f"{field}[{k}] {name}", v) for (name, check), v in zip(columns, row)])
    return rows


def _arc_ranges(field: str, rows: list[list], length: float) -> None:
    """Rows [s_from, s_to, ...] must satisfy 0 <= s_from < s_to <= length."""
    for k, (s_from, s_to, *_) in enumerate(rows):
        if not 0.0 <= s_from < s_to <= length:
            raise ValueError(f"{field}[{k}]={rows[k]!r}: must have 0 <= s_from < s_to <= the route's length {length:.1f} m")


# --- the route ---------------------------------------------------------------------------------


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles to [−π, π)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _moving_average(values: np.ndarray, window: float, spacing: float, closed: bool) -> np.ndarray:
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
    """A road's centreline, sampled ~2 m apart (see the module docstring for the conventions).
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
        """The route through `waypoints` [[x, y], ...] [m] (see the module docstring);
        speed_limits [[s_from, s_to, limit_mps], ...] and patches [[s_from, s_to, surface], ...]
        apply over arc-length ranges. ValueError names the offending argument."""
        width = _number(gt=0)("width", width)
        road = Surface.parse(surface, field="surface")
        pts = np.array(_rows("waypoints", waypoints, (("x", _number()), ("y", _number()))), dtype=np.float64)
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
        curvature = _moving_average(_curvature(points, closed), CURVATURE_SMOOTHING, spacing, closed)
        limits = _rows("speed_limits", speed_limits, (("s_from", _number()), ("s_to", _number()), ("limit", _number(gt=0))))
        _arc_ranges("speed_limits", limits, length)
        patch_rows = _rows("patches", patches, (("s_from", _number()), ("s_to", _number()), ("surface", _surface)))
        _arc_ranges("patches", patch_rows, length)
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

    def _locate(self, s: Any) -> tuple[np.ndarray, np.ndarray]:
        """(segment index, fraction along it) of arc lengths s, wrapped or clamped."""
        s = np.asarray(s, dtype=np.float64).ravel()
        s = np.mod(s, self.length) if self.closed else np.clip(s, 0.0, self.length)
        _, _, seg_len = self._segments
        index = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(seg_len) - 1)
        return index, np.clip((s - self.s[index]) / seg_len[index], 0.0, 1.0)

    def at(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (n, 2), heading (n,), index (n,)) at arc lengths s (n,), interpolated; s wraps
        modulo length on closed routes and clamps to [0, length] on open ones. index: the sample
        starting the segment s lies on."""
        index, t = self._locate(s)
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
        index, t = self._locate(s)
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
        s, lateral, index = self._project(x, y, hint, window)
        if hint is not None and window < PROJECT_WINDOW:
            off = np.abs(index - hint)
            if self.closed:
                off = np.minimum(off, len(self.points) - off)
            edge = np.flatnonzero(off >= window)
            if len(edge):  # moved further than the small window: search wider
                s[edge], lateral[edge], index[edge] = self._project(x[edge], y[edge], hint[edge], PROJECT_WINDOW)
        return s, lateral, index

    def _project(
        self, x: np.ndarray, y: np.ndarray, hint: np.ndarray | None, window: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """project() for (n,) float arrays, searching ±window segments around the hints."""
        start, vec, seg_len = self._segments
        n_seg = len(seg_len)
        if hint is None:
            candidates = np.arange(n_seg)[None, :]
        else:
            candidates = hint.astype(np.int64)[:, None] + np.arange(-window, window + 1)
            candidates = candidates % n_seg if self.closed else np.clip(candidates, 0, n_seg - 1)
        step = max(1, _CHUNK // candidates.shape[1])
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


# --- the stage file's tables ------------------------------------------------------------------

_Schema = dict[str, tuple[Callable[[str, Any], Any], Any]]  # key → (checker, default or _REQUIRED)


def _read(table: Any, schema: _Schema, what: str = "") -> dict[str, Any]:
    """The table's values checked against `schema`, defaults filled in. Unknown keys (with the
    closest allowed one) and missing required keys are errors; `what` qualifies the allowed set."""
    if not isinstance(table, dict):
        raise ValueError(f"must be a table, got {table!r}")
    for key in table:
        if key not in schema:
            close = difflib.get_close_matches(key, list(schema), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"unknown key {key!r}{hint}; allowed{what}: {', '.join(schema)}")
    for key, (_, default) in schema.items():
        if default is _REQUIRED and key not in table:
            raise ValueError(f"missing required key {key!r}")
    return {key: check(key, table[key]) if key in table else default for key, (check, default) in schema.items()}


def _read_kind(table: Any, key: str, kinds: dict[str, _Schema]) -> tuple[str, dict[str, Any]]:
    """A table whose allowed keys depend on its `key` (kind, shape, layout) value."""
    if not isinstance(table, dict):
        raise ValueError(f"must be a table, got {table!r}")
    if key not in table:
        raise ValueError(f"missing required key {key!r}")
    kind = _choice(*kinds)(key, table[key])
    return kind, _read(table, kinds[kind], f" for {key}={kind!r}")


_TOP: _Schema = {
    "name": (_text, _REQUIRED),
    "description": (_text, ""),
    "terrain": (_as_is, _REQUIRED),
    "route": (_as_is, _REQUIRED),
    "paint": (_as_is, []),
    "spawn": (_as_is, _REQUIRED),
}
_TERRAIN_COMMON: _Schema = {
    "kind": (_as_is, _REQUIRED),
    "cell": (_number(gt=0, le=MAX_CELL), _REQUIRED),
    "surface": (_surface, _REQUIRED),
    "slope": (_pair(), (0.0, 0.0)),
}
_TERRAIN: dict[str, _Schema] = {
    "flat": _TERRAIN_COMMON | {"size": (_pair(gt=0), _REQUIRED), "height": (_number(), 0.0)},
    # None: leave the parameter to Terrain.procedural's default.
    "procedural": _TERRAIN_COMMON | {
        "size": (_pair(gt=0), _REQUIRED),
        "seed": (_integer(ge=0), _REQUIRED),
        "hill_amplitude": (_number(ge=0), None),
        "hill_wavelength": (_number(gt=0), None),
        "bump_amplitude": (_number(ge=0), None),
        "bump_wavelength": (_number(gt=0), None),
    },
    "heightmap": _TERRAIN_COMMON | {"file": (_text, _REQUIRED), "height_scale": (_number(gt=0), _REQUIRED)},
}
_ROUTE: _Schema = {
    "waypoints": (_as_is, _REQUIRED),
    "road_width": (_number(gt=0, le=MAX_ROAD_WIDTH), _REQUIRED),
    "surface": (_surface, _REQUIRED),
    "closed": (_boolean, False),
    "grade": (_boolean, True),
    "shoulder": (_number(ge=0, le=MAX_SHOULDER), 4.0),
    "speed_limits": (_as_is, []),
    "patches": (_as_is, []),
    "jumps": (_as_is, []),
}
_PAINT_COMMON: _Schema = {"shape": (_as_is, _REQUIRED), "center": (_pair(), _REQUIRED), "surface": (_surface, _REQUIRED)}
_PAINT: dict[str, _Schema] = {
    "circle": _PAINT_COMMON | {"radius": (_number(gt=0), _REQUIRED), "width": (_number(gt=0), None)},
    "rect": _PAINT_COMMON | {"size": (_pair(gt=0), _REQUIRED), "angle": (_number(), 0.0)},
}
_SPAWN_QUEUE: _Schema = {"layout": (_as_is, _REQUIRED), "spacing": (_number(gt=0), 9.0)}
_SPAWN: dict[str, _Schema] = {
    "grid": _SPAWN_QUEUE | {"lanes": (_integer(ge=1), 2)},
    "queue": _SPAWN_QUEUE,
    "spread": _SPAWN_QUEUE | {"lanes": (_integer(ge=1), 2)},
}


@contextlib.contextmanager
def _where(file: Path, table: str):
    """Prefix ValueErrors raised inside with the file and the table they concern."""
    try:
        yield
    except ValueError as e:
        raise ValueError(f"{file}: {table}{e}") from None


# --- building the stage ------------------------------------------------------------------------


def _base_terrain(t: dict[str, Any], kind: str, folder: Path) -> Terrain:
    """The terrain before the road: the chosen kind, plus the slope plane, off-road surface."""
    if kind == "flat":
        base = Terrain.flat(t["size"], t["cell"], surface=t["surface"], height=t["height"])
    elif kind == "procedural":
        keys = ("hill_amplitude", "hill_wavelength", "bump_amplitude", "bump_wavelength")
        noise = {k: t[k] for k in keys if t[k] is not None}
        base = Terrain.procedural(t["size"], t["cell"], seed=t["seed"], surface=t["surface"], **noise)
    else:
        path = _inside(folder, t["file"])
        try:
            base = Terrain.from_image(path, t["cell"], t["height_scale"], surfaces=t["surface"])
        except ValueError as e:
            raise ValueError(f"file={t['file']!r}: {e}") from None
    if t["slope"] == (0.0, 0.0):
        return base
    nx, ny = base.shape
    plane = t["slope"][0] * base.cell * np.arange(nx)[:, None] + t["slope"][1] * base.cell * np.arange(ny)[None, :]
    return Terrain.from_heights(base.heights + plane, base.cell, base.origin, base.surfaces)


def _inside(folder: Path, name: str) -> Path:
    """`name` as a path inside `folder`; absolute paths and escapes (..) are errors."""
    if "\0" in name:
        raise ValueError(f"file={name!r}: not a valid file name (it contains a NUL character)")
    if PurePath(name).is_absolute() or Path(name).anchor:
        raise ValueError(f"file={name!r}: must be a path relative to the stage file's folder, not absolute")
    path = (folder / name).resolve()
    if not path.is_relative_to(folder.resolve()):
        raise ValueError(f"file={name!r}: must lie inside the stage file's folder {folder}")
    if not path.is_file():
        raise ValueError(f"file={name!r}: no such file in the stage file's folder {folder}")
    return path


def _check_margin(route: Route, terrain: Terrain) -> None:
    (x0, x1), (y0, y1) = terrain.extent
    x, y = route.points[:, 0], route.points[:, 1]
    margin = np.minimum.reduce([x - x0, x1 - x, y - y0, y1 - y])
    k = int(margin.argmin())
    if margin[k] < EDGE_MARGIN:
        raise ValueError(
            f"waypoints: the route comes {margin[k]:.1f} m from the terrain's edge at ({x[k]:.1f}, {y[k]:.1f}) "
            f"(s = {route.s[k]:.0f} m); it must stay >= {EDGE_MARGIN:g} m inside x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}]"
        )


def _jumps(value: Any, length: float) -> list[list[float]]:
    rows = _rows("jumps", value, (("s", _number(ge=0)), ("height", _number()), ("length", _number(gt=0))))
    for k, (s, _, _) in enumerate(rows):
        if s > length:
            raise ValueError(f"jumps[{k}]={rows[k]!r}: s must be <= the route's length {length:.1f} m")
    return rows


def _window(reach: float, cell: float) -> int:
    """Half-width [cells] of the window of grid points _near_road looks at around each sample."""
    return int(math.ceil((reach + SAMPLE_SPACING + cell) / cell))


def _check_road_cells(route: Route, terrain: Terrain, shoulder: float) -> None:
    """Refuse a road whose building would visit more than MAX_ROAD_CELLS grid points."""
    r = _window(route.width / 2 + shoulder, terrain.cell)
    cells = len(route.points) * (2 * r + 1) ** 2
    if cells > MAX_ROAD_CELLS:
        raise ValueError(
            f"road_width={route.width:g} m with shoulder={shoulder:g} m reaches {r} cells of {terrain.cell:g} m either "
            f"side of the route's {len(route.points)} samples: {cells} grid-point visits to build, at most "
            f"{MAX_ROAD_CELLS} allowed; use a narrower road or shoulder, or a coarser cell"
        )


def _near_road(route: Route, terrain: Terrain, reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, nearest route sample) of the grid points within ~reach of the route.

    Each route sample looks at the grid points in a window around it (broadcast over the window
    offsets, in batches of samples); each grid point keeps the nearest sample seen, a hint for
    Route._project. Padded by a sample spacing and a cell, so that no point within reach of the
    centreline polyline (or whose cell centre is) is missed."""
    cell, (ox, oy), (nx, ny) = terrain.cell, terrain.origin, terrain.shape
    radius = reach + SAMPLE_SPACING + cell
    r = _window(reach, cell)
    di, dj = (a.ravel() for a in np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij"))
    # Per grid point the least key: float32 distance² bits (ordered like the distances, as they
    # are >= 0) above the sample index, so one minimum finds the nearest sample.
    best = np.full(nx * ny, np.iinfo(np.uint64).max, dtype=np.uint64)
    batch = max(1, _CHUNK // len(di))
    for k0 in range(0, len(route.points), batch):
        p = route.points[k0 : k0 + batch]
        i = np.rint((p[:, 0] - ox) / cell).astype(np.int64)[:, None] + di
        j = np.rint((p[:, 1] - oy) / cell).astype(np.int64)[:, None] + dj
        d2 = (ox + i * cell - p[:, :1]) ** 2 + (oy + j * cell - p[:, 1:]) ** 2
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny) & (d2 <= radius * radius)
        sample = np.broadcast_to(np.arange(k0, k0 + len(p), dtype=np.uint64)[:, None], ok.shape)[ok]
        key = (d2[ok].astype(np.float32).view(np.uint32).astype(np.uint64) << np.uint64(32)) | sample
        np.minimum.at(best, i[ok] * ny + j[ok], key)
    near = np.flatnonzero(best != np.iinfo(np.uint64).max)
    i, j = np.divmod(near, ny)
    return i, j, (best[near] & np.uint64(0xFFFFFFFF)).astype(np.int64)


def _paint_mask(paint: tuple[str, dict[str, Any]], x: np.ndarray, y: np.ndarray) -> np.ndarray:
    shape, p = paint
    dx, dy = x - p["center"][0], y - p["center"][1]
    if shape == "circle":
        r = np.hypot(dx, dy)
        return r <= p["radius"] if p["width"] is None else np.abs(r - p["radius"]) <= p["width"] / 2
    c, s = math.cos(math.radians(p["angle"])), math.sin(math.radians(p["angle"]))
    return (np.abs(c * dx + s * dy) <= p["size"][0] / 2) & (np.abs(-s * dx + c * dy) <= p["size"][1] / 2)


def _check_paint_inside(paint: tuple[str, dict[str, Any]], terrain: Terrain) -> None:
    shape, p = paint
    if shape == "circle":
        half = (p["radius"] + (p["width"] or 0.0) / 2,) * 2
    else:
        c, s = abs(math.cos(math.radians(p["angle"]))), abs(math.sin(math.radians(p["angle"])))
        sx, sy = p["size"]
        half = ((c * sx + s * sy) / 2, (s * sx + c * sy) / 2)
    (x0, x1), (y0, y1) = terrain.extent
    (cx, cy) = p["center"]
    if not (x0 <= cx - half[0] and cx + half[0] <= x1 and y0 <= cy - half[1] and cy + half[1] <= y1):
        raise ValueError(
            f"center={list(p['center'])!r}: the {shape} must lie on the terrain x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}]"
        )


def _build_terrain(base: Terrain, route: Route, r: dict[str, Any], jumps: list, paints: list) -> Terrain:
    """The base terrain with the road graded, its jumps raised and its surfaces painted."""
    half = route.width / 2
    reach = half + r["shoulder"]
    heights = base.heights.astype(np.float64)
    surfaces = base.surfaces.copy()
    i, j, hint = _near_road(route, base, reach)
    gx, gy = base.origin[0] + i * base.cell, base.origin[1] + j * base.cell
    s, lateral, _ = route._project(gx, gy, hint, NEAR_WINDOW)
    distance = np.abs(lateral)
    # 1 on the road, fading linearly to 0 across the shoulder.
    weight = np.clip((reach - distance) / r["shoulder"], 0.0, 1.0) if r["shoulder"] > 0 else (distance <= half) * 1.0
    if r["grade"]:
        centre = _moving_average(base.height(route.points[:, 0], route.points[:, 1]), CENTRELINE_SMOOTHING,
                                 route.length / len(route.points), route.closed)
        heights[i, j] += weight * (route.sample(centre, s) - heights[i, j])
    for s_jump, height, length in jumps:
        ds = s - s_jump
        if route.closed:  # the shorter way round
            ds = (ds + route.length / 2) % route.length - route.length / 2
        heights[i, j] += weight * height * np.where(np.abs(ds) < length / 2, np.cos(np.pi * ds / length) ** 2, 0.0)
    # Surfaces: by cell centre, each road cell taking the surface of its nearest route sample.
    cs, clat, _ = route._project(gx + base.cell / 2, gy + base.cell / 2, hint, NEAR_WINDOW)
    index, t = route._locate(cs)
    nearest = (index + (t >= 0.5)) % len(route.points)
    road = np.abs(clat) <= half
    surfaces[i[road], j[road]] = route.surface[nearest[road]]
    if paints:
        nx, ny = base.shape
        cx = base.origin[0] + (np.arange(nx)[:, None] + 0.5) * base.cell
        cy = base.origin[1] + (np.arange(ny)[None, :] + 0.5) * base.cell
        for paint in paints:
            surfaces[_paint_mask(paint, cx, cy)] = paint[1]["surface"]
    return Terrain.from_heights(heights, base.cell, base.origin, surfaces)


# --- stages ------------------------------------------------------------------------------------


def _stage_folder() -> Path:
    """The bundled stages: bitshox_ti/stages when installed, else the repository's stages/."""
    package = Path(__file__).parent.parent
    installed = package / "stages"
    return installed if installed.is_dir() else package.parent / "stages"


def stages() -> list[str]:
    """Names of the bundled stages, sorted."""
    return sorted(p.stem for p in _stage_folder().glob("*.toml"))


@dataclasses.dataclass(frozen=True, eq=False)
class Stage:
    """A loaded stage (see the module docstring): the built terrain, the route and the spawn."""

    name: str
    description: str
    path: Path
    terrain: Terrain
    route: Route
    spawn_layout: str  # "grid" | "queue" | "spread"
    spawn_spacing: float  # [m]
    spawn_lanes: int  # 1 for "queue"

    @classmethod
    def load(cls, path_or_name: str | Path) -> "Stage":
        """A stage from a TOML file, or a bundled stage by name (see ``stages()``): a str with
        neither folder nor suffix is a name, anything else a path."""
        path = Path(path_or_name)
        if isinstance(path_or_name, str) and path.suffix == "" and len(path.parts) == 1:
            names = stages()
            if path_or_name not in names:
                close = difflib.get_close_matches(path_or_name, names, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ValueError(f"stage={path_or_name!r}: no bundled stage of that name{hint}; bundled: {', '.join(names)}")
            path = _stage_folder() / f"{path_or_name}.toml"
        return cls._from_dict(read_toml(path, "stage file"), path)

    @classmethod
    def _from_dict(cls, data: dict[str, Any], path: Path) -> "Stage":
        with _where(path, ""):
            top = _read(data, _TOP)
        with _where(path, "[terrain] "):
            kind, t = _read_kind(top["terrain"], "kind", _TERRAIN)
            base = _base_terrain(t, kind, path.parent)
        with _where(path, "[route] "):
            r = _read(top["route"], _ROUTE)
            route = Route.from_waypoints(r["waypoints"], width=r["road_width"], closed=r["closed"], surface=r["surface"],
                                         speed_limits=r["speed_limits"], patches=r["patches"])
            _check_margin(route, base)
            jumps = _jumps(r["jumps"], route.length)
        with _where(path, "[[paint]] "):
            if not isinstance(top["paint"], list):
                raise ValueError(f"must be an array of tables [[paint]], got {top['paint']!r}")
        paints = []
        for k, table in enumerate(top["paint"]):
            with _where(path, f"[[paint]] #{k + 1} "):
                paints.append(_read_kind(table, "shape", _PAINT))
                _check_paint_inside(paints[-1], base)
        with _where(path, "[spawn] "):
            layout, sp = _read_kind(top["spawn"], "layout", _SPAWN)
            lanes = sp.get("lanes", 1)
            if lanes > route.width / MIN_LANE_WIDTH:  # (int vs float: exact, even for a huge lanes)
                wide = f"{route.width / lanes:.2f} m" if lanes < 2**53 else "next to nothing"
                raise ValueError(f"lanes={_show(lanes)}: road_width={route.width:g} m gives lanes {wide} "
                                 f"wide; each must be >= {MIN_LANE_WIDTH:g} m")
        with _where(path, "[route] "):
            _check_road_cells(route, base, r["shoulder"])
            try:
                terrain = _build_terrain(base, route, r, jumps, paints)
            except ValueError as e:  # e.g. jumps raising heights beyond float32
                raise ValueError(f"the graded road and its jumps give an invalid terrain: {e}") from None
        return cls(top["name"], top["description"], path, terrain, route, layout, sp["spacing"], lanes)

    # --- start, finish and spawning ---

    def start_s(self, n: int) -> float:
        """[m] arc length of the start line for a field of n cars (see the module docstring)."""
        if self.spawn_layout == "spread" or self.route.closed:
            return 0.0
        return self._rows(min(n, self.start_slots)) * self.spawn_spacing + START_MARGIN

    @property
    def start_slots(self) -> int:
        """How many cars the start field holds at once (grid and queue layouts): as many rows as
        fit in a quarter of the route (at least one). Larger fields start in waves (``waves``)."""
        # Capped (far above any fleet) so that a tiny spacing cannot make the count inf.
        rows = max(1, int(min(START_FIELD_SHARE * self.route.length // self.spawn_spacing, 2**40)))
        return rows * self.spawn_lanes

    def waves(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(slot (n,), wave (n,)): car k stands on start slot k mod start_slots, in wave
        k // start_slots. Wave 0 starts at once; a later car waits, parked on its slot, until the
        car before it on that slot has crossed the start line (see ``bitshox_ti.runs.run``). The
        ``spread`` layout has one wave."""
        k = np.arange(n)
        if self.spawn_layout == "spread":
            return k, np.zeros(n, int)
        return k % self.start_slots, k // self.start_slots

    @property
    def finish_s(self) -> float:
        """[m] arc length of the finish line: on open routes a flying finish ``finish_runoff``
        before the road's end, leaving room to stop; on closed routes the start line again after
        each lap (s = length ≡ 0)."""
        if self.route.closed:
            return self.route.length
        return self.route.length - self.finish_runoff

    @property
    def finish_runoff(self) -> float:
        """[m] road past the finish of an open route: 100 m, or 15% of a shorter road."""
        return 0.0 if self.route.closed else min(FINISH_RUNOFF, 0.15 * self.route.length)

    def _rows(self, n: int) -> int:
        return -(-n // self.spawn_lanes)

    def spawn(self, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, yaw) (n,) of n cars per the layout (see the module docstring), on the road and
        facing along it. Deterministic: the jitter of car k depends only on (seed, k)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n={n!r}: must be an integer >= 0")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
            raise ValueError(f"seed={seed!r}: must be an integer >= 0 and < 2**64")
        k = np.arange(n)
        lane = k % self.spawn_lanes
        if self.spawn_layout == "spread":
            s = self._spread(n)
        else:  # later waves stand on the slots of the first (waves())
            slot = self.waves(n)[0]
            s = self._field(min(n, self.start_slots), lane[: self.start_slots])[slot]
        lateral = self.route.width * (0.5 - (lane + 0.5) / self.spawn_lanes)  # lane 0 on the left
        # Philox is counter-based: car k always gets draws 2k, 2k + 1 of the seed's stream.
        jitter = np.random.Generator(np.random.Philox(key=int(seed))).uniform(-1.0, 1.0, size=(n, 2))
        points, yaw, _ = self.route.at(s + SPAWN_JITTER[0] * jitter[:, 0])
        lateral = lateral + SPAWN_JITTER[1] * jitter[:, 1]
        return points[:, 0] - np.sin(yaw) * lateral, points[:, 1] + np.cos(yaw) * lateral, yaw

    def _field(self, n: int, lane: np.ndarray) -> np.ndarray:
        """Arc lengths of a grid or queue of n cars behind the start line."""
        spacing = self.spawn_spacing
        row = np.arange(n) // self.spawn_lanes
        return self.start_s(n) - spacing * (row + (lane + 0.5) / self.spawn_lanes)

    def _spread(self, n: int) -> np.ndarray:
        """Arc lengths of n cars evenly along the route, no denser than a grid."""
        closed, length = self.route.closed, self.route.length
        usable = length if closed else length - 2 * START_MARGIN
        gap = usable / max(n, 1)
        densest = self.spawn_spacing / self.spawn_lanes
        if gap < densest:
            raise ValueError(
                f"n={n}: {n} cars spread over {usable:.0f} m are {gap:.2f} m apart; spacing={self.spawn_spacing:g} m "
                f"over lanes={self.spawn_lanes} allows at most {int(usable // densest)}"
            )
        return np.arange(n) * gap if closed else START_MARGIN + (np.arange(n) + 0.5) * gap
