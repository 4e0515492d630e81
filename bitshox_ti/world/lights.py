"""Traffic lights as arrays: the state of every road's signal at every lights junction at a time.

A junction with ``control = "lights"`` runs its phases in a fixed cycle from its ``offset``; each
phase gives green to its roads and red to the others. The first ``ALL_RED`` seconds of every phase
are red for every road (the junction clears of the last phase's cars), and the last seconds of
green are amber: at least ``AMBER``, and v/(2·AMBER_DECEL) for the fastest speed limit v of the
junction's roads, so that a car that cannot stop at AMBER_DECEL when amber shows
(distance d < v²/(2·AMBER_DECEL)) is over the line within d/v < v/(2·AMBER_DECEL) seconds, before
red. Roads at a priority or merge junction always show green here. The traffic driver obeys these
states (runs/junctions.py); the recording shows them (outputs/telemetry.py).
"""

from __future__ import annotations

import numpy as np

AMBER = 3.0  # [s] the end of each green phase, at least
ALL_RED = 2.0  # [s] the start of each phase, red for every road
AMBER_DECEL = 3.5  # [m/s²] a car that can stop for amber braking this hard stops
UNLIMITED = 30.0  # [m/s] the speed a road without a limit counts with for the amber
GREEN, YELLOW, RED = 0, 1, 2  # signal states


class Lights:
    """The phases of a network's junctions as arrays, J junctions × their roads (padded)."""

    def __init__(self, network):
        junctions = network.junctions
        J = len(junctions)
        most_roads = max([len(jn.roads) for jn in junctions] + [1])
        most_phases = max([len(jn.durations) for jn in junctions] + [1])
        self.roads = np.full((J, most_roads), -1, np.int64)  # each junction's roads (−1: padding)
        self.ends = np.full((J, most_phases), np.inf)  # [s] into the cycle where each phase ends
        self.cycle, self.offset = np.ones(J), np.zeros(J)
        self.lights = np.array([jn.control == "lights" for jn in junctions], bool)
        self.green_in = np.ones((J, most_roads, most_phases), bool)  # (junction, road slot, phase)
        for j, jn in enumerate(junctions):
            self.roads[j, :len(jn.roads)] = jn.roads
            if jn.control != "lights":
                continue
            self.ends[j, :len(jn.durations)] = np.cumsum(jn.durations)
            self.cycle[j], self.offset[j] = jn.cycle, jn.offset
            for k, r in enumerate(jn.roads):
                self.green_in[j, k] = [p < len(jn.phases) and r in jn.phases[p] for p in range(most_phases)]
        fastest = [max(min(network.roads[r].speed_limit, UNLIMITED) for r in jn.roads) for jn in junctions]
        self.amber = np.maximum(AMBER, np.array(fastest, float) / (2 * AMBER_DECEL)) if J else np.zeros(0)

    def slot(self, junction: int, road: int) -> int:
        """The index of ``road`` among ``junction``'s roads."""
        return int(np.flatnonzero(self.roads[junction] == road)[0])

    def state(self, t: float) -> np.ndarray:
        """(J, roads) int: GREEN, YELLOW or RED for each road of each junction at time t."""
        tau = np.mod(t - self.offset, self.cycle)
        phase = (tau[:, None] >= self.ends).sum(axis=1)
        last = self.ends.shape[1] - 1
        end = np.take_along_axis(self.ends, np.minimum(phase, last)[:, None], 1)[:, 0]
        start = np.where(phase > 0, np.take_along_axis(self.ends, np.maximum(phase - 1, 0)[:, None], 1)[:, 0], 0.0)
        green = np.take_along_axis(self.green_in, np.minimum(phase, last)[:, None, None], 2)[:, :, 0]
        green &= ((tau - start) >= ALL_RED)[:, None] | ~self.lights[:, None]
        amber = green & ((end - tau) < self.amber)[:, None] & self.lights[:, None]
        return np.where(green, np.where(amber, YELLOW, GREEN), RED)
