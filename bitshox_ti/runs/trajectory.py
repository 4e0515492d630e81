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
        route = stage.route
        self.route, self.lanes = route, int(getattr(stage, "spawn_lanes", 1))
        start_s = float(stage.start_s(field))
        self.origin = self._origin(stage, start, start_s)
        trip = route.length if route.closed else float(stage.finish_s) - start_s
        road = {"id": 0, "name": "route", "length": route.length, "closed": route.closed, "lanes": self.lanes}
        meta = {"stage": stage.name, "hz": control_hz / self.every, "cars": field, "roads": [road],
                "routes": [{"id": 0, "roads": [0], "length": trip, "closed": route.closed}]}
        self.writer = TrajectoryWriter(path, names, first=first, meta=meta)

    def _origin(self, stage, start, start_s: float) -> np.ndarray:
        """(n,) [m] each car's distance 0: the start line, or (spread) its own place, unwrapped on a
        closed route as the run's route tracker unwraps its first position."""
        n = len(start.x)
        if getattr(stage, "spawn_layout", "grid") != "spread":
            return np.full(n, start_s)
        s, _, _ = self.route.project(start.x, start.y)
        if self.route.closed:
            L = self.route.length
            s = start_s + (s - start_s % L + L / 2) % L - L / 2
        return s

    def after_control_step(self, t: float, state, outcomes) -> None:
        """Called after every control step's outcomes (and once at the start): a sample at every
        ``every``-th control step since t = 0 (so a resumed run samples where it would have)."""
        k = round(t * self.control_hz)
        if abs(t * self.control_hz - k) < 1e-6 and k % self.every == 0:
            self.sample(t, state, outcomes)

    def sample(self, t: float, state, outcomes) -> None:
        """One row per car on the road (not parked, not diverged)."""
        route, lanes = self.route, self.lanes
        cars = np.flatnonzero(~(state.parked | state.diverged))
        progress, lateral = outcomes.tracker.progress, outcomes.tracker.lateral
        fwd = quat.rotate(state.orientation, np.array([1.0, 0.0, 0.0]))
        half = route.width / 2
        lane = np.floor((half - lateral) / (route.width / lanes))
        on_road = np.abs(lateral) <= half
        self.writer.sample(
            t, cars, route=np.zeros(len(progress), np.int32), road=np.zeros(len(progress), np.int32),
            lane=np.where(on_road, np.clip(lane, 0, lanes - 1), -1),
            s=np.mod(progress, route.length) if route.closed else np.clip(progress, 0.0, route.length),
            lateral=lateral, distance=progress - self.origin,
            x=state.position[:, 0], y=state.position[:, 1], z=state.position[:, 2],
            yaw=np.arctan2(fwd[:, 1], fwd[:, 0]), speed=np.linalg.norm(state.velocity, axis=1),
            acceleration=np.einsum("ij,ij->i", outcomes.acceleration, fwd), in_contact=state.car_contacts > 0)

    def close(self) -> None:
        self.writer.close()
