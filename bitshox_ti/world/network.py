"""Road networks: roads with lanes, junctions with rules and lights, routes through them.

A stage of one road (``[route]``) is a network of one one-way road and one route; a network stage
declares ``[[roads]]``, ``[[junctions]]`` and ``[[routes]]`` (the schema is in
``bitshox_ti.world.stage``). Traffic keeps to the right: on a two-way road the forward lanes (along
the waypoints) are the right half, the backward lanes the left half; lane 0 is the leftmost lane of
a carriageway in the direction of travel.

A route is a sequence of roads, each joined to the next by a junction; it is driven as one path
(``NetworkRoute.path``, a ``Route``): the centre of each road's carriageway in the direction of
travel, from junction to junction, the corners cut on a spline from ``TURN_TRIM`` before each
junction. ``NetworkRoute.on_road(s)`` gives the road and the position along it of a point of the
path, so that cars on different routes that share a road see each other.

Every error is a one-line ValueError naming the table and the key (the stage prefixes its file).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np

from . import checks
from .checks import REQUIRED, Schema, as_is, boolean, choice, integer, number, pair, read, surface, text, within
from .route import Route

MIN_LANE_WIDTH = 2.5  # [m] a car (~1.8 m wide) with room on both sides
MAX_ROAD_WIDTH = 100.0  # [m]
MEET_TOLERANCE = 1.0  # [m] beyond half its width, how far a junction's road may pass from its point
TURN_TRIM = 3.0  # [m] beyond half the crossing road's width, where a path leaves a road before a junction
TURN_LOOK, TURN_SIDE = 25.0, 2.0  # [m] how far past a stop line and how far aside a route's path turns
TURN_LANE_DISTANCE = 120.0  # [m] before a turn, where a route keeps to the turn's lane

ROAD: Schema = {
    "name": (text, REQUIRED),
    "waypoints": (as_is, REQUIRED),
    "road_width": (number(gt=0, le=MAX_ROAD_WIDTH), REQUIRED),
    "lanes": (integer(ge=1), 1),
    "one_way": (boolean, False),
    "surface": (surface, "tarmac"),
    "speed_limit": (number(gt=0), None),
    "priority": (integer(ge=0), 0),
    "closed": (boolean, False),
    "grade": (boolean, True),
    "shoulder": (number(ge=0, le=100.0), 4.0),
}
JUNCTION: Schema = {
    "name": (text, REQUIRED),
    "at": (pair(), REQUIRED),
    "roads": (as_is, REQUIRED),
    "control": (choice("priority", "lights", "merge"), "priority"),
    "phases": (as_is, []),
    "durations": (as_is, []),
    "offset": (number(), 0.0),
}
ROUTE: Schema = {
    "name": (text, REQUIRED),
    "roads": (as_is, REQUIRED),
    "weight": (number(gt=0), 1.0),
    "closed": (boolean, False),
}


@dataclasses.dataclass(frozen=True, eq=False)
class Road:
    """One road: its centreline (``route``, a Route of the whole width), lanes per direction."""

    name: str
    route: Route
    lanes: int  # per direction
    one_way: bool
    speed_limit: float  # [m/s], inf: none
    priority: int  # at a priority junction the roads of lower priority yield
    grade: bool
    shoulder: float  # [m]

    @property
    def carriageway(self) -> float:
        """[m] the width of one direction's lanes."""
        return self.route.width if self.one_way else self.route.width / 2

    @property
    def lane_width(self) -> float:
        return self.carriageway / self.lanes

    def offset(self, direction: int) -> float:
        """[m] the carriageway's centre from the centreline, + to the left of the waypoints' order
        (two-way roads: the forward one on the right, the backward one on the left)."""
        return 0.0 if self.one_way else -direction * self.route.width / 4

    @property
    def lane_km(self) -> float:
        """Lane-kilometres of the road, both directions."""
        return self.route.length / 1000.0 * self.lanes * (1 if self.one_way else 2)


@dataclasses.dataclass(frozen=True, eq=False)
class Junction:
    """Where roads meet: the point, the roads and each one's position there; its rule, and for
    lights the phases (the roads with green in each), their durations [s] and the cycle's offset."""

    name: str
    at: tuple[float, float]
    roads: tuple[int, ...]
    s: tuple[float, ...]  # [m] along each of its roads, where it passes nearest ``at``
    control: str  # "priority" | "lights"
    phases: tuple[frozenset[int], ...] = ()
    durations: tuple[float, ...] = ()
    offset: float = 0.0  # [s]

    @property
    def cycle(self) -> float:
        return float(sum(self.durations))

    def phase(self, t: float) -> int:
        """The phase showing at time t [s] (lights only)."""
        edges = np.cumsum(self.durations)
        return int(np.searchsorted(edges, (t - self.offset) % self.cycle, side="right"))

    def green(self, road: int, t: float) -> bool:
        """Whether ``road`` may enter at time t: always at a priority junction."""
        return self.control != "lights" or road in self.phases[self.phase(t)]


@dataclasses.dataclass(frozen=True, eq=False)
class NetworkRoute:
    """A route: its legs (road, direction ±1, road position of entry and exit [m]), the junction
    ending each leg (−1: none), its path and the road under each path sample."""

    name: str
    legs: tuple[tuple[int, int, float, float], ...]
    ends: tuple[int, ...]  # junction index at the end of each leg, −1 where the route ends
    path: Route
    leg_of_sample: np.ndarray  # (M,) int: which leg each path sample lies on
    road_s: np.ndarray  # (M,) [m] position along its leg's road
    leg_end_s: np.ndarray  # (legs,) [m] path position where each leg leaves its road: the stop line
    weight: float

    @property
    def closed(self) -> bool:
        return self.path.closed

    def on_road(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(leg (n,), road (n,), s along the road (n,) [m]) of path positions s (wrapped or clamped)."""
        index, t = self.path.locate(s)
        leg = self.leg_of_sample[index]
        nxt = (index + 1) % len(self.road_s)
        same = self.leg_of_sample[nxt] == leg
        road_s = np.where(same, (1 - t) * self.road_s[index] + t * self.road_s[nxt], self.road_s[index])
        roads = np.array([r for r, _, _, _ in self.legs])
        return leg, roads[leg], road_s


@dataclasses.dataclass(frozen=True, eq=False)
class Network:
    roads: tuple[Road, ...]
    junctions: tuple[Junction, ...]
    routes: tuple[NetworkRoute, ...]
    one_road: bool = False  # the network of a one-road stage (Network.single)

    @property
    def lane_km(self) -> float:
        return float(sum(r.lane_km for r in self.roads))

    def road_index(self, name: str) -> int:
        return [r.name for r in self.roads].index(name)

    def entry_sides(self) -> np.ndarray:
        """(routes, most legs) int: the side each leg's road is joined from: +1 from its left, −1
        from its right (the previous leg's stop line point, offset from the new carriageway's
        centre), 0 for a route's first leg. A car joining from the right takes the rightmost lane."""
        legs = max(len(r.legs) for r in self.routes)
        out = np.zeros((len(self.routes), legs), np.int64)
        for i, route in enumerate(self.routes):
            for k in range(1 if not route.closed else 0, len(route.legs)):
                r, d, entry, _ = route.legs[k]
                point = route.path.at(np.array([route.leg_end_s[k - 1]]))[0]
                road = self.roads[r]
                _, lateral, _ = road.route.project(point[:, 0], point[:, 1])
                side = d * (lateral[0] - road.offset(d))
                out[i, k] = 1 if side > 0 else -1
        return out

    def turns(self) -> np.ndarray:
        """(routes, most legs) int: which way each leg of each route leaves its road: +1 to the left,
        −1 to the right, 0 on (the path TURN_LOOK metres past the leg's stop line lies more than
        TURN_SIDE metres left or right of the leg's carriageway centre, or not): a turn, or a ramp
        that leaves the carriageway on one side, wants that side's lane."""
        legs = max(len(r.legs) for r in self.routes)
        out = np.zeros((len(self.routes), legs), np.int64)
        for i, route in enumerate(self.routes):
            path = route.path
            for k in range(len(route.legs) - (0 if route.closed else 1)):
                r, d, *_ = route.legs[k]
                after = route.leg_end_s[k] + TURN_LOOK
                point = path.at(np.array([after % path.length if route.closed else min(after, path.length)]))[0]
                _, lateral, _ = self.roads[r].route.project(point[:, 0], point[:, 1])
                side = d * lateral[0] - d * self.roads[r].offset(d)  # from the carriageway's centre, + left
                out[i, k] = 1 if side > TURN_SIDE else (-1 if side < -TURN_SIDE else 0)
        return out

    @classmethod
    def single(cls, route: Route, lanes: int, name: str = "route") -> "Network":
        """The network of a one-road stage: the route as a one-way road of ``lanes`` lanes, one route."""
        limit = float(np.min(route.speed_limit))
        road = Road(name, route, lanes, True, limit, 0, True, 0.0)
        legs = ((0, 1, 0.0, route.length),)
        m = len(route.points)
        net = NetworkRoute(name, legs, (-1,), route, np.zeros(m, int), route.s.copy(), np.array([route.length]), 1.0)
        return cls((road,), (), (net,), one_road=True)

    @classmethod
    def from_tables(cls, roads: Any, junctions: Any, routes: Any) -> "Network":
        """The network of a stage's [[roads]], [[junctions]] and [[routes]] arrays (checked tables)."""
        built = tuple(_road(t, k) for k, t in enumerate(_tables("roads", roads, required=True)))
        names = [r.name for r in built]
        for k, name in enumerate(names):
            if names.index(name) != k:
                raise ValueError(f"[[roads]] #{k + 1} name={name!r}: another road has that name")
        joins = tuple(_junction(t, k, built) for k, t in enumerate(_tables("junctions", junctions)))
        tables = _tables("routes", routes)
        if not tables:  # each road, each way it may be driven, is a route of its own
            tables = [{"name": f"{r.name}{'' if d > 0 else '-'}", "roads": [r.name if d > 0 else f"-{r.name}"],
                       "closed": r.route.closed} for r in built for d in ((1,) if r.one_way else (1, -1))]
        paths = tuple(_route(t, k, built, joins) for k, t in enumerate(tables))
        return cls(built, joins, paths)


def _tables(key: str, value: Any, required: bool = False) -> list:
    if not isinstance(value, list) or (required and not value):
        raise ValueError(f"[[{key}]]: must be an array of tables{' (at least one)' if required else ''}, got {value!r}")
    return value


def _road(table: Any, k: int) -> Road:
    with within(f"[[roads]] #{k + 1} "):
        t = read(table, ROAD)
    with within(f"[[roads]] {t['name']!r} "):
        route = Route.from_waypoints(t["waypoints"], width=t["road_width"], closed=t["closed"], surface=t["surface"])
        if t["speed_limit"] is not None:
            route = Route.from_waypoints(t["waypoints"], width=t["road_width"], closed=t["closed"],
                                         surface=t["surface"], speed_limits=[[0.0, route.length, t["speed_limit"]]])
        ways = 1 if t["one_way"] else 2
        if t["lanes"] * ways * MIN_LANE_WIDTH > t["road_width"]:
            wide = t["road_width"] / (t["lanes"] * ways)
            raise ValueError(f"lanes={t['lanes']}: road_width={t['road_width']:g} m gives {t['lanes'] * ways} lanes "
                             f"{wide:.2f} m wide{'' if t['one_way'] else ' (lanes is per direction)'}; each must be "
                             f">= {MIN_LANE_WIDTH:g} m")
    limit = np.inf if t["speed_limit"] is None else t["speed_limit"]
    return Road(t["name"], route, t["lanes"], t["one_way"], limit, t["priority"], t["grade"], t["shoulder"])


def _names(key: str, value: Any, roads: tuple[Road, ...], signed: bool = False) -> list[tuple[int, int]]:
    """(road index, direction) of a list of road names (``signed``: "-name" is the backward way)."""
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{key}={value!r}: must be a list of road names")
    names = [r.name for r in roads]
    out = []
    for v in value:
        back = signed and v.startswith("-")
        name = v[1:] if back else v
        if name not in names:
            raise ValueError(f"{key}: no road named {name!r}; roads: {', '.join(names)}")
        out.append((names.index(name), -1 if back else 1))
    return out


def _junction(table: Any, k: int, roads: tuple[Road, ...]) -> Junction:
    with within(f"[[junctions]] #{k + 1} "):
        t = read(table, JUNCTION)
    with within(f"[[junctions]] {t['name']!r} "):
        members = [i for i, _ in _names("roads", t["roads"], roads)]
        if len(members) < 2 or len(set(members)) != len(members):
            raise ValueError(f"roads={t['roads']!r}: a junction joins two or more different roads")
        s = []
        for i in members:
            road = roads[i].route
            at, lateral, _ = road.project(np.array([t["at"][0]]), np.array([t["at"][1]]))
            if abs(lateral[0]) > road.width / 2 + MEET_TOLERANCE:
                raise ValueError(f"at={list(t['at'])!r}: road {roads[i].name!r} passes {abs(lateral[0]):.1f} m from it; "
                                 f"a junction's roads must meet at it (within half the road's width + "
                                 f"{MEET_TOLERANCE:g} m)")
            s.append(float(at[0]))
        phases, durations = _lights(t, members, roads)
    return Junction(t["name"], t["at"], tuple(members), tuple(s), t["control"], phases, durations, t["offset"])


def _lights(t: dict, members: list[int], roads: tuple[Road, ...]) -> tuple[tuple, tuple]:
    """The phases (sets of road indices with green) and durations [s] of a junction's lights."""
    if t["control"] != "lights":
        if t["phases"] or t["durations"]:
            raise ValueError("phases, durations: only for control='lights'")
        return (), ()
    if not isinstance(t["phases"], list) or not t["phases"]:
        raise ValueError(f"phases={t['phases']!r}: lights need a list of phases, each a list of the roads with green")
    durations = t["durations"]
    if not isinstance(durations, list) or len(durations) != len(t["phases"]):
        raise ValueError(f"durations={durations!r}: one duration [s] per phase ({len(t['phases'])} phases)")
    checked = tuple(checks.number(gt=0)(f"durations[{p}]", d) for p, d in enumerate(durations))
    phases = []
    for p, phase in enumerate(t["phases"]):
        green = [i for i, _ in _names(f"phases[{p}]", phase, roads)]
        stray = [roads[i].name for i in green if i not in members]
        if stray:
            raise ValueError(f"phases[{p}]: road {stray[0]!r} is not one of the junction's roads")
        phases.append(frozenset(green))
    return tuple(phases), checked


def _route(table: Any, k: int, roads: tuple[Road, ...], joins: tuple[Junction, ...]) -> NetworkRoute:
    with within(f"[[routes]] #{k + 1} "):
        t = read(table, ROUTE)
    with within(f"[[routes]] {t['name']!r} "):
        seq = _names("roads", t["roads"], roads, signed=True)
        legs, ends = _legs(seq, t["closed"], roads, joins)
        return _compile(t["name"], legs, ends, t["closed"], t["weight"], roads, joins)


@functools.lru_cache(maxsize=4)
def _junctions_of(joins: tuple[Junction, ...]) -> dict[int, list[int]]:
    """{road: the junctions it meets, by index}: so a route's legs find their junctions by road,
    not by a pass over every junction of the network for each."""
    out: dict[int, list[int]] = {}
    for j, junction in enumerate(joins):
        for road in set(junction.roads):
            out.setdefault(road, []).append(j)
    return out


def _meeting(a: int, b: int, joins: tuple[Junction, ...], roads: tuple[Road, ...], entry: float | None = None,
             direction: int = 1) -> int:
    """The junction where road a meets road b: the nearest one ahead of ``entry`` along road a in
    ``direction`` (if they meet more than once), else the first."""
    at = _junctions_of(joins)
    found = sorted(set(at.get(a, ())) & set(at.get(b, ())))
    if not found:
        raise ValueError(f"roads {roads[a].name!r} and {roads[b].name!r} are not joined: no junction has both")
    if entry is None or len(found) == 1:
        return found[0]
    length = roads[a].route.length
    ahead = [((joins[j].s[joins[j].roads.index(a)] - entry) * direction) for j in found]
    ahead = [d % length if roads[a].route.closed else (d if d > 0 else np.inf) for d in ahead]
    return found[int(np.argmin(ahead))]


def _legs(seq, closed, roads, joins) -> tuple[list[tuple[int, int, float, float]], list[int]]:
    """Each leg's (road, direction, entry s, exit s) and the junction ending it. A road's direction
    is its name's sign ("-name": against its waypoints); a route starts at its first road's start
    in that direction and ends at its last road's end, unless closed (then every leg runs from
    junction to junction); a closed road is driven from one junction to the next that way round."""
    n = len(seq)
    if n == 1:
        (r, d), = seq
        road = roads[r]
        if closed and not road.route.closed:
            raise ValueError(f"closed=true: the route's one road {road.name!r} is not a closed road")
        if road.one_way and d < 0:
            raise ValueError(f"roads: {road.name!r} is one-way; it cannot be driven backward")
        ends = (0.0, road.route.length) if d > 0 else (road.route.length, 0.0)
        return [(r, d, *ends)], [-1]
    for i in range(n if closed else n - 1):
        if seq[i][0] == seq[(i + 1) % n][0]:
            raise ValueError(f"roads: {roads[seq[i][0]].name!r} follows itself; a route turns from one road onto another")
    meet = [-1] * n
    if closed:  # the junction back to the first road (the first found where there are several)
        meet[-1] = _meeting(seq[-1][0], seq[0][0], joins, roads)
    legs = []
    for i, (r, d) in enumerate(seq):
        road, length = roads[r], roads[r].route.length
        prev = meet[i - 1] if (closed or i > 0) else -1
        entry_s = joins[prev].s[joins[prev].roads.index(r)] if prev >= 0 else (0.0 if d > 0 else length)
        if i < n - 1:
            meet[i] = _meeting(r, seq[i + 1][0], joins, roads, entry_s, d)
        exit_s = joins[meet[i]].s[joins[meet[i]].roads.index(r)] if meet[i] >= 0 else (length if d > 0 else 0.0)
        if road.route.closed and (prev < 0 or meet[i] < 0):
            raise ValueError(f"roads: the closed road {road.name!r} can only be driven from one junction to another")
        if road.one_way and d < 0:
            raise ValueError(f"roads: {road.name!r} is one-way; it cannot be driven backward ('-{road.name}')")
        if exit_s == entry_s:
            raise ValueError(f"roads: the route enters and leaves {road.name!r} at the same junction")
        if not road.route.closed and (exit_s - entry_s) * d < 0:
            way = "-" if d > 0 else ""
            raise ValueError(f"roads: from s = {entry_s:.0f} m to {exit_s:.0f} m the route drives {road.name!r} "
                             f"{'backward' if d > 0 else 'forward'}; write '{way}{road.name}'")
        legs.append((r, d, float(entry_s), float(exit_s)))
    return legs, meet


def _compile(name, legs, ends, closed, weight, roads, joins) -> NetworkRoute:
    """The route's path through its legs, with each path sample's leg and road position."""
    points, leg_id, road_pos = [], [], []
    for i, (r, d, s0, s1) in enumerate(legs):
        road = roads[r]
        length = road.route.length
        span = ((s1 - s0) * d) % length if road.route.closed else abs(s1 - s0)
        if road.route.closed and span == 0.0:
            span = length
        trim0 = stop_reach(joins[ends[i - 1]], r, roads) if (closed or i > 0) and ends[i - 1] >= 0 else 0.0
        trim1 = stop_reach(joins[ends[i]], r, roads) if ends[i] >= 0 else 0.0
        if span <= trim0 + trim1 + 2.0:
            raise ValueError(f"roads: leg {i + 1} on {road.name!r} is {span:.1f} m long, too short between its "
                             f"junctions (at least {trim0 + trim1 + 2:.1f} m)")
        u = np.arange(trim0, span - trim1, 2.0)
        s = s0 + d * u
        if road.route.closed:
            s = np.mod(s, length)
        centre, heading, _ = road.route.at(s)
        off = road.offset(d)
        p = centre + off * np.stack([-np.sin(heading), np.cos(heading)], axis=1)
        points.append(p)
        leg_id.append(np.full(len(p), i))
        road_pos.append(s)
    pts, leg_of, pos = np.vstack(points), np.concatenate(leg_id), np.concatenate(road_pos)
    keep = np.r_[True, np.hypot(*np.diff(pts, axis=0).T) >= 1.0]
    if closed:  # nor the last one on the first (the path closes itself)
        keep &= np.hypot(*(pts - pts[0]).T) >= 1.0
        keep[0] = True
    pts, leg_of, pos = pts[keep], leg_of[keep], pos[keep]
    width = min(roads[r].carriageway for r, *_ in legs)
    path = Route.from_waypoints(pts, width=width, closed=closed, surface=int(roads[legs[0][0]].route.surface[0]))
    # Each path sample: the leg of the next waypoint (so a corner belongs to the road it turns onto;
    # the spline's arc length is the chords' to a few mm per 2 m), its position along that road.
    chord = _chord_s(pts)
    nearest = np.searchsorted(chord, path.s, side="left")
    nearest = np.where(nearest < len(pts), nearest, 0 if closed else len(pts) - 1)
    sample_leg = leg_of[nearest]
    limits = _limits(path, sample_leg, legs, roads)
    if limits:  # the same waypoints: the same samples, now with their limits
        path = Route.from_waypoints(pts, width=width, closed=closed, surface=int(roads[legs[0][0]].route.surface[0]),
                                    speed_limits=limits)
    road_s = np.empty(len(path.points))
    for i, (r, *_rest) in enumerate(legs):
        on = sample_leg == i
        hint = roads[r].route.locate(pos[nearest[on]])[0]
        road_s[on] = roads[r].route.project(path.points[on, 0], path.points[on, 1], hint)[0]
    last = np.flatnonzero(np.r_[leg_of[1:] != leg_of[:-1], True])  # each leg's last waypoint
    leg_end = np.minimum(chord[last], path.length)
    return NetworkRoute(name, tuple(legs), tuple(ends), path, sample_leg, road_s, leg_end, weight)


def _chord_s(points: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])


def stop_reach(junction, road: int, roads) -> float:
    """[m] how far before ``junction``'s point a path leaves ``road`` (or after it joins it): its
    stop line, TURN_TRIM beyond half the widest other road there."""
    others = [roads[i].route.width for i in junction.roads if i != road]
    return max(others) / 2 + TURN_TRIM


def _limits(path: Route, sample_leg: np.ndarray, legs, roads) -> list[list[float]]:
    """The path's speed limits [[s_from, s_to, limit]] from its legs' roads."""
    out = []
    for i, (r, *_rest) in enumerate(legs):
        on = np.flatnonzero(sample_leg == i)
        if np.isfinite(roads[r].speed_limit) and len(on):
            end = path.s[on[-1] + 1] if on[-1] + 1 < len(path.s) else path.length
            out.append([float(path.s[on[0]]), float(end), roads[r].speed_limit])
    return out
