"""A spread start on a road network: slots along every lane that a route drives, and a route for each.

The slots of a lane are ``spacing`` apart along its road, from the road's start in the direction of
travel (the lanes of a carriageway staggered by spacing / lanes), none within half the crossing
road's width + JUNCTION_CLEAR of a junction (no car starts inside a crossing). A slot that several
routes drive gets one of them, drawn by their weights from a hash of (seed, slot), so every route's
share of the field follows its weight and where it goes. A car on a slot stands on its route's path
at the slot's position, offset to its lane.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from ..base import rng
from .network import Network
from .paths import finish_s

JUNCTION_CLEAR = 2.0  # [m] beyond half the crossing road's width
ROUTE_STREAM = 3  # rng stream of the slots' route draws


@dataclasses.dataclass(frozen=True)
class Slots:
    """K slots, in the order a field fills them: by distance from their road's start, then road,
    direction and lane (so a field smaller than the slots spreads over every road's start)."""

    route: np.ndarray  # (K,) int the route a car there drives
    s: np.ndarray  # (K,) [m] its position along that route's path
    lateral: np.ndarray  # (K,) [m] its lane's offset from the path, + left
    lane_width: np.ndarray  # (K,) [m]


@functools.lru_cache(maxsize=4)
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
    side a slot must keep from them: half the widest crossing road's width + JUNCTION_CLEAR."""
    out: dict[int, tuple[list, list]] = {}
    for junction in network.junctions:
        for road in dict.fromkeys(junction.roads):  # a road met twice: where it first meets
            reach = max(network.roads[i].route.width for i in junction.roads if i != road) / 2 + JUNCTION_CLEAR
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


def slots(network: Network, spacing: float, seed: int) -> Slots:
    """Every slot of the network at ``spacing`` [m] in each lane (module docstring)."""
    parts = []
    weights = np.array([r.weight for r in network.routes])
    serial = 0
    for (r, d), covers in sorted(_covers(network).items()):
        road = network.roads[r]
        lanes, length = road.lanes, road.route.length
        k = np.arange(int(length // spacing) + 1)
        lane = np.repeat(np.arange(lanes), len(k))
        u = np.tile(k, lanes) * spacing + (lane + 0.5) / lanes * spacing
        keep = (u <= length) & _clear_of_junctions(network, r, d, u)
        u, lane = u[keep], lane[keep]
        ids = serial + np.flatnonzero(keep)
        serial += len(keep)
        lo, hi = np.array([c[2] for c in covers]), np.array([c[3] for c in covers])
        cover = (u[:, None] >= lo[None, :]) & (u[:, None] <= hi[None, :])
        w = cover * weights[[c[0] for c in covers]][None, :]
        total = w.sum(axis=1)
        draw = rng.uniform(seed, ROUTE_STREAM, ids) * total
        pick = np.argmax(np.cumsum(w, axis=1) > draw[:, None], axis=1)
        driven = total > 0
        u, lane, pick = u[driven], lane[driven], pick[driven]
        s = np.zeros(len(u))
        for c, (ri, leg, _, _) in enumerate(covers):
            on = pick == c
            if on.any():
                path = network.routes[ri]
                samples = path.leg_of_sample == leg
                along = path.road_s[samples] if d > 0 else length - path.road_s[samples]
                order = np.argsort(along, kind="stable")  # a closed route's first leg has its corner at the end
                s[on] = np.interp(u[on], along[order], path.path.s[samples][order])
        lateral = road.carriageway / 2 - (lane + 0.5) * road.lane_width
        route = np.array([covers[c][0] for c in pick], np.int64).reshape(-1)
        parts.append((u, r, d, lane, route, s, lateral, np.full(len(u), road.lane_width)))
    if not parts:
        return Slots(*(np.zeros(0) for _ in range(4)))
    u = np.concatenate([p[0] for p in parts])
    keys = np.concatenate([np.full(len(p[0]), k) for k, p in enumerate(parts)])
    lane = np.concatenate([p[3] for p in parts])
    order = np.lexsort((lane, keys, u))
    cat = lambda j: np.concatenate([p[j] for p in parts])[order]  # noqa: E731
    return Slots(cat(4).astype(np.int64), cat(5), cat(6), cat(7))


def driven_lane_length(network: Network) -> float:
    """[m] the length of every lane that a route drives, the junctions left out roughly (each road's
    covered stretches; what a spread start can fill)."""
    total = 0.0
    for (r, _d), covers in _covers(network).items():
        lo = min(c[2] for c in covers)
        hi = max(c[3] for c in covers)
        total += (hi - lo) * network.roads[r].lanes
    return total
