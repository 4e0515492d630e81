"""Per-car outcomes of a run on a stage, tracked at the control rate (vectorised over the fleet).

- ``distance`` [m]: path length driven (∫|v_xy| dt);
- ``progress`` (0–1): furthest fraction of the stage reached (open routes: start line to finish;
  closed routes: of all ``laps`` laps);
- ``finished``, ``finish_time`` [s]: crossing the finish (open) or completing the laps (closed),
  interpolated between updates; ``start_time`` [s] when the car left (later waves of a large
  field start later) and the ``stage time`` finish − start; ``lap_times`` [s] on closed routes,
  each from one crossing of the start/finish line to the next (the run-up from the grid to the
  line is in the stage time, not in lap 1);
- ``max_speed``, ``mean_speed`` [m/s] (mean = distance / time until finish or end);
- ``max_lateral_acceleration`` [m/s²]: largest |a·y_car| of the finite-difference acceleration;
- ``time_off_road`` [s]: time with the centre of mass further than half the road width from the
  centreline;
- ``rolled``, ``off_terrain``, ``diverged``: ever upside down / left the grid / blew up (frozen);
- ``collisions``: car-to-car contacts begun (each touch of another car, counted for both cars of
  the pair), ``max_collision_speed`` [m/s] the highest closing speed at first touch among them
  (0 if none): from the fleet's ``contact_events`` after every step call (``contact_events``).

A run's summary figures (:func:`aggregates`, :func:`per_preset`) are computed from the per-car
records as written (``Outcomes.records``), so that they can be recomputed exactly from the records
of a summary, e.g. of the shards of one run merged (``bitshox_ti.runs.summary.merge_summaries``).
"""

from __future__ import annotations

import numpy as np

from ..base import quat
from ..fleet import FleetState
from ..world.paths import PathTracker, finish_s, stage_paths


class Outcomes:
    def __init__(self, stage, n_cars: int, *, laps: int = 1, tracker: PathTracker | None = None,
                 field: int | None = None, routes=None):
        """``field``: the cars of the whole run when these are a shard's (``bitshox_ti.runs.shard``): the
        start line is the whole field's (default ``n_cars``). ``routes``: each car's route (index into
        the stage's routes; default all on the first, a one-road stage's only one)."""
        if not isinstance(laps, int) or laps < 1:
            raise ValueError(f"laps={laps!r}: must be a positive integer")
        self.paths = stage_paths(stage)
        self.car_route = np.zeros(n_cars, np.int64) if routes is None else np.asarray(routes, np.int64)
        self.closed = self.paths.closed[self.car_route]  # (n,) per car, from its route
        self.length = self.paths.length[self.car_route]  # [m]
        self.width = self.paths.width[self.car_route]  # [m] the road's (a network route's carriageway's)
        self.start_s = float(stage.start_s(n_cars if field is None else field))
        self.finish_s = finish_s(self.length, self.closed)  # (n,) [m] as Stage.finish_s, per car
        network = getattr(stage, "is_network", False)
        self.carriageways = stage.carriageways if network else None
        self.carriageway_width = np.array([r.carriageway for r in stage.network.roads]) if network else None
        self.laps = laps
        n = n_cars
        self.n = n
        self.distance = np.zeros(n)
        self.progress = np.zeros(n)
        self.finished = np.zeros(n, bool)
        self.finish_time = np.full(n, np.nan)
        self.lap_times: list[list[float]] = [[] for _ in range(n)]
        self.max_speed = np.zeros(n)
        self.max_lateral_acceleration = np.zeros(n)
        self.time_off_road = np.zeros(n)
        self.rolled = np.zeros(n, bool)
        self.off_terrain = np.zeros(n, bool)
        self.diverged = np.zeros(n, bool)
        self.collisions = np.zeros(n, np.int64)  # car-to-car contacts begun
        self.max_collision_speed = np.zeros(n)  # [m/s] closing speed at first touch, the highest
        self.rolled_time = np.full(n, np.nan)
        self.start_time = np.zeros(n)  # [s] when each car left (NaN: still waiting to start)
        self.position = np.zeros(n)  # [m] route position (unwrapped on closed routes)
        self.out = np.zeros(n, bool)  # out of the race: rolled, off the terrain or diverged
        self.off_road = np.zeros(n, bool)  # off the road now
        self.acceleration = np.zeros((n, 3))  # [m/s²] Δv / Δt over the last update's interval
        self.elapsed = 0.0
        self.tracker = tracker or PathTracker(self.paths, self.car_route, self.start_s)
        self._s = None  # route position at the last update [m]
        self._t = None
        self._vel = None
        self._lap_start = np.zeros(n)

    _ARRAYS = ("distance", "progress", "finished", "finish_time", "max_speed", "max_lateral_acceleration",
               "time_off_road", "rolled", "off_terrain", "diverged", "rolled_time", "start_time", "position",
               "out", "off_road", "_lap_start")
    # Arrays a checkpoint written before car-to-car contact (or trajectories) lacks: zero.
    _SINCE_CONTACT = ("collisions", "max_collision_speed", "acceleration")

    def state_dict(self) -> dict:
        """Everything a resumed run needs to continue these outcomes exactly (for checkpoints)."""
        d = {name: getattr(self, name) for name in self._ARRAYS + self._SINCE_CONTACT}
        d.update(elapsed=self.elapsed, _s=self._s, _t=self._t, _vel=self._vel, tracker=self.tracker.state_dict(),
                 lap_times=[list(t) for t in self.lap_times])
        return d

    def load_state_dict(self, d: dict) -> None:
        for name in self._ARRAYS:
            getattr(self, name)[...] = d[name]
        for name in self._SINCE_CONTACT:
            getattr(self, name)[...] = d.get(name, 0)
        self.elapsed, self._s, self._t, self._vel = d["elapsed"], d["_s"], d["_t"], d["_vel"]
        self.lap_times = [list(t) for t in d["lap_times"]]
        self.tracker.load_state_dict(d["tracker"])

    def road_width(self, s: np.ndarray) -> np.ndarray:
        """(n,) [m] the width of the road each car is on at its route position s: its route's, or on
        a road network its carriageway's (a route's path is as narrow as its narrowest road)."""
        if self.carriageways is None:
            return self.width
        at_progress = s is self.tracker.progress  # (the tracker's positions: computed once per update)
        key = (self.tracker.on_roads(self.carriageways) if at_progress else self.carriageways.position(self.car_route, s))[0]
        return self.carriageway_width[key // 2]

    def contact_events(self, car, other, step, speed) -> None:
        """Count the car-to-car contacts begun in a step call (``fleet.contact_events``: arrays of
        car, other car, physics step, closing speed [m/s], each pair once, fleet indices): one
        contact for each car of a pair, and each car's highest closing speed at first touch."""
        car, other = np.asarray(car, np.int64), np.asarray(other, np.int64)
        if len(car) == 0:
            return
        speed = np.asarray(speed, np.float64)
        for cars in (car, other):
            np.add.at(self.collisions, cars, 1)
            np.maximum.at(self.max_collision_speed, cars, speed)

    def update(self, t: float, state: FleetState) -> list[tuple[int, str]]:
        """Advance to time t; returns the events that happened since the last update as
        (car, text) pairs (the text does not repeat the car)."""
        s, lateral = self.tracker.update(t, state.position[:, 0], state.position[:, 1], still=state.parked)
        speed = np.linalg.norm(state.velocity[:, :2], axis=1)
        self.off_road = np.abs(lateral) > self.road_width(s) / 2
        events: list[tuple[int, str]] = []
        if self._t is None:
            self._lap_start[:] = t
        else:
            dt = t - self._t
            running = ~self.finished
            self.distance += np.where(running, speed * dt, 0.0)
            self.elapsed = t
            self.time_off_road += np.where(running & self.off_road, dt, 0.0)
            left = quat.rotate(state.orientation, np.array([0.0, 1.0, 0.0]))
            self.acceleration = (state.velocity - self._vel) / dt
            a_lat = np.abs(np.einsum("ij,ij->i", self.acceleration, left))
            self.max_lateral_acceleration = np.maximum(self.max_lateral_acceleration, np.where(running, a_lat, 0.0))
            events += self._crossings(self._s, s, self._t, t)
        self.max_speed = np.maximum(self.max_speed, np.where(self.finished, 0.0, speed))
        total = np.where(self.closed, self.laps * self.length, self.finish_s - self.start_s)
        self.progress = np.maximum(self.progress, np.clip((s - self.start_s) / total, 0.0, 1.0))
        for i in np.flatnonzero(state.rolled & ~self.rolled):
            self.rolled_time[i] = t
            events.append((int(i), f"rolled at t = {t:.2f} s"))
        for i in np.flatnonzero(state.off_terrain & ~self.off_terrain):
            events.append((int(i), f"left the terrain at t = {t:.2f} s"))
        for i in np.flatnonzero(state.diverged & ~self.diverged):
            events.append((int(i), f"diverged at t = {t:.2f} s: frozen at its last good state"))
        self.rolled |= state.rolled
        self.off_terrain |= state.off_terrain
        self.diverged |= state.diverged
        self.out = self.rolled | self.off_terrain | self.diverged
        self._s, self._t, self._vel = s, t, state.velocity.copy()
        self.position = s
        return events

    def _crossings(self, s0, s1, t0, t1) -> list[tuple[int, str]]:
        events = []
        frac = lambda target: np.clip((target - s0) / np.where(s1 != s0, s1 - s0, 1.0), 0.0, 1.0)  # noqa: E731
        if self.closed.any():
            L = self.length
            lap0 = np.floor((s0 - self.start_s) / L)
            lap1 = np.floor((s1 - self.start_s) / L)
            line = frac(self.start_s + lap1 * L)
            for i in np.flatnonzero(self.closed & (lap1 > lap0) & ~self.finished):
                t_cross = t0 + line[i] * (t1 - t0)
                if lap0[i] >= 0:  # a lap was under way (from the grid, the first crossing starts lap 1)
                    self.lap_times[i].append(float(t_cross - self._lap_start[i]))
                    events.append((int(i), f"lap {int(lap1[i])} in {self.lap_times[i][-1]:.2f} s"))
                self._lap_start[i] = t_cross
                if lap1[i] >= self.laps:
                    self._finish(i, t_cross, events)
        if not self.closed.all():
            at = frac(self.finish_s)
            for i in np.flatnonzero(~self.closed & (s0 < self.finish_s) & (s1 >= self.finish_s) & ~self.finished):
                self._finish(i, t0 + at[i] * (t1 - t0), events)
        return events

    def _finish(self, i, t_cross, events):
        self.finished[i] = True
        self.finish_time[i] = t_cross
        events.append((int(i), f"finished at t = {t_cross:.2f} s, stage time {t_cross - self.start_time[i]:.2f} s"))

    @property
    def stage_time(self) -> np.ndarray:
        """[s] finish − start (NaN until finished)."""
        return self.finish_time - self.start_time

    @property
    def mean_speed(self) -> np.ndarray:
        span = np.where(self.finished, self.finish_time, self.elapsed) - self.start_time  # NaN: not started
        return np.where(span > 0, self.distance / np.where(span > 0, span, 1.0), 0.0)

    def records(self, names: list[str], first: int = 0) -> list[dict]:
        """One JSON-ready dict per car; ``first``: the global index of car 0 (a shard's)."""
        mean = self.mean_speed
        out = []
        for i in range(self.n):
            rec = {
                "car": first + i,
                "preset": names[i],
                "finished": bool(self.finished[i]),
                "start_time_s": None if np.isnan(self.start_time[i]) else round(float(self.start_time[i]), 4),
                "finish_time_s": None if np.isnan(self.finish_time[i]) else round(float(self.finish_time[i]), 4),
                "stage_time_s": (None if np.isnan(self.finish_time[i])
                                 else round(float(self.finish_time[i] - self.start_time[i]), 4)),
                "progress": round(float(self.progress[i]), 6),
                "distance_m": round(float(self.distance[i]), 3),
                "max_speed_mps": round(float(self.max_speed[i]), 3),
                "mean_speed_mps": round(float(mean[i]), 3),
                "max_lateral_acceleration_mps2": round(float(self.max_lateral_acceleration[i]), 3),
                "time_off_road_s": round(float(self.time_off_road[i]), 3),
                "rolled": bool(self.rolled[i]),
                "off_terrain": bool(self.off_terrain[i]),
                "diverged": bool(self.diverged[i]),
                "collisions": int(self.collisions[i]),
                "max_collision_speed_mps": round(float(self.max_collision_speed[i]), 3),
            }
            if self.closed[i]:
                rec["lap_times_s"] = [round(x, 4) for x in self.lap_times[i]]
            out.append(rec)
        return out

    def aggregates(self) -> dict:
        """The fleet's figures (see :func:`aggregates`)."""
        return aggregates(self.records([""] * self.n))


def _column(records: list[dict], key: str, missing=np.nan) -> np.ndarray:
    return np.array([missing if r[key] is None else r[key] for r in records], dtype=np.float64)


def aggregates(records: list[dict]) -> dict:
    """The run's figures from its per-car records (``Outcomes.records``, a summary's
    ``car_results``): counts of started, finished, rolled, off-terrain and diverged cars, best and
    median stage time, mean progress and distance, top speed and lateral acceleration, total time
    off road, and ``collisions``: the car-to-car contacts begun, each pair's once (half the cars'
    counts: both cars of a pair are always in the same run, or the same shard). Records without
    ``collisions`` (summaries from before car-to-car contact) count none."""
    finished = np.array([r["finished"] for r in records], bool)
    times = _column(records, "stage_time_s")[finished]
    return {
        "finished": int(finished.sum()),
        "rolled": sum(bool(r["rolled"]) for r in records),
        "off_terrain": sum(bool(r["off_terrain"]) for r in records),
        "diverged": sum(bool(r["diverged"]) for r in records),
        "started": sum(r["start_time_s"] is not None for r in records),
        "best_stage_time_s": round(float(times.min()), 4) if len(times) else None,
        "median_stage_time_s": round(float(np.median(times)), 4) if len(times) else None,
        "mean_progress": round(float(_column(records, "progress").mean()), 6),
        "mean_distance_m": round(float(_column(records, "distance_m").mean()), 3),
        "max_speed_mps": round(float(_column(records, "max_speed_mps").max()), 3),
        "max_lateral_acceleration_mps2": round(float(_column(records, "max_lateral_acceleration_mps2").max()), 3),
        "total_time_off_road_s": round(float(_column(records, "time_off_road_s").sum()), 3),
        "collisions": sum(int(r.get("collisions", 0)) for r in records) // 2,
    }


def per_preset(records: list[dict]) -> dict:
    """Per class name (``preset`` of the records, in order of first appearance): cars, finished,
    rolled, best stage time, mean progress, top speed."""
    names = np.array([r["preset"] for r in records])
    finished = np.array([r["finished"] for r in records], bool)
    rolled = np.array([r["rolled"] for r in records], bool)
    times = _column(records, "stage_time_s")
    progress = _column(records, "progress")
    speed = _column(records, "max_speed_mps")
    out = {}
    for name in dict.fromkeys(names.tolist()):
        m = names == name
        best = times[m & finished]
        out[name] = {
            "cars": int(m.sum()),
            "finished": int(finished[m].sum()),
            "rolled": int(rolled[m].sum()),
            "best_stage_time_s": round(float(best.min()), 4) if len(best) else None,
            "mean_progress": round(float(progress[m].mean()), 6),
            "max_speed_mps": round(float(speed[m].max()), 3),
        }
    return out
