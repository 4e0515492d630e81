"""Junction rules for the traffic driver on a road network: where a car must stop before a junction.

Every junction a carriageway passes has a stop line, half the widest crossing road's width +
``TURN_TRIM`` before the junction's point. A car approaching it (the next junction along its
carriageway) must stop there (its stop line is a standing car ahead for the IDM) when

- lights: its road's signal is red, or amber and the car can still stop braking at
  ``AMBER_DECEL`` (the signals' timing, amber and all-red, is in ``bitshox_ti.world.lights``: a car
  that cannot stop when amber shows is over the line before red, so no car enters on red);
- priority: its road's priority is below the junction's highest, and a car on a road of that
  priority is in the junction or would reach it within ``GAP_ACCEPT`` seconds (gap acceptance: a
  yield road waits for a gap, e.g. Treiber & Kesting, Traffic Flow Dynamics, 2013, §14.4);
- merge (a ramp joining a carriageway from its right): a car of the ramp enters when no car in the
  main road's rightmost lane would reach the merge point within ``MERGE_GAP`` seconds nor is within
  the junction's reach past it;
- turning left (keep-right traffic), at lights or not: an oncoming car is in the junction or would
  reach it within ``GAP_ACCEPT`` (a permissive left turn yields to oncoming traffic);
- the junction is occupied (lights and priority junctions): a car that came from another road is
  in it, past its stop line and not yet its reach past the junction's point (one still clearing the
  junction after its green, one that crossed in a gap and is slow to leave, one held up by the queue
  beyond), or one that came the other way along the car's road and turned off it, across its way,
  or, at lights, one from the car's own way that turned off (no longer in its queue, still in front
  of it): cars do not drive into a car in the junction. Cars that go on along the car's road, and
  at priority junctions (a motorway's diverge) those that turned off its way, do not count.

A car past its stop line goes on. Cars on the roads of highest priority never stop for the rule.
Everything is vectorised over the fleet: the junctions of each carriageway are sorted along it and
each car finds its next and previous junction with one search (as the queues of the car-following).
"""

from __future__ import annotations

import numpy as np

from ..world.lights import AMBER_DECEL, RED, YELLOW, Lights
from ..world.network import stop_reach

GAP_ACCEPT = 6.0  # [s] the gap a yielding car needs before the next main-road car arrives (critical gaps: 5–7 s)
MERGE_GAP = 2.5  # [s] the gap a merging car needs in the main road's rightmost lane
CREEP_SPEED = 1.0  # [m/s] a car slower than this counts as arriving at this speed (time to junction)


class JunctionRules:
    """Each carriageway's junctions (sorted along it) and the rule that holds there (module docstring)."""

    def __init__(self, network, carriageways):
        keys, pos, reach, junction = [], [], [], []
        for j, jn in enumerate(network.junctions):
            for r, s in zip(jn.roads, jn.s):
                road = network.roads[r]
                for d in ((1,) if road.one_way else (1, -1)):
                    keys.append(2 * r + (d > 0))
                    pos.append(s if d > 0 else road.route.length - s)
                    reach.append(stop_reach(jn, r, network.roads))
                    junction.append(j)
        self.network = network
        self.key = np.array(keys, np.int64)
        self.pos = np.array(pos, float)
        self.reach = np.array(reach, float)
        self.junction = np.array(junction, np.int64)
        order = np.lexsort((self.pos, self.key))
        self.key, self.pos, self.reach, self.junction = (a[order] for a in (self.key, self.pos, self.reach, self.junction))
        self.span = float(carriageways.road_length.max()) + 1.0
        self.sorted = self.key * self.span + self.pos
        where = {(int(k), int(j)): e for e, (k, j) in enumerate(zip(self.key, self.junction))}
        self.opposite = np.array([where.get((int(k) ^ 1, int(j)), -1) for k, j in zip(self.key, self.junction)], np.int64)
        self.left_turn = network.turns() > 0  # (routes, legs) bool: the leg ends turning left
        self.came_at, self.came_from = _leg_starts(network)
        self.lights = Lights(network)
        self.slot = np.array([self.lights.slot(j, k // 2) for k, j in zip(self.key, self.junction)], np.int64)
        priority = np.array([r.priority for r in network.roads])
        top = np.array([max(priority[list(jn.roads)]) for jn in network.junctions] or [0])
        self.road_priority = priority[self.key // 2]
        self.major = self.road_priority >= top[self.junction]  # (J·ways,) never yields at this junction

    def nearby(self, key: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(next, previous): the index (into this object's arrays; −1: none) of each car's next
        junction along its carriageway and of the one it last passed."""
        k = np.searchsorted(self.sorted, key * self.span + pos, side="right")
        nxt = np.where((k < len(self.key)) & (self.key[np.minimum(k, len(self.key) - 1)] == key), k, -1)
        prv = np.where((k > 0) & (self.key[np.maximum(k - 1, 0)] == key), k - 1, -1)
        return nxt, prv

    def stop_gaps(self, t: float, key, pos, speed, present, route, leg, slow_lane) -> np.ndarray:
        """(n,) [m] from each car (front bumper not counted) to the stop line where it must stop,
        inf where it may go. key, pos: its carriageway and position; speed [m/s]; present: (n,) the
        cars on the road (those others yield to); route, leg: where on its route it is (a car
        turning left yields to oncoming traffic); slow_lane: (n,) whether it is in its carriageway's
        rightmost lane (the one a merge joins)."""
        n = len(key)
        gaps = np.full(n, np.inf)
        if len(self.key) == 0:
            return gaps
        nxt, prv = self.nearby(key, pos)
        has = nxt >= 0
        e = np.maximum(nxt, 0)
        to_line = np.where(has, self.pos[e] - self.reach[e] - pos, np.inf)
        ahead = has & (to_line > 0)
        control = np.array([jn.control for jn in self.network.junctions] or ["priority"])[self.junction[e]]
        lights, merge = control == "lights", control == "merge"
        arrival = self.arrivals(pos, speed, nxt, prv, present)
        stop = ahead & lights & self.red(t, e, to_line, speed)
        major = np.full(len(self.network.junctions), np.inf)
        np.minimum.at(major, self.junction[self.major], arrival[self.major])
        stop |= ahead & (control == "priority") & ~self.major[e] & (major[self.junction[e]] < GAP_ACCEPT)
        if merge.any():  # only the main road's rightmost lane counts, with the shorter gap
            slow = self.arrivals(pos, speed, nxt, prv, present & slow_lane)
            into = np.full(len(self.network.junctions), np.inf)
            np.minimum.at(into, self.junction[self.major], slow[self.major])
            stop |= ahead & merge & ~self.major[e] & (into[self.junction[e]] < MERGE_GAP)
        turning = ahead & self.left_turn[route, np.minimum(leg, self.left_turn.shape[1] - 1)] & (self.opposite[e] >= 0)
        stop |= turning & (arrival[np.maximum(self.opposite[e], 0)] < GAP_ACCEPT)
        occupied = self.occupants(key, pos, nxt, prv, present, to_line, route, leg)
        stop |= ahead & ~merge & self.crossing_occupied(e, occupied, lights)
        return np.where(stop, to_line, gaps)

    def occupants(self, key, pos, nxt, prv, present, to_line, route, leg) -> tuple[np.ndarray, np.ndarray]:
        """The cars in each junction: past their stop line before it, or past its point by less than
        its reach, by where they came from (those whose leg began there came from their route's
        previous carriageway). (by_road (junctions × roads,): by the road they came from; turned
        (junctions × carriageways,): those now on another road, by the carriageway they came from.)"""
        n_roads, n_junctions = len(self.network.roads), len(self.network.junctions)
        entering = present & (nxt >= 0) & (to_line <= 0)
        p = np.maximum(prv, 0)
        inside = present & (prv >= 0) & (pos - self.pos[p] < self.reach[p])
        r, g = route[inside], np.minimum(leg[inside], self.came_from.shape[1] - 1)
        j_past = self.junction[p[inside]]
        began = self.came_at[r, g] == j_past
        came = np.where(began, self.came_from[r, g], key[inside])
        j = np.concatenate([self.junction[nxt[entering]], j_past])
        origin = np.concatenate([key[entering], came])
        by_road = np.bincount(j * n_roads + origin // 2, minlength=n_junctions * n_roads)
        turned = np.concatenate([np.zeros(entering.sum(), bool), began & (came // 2 != key[inside] // 2)])
        by_way = np.bincount((j * 2 * n_roads + origin)[turned], minlength=n_junctions * 2 * n_roads)
        return by_road, by_way

    def crossing_occupied(self, e, occupants, lights) -> np.ndarray:
        """Whether a car in entry ``e``'s junction is in the way of a car coming from e: one that
        came from another road, or from e's road the other way and turned off it (across e's way),
        or, at ``lights``, from e's own way and turned off it (its corner leaves e's queue while it
        is still in front)."""
        by_road, turned = occupants
        n_roads = len(self.network.roads)
        j, k = self.junction[e], self.key[e]
        others = by_road.reshape(-1, n_roads).sum(axis=1)[j] - by_road[j * n_roads + k // 2]
        ahead = np.where(lights, turned[j * 2 * n_roads + k], 0)
        return (others + turned[j * 2 * n_roads + (k ^ 1)] + ahead) > 0

    def red(self, t, e, to_line, speed) -> np.ndarray:
        """Whether each car must stop for its light: red, or amber and it can stop (at AMBER_DECEL)."""
        state = self.lights.state(t)[self.junction[e], self.slot[e]]
        can_stop = speed**2 / (2 * AMBER_DECEL) <= to_line
        return (state == RED) | ((state == YELLOW) & can_stop)

    def arrivals(self, pos, speed, nxt, prv, present) -> np.ndarray:
        """(entries,) [s] for each (carriageway, junction): the soonest a car on it reaches the
        junction (0: one is in it, within its reach past the point)."""
        arrival = np.full(len(self.key), np.inf)
        coming = present & (nxt >= 0)
        k = nxt[coming]
        np.minimum.at(arrival, k, (self.pos[k] - pos[coming]) / np.maximum(speed[coming], CREEP_SPEED))
        inside = present & (prv >= 0)
        p = prv[inside]
        within = pos[inside] - self.pos[p] < self.reach[p]
        np.minimum.at(arrival, p[within], 0.0)
        return arrival


def _leg_starts(network) -> tuple[np.ndarray, np.ndarray]:
    """(junction, carriageway) (routes, legs) int: where each leg of each route begins, the junction
    (−1: the route's start) and the carriageway key the route came from there (its previous leg's; a
    closed route's first leg comes from its last)."""
    legs = max((len(r.legs) for r in network.routes), default=1)
    at = np.full((len(network.routes), legs), -1, np.int64)
    came = np.full((len(network.routes), legs), -1, np.int64)
    for i, route in enumerate(network.routes):
        for k in range(len(route.legs)):
            before = k - 1 if k > 0 else (len(route.legs) - 1 if route.closed else -1)
            if before >= 0:
                road, direction = route.legs[before][:2]
                at[i, k], came[i, k] = route.ends[before], 2 * road + (direction > 0)
    return at, came
