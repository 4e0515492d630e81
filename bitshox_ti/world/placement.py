"""A spread start on a road network: slots along every lane that a route drives, and a route for each.

The slots of a lane are ``spacing`` apart along its road, from the road's start in the direction of
travel (the lanes of a carriageway staggered by spacing / lanes), none within half the crossing
road's width + TURN_TRIM + JUNCTION_CLEAR of a junction: no car starts inside a crossing, nor with
its front past the stop line before it (the traffic driver lets a car past its line go on, so two
cars started there from crossing roads would meet). Within TURN_LANE_DISTANCE of a route's turn, a
multi-lane carriageway's slots are that route's only in the turn's lane (a car started in another
lane there could be trapped beside a standing queue it must join). A slot that several
routes drive gets one of them, drawn by their weights from a hash of (seed, slot), so every route's
share of the field follows its weight and where it goes. A car on a slot stands on its route's path
at the slot's position, offset to its lane.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..base import rng
from .network import TURN_LANE_DISTANCE, Network, stop_reach
from .paths import finish_s

JUNCTION_CLEAR = 3.0  # [m] beyond a junction's stop line (or its reach past it): half a long car and a margin
ROUTE_STREAM = 3  # rng stream of the slots' route draws


@dataclasses.dataclass(frozen=True)
class Slots:
    """K slots, in the order a field fills them: by distance from their road's start, then road,
    direction and lane (so a field smaller than the slots spreads over every road's start)."""

    route: np.ndarray  # (K,) int the route a car there drives
    s: np.ndarray  # (K,) [m] its position along that route's path
    lateral: np.ndarray  # (K,) [m] its lane's offset from the path, + left
    lane_width: np.ndarray  # (K,) [m]
    # With slots(..., every_route=True): every route through each slot, as P (slot, route) pairs.
    pair_slot: np.ndarray | None = None  # (P,) int, sorted
    pair_route: np.ndarray | None = None  # (P,) int
    pair_s: np.ndarray | None = None  # (P,) [m] the slot's position along that route's path


def _covered(network: Network, r: int, covers, u: np.ndarray, lane: np.ndarray) -> np.ndarray:
    """(K, C) bool: whether each lane position (u, lane) of carriageway road r lies on each of its
    covers, and, within TURN_LANE_DISTANCE of the cover's leg end where the route turns off a
    multi-lane road, in the turn's lane (left turns: lane 0, right turns: the rightmost)."""
    lo, hi = np.array([c[2] for c in covers]), np.array([c[3] for c in covers])
    out = (u[:, None] >= lo[None, :]) & (u[:, None] <= hi[None, :])
    lanes = network.roads[r].lanes
    if lanes > 1:
        turn = _turns(network)[[c[0] for c in covers], [c[1] for c in covers]]
        need = np.where(turn > 0, 0, lanes - 1)
        near = (turn != 0)[None, :] & (hi[None, :] - u[:, None] < TURN_LANE_DISTANCE)
        out &= ~near | (lane[:, None] == need[None, :])
    return out


@functools.lru_cache(maxsize=4)
def _turns(network: Network) -> np.ndarray:
    return network.turns()


def _covers(network: Network) -> dict[tuple[int, int], list[tuple[int, int, float, float]]]:
    """{(road, direction): [(route, leg, u_from, u_to)]}: the stretches of each carriageway a route
    drives before its finish, u [m] along the road in the direction of travel from its start."""
    out: dict[tuple[int, int], list] = {}
    for ri, route in enumerate(network.routes):
        before_finish = route.path.s <= finish_s(route.path.length, route.closed)  # not past an open route's finish
        for i, (r, d, *_ends) in enumerate(route.legs):
            on = (route.leg_of_sample == i) & before_finish
            if not on.any():
                continue
            length = network.roads[r].route.length
            u = route.road_s[on] if d > 0 else length - route.road_s[on]
            out.setdefault((r, d), []).append((ri, i, float(u.min()), float(u.max())))
    return out


@functools.lru_cache(maxsize=4)
def _junction_reach(network: Network) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """{road: (s (J,), reach (J,))}: where along each road its junctions are [m] and how far either
    side a slot must keep from them: their stop lines' reach (``network.stop_reach``) +
    JUNCTION_CLEAR."""
    out: dict[int, tuple[list, list]] = {}
    for junction in network.junctions:
        for road in dict.fromkeys(junction.roads):  # a road met twice: where it first meets
            reach = stop_reach(junction, road, network.roads) + JUNCTION_CLEAR
            at, reaches = out.setdefault(road, ([], []))
            at.append(junction.s[junction.roads.index(road)])
            reaches.append(reach)
    return {road: (np.array(at), np.array(reach)) for road, (at, reach) in out.items()}


def _clear_of_junctions(network: Network, road: int, direction: int, u: np.ndarray) -> np.ndarray:
    """(K,) bool: positions u along a carriageway that are not inside a junction."""
    if road not in _junction_reach(network):
        return np.ones(len(u), bool)
    s, reach = _junction_reach(network)[road]
    at = s if direction > 0 else network.roads[road].route.length - s
    return (np.abs(u[:, None] - at[None, :]) > reach[None, :]).all(axis=1)


def slot_count(network: Network, spacing: float) -> int:
    """How many slots ``slots(network, spacing, seed)`` has (whatever the seed), without placing
    them: the lane positions clear of junctions that a route drives."""
    count = 0
    for (r, d), covers in _covers(network).items():
        u, lane, _ = _lane_positions(network, r, d, spacing)
        count += int(_covered(network, r, covers, u, lane).any(axis=1).sum())
    return count


def _lane_positions(network: Network, r: int, d: int, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, lane) of a carriageway's lane positions ``spacing`` apart (the lanes staggered) clear of
    its junctions, and the mask of those kept among all of them (for their serial numbers)."""
    road = network.roads[r]
    lanes, length = road.lanes, road.route.length
    k = np.arange(int(length // spacing) + 1)
    lane = np.repeat(np.arange(lanes), len(k))
    u = np.tile(k, lanes) * spacing + (lane + 0.5) / lanes * spacing
    keep = (u <= length) & _clear_of_junctions(network, r, d, u)
    return u[keep], lane[keep], keep


def slots(network: Network, spacing: float, seed: int, every_route: bool = False) -> Slots:
    """Every slot of the network at ``spacing`` [m] in each lane (module docstring); with
    ``every_route`` also every route through each (``Slots.pair_*``, for ``assign_routes``)."""
    weights = np.array([r.weight for r in network.routes])
    parts, serial = [], 0
    for (r, d), covers in sorted(_covers(network).items()):
        part, serial = _carriageway_slots(network, r, d, covers, spacing, seed, serial, weights, every_route)
        parts.append(part)
    if not parts:
        return Slots(*(np.zeros(0) for _ in range(4)))
    cat = lambda name: np.concatenate([p[name] for p in parts])  # noqa: E731
    keys = np.concatenate([np.full(len(p["u"]), k) for k, p in enumerate(parts)])
    order = np.lexsort((cat("lane"), keys, cat("u")))
    out = Slots(cat("route")[order].astype(np.int64), cat("s")[order], cat("lateral")[order], cat("lane_width")[order])
    if not every_route:
        return out
    offset = np.cumsum([0] + [len(p["u"]) for p in parts])[:-1]
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))  # each slot's place in the fill order
    slot = rank[np.concatenate([p["pair_slot"] + o for p, o in zip(parts, offset)])]
    route, s = cat("pair_route"), cat("pair_s")
    by = np.lexsort((route, slot))
    slot, route, s = slot[by], route[by], s[by]
    first = np.ones(len(slot), bool)  # a route through a slot twice (two legs on one road): its first
    first[1:] = (slot[1:] != slot[:-1]) | (route[1:] != route[:-1])
    return dataclasses.replace(out, pair_slot=slot[first], pair_route=route[first], pair_s=s[first])


def _carriageway_slots(network, r, d, covers, spacing, seed, serial, weights, every_route):
    """One carriageway's slots (a dict of arrays) and the next slot serial number (the route draws'
    keys)."""
    road = network.roads[r]
    length = road.route.length
    u, lane, keep = _lane_positions(network, r, d, spacing)
    ids = serial + np.flatnonzero(keep)
    cover = _covered(network, r, covers, u, lane)
    w = cover * weights[[c[0] for c in covers]][None, :]
    total = w.sum(axis=1)
    draw = rng.uniform(seed, ROUTE_STREAM, ids) * total
    pick = np.argmax(np.cumsum(w, axis=1) > draw[:, None], axis=1)
    driven = total > 0
    u, lane, pick, cover = u[driven], lane[driven], pick[driven], cover[driven]
    s = np.zeros(len(u))
    pairs = ([], [], [])
    for c, (ri, leg, _, _) in enumerate(covers):
        on = np.flatnonzero(cover[:, c] if every_route else pick == c)
        if len(on):
            at = _along_route(network.routes[ri], leg, d, length, u[on])
            mine = pick[on] == c
            s[on[mine]] = at[mine]
            for acc, values in zip(pairs, (on, np.full(len(on), ri), at)):
                acc.append(values)
    part = {"u": u, "lane": lane, "route": np.array([covers[c][0] for c in pick], np.int64).reshape(-1), "s": s,
            "lateral": road.carriageway / 2 - (lane + 0.5) * road.lane_width,
            "lane_width": np.full(len(u), road.lane_width)}
    if every_route:
        part.update(zip(("pair_slot", "pair_route", "pair_s"),
                        (np.concatenate(a) if a else np.zeros(0) for a in pairs)))
    return part, serial + len(keep)


def _along_route(route, leg, direction: int, length: float, u: np.ndarray) -> np.ndarray:
    """[m] positions u along a carriageway (from its start, in the direction of travel) as
    positions along the path of ``route``, on its leg ``leg``. A closed route's path starts (s = 0)
    inside a leg: between the two samples either side of that seam, a position is carried on from
    the nearer one (interpolating between s ≈ length and s ≈ 0 would put it half a lap away)."""
    samples = route.leg_of_sample == leg
    along = route.road_s[samples] if direction > 0 else length - route.road_s[samples]
    order = np.argsort(along, kind="stable")  # a closed route's first leg has its corner at the end
    along, s = along[order], route.path.s[samples][order]
    out = np.interp(u, along, s)
    if route.closed and len(along) > 1:
        i = np.clip(np.searchsorted(along, u), 1, len(along) - 1)
        a0, a1, s0, s1 = along[i - 1], along[i], s[i - 1], s[i]
        seam = np.abs(s1 - s0) > route.path.length / 2
        nearer = np.where(u - a0 <= a1 - u, s0 + (u - a0), s1 - (a1 - u))
        out = np.where(seam, np.mod(nearer, route.path.length), out)
    return out


def assign_routes(sl: Slots, wanted: np.ndarray, names: list[str], spacing: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(route, s, lateral) (n,) of cars whose routes are given (``wanted`` (n,), route indices):
    each route's cars on the slots it drives (``slots(..., every_route=True)``), spread evenly over
    those still free, the routes with the fewest free slots per car first. ValueError, naming the
    route, if its lanes do not hold its cars at ``spacing``."""
    n = len(wanted)
    route, s, lateral = np.zeros(n, np.int64), np.zeros(n), np.zeros(n)
    taken = np.zeros(len(sl.route), bool)
    counts = np.bincount(wanted, minlength=len(names))
    through = {r: np.flatnonzero(sl.pair_route == r) for r in np.flatnonzero(counts)}
    for r in sorted(through, key=lambda r: (len(through[r]) / counts[r], r)):
        pairs = through[r][~taken[sl.pair_slot[through[r]]]]
        cars = np.flatnonzero(wanted == r)
        if len(pairs) < len(cars):
            raise ValueError(f"routes: {len(cars)} cars drive route {names[r]!r}, whose lanes have {len(pairs)} "
                             f"free slots {spacing:.1f} m apart; give it fewer cars (or, at a density, a higher one)")
        pick = pairs[(np.arange(len(cars)) * len(pairs)) // len(cars)]
        taken[sl.pair_slot[pick]] = True
        route[cars], s[cars], lateral[cars] = r, sl.pair_s[pick], sl.lateral[sl.pair_slot[pick]]
    return route, s, lateral


def driven_lane_length(network: Network) -> float:
    """[m] the length of every lane that a route drives, the junctions left out roughly (each road's
    covered stretches; what a spread start can fill)."""
    total = 0.0
    for (r, _d), covers in _covers(network).items():
        lo = min(c[2] for c in covers)
        hi = max(c[3] for c in covers)
        total += (hi - lo) * network.roads[r].lanes
    return total
