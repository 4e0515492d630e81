"""What the player watches: the Rerun viewer process (``Viewer``), the session's layout in it
(``drive_blueprint``) and the chase camera behind car 0 (``ChaseCamera``)."""

from __future__ import annotations

import math
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...base import quat
from .window import has_display

VIEWER_PORT = 9876
CAMERA = "world/chase_camera"  # the chase camera's entity; the chase view tracks it
APPLICATION_ID = "bitshox_drive"  # its own blueprint, apart from `bitshox view`'s
PLOT_SECONDS = 20.0  # the live plots show this much recent simulated time


class ViewerError(RuntimeError):
    """The Rerun viewer cannot be started or reached."""


def _listening(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def rerun_executable() -> str:
    """The ``rerun`` viewer installed with rerun-sdk (on PATH, or next to this Python)."""
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if shutil.which(exe) is None and not Path(exe).exists():
        raise ViewerError("the Rerun viewer ('rerun', installed with rerun-sdk) was not found on PATH")
    return exe


class Viewer:
    """A native Rerun viewer on this machine, listening on ``port``: one already running there is
    used, else one is started (it stays open after the session, to look at it). ``alive()`` is
    False once it has been closed (checked at most once a second)."""

    def __init__(self, port: int = VIEWER_PORT, *, start_timeout: float = 20.0):
        self.port = port
        self.url = f"rerun+http://127.0.0.1:{port}/proxy"
        self.process: subprocess.Popen | None = None
        self._checked, self._alive = 0.0, True
        if _listening(port):
            return
        if not has_display():
            raise ViewerError("no display for the Rerun viewer (DISPLAY and WAYLAND_DISPLAY are unset): "
                              "use --no-viewer, with --record FILE.rrd to keep the session")
        cmd = [rerun_executable(), "--port", str(port), "--hide-welcome-screen"]
        # Its own session: Ctrl-C in this terminal ends the drive, not the viewer.
        self.process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, start_new_session=True,
                                        env=dict(os.environ, RERUN_APP_ONLY="true"))
        deadline = time.monotonic() + start_timeout
        while not _listening(port):
            if self.process.poll() is not None:
                raise ViewerError(f"the Rerun viewer exited at start (code {self.process.returncode}; "
                                  f"see its messages above): use --no-viewer")
            if time.monotonic() > deadline:
                raise ViewerError(f"the Rerun viewer did not listen on port {port} within {start_timeout:g} s")
            time.sleep(0.1)

    def alive(self) -> bool:
        now = time.monotonic()
        if self._alive and now - self._checked >= 1.0:
            self._checked = now
            self._alive = (self.process.poll() is None) if self.process is not None else _listening(self.port)
        return self._alive

    def sink(self) -> Any:
        import rerun as rr

        return rr.GrpcSink(self.url)


def drive_blueprint(stage_name: str, car_label: str, terrain: Any = None, sim: bool = False) -> Any:
    """The live layout: the chase view behind car 0 over the whole stage on the left; car 0's speed,
    inputs and wheel compression (a sim car: also engine rpm, gear and slip ratios) over the last
    ``PLOT_SECONDS`` and the event log on the right. With the ``terrain``, the overview's eye starts
    south of the stage looking down at its middle."""
    import rerun.blueprint as rrb

    recent = rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.cursor_relative(seconds=-PLOT_SECONDS),
                                  end=rrb.TimeRangeBoundary.cursor_relative())
    # The chase view looks through the camera it tracks, framing its 16:9 picture (hiding the camera
    # in this view would stop the tracking).
    chase = rrb.Spatial3DView(origin="world", name=f"chase: {car_label}",
                              eye_controls=rrb.EyeControls3D(tracking_entity=CAMERA))
    eye = None
    if terrain is not None:
        (x0, x1), (y0, y1) = terrain.extent
        size = max(x1 - x0, y1 - y0)
        middle = [(x0 + x1) / 2, (y0 + y1) / 2, float(np.median(terrain.heights))]
        eye = rrb.EyeControls3D(look_target=middle, position=[middle[0], middle[1] - 0.6 * size, middle[2] + 0.55 * size],
                                eye_up=[0.0, 0.0, 1.0])
    overview = rrb.Spatial3DView(origin="world", name=f"stage {stage_name}", eye_controls=eye)
    base = "telemetry/car_0"
    views = [rrb.TimeSeriesView(origin=f"{base}/speed", name="speed [m/s]", time_ranges=recent),
             rrb.TimeSeriesView(origin=f"{base}/inputs", name="throttle, brake, steer", time_ranges=recent),
             rrb.TimeSeriesView(origin=f"{base}/compression", name="compression [m] fl fr rl rr", time_ranges=recent)]
    if sim:
        views += [rrb.TimeSeriesView(origin=f"{base}/engine_rpm", name="engine [rpm]", time_ranges=recent),
                  rrb.TimeSeriesView(origin=f"{base}/gear", name="gear engaged, requested (0 auto)", time_ranges=recent),
                  rrb.TimeSeriesView(origin=f"{base}/slip_ratio", name="slip ratio fl fr rl rr", time_ranges=recent)]
    plots = rrb.Vertical(*views, rrb.TextLogView(origin="events", name="events"), row_shares=[1] * (len(views) + 1))
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(chase, overview, row_shares=[3, 2]), plots, column_shares=[3, 2]),
                         rrb.TimePanel(timeline="sim_time", state="collapsed"), collapse_panels=True)


class ChaseCamera:
    """The chase camera behind car 0: ``distance`` from a point ``target_height`` above its centre
    of mass, ``elevation_deg`` above the horizontal, looking along the car's heading (smoothed over
    ``lag_s``, so it swings round smoothly). look_x swings it round the car (±1: looking back over
    either shoulder), look_y raises it (up to 70°) or lowers it (down to 2°); it stays above the
    terrain. ``update`` → (eye position (3,), quaternion (x, y, z, w) of a camera whose X axis
    looks along the view, Y left, Z up: the ``FLU`` camera frame)."""

    def __init__(self, terrain: Any = None, *, distance: float = 8.0, elevation_deg: float = 14.0,
                 target_height: float = 1.0, lag_s: float = 0.25):
        self.terrain = terrain
        self.distance, self.elevation = distance, math.radians(elevation_deg)
        self.target_height, self.lag = target_height, lag_s
        self.heading: float | None = None

    def update(self, position: Sequence[float], orientation: Sequence[float], look_x: float = 0.0,
               look_y: float = 0.0, dt: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        position = np.asarray(position, np.float64)
        fwd = quat.rotate(np.asarray(orientation, np.float64), np.array([1.0, 0.0, 0.0]))
        heading = math.atan2(fwd[1], fwd[0]) if math.hypot(fwd[0], fwd[1]) > 1e-6 else (self.heading or 0.0)
        if self.heading is None:
            self.heading = heading
        else:
            turn = (heading - self.heading + math.pi) % (2 * math.pi) - math.pi
            self.heading += turn * (1.0 - math.exp(-max(dt, 0.0) / self.lag))
        yaw = self.heading - max(-1.0, min(1.0, look_x)) * math.pi
        up = max(-1.0, min(1.0, look_y))
        el = self.elevation + up * ((math.radians(70.0) - self.elevation) if up > 0 else (self.elevation - math.radians(2.0)))
        target = position + np.array([0.0, 0.0, self.target_height])
        view = np.array([math.cos(el) * math.cos(yaw), math.cos(el) * math.sin(yaw), -math.sin(el)])
        eye = target - self.distance * view
        if self.terrain is not None:
            (x0, x1), (y0, y1) = self.terrain.extent
            ground = float(self.terrain.height(np.clip(eye[0], x0, x1), np.clip(eye[1], y0, y1)))
            if eye[2] < ground + 0.5:
                eye[2] = ground + 0.5
                view = (target - eye) / max(np.linalg.norm(target - eye), 1e-9)
        yaw_v = math.atan2(view[1], view[0])
        pitch = math.asin(max(-1.0, min(1.0, -view[2])))  # about Y, positive tilts X down
        return eye, quat.multiply(quat.about_axis(2, yaw_v), quat.about_axis(1, pitch))
