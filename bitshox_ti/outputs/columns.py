"""A recording's frame buffers: what each frame copies of the fleet (by name, from ``fleet.view``:
float32 copies of only the fields it records) and how a batch of buffered frames is written with
``send_columns``, everything derived (box centres, magnitudes, the wheels' car-frame transforms)
computed per batch, vectorised over the frames. One row per frame, on the ``sim_time`` and ``step``
timelines. The entity paths are documented in ``bitshox_ti.outputs.telemetry``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import rerun as rr

from ..base import quat
from ..state import FleetView
from .names import FORCES, SERIES, SIM_SERIES, SIM_WHEEL_SERIES, WHEELS
from .scene import box_centers

FORCE_SCALE = 1.0 / 5000.0  # [m/N] force arrows: 1 m per 5 kN
SCENE_BYTES_PER_CAR = 4 * (7 + 4 * 3)  # float32 position, quaternion and 4 wheel centres per frame
TRACKED_FIELDS = ("pose", "velocity", "wheel_center", "wheel_compression", "suspension_force", "lateral_force",
                  "throttle_force", "wheel_surface", "wheel_steer", "wheel_spin",
                  "car_contact_force")  # a tracked car's, per frame
SIM_FIELDS = ("engine_rpm", "clutch", "gear") + SIM_WHEEL_SERIES  # and a tracked sim car's
Send = Callable[..., None]  # a RecordingStream's send_columns


def ns(seconds: Any) -> np.timedelta64 | np.ndarray:
    """Seconds as nanosecond durations, rounded (Rerun truncates float seconds: 1.025 → 1.024999999)."""
    return np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype("timedelta64[ns]")


class ColumnBuffer:
    """Rows of time series (one per frame) waiting for a ``send_columns`` batch."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.steps: list[int] = []
        self.rows: dict[str, list[np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.times)

    def append(self, time: float, step: int, values: dict[str, np.ndarray]) -> None:
        self.times.append(time)
        self.steps.append(step)
        for k, v in values.items():
            self.rows.setdefault(k, []).append(v)

    def take(self) -> tuple[list[rr.TimeColumn], dict[str, np.ndarray]]:
        indexes = [rr.TimeColumn("sim_time", duration=ns(np.array(self.times))),
                   rr.TimeColumn("step", sequence=np.array(self.steps, np.int64))]
        cols = {k: np.array(v) for k, v in self.rows.items()}
        self.times, self.steps, self.rows = [], [], {}
        return indexes, cols


class FleetFrames(ColumnBuffer):
    """Every car's body box and wheel centres per frame: ``<path>/bodies`` (box centres, the
    quaternions) and ``<path>/wheels``. ``box_center``: (N, 3) [m] each car's box centre in its car
    frame (``scene.body_boxes``)."""

    def __init__(self, path: str, box_center: np.ndarray, points: bool = False) -> None:
        super().__init__()
        self.path = path
        self.box_center32 = box_center.astype(np.float32)
        self.points = points  # a large fleet: ``<path>/points``, its box centres only

    def add(self, time: float, step: int, view: FleetView) -> None:
        """Buffer the frame: copies of the pose (position, quaternion (x, y, z, w)) and wheel centres."""
        self.append(time, step, {"pose": view.pose.copy(), "wheels": view.wheel_center.copy()})

    def write(self, send: Send) -> None:
        """Send the buffered frames (if any) as one batch."""
        if not self:
            return
        indexes, cols = self.take()
        pose = cols["pose"]  # (frames, N, 7) float32
        frames, n = pose.shape[:2]
        # float32, as the state is: the offset's rounding (~1e-7 m) is far below the position's.
        centers = box_centers(pose[..., :3], pose[..., 3:], self.box_center32)
        if self.points:
            send(f"{self.path}/points", indexes=indexes, columns=rr.Points3D.columns(
                positions=centers.reshape(-1, 3)).partition(np.full(frames, n)))
            return
        send(f"{self.path}/bodies", indexes=indexes, columns=rr.Boxes3D.columns(
            centers=centers.reshape(-1, 3), quaternions=pose[..., 3:].reshape(-1, 4),
        ).partition(np.full(frames, n)))
        send(f"{self.path}/wheels", indexes=indexes, columns=rr.Points3D.columns(
            positions=cols["wheels"].reshape(-1, 3)).partition(np.full(frames, 4 * n)))


class TrackedFrames(ColumnBuffer):
    """The tracked cars' frames: transforms, force arrows and ``telemetry/car_<i>/…`` series (and
    the sim series of those that are sim-model cars). ``track``: the fleet's indices of the tracked
    cars; ``first``: the run's index of the fleet's car 0 (cars are named by it)."""

    def __init__(self, view: FleetView, track: Sequence[int], first: int) -> None:
        super().__init__()
        self.track, self.first = list(track), first
        self.cars = np.array(self.track, np.int64)
        sim = view.sim
        self.sim_track = [j for j, i in enumerate(self.track) if sim[i]]  # positions in track
        # Their rows in the fleet's sim buffers (sim_cars is in fleet order).
        self.sim_rows = np.searchsorted(view.sim_cars, [self.track[j] for j in self.sim_track]).astype(np.int64)

    def add(self, time: float, step: int, view: FleetView, inputs: np.ndarray) -> None:
        """Buffer the frame: copies of the tracked cars' fields that are recorded, and ``inputs``
        ((T, 3) throttle, brake, steer)."""
        self.append(time, step, {**view.rows(self.cars, self.sim_rows), "inputs": inputs})

    def write(self, send: Send) -> None:
        """Send the buffered frames (if any) as one batch per entity."""
        if not self:
            return
        indexes, rows = self.take()
        cols = self._fields(rows)
        values = self._series(cols)
        for j, i in enumerate(self.track):
            self._write_car(send, indexes, cols, values, j, i + self.first)  # named by the car's index in the run
        for r, j in enumerate(self.sim_track):
            self._write_sim_car(send, indexes, cols, r, f"telemetry/car_{self.track[j] + self.first}")

    def _fields(self, rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The recorded fields, (frames, T[, ...]), of the buffered rows (FleetView.rows, stacked)."""
        view = FleetView.of_rows({k: v for k, v in rows.items() if k != "inputs"})
        cols = {name: getattr(view, name) for name in TRACKED_FIELDS}
        cols["inputs"] = rows["inputs"]
        if self.sim_track:
            cols.update({name: getattr(view, name) for name in SIM_FIELDS})
            cols["sim_controls"] = np.stack([view.handbrake[:, self.sim_track], view.gear_request[:, self.sim_track]],
                                            axis=-1)  # (frames, sim cars tracked, 2)
        return cols

    @staticmethod
    def _series(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The telemetry series of every tracked car: (frames, T[, 4]) float64."""
        f64 = {name: cols[name].astype(np.float64) for name in ("velocity", "wheel_compression", "suspension_force",
                                                                 "lateral_force", "wheel_surface")}
        return {
            "speed": np.linalg.norm(f64["velocity"], axis=-1),
            "inputs": cols["inputs"].astype(np.float64),
            "compression": f64["wheel_compression"],
            "suspension_force": np.linalg.norm(f64["suspension_force"], axis=-1),
            "lateral_force": np.linalg.norm(f64["lateral_force"], axis=-1),
            "surface": f64["wheel_surface"],
            "contact_force": np.linalg.norm(cols["car_contact_force"].astype(np.float64), axis=-1),
        }

    @staticmethod
    def _write_car(send: Send, indexes: list, cols: dict[str, np.ndarray], values: dict[str, np.ndarray],
                   j: int, i: int) -> None:
        """Tracked car ``j`` (named ``car_<i>``): its transform, wheels' transforms, force arrows, series."""
        pose = cols["pose"][:, j]  # (frames, 7) float32
        frames = len(pose)
        send(f"world/tracked/car_{i}", indexes=indexes, columns=rr.Transform3D.columns(
            translation=pose[:, :3], quaternion=pose[:, 3:]))
        pose64 = pose.astype(np.float64)
        pos, q_body = pose64[:, None, :3], pose64[:, None, 3:]
        center = cols["wheel_center"][:, j]  # (frames, 4, 3) float32
        local = quat.rotate(quat.conjugate(q_body), center.astype(np.float64) - pos)  # car frame
        wheel_q = quat.multiply(quat.about_axis(2, cols["wheel_steer"][:, j].astype(np.float64)),
                                quat.about_axis(1, cols["wheel_spin"][:, j]))
        for k, wheel in enumerate(WHEELS):
            send(f"world/tracked/car_{i}/wheel_{wheel}", indexes=indexes, columns=rr.Transform3D.columns(
                translation=local[:, k].astype(np.float32), quaternion=wheel_q[:, k].astype(np.float32)))
        origins = center.reshape(-1, 3)
        for kind in FORCES:
            force = cols[f"{kind}_force"][:, j].astype(np.float64)
            vectors = (force * FORCE_SCALE).reshape(-1, 3).astype(np.float32)
            send(f"world/forces/car_{i}/{kind}", indexes=indexes, columns=rr.Arrows3D.columns(
                origins=origins, vectors=vectors).partition(np.full(frames, 4)))
        for key in SERIES:
            send(f"telemetry/car_{i}/{key}", indexes=indexes, columns=rr.Scalars.columns(scalars=values[key][:, j]))

    @staticmethod
    def _write_sim_car(send: Send, indexes: list, cols: dict[str, np.ndarray], r: int, base: str) -> None:
        """The sim series of the tracked sim car in sim row ``r`` of the buffers, under ``base``."""
        ctrl = cols["sim_controls"][:, r].astype(np.float64)  # (frames, 2) handbrake, gear request
        so = {name: cols[name][:, r].astype(np.float64) for name in SIM_FIELDS}  # (frames[, 4])
        values = {"engine_rpm": so["engine_rpm"], "clutch": so["clutch"], "handbrake": ctrl[:, 0],
                  "gear": np.stack([so["gear"], ctrl[:, 1]], axis=1)}
        values.update({name: so[name] for name in SIM_WHEEL_SERIES})
        for key in SIM_SERIES:
            send(f"{base}/{key}", indexes=indexes, columns=rr.Scalars.columns(scalars=values[key]))


class FleetSeries:
    """The fleet series (``fleet/<name><part>``), one buffer per name, one row per frame it is given in."""

    def __init__(self, part: str) -> None:
        self.part = part
        self.buffers: dict[str, ColumnBuffer] = {}

    def add(self, time: float, step: int, series: dict[str, float]) -> None:
        for k, v in series.items():
            self.buffers.setdefault(k, ColumnBuffer()).append(time, step, {"value": v})

    def write(self, send: Send) -> None:
        for name, buf in self.buffers.items():
            if buf:
                indexes, cols = buf.take()
                send(f"fleet/{name}{self.part}", indexes=indexes, columns=rr.Scalars.columns(scalars=cols["value"]))
