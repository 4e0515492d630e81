"""A road network in a recording: every road's centreline and edges and the junctions (static), and
the traffic lights (``world/lights/<junction>``: a point over each approach of each road, green,
amber or red, logged whenever a junction's lights change).

Entities: ``world/stage/roads`` (one strip per road, labelled with its name), ``world/stage/road_edges``,
``world/stage/junctions`` (a point per junction, labelled); ``world/lights/<junction name>``.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import rerun as rr

from ..model.terrain import Terrain
from ..world.lights import Lights
from .scene import ROUTE_LIFT, Log

LIGHT_COLORS = np.array([(40, 210, 70), (245, 185, 20), (225, 40, 40)], np.uint8)  # green, amber, red
LIGHT_HEIGHT = 4.0  # [m] the lights' points above the road
LIGHT_BACK = 4.0  # [m] beyond half the crossing road's width, where an approach's light stands


def _lifted(terrain: Terrain, xy: np.ndarray) -> np.ndarray:
    z = terrain.height(xy[:, 0], xy[:, 1]) + ROUTE_LIFT
    return np.column_stack([xy, z]).astype(np.float32)


def log_network(log: Log, network: Any, terrain: Terrain) -> None:
    """The static roads and junctions of a network (module docstring)."""
    centre, edges, names = [], [], []
    for road in network.roads:
        r = road.route
        pts = np.vstack([r.points, r.points[:1]]) if r.closed else r.points
        heading = np.r_[r.heading, r.heading[:1]] if r.closed else r.heading
        normal = np.column_stack([-np.sin(heading), np.cos(heading)])
        centre.append(_lifted(terrain, pts))
        edges += [_lifted(terrain, pts + side * r.width / 2 * normal) for side in (1.0, -1.0)]
        names.append(road.name)
    log("world/stage/roads", rr.LineStrips3D(centre, radii=0.2, colors=[(255, 255, 255)], labels=names,
                                             show_labels=False), static=True)
    log("world/stage/road_edges", rr.LineStrips3D(edges, radii=0.1, colors=[(255, 200, 40)]), static=True)
    if network.junctions:
        at = np.array([jn.at for jn in network.junctions], float)
        log("world/stage/junctions", rr.Points3D(_lifted(terrain, at) + np.float32([0, 0, 0.5]), radii=1.0,
                                                 colors=[(160, 160, 255)],
                                                 labels=[jn.name for jn in network.junctions], show_labels=False),
            static=True)


class LightMarkers:
    """The lights of a network's junctions in a recording, logged when they change."""

    def __init__(self, network: Any, terrain: Terrain):
        self.lights = Lights(network)
        self.names = [re.sub(r"[^A-Za-z0-9_.\-]", "_", jn.name) for jn in network.junctions]  # entity path parts
        self.junctions = np.flatnonzero(self.lights.lights)
        self.points: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # junction → (points (k, 3), road slot (k,))
        for j in self.junctions:
            jn = network.junctions[j]
            pts, slots = [], []
            for k, (r, s) in enumerate(zip(jn.roads, jn.s)):
                road = network.roads[r].route
                cross = max(network.roads[i].route.width for i in jn.roads if i != r) / 2 + LIGHT_BACK
                for side in (-1.0, 1.0):  # both approaches (a one-way road's far one shows too)
                    p, _, _ = road.at(np.array([s + side * cross]))
                    pts.append(p[0])
                    slots.append(k)
            xyz = _lifted(terrain, np.array(pts)) + np.float32([0, 0, LIGHT_HEIGHT])
            self.points[int(j)] = (xyz, np.array(slots))
        self.shown = np.full(self.lights.roads.shape, -1)

    def update(self, log: Log, t: float) -> None:
        """Log the junctions whose lights differ from what was last logged (the time set by the caller)."""
        if not len(self.junctions):
            return
        state = self.lights.state(t)
        for j in self.junctions[(state[self.junctions] != self.shown[self.junctions]).any(axis=1)]:
            xyz, slots = self.points[int(j)]
            log(f"world/lights/{self.names[j]}", rr.Points3D(xyz, radii=1.2, colors=LIGHT_COLORS[state[j, slots]]))
            self.shown[j] = state[j]
