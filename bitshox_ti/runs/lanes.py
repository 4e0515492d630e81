"""Lanes on a road network for the traffic driver: the lane a car keeps, the one it needs before a
turn, and lane changes by MOBIL (Kesting, Treiber & Helbing 2007; the law in runs/idm.py).

Each car has a lane index on its carriageway (0 the leftmost). Within ``TURN_LANE_DISTANCE`` of the
end of a leg that turns, it wants the turn's lane (left turns: the leftmost, right turns: the
rightmost) and changes towards it one lane at a time whenever that is safe: the car behind in the
new lane would not have to brake harder than MOBIL's b_safe, nor would the car itself behind the car
ahead there, and there is room ahead and behind; a car not in
it by the end of its leg waits there (the traffic driver stops it at the leg's end). Elsewhere a
car changes lane when MOBIL says so (safe, and its own advantage plus politeness × its followers'
exceeds the threshold, with a bias towards the right lane). The car's lateral offset follows its
lane at ``LANE_RATE``; on a new road it takes the lane on the side it joins from (a right turn or a
merge from the right: the rightmost lane; a left turn: the leftmost).
"""

from __future__ import annotations

import numpy as np

from ..world.network import TURN_LANE_DISTANCE
from .idm import IDMParams, MOBILParams, idm_acceleration, mobil_change

LANE_RATE = 1.0  # [m/s] lateral speed of a lane change (a 3.5 m lane in 3.5 s)
MIN_ROOM = 1.0  # [m] bumper to bumper, the least room ahead and behind in a new lane


class LaneChoice:
    """The lanes of a traffic driver's cars on a network (module docstring)."""

    def __init__(self, network, carriageways):
        self.network, self.carriageways = network, carriageways
        self.lanes = np.array([r.lanes for r in network.roads])
        self.lane_width = np.array([r.lane_width for r in network.roads])
        self.carriageway = np.array([r.carriageway for r in network.roads])
        self.turn = network.turns()  # (routes, legs): −1 right, 0 straight, +1 left at the leg's end
        self.side = network.entry_sides()  # (routes, legs): the side each leg's road is joined from
        self.next_key, self.next_entry, self.corner = _next_carriageways(network)
        self.leg_end = np.full(self.next_key.shape, np.inf)  # (routes, legs) [m] each leg's stop line
        for i, route in enumerate(network.routes):
            self.leg_end[i, :len(route.leg_end_s)] = route.leg_end_s
        self.route_length = np.array([r.path.length for r in network.routes])
        self.route_closed = np.array([r.path.closed for r in network.routes])

    def to_leg_end(self, route, leg, progress) -> np.ndarray:
        """[m] along the route from route positions ``progress`` to the end of leg ``leg`` (its
        stop line); on a closed route, progress counts laps (and is negative before the start
        line): the distance is taken round the loop, so the corner into the first leg, at the
        path's end, is that leg's too."""
        ahead = self.leg_end[route, np.minimum(leg, self.leg_end.shape[1] - 1)] - progress
        return np.where(self.route_closed[route], np.mod(ahead, self.route_length[route]), ahead)

    def offset(self, road: np.ndarray, lane: np.ndarray) -> np.ndarray:
        """[m] a lane's centre from its carriageway's centre, + left."""
        return self.carriageway[road] / 2 - (lane + 0.5) * self.lane_width[road]

    def entry_lane(self, route, leg, road, lane) -> np.ndarray:
        """The lane a car takes on the road of a new leg: the rightmost if it joins from the right,
        the leftmost from the left (a turn into the near lane, a merge into the slow lane)."""
        side = self.side[route, np.minimum(leg, self.side.shape[1] - 1)]
        return np.where(side < 0, self.lanes[road] - 1, np.where(side > 0, 0, np.minimum(lane, self.lanes[road] - 1)))

    def lane_of(self, road: np.ndarray, lateral: np.ndarray) -> np.ndarray:
        """The lane a lateral offset lies in, within the road's lanes."""
        lane = np.floor((self.carriageway[road] / 2 - lateral) / self.lane_width[road])
        return np.clip(lane, 0, self.lanes[road] - 1).astype(np.int64)

    def wanted(self, route, leg, progress, road, lane) -> tuple[np.ndarray, np.ndarray]:
        """(lane, to_end [m]): the lane each car needs (the turn's near a turn, else the one it is
        in) and how far it is from the end of its leg (where it turns)."""
        turn = self.turn[route, np.minimum(leg, self.turn.shape[1] - 1)]
        to_end = self.to_leg_end(route, leg, progress)
        near = (to_end > 0) & (to_end < TURN_LANE_DISTANCE)
        want = np.where(near & (turn > 0), 0, np.where(near & (turn < 0), self.lanes[road] - 1, lane))
        return np.clip(want, 0, self.lanes[road] - 1), to_end


def _next_carriageways(network) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(key, entry, corner) (routes, most legs): the carriageway each leg's route goes on to (−1:
    none), the position along it [m] where the route's path joins it (its first path sample there)
    and the length of path [m] from the leg's stop line to that point (the corner)."""
    legs = max(len(r.legs) for r in network.routes)
    key, entry = np.full((len(network.routes), legs), -1, np.int64), np.zeros((len(network.routes), legs))
    corner = np.zeros((len(network.routes), legs))
    for i, route in enumerate(network.routes):
        for k in range(len(route.legs)):
            nxt = k + 1 if k + 1 < len(route.legs) else (0 if route.closed else -1)
            if nxt < 0 or nxt == k:
                continue
            r, d, *_ = route.legs[nxt]
            first = np.flatnonzero(route.leg_of_sample == nxt)
            if not len(first):
                continue
            along = route.road_s[first[0]]
            key[i, k] = 2 * r + (d > 0)
            entry[i, k] = along if d > 0 else network.roads[r].route.length - along
            corner[i, k] = (route.path.s[first[0]] - route.leg_end_s[k]) % route.path.length
    return key, entry, corner


def look_through(driver, live, progress, lateral, blocking, reach: float):
    """(ahead, gap) (len(live),) for the cars within ``reach`` [m] of their leg's end: the first car
    on the carriageway their route goes on to past the point where the route joins it, and the gap
    to it along the car's path (theirs to the leg's end, the corner, then along that road): so a car
    about to turn or merge queues behind the cars that just did. inf where there is none (or the car
    is not that near)."""
    choice = driver.lane_choice
    key, pos, period = driver.queues(progress)
    leg = driver.on_roads(progress)[3]
    route = driver.car_route[live]
    leg_live = np.minimum(leg[live], choice.next_key.shape[1] - 1)
    remaining = choice.to_leg_end(route, leg_live, progress[live])
    next_key = choice.next_key[route, leg_live]
    near = (next_key >= 0) & (remaining >= 0) & (remaining < reach)
    if not near.any():
        return np.zeros(len(live), int), np.full(len(live), np.inf)
    key, pos = key.copy(), pos.copy()
    key[live[near]] = next_key[near]
    # From where the route joins the next carriageway: the cars past it are ahead (a car still
    # approaching that point on the other road is not); the gap adds the corner's length to it.
    pos[live[near]] = choice.next_entry[route, leg_live][near]
    road = next_key[near] // 2
    moved = lateral.copy()
    moved[live[near]] = choice.offset(road, choice.entry_lane(route[near], np.minimum(leg_live[near] + 1,
                                                                                     choice.side.shape[1] - 1),
                                                           road, np.zeros(near.sum(), np.int64)))
    period = period.copy()
    cw = driver.carriageways
    period[live[near]] = np.where(cw.road_closed[road], cw.road_length[road], np.inf)
    ahead, gap = driver.leaders(live[near], progress, moved, blocking, (key, pos, period))
    out_ahead, out_gap = np.zeros(len(live), int), np.full(len(live), np.inf)
    out_ahead[near], out_gap[near] = ahead, gap + remaining[near] + choice.corner[route, leg_live][near]
    return out_ahead, out_gap


def changes(driver, live, state, progress, lateral, speed_all, finished, p: IDMParams, v0, mobil: MOBILParams,
            road, lane, want, blocking) -> np.ndarray:
    """(len(live),) the lane each live car moves to this control step: one lane towards ``want``
    where that is safe (a mandatory change before a turn), else MOBIL's choice of left, right or
    none. ``driver`` finds the cars ahead and behind (its ``leaders`` over its queues)."""
    key, pos, period = driver.queues(progress)
    wraps = np.isfinite(period)
    ring = np.where(wraps, period, 1.0)
    flipped = np.where(wraps, np.mod(ring - pos, ring), float(np.max(pos, initial=0.0)) + 1.0 - pos)
    behind_queues = (key, flipped, period)
    v = speed_all[live]
    ahead, gap = driver.leaders(live, progress, lateral, blocking)
    a_now = idm_acceleration(v, v0, gap, v - speed_all[ahead], p)
    follower, back_gap = driver.leaders(live, progress, lateral, blocking, behind_queues)
    best = lane[live].copy()
    best_gain = np.zeros(len(live))
    lanes = driver.lane_choice.lanes[road[live]]
    for step in (-1, 1):  # −1: to the left (a lower index), +1: to the right
        target = lane[live] + step
        possible = (target >= 0) & (target < lanes)
        if not possible.any():
            continue
        moved = lateral.copy()
        moved[live] = driver.lane_choice.offset(road[live], np.clip(target, 0, lanes - 1))
        new_ahead, new_gap = driver.leaders(live, progress, moved, blocking)
        new_follower, new_back = driver.leaders(live, progress, moved, blocking, behind_queues)
        a_new = idm_acceleration(v, v0, new_gap, v - speed_all[new_ahead], p)
        fv = speed_all[new_follower]
        has_nf = np.isfinite(new_back)
        nf_now = np.where(has_nf, idm_acceleration(fv, v0, new_gap + new_back + driver.length[live], fv
                                                   - speed_all[new_ahead], p), 0.0)
        nf_new = np.where(has_nf, idm_acceleration(fv, v0, new_back, fv - v, p), 0.0)
        ov = speed_all[follower]
        has_of = np.isfinite(back_gap)
        of_now = np.where(has_of, idm_acceleration(ov, v0, back_gap, ov - v, p), 0.0)
        of_new = np.where(has_of, idm_acceleration(ov, v0, back_gap + gap + driver.length[live], ov
                                                   - speed_all[ahead], p), 0.0)
        room = (new_gap > MIN_ROOM) & (new_back > MIN_ROOM)
        safe = room & (nf_new >= -mobil.safe_decel) & (a_new >= -mobil.safe_decel)  # nor itself brake harder
        bias = np.where(step > 0, mobil.keep_right_bias, -mobil.keep_right_bias)
        mandatory = np.sign(want[live] - lane[live]) == step
        gain = (a_new - a_now) + mobil.politeness * ((nf_new - nf_now) + (of_new - of_now)) + bias
        worth = mobil_change(a_now, a_new, nf_now, nf_new, of_now, of_new, mobil, bias) & (want[live] == lane[live])
        go = possible & safe & (mandatory | worth) & ((gain > best_gain) | mandatory)
        best = np.where(go, target, best)
        best_gain = np.where(go, np.where(mandatory, np.inf, gain), best_gain)
    return best
