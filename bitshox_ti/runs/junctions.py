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
  reach it within ``GAP_ACCEPT`` (a permissive left turn yields to oncoming traffic).

A car past its stop line goes on. Cars on the roads of highest priority never stop for the rule.
Everything is vectorised over the fleet: the junctions of each carriageway are sorted along it and
each car finds its next and previous junction with one search (as the queues of the car-following).
"""

from __future__ import annotations

import numpy as np

from ..world.lights import AMBER_DECEL, RED, YELLOW, Lights
from ..world.network import TURN_TRIM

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
                cross = max(network.roads[i].route.width for i in jn.roads if i != r) / 2
                for d in ((1,) if road.one_way else (1, -1)):
                    keys.append(2 * r + (d > 0))
                    pos.append(s if d > 0 else road.route.length - s)
                    reach.append(cross + TURN_TRIM)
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
        return np.where(stop, to_line, gaps)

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
