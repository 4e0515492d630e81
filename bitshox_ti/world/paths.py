"""Many routes' paths as one set of arrays, and a fleet followed along them, each car on its own route.

``Paths(routes)`` lays the routes' samples one after another (route r's sample i is sample
``first[r] + i``) and gives each route an offset ``base[r]`` on one global arc length, so that every
car's lookup on its own route (``locate``, ``at``, ``sample``, ``project``) is one vectorised
operation over the fleet, whatever the number of routes. With one route every result is the one
``Route`` gives, to the bit (its offset is 0). ``PathTracker`` is ``RouteTracker`` for a fleet whose
cars have routes of their own.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..kernels.projection import nearest_segments
from .route import PROJECT_WINDOW, TRACK_WINDOW, Route

FINISH_RUNOFF = 100.0  # [m] road after an open route's flying finish, to stop in


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


class Paths:
    """The paths of ``routes`` (Routes) as one set of arrays (module docstring)."""

    def __init__(self, routes: Sequence[Route]):
        self.routes = tuple(routes)
        counts = np.array([len(r.points) for r in self.routes])
        self.first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.count = counts
        self.length = np.array([r.length for r in self.routes])
        self.closed = np.array([r.closed for r in self.routes])
        self.width = np.array([r.width for r in self.routes])
        self.segments = np.where(self.closed, counts, counts - 1)  # segments per route
        self.base = np.concatenate([[0.0], np.cumsum(self.length + 1.0)[:-1]])  # [m] each route's offset
        self.per_metre = self.segments / np.maximum(self.length, 1e-9)  # [1/m] segments per metre, each route
        cat = lambda name: np.concatenate([getattr(r, name) for r in self.routes])  # noqa: E731
        self.points, self.s, self.heading = cat("points"), cat("s"), cat("heading")
        self.curvature, self.speed_limit, self.surface = cat("curvature"), cat("speed_limit"), cat("surface")
        self.route_of = np.repeat(np.arange(len(self.routes)), counts)  # (M,) each sample's route
        self.global_s = self.base[self.route_of] + self.s
        last = self.first + counts - 1
        nxt = np.arange(len(self.s)) + 1
        nxt[last] = np.where(self.closed, self.first, last)  # an open route's last sample has no next
        self.next = nxt
        self.seg_vec = self.points[nxt] - self.points
        self.seg_len = np.hypot(self.seg_vec[:, 0], self.seg_vec[:, 1])

    @functools.cached_property
    def kernel_tables(self) -> tuple[np.ndarray, ...]:
        """The arrays a path kernel reads (``kernels.preview``): per route first, segments, length,
        closed, per_metre, base; per sample global_s, s, seg_len, next, curvature, speed_limit."""
        return kernel_arrays(self.first, self.segments, self.length, self.closed, self.per_metre, self.base,
                             self.global_s, self.s, self.seg_len, self.next, self.curvature, self.speed_limit)

    @functools.cached_property
    def point_tables(self) -> tuple[np.ndarray, ...]:
        """Per sample x, y, the segment's vector (x, y) and the heading (``kernels.preview.route_points``)."""
        return kernel_arrays(self.points[:, 0], self.points[:, 1], self.seg_vec[:, 0], self.seg_vec[:, 1],
                             self.heading)

    def locate(self, route: np.ndarray, s: Any) -> tuple[np.ndarray, np.ndarray]:
        """(global segment index, fraction along it) of positions s (n,) on routes ``route`` (n,),
        wrapped (closed routes) or clamped (open ones), as ``Route.locate``."""
        s = np.asarray(s, dtype=np.float64).ravel()
        length = self.length[route]
        s = np.where(self.closed[route], np.mod(s, length), np.clip(s, 0.0, length))
        index = self.segment_of(route, s)
        return index, np.clip((s - self.s[index]) / self.seg_len[index], 0.0, 1.0)

    def segment_of(self, route: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The global segment index holding s (n,) (in [0, length]) on each route: the last sample
        at or before it, as ``np.searchsorted(global_s, base + s, "right") − 1`` clipped to the
        route's segments gives, but found from the sample spacing (~2 m, nearly uniform) and moved
        a sample at a time until it brackets s: two gathers per car instead of a binary search's
        ~20 cache misses."""
        first, last = self.first[route], self.first[route] + self.segments[route] - 1
        q = self.base[route] + s
        with np.errstate(invalid="ignore"):
            guess = np.where(np.isfinite(s), s * self.per_metre[route], 0.0).astype(np.int64)
        index = np.where(np.isnan(s), last, np.clip(first + guess, first, last))
        while True:
            down = (index > first) & (self.global_s[index] > q)
            up = (index < last) & (self.global_s[np.minimum(index + 1, len(self.s) - 1)] <= q)
            if not (down.any() or up.any()):
                return index
            index = index - down + up

    def at(self, route: np.ndarray, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (n, 2), heading (n,), global index (n,)) at s on each car's route (``Route.at``)."""
        index, t = self.locate(route, s)
        h0, h1 = self.heading[index], self.heading[self.next[index]]
        return self.points[index] + t[:, None] * self.seg_vec[index], _wrap(h0 + t * _wrap(h1 - h0)), index

    def sample(self, field: np.ndarray, route: np.ndarray, s: Any) -> np.ndarray:
        """A per-sample field (M,) or (M, k) (the routes' fields concatenated) at s (``Route.sample``)."""
        values = np.asarray(field, dtype=np.float64)
        index, t = self.locate(route, s)
        return interpolate(values, index, self.next[index], t[:, None] if values.ndim == 2 else t)

    def project(self, route: np.ndarray, x: np.ndarray, y: np.ndarray, hint: np.ndarray | None,
                window: int = PROJECT_WINDOW) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s (n,) along each car's route, lateral (n,), global index (n,)) of the nearest point of
        its route's centreline (``Route.project``): ±window segments around the hints (global
        indices), searched again over ±PROJECT_WINDOW where the nearest lands on the window's edge;
        hint=None searches each route whole."""
        x, y = np.asarray(x, dtype=np.float64).ravel(), np.asarray(y, dtype=np.float64).ravel()
        route = np.asarray(route)
        if hint is None:
            s, lateral, index = np.zeros(len(x)), np.zeros(len(x)), np.zeros(len(x), np.int64)
            for r in np.unique(route):
                on = np.flatnonzero(route == r)
                s[on], lateral[on], local = self.routes[r].project(x[on], y[on])
                index[on] = local + self.first[r]
            return s, lateral, index
        s, lateral, index = self.project_within(route, x, y, hint, window)
        if window < PROJECT_WINDOW:
            local, local_hint = index - self.first[route], hint - self.first[route]
            off = np.abs(local - local_hint)
            off = np.where(self.closed[route], np.minimum(off, self.count[route] - off), off)
            edge = np.flatnonzero(off >= window)
            if len(edge):
                s[edge], lateral[edge], index[edge] = self.project_within(route[edge], x[edge], y[edge], hint[edge],
                                                                         PROJECT_WINDOW)
        return s, lateral, index

    def project_within(self, route, x, y, hint, window):
        """project() around the hints only (``Route.project_within`` per car's route), the search
        in a kernel (``kernels.projection``)."""
        index, t, ox, oy = nearest_segments(self.projection_tables, route, x, y, hint, window)
        side = self.seg_vec[index, 0] * oy - self.seg_vec[index, 1] * ox
        lateral = np.where(side >= 0.0, 1.0, -1.0) * np.hypot(ox, oy)
        s = self.s[index] + t * self.seg_len[index]
        length = self.length[route]
        s = np.where(self.closed[route] & (s >= length), s - length, s)
        return s, lateral, index

    @functools.cached_property
    def projection_tables(self) -> tuple[np.ndarray, ...]:
        """The arrays the projection kernel reads (``kernels.projection``): per route first,
        segments, closed; per sample x, y, the segment's vector and length."""
        return kernel_arrays(self.first, self.segments, self.closed, self.points[:, 0], self.points[:, 1],
                             self.seg_vec[:, 0], self.seg_vec[:, 1], self.seg_len)


def kernel_arrays(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """The arrays as a kernel takes them, C-contiguous: floats as float64, integers and booleans as
    int64."""
    return tuple(np.ascontiguousarray(a, np.float64 if np.asarray(a).dtype.kind == "f" else np.int64) for a in arrays)


def interpolate(values: np.ndarray, index: np.ndarray, nxt: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``values`` between samples ``index`` and ``nxt`` at fractions t, linearly; exactly a sample's
    value at t = 0 or 1 or where the two are equal (so an infinite speed limit stays infinite)."""
    f0, f1 = values[index], values[nxt]
    with np.errstate(invalid="ignore"):
        mid = (1.0 - t) * f0 + t * f1
    return np.where((f0 == f1) | (t <= 0.0), f0, np.where(t >= 1.0, f1, mid))


class PathTracker:
    """``RouteTracker`` for cars on routes of their own: each car's position along its route
    (unwrapped across laps on closed routes, from ``start_s``), its lateral offset, cached per time."""

    def __init__(self, paths: Paths, route: np.ndarray, start_s: Any = 0.0):
        self.paths = paths
        self.car_route = np.asarray(route, np.int64)
        self.start_s = np.broadcast_to(np.asarray(start_s, np.float64), self.car_route.shape).copy()
        self.time: float | None = None
        self.progress: np.ndarray | None = None
        self.lateral: np.ndarray | None = None
        self._hint: np.ndarray | None = None
        self._roads: tuple | None = None

    def on_roads(self, carriageways: "Carriageways") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``carriageways.position`` of every car at its progress, computed once per update (the
        driver's car-following, lane changes and junction rules and the outcomes all ask)."""
        if self._roads is None or self._roads[0] is not self.progress:
            self._roads = (self.progress, carriageways.position(self.car_route, self.progress))
        return self._roads[1]

    def state_dict(self) -> dict:
        return {"time": self.time, "progress": self.progress, "lateral": self.lateral, "hint": self._hint}

    def load_state_dict(self, d: dict) -> None:
        self.time, self.progress, self.lateral, self._hint = d["time"], d["progress"], d["lateral"], d["hint"]

    def update(self, t: float, x: np.ndarray, y: np.ndarray, still: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """(progress, lateral) of every car at time t (``RouteTracker.update``)."""
        if t == self.time:
            return self.progress, self.lateral
        paths = self.paths
        if still is None or self.progress is None:
            moved = np.arange(len(self.car_route))
        else:
            moved = np.flatnonzero(~still)
        route = self.car_route[moved]
        hint = None if self._hint is None else self._hint[moved]
        s, lateral, index = paths.project(route, x[moved], y[moved], hint, window=TRACK_WINDOW)
        closed = paths.closed[route]
        if closed.any():
            length = paths.length[route]
            ref = self.start_s[moved] if self.progress is None else self.progress[moved]
            s = np.where(closed, ref + (s - np.mod(ref, length) + length / 2) % length - length / 2, s)
        if self.progress is None:
            self.progress, self.lateral, self._hint = s, lateral, index
        else:  # new arrays: results handed out earlier stay as they were
            self.progress, self.lateral, self._hint = self.progress.copy(), self.lateral.copy(), self._hint.copy()
            self.progress[moved], self.lateral[moved], self._hint[moved] = s, lateral, index
        self.time = t
        return self.progress, self.lateral


class Carriageways:
    """Where on the roads of a network the cars of its routes are: each path sample's road, its
    direction and position along the road (``NetworkRoute.on_road``), laid out as ``Paths`` lays
    the samples, so that a fleet's cars map to (carriageway, position) in one lookup. A carriageway
    is one road's lanes one way: cars on it queue behind each other, whatever their routes."""

    def __init__(self, network, paths: Paths):
        self.road = np.concatenate([np.array([r for r, *_ in route.legs])[route.leg_of_sample] for route in network.routes])
        self.direction = np.concatenate([np.array([d for _, d, *_ in route.legs])[route.leg_of_sample]
                                         for route in network.routes])
        self.road_s = np.concatenate([route.road_s for route in network.routes])
        self.leg = np.concatenate([route.leg_of_sample for route in network.routes])
        self.road_length = np.array([r.route.length for r in network.roads])
        self.road_closed = np.array([r.route.closed for r in network.roads])
        self.paths = paths

    def position(self, route: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(carriageway key, position [m] along it in the direction of travel, period [m] (inf: an
        open road), leg) of cars at path positions s on routes ``route`` (n,)."""
        index, t = self.paths.locate(route, s)
        nxt = self.paths.next[index]
        road, direction = self.road[index], self.direction[index]
        same = (self.road[nxt] == road) & (self.direction[nxt] == direction)
        along = np.where(same, (1 - t) * self.road_s[index] + t * self.road_s[nxt], self.road_s[index])
        length = self.road_length[road]
        pos = np.where(direction > 0, along, length - along)
        closed = self.road_closed[road]
        pos = np.where(closed, np.mod(pos, length), pos)
        return 2 * road + (direction > 0), pos, np.where(closed, length, np.inf), self.leg[index]


def finish_s(length: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """[m] where a route's finish is: a closed route's at its start again (s = length), an open
    one's a flying finish FINISH_RUNOFF (or 15 % of a shorter route) before its end, leaving room
    to stop."""
    return np.where(closed, length, length - np.minimum(FINISH_RUNOFF, 0.15 * length))


def stage_paths(stage) -> Paths:
    """A stage's route paths (``Stage.paths``), or the one route of a stage-like object without them."""
    paths = getattr(stage, "paths", None)
    return paths if paths is not None else Paths([stage.route])
