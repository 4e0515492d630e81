"""A run's trajectories (``run(..., trajectory=PATH, trajectory_hz=HZ)``, ``bitshox run --trajectory``):
what each sample holds, from the run's outcomes and the fleet's state, for the Parquet writer in
``bitshox_ti.outputs.trajectory`` (where the columns are documented).

Samples are taken at control steps, every ``round(control_hz / hz)`` of them (so ``hz`` is at most
the control rate; the file's metadata gives the rate used). On a stage of one road (its route):
``road`` 0, ``route`` 0; ``lane`` from the car's offset among the stage's ``[spawn] lanes`` of equal
width (lane 0 on the left); ``s`` the route position (wrapped on a closed route); ``distance`` the
route position past the start line for a grid or queue start (negative behind it), past the car's
own place for a spread start (there is no start line), so that ``distance`` = the route's ``length``
in the metadata (the stage's start line to its finish, or a lap) is one trip.
"""

from __future__ import annotations

import numpy as np

from ..base import quat
from ..outputs.trajectory import TrajectoryWriter
from ..world.paths import finish_s, stage_paths


def check_trajectory_hz(hz, control_hz: float) -> None:
    """Samples per simulated second, in (0, control_hz]."""
    if not (isinstance(hz, (int, float)) and not isinstance(hz, bool) and np.isfinite(hz) and 0 < hz <= control_hz):
        raise ValueError(f"trajectory_hz={hz!r}: must be in (0, {control_hz:g}] Hz (samples are taken at control "
                         f"steps, at most the driver's control rate)")


class Trajectories:
    """The trajectory output of one run: when to sample, and each sample's columns."""

    def __init__(self, path, *, hz: float, control_hz: float, stage, start, names, first: int, field: int):
        check_trajectory_hz(hz, control_hz)
        self.every = max(1, round(control_hz / hz))  # control steps between samples
        self.control_hz = control_hz
        self.network = stage.carriageways if getattr(stage, "is_network", False) else None
        start_s = float(stage.start_s(field))
        self.paths = stage_paths(stage)
        self.car_route = np.asarray(getattr(start, "route", np.zeros(len(start.x), np.int64)))
        self.origin = self._origin(stage, start, start_s)
        if self.network is None:
            route = stage.route
            self.lanes = np.full(len(self.car_route), int(getattr(stage, "spawn_lanes", 1)))
            trip = route.length if route.closed else float(stage.finish_s) - start_s
            roads = [{"id": 0, "name": "route", "length": route.length, "closed": route.closed,
                      "lanes": int(self.lanes[0]) if len(self.lanes) else 1}]
            routes = [{"id": 0, "roads": [0], "length": trip, "closed": route.closed}]
        else:
            roads, routes = self._network_meta(stage)
        meta = {"stage": stage.name, "hz": control_hz / self.every, "cars": field, "roads": roads, "routes": routes}
        self.writer = TrajectoryWriter(path, names, first=first, meta=meta)

    def _network_meta(self, stage) -> tuple[list[dict], list[dict]]:
        """The file's roads on a network are its carriageways (a road's lanes one way), numbered in
        the order of (road, way): id k for key 2·road + (forward), as ``Carriageways`` keys them."""
        net = stage.network
        keys = sorted({2 * r + (d > 0) for route in net.routes for r, d, *_ in route.legs})
        self.carriageway_id = np.full(2 * len(net.roads), -1, np.int64)
        self.carriageway_id[keys] = np.arange(len(keys))
        roads = []
        for k, key in enumerate(keys):
            road = net.roads[key // 2]
            way = "" if key % 2 else " (back)"
            roads.append({"id": k, "name": f"{road.name}{way}", "length": road.route.length,
                          "closed": road.route.closed, "lanes": road.lanes})
        routes = []
        for i, route in enumerate(net.routes):
            ids = [int(self.carriageway_id[2 * r + (d > 0)]) for r, d, *_ in route.legs]
            trip = route.path.length if route.closed else float(finish_s(route.path.length, False))
            routes.append({"id": i, "name": route.name, "roads": ids, "length": trip, "closed": route.closed})
        self.road_carriageway = np.array([r.carriageway for r in net.roads])  # [m] per road
        self.road_lanes = np.array([r.lanes for r in net.roads])
        return roads, routes

    def _origin(self, stage, start, start_s: float) -> np.ndarray:
        """(n,) [m] each car's distance 0: the start line, or (spread) its own place, unwrapped on a
        closed route as the run's route tracker unwraps its first position."""
        n = len(start.x)
        if getattr(stage, "spawn_layout", "grid") != "spread":
            return np.full(n, start_s)
        s, _, _ = self.paths.project(self.car_route, start.x, start.y, None)
        closed = self.paths.closed[self.car_route]
        length = self.paths.length[self.car_route]
        return np.where(closed, start_s + (s - start_s % length + length / 2) % length - length / 2, s)

    def after_control_step(self, t: float, state, outcomes) -> None:
        """Called after every control step's outcomes (and once at the start): a sample at every
        ``every``-th control step since t = 0 (so a resumed run samples where it would have)."""
        k = round(t * self.control_hz)
        if abs(t * self.control_hz - k) < 1e-6 and k % self.every == 0:
            self.sample(t, state, outcomes)

    def sample(self, t: float, state, outcomes) -> None:
        """One row per car on the road (not parked, not diverged)."""
        cars = np.flatnonzero(~(state.parked | state.diverged))
        progress, lateral = outcomes.tracker.progress, outcomes.tracker.lateral
        road, s, width, lanes = self.where(progress)
        fwd = quat.rotate(state.orientation, np.array([1.0, 0.0, 0.0]))
        lane = np.floor((width / 2 - lateral) / (width / lanes))
        on_road = np.abs(lateral) <= width / 2
        self.writer.sample(
            t, cars, route=self.car_route, road=road, lane=np.where(on_road, np.clip(lane, 0, lanes - 1), -1),
            s=s, lateral=lateral, distance=progress - self.origin,
            x=state.position[:, 0], y=state.position[:, 1], z=state.position[:, 2],
            yaw=np.arctan2(fwd[:, 1], fwd[:, 0]), speed=np.linalg.norm(state.velocity, axis=1),
            acceleration=np.einsum("ij,ij->i", outcomes.acceleration, fwd), in_contact=state.car_contacts > 0)

    def where(self, progress) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(road, s, carriageway width, lanes) (n,) of each car at its route position: on one road
        its route position (wrapped or clamped); on a network its carriageway and position along it."""
        paths, route = self.paths, self.car_route
        if self.network is None:
            length = paths.length[route]
            s = np.where(paths.closed[route], np.mod(progress, length), np.clip(progress, 0.0, length))
            return np.zeros(len(route), np.int32), s, paths.width[route], self.lanes
        key, pos, _, _ = self.network.position(route, progress)
        road = key // 2
        return self.carriageway_id[key], pos, self.road_carriageway[road], self.road_lanes[road]

    def close(self) -> None:
        self.writer.close()
