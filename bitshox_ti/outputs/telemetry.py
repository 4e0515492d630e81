"""Rerun recordings (.rrd) of a fleet run: what ``bitshox run`` writes.

A :class:`Recording` logs the static scene when it is made, then one frame per
:meth:`Recording.log`, and stores a default blueprint, so that ``rerun FILE`` opens on a 3D view,
the tracked cars' plots, the fleet plots and the event log.

Writing: everything per frame is buffered in memory as float32 copies of the fields it records (read
by name from ``fleet.view``, ``bitshox_ti.state.FleetView``) and written with ``send_columns`` in
batches (one row per logged frame, all derived values computed per batch): the fleet's boxes and
wheels every ``SCENE_FLUSH_BYTES`` (4 MiB) of them or ``FLUSH_EVERY`` (64) frames, whichever comes
first, the tracked cars and fleet series every ``FLUSH_EVERY`` frames, and whatever is left at
``close``. Rerun's file sink streams each batch to disk, so memory stays
bounded on long runs (a few MiB of buffers, plus Rerun's per-chunk index until the file is closed).
A process killed before ``close`` leaves a file without Rerun's footer: it still holds every
batch written (``RrdReader(path).stream()`` and the viewer read it), but ``rerun rrd verify`` and
``RrdReader(path).store()`` reject it.

Live viewing (``bitshox drive``): ``live=`` adds Rerun sinks (e.g. ``rr.GrpcSink(url)`` of a running
viewer) that get the same stream as the file (``path=None``: no file, the live sinks only);
``flush_every=1`` writes every frame at once instead of in batches, so that a viewer shows it
without delay; ``blueprint=`` replaces the default layout (with live sinks it is made the viewer's
active layout); ``log_entity`` logs anything else at the current frame's time.

Timelines: ``sim_time`` (duration, seconds of simulated time) and ``step`` (sequence; the ``step``
given to :meth:`Recording.log`, by default the fleet's physics step count). Rerun's automatic
``log_time``/``log_tick`` timelines are switched off. Units SI; wheel order FL, FR, RL, RR.

Entity layout (*static* = logged once, for all times; *frame* = every :meth:`Recording.log`):

- ``world`` *static*: view coordinates right-handed, Z up; the ``AnnotationContext`` of the car
  classes (one class id per distinct class name, usually the preset, with its colour and label).
- ``world/terrain`` *static*: the heightfield as one ``Mesh3D`` (the terrain's own triangulation,
  diagonal (i, j)–(i+1, j+1)), vertex colours by surface, vertex normals. Grids over
  ``MAX_MESH_VERTICES`` (250 000) points are decimated by taking every k-th row and column (plus the
  last ones, so the mesh covers the whole grid), with the smallest k that fits.
- ``world/stage/centerline``, ``world/stage/edges`` *static* (with a stage): the route's centreline
  (labelled with the stage name) and its two road edges (centreline ± width/2 along the normal) as
  ``LineStrips3D``, resampled to at most one terrain cell between points and lifted
  ``ROUTE_LIFT`` (5 cm) above the terrain under them; closed routes are drawn closed.
- ``world/stage/markers`` *static* (with a stage): ``Points3D`` 1 m above the road at the start
  line (``stage.start_s(N)`` where the stage has it, else the route's start) and the finish
  (``stage.finish_s``, else the route's end), labelled ``start`` and ``finish`` (a closed route:
  one, ``start/finish``), and ``world/stage/marker_lines``: a line across the road at each.
- ``world/fleet/bodies``: every car's body box as ONE ``Boxes3D`` with N instances; half sizes,
  class ids, colours (each car's ``spec.color``) and solid fill *static*; centres (the box centre,
  position + rotate(q, (−com_offset, 0, body_height/2 − com_height))) and quaternions (x, y, z, w)
  per *frame*.
- ``world/fleet/wheels``: every wheel centre as ONE ``Points3D`` with 4·N instances (car-major,
  FL, FR, RL, RR); radii (tire radius) *static*, positions per *frame*.
- ``world/fleet/points`` instead of both for a fleet of more than ``POINTS_ABOVE`` (5,000) cars:
  every car's box centre as ONE ``Points3D``; radii (half the car's length), colours and class ids
  *static*, positions at most ``POINTS_HZ`` (2) frames per simulated second (the tracked cars, the
  series and the events keep every frame): Rerun draws points far faster than many boxes, and the
  file stays small (~12 bytes per car per frame).
- ``world/tracked/car_<i>`` (tracked cars): ``Transform3D`` per *frame*, translation = centre of
  mass, quaternion = orientation; child ``world/tracked/car_<i>/box``: the body box in the car frame
  as a highlighted wireframe *static*.
- ``world/tracked/car_<i>/wheel_<fl|fr|rl|rr>`` (tracked cars): ``Transform3D`` per *frame* in the
  car frame: translation = the wheel centre, rotation = the steer angle about Z then the spin angle
  about the axle (Y); child ``…/tire``: a ``Cylinders3D`` of the tire's radius and width with its
  axis along the axle, *static*.
- ``world/forces/car_<i>/{suspension,lateral,throttle}`` (tracked cars): ``Arrows3D`` with 4 arrows
  each (one per wheel, from the wheel centre, in world coordinates; the suspension force too, which
  acts at the strut base), per *frame*, scaled ``FORCE_SCALE`` = 1 m per 5 kN; colours green, red,
  blue *static*.
- ``telemetry/car_<i>/…`` (tracked cars), one row per logged frame, written in batches with
  ``send_columns`` (every ``FLUSH_EVERY`` = 64 frames and at ``close``):

  - ``speed`` [m/s]: |velocity| of the centre of mass;
  - ``inputs``: 3 series throttle, brake, steer (the ``controls`` passed to ``log``, by default
    the fleet's current controls);
  - ``compression`` [m]: 4 series fl, fr, rl, rr, the spring compression C;
  - ``suspension_force`` [N], ``lateral_force`` [N]: 4 series each, the force magnitudes;
  - ``surface``: 4 series, the surface id under each wheel (−1 in the air), drawn as steps;
  - ``contact_force`` [N]: the magnitude of the other cars' force on it (car-to-car contact; 0
    while it touches none).

  Tracked sim-model cars (``model = "sim"``) have these too (classic cars' recordings have none of
  them), from the kernel's outputs of the last step (``fleet.view``'s sim fields, which mean what
``FleetState``'s do) and the controls:

  - ``engine_rpm`` [rpm]; ``clutch``: engagement in [0, 1]; ``handbrake``: the control in [0, 1];
  - ``gear``: 2 series, drawn as steps: ``engaged`` (−1 reverse, 0 neutral or shifting, 1..n) and
    ``requested`` (the gear control: 0 automatic, −1 reverse, 1..n a held gear);
  - ``slip_ratio`` (κ), ``slip_angle`` [rad] (α), ``tire_force_long`` [N] (along the rolling
    direction, drive > 0) and ``tire_force_lat`` [N] (to the wheel's left): 4 series each.

- ``fleet/<name>``: one scalar series per key of the ``fleet_series`` dict given to ``log``
  (e.g. ``mean_speed``, ``finished``, ``rolled``, ``off_road``), one row per frame it was given in,
  batched like the tracked series; and the recording's own ``fleet/in_contact`` (``CONTACT_SERIES``),
  every frame: how many cars touch another car (``fleet.view.car_contacts`` > 0).
- ``events``: ``TextLog`` entries from :meth:`Recording.event`, at the recorded fleet's current
  time (``sim_time`` = ``fleet.time``; ``step`` = ``fleet.steps`` where ``log`` is given physics
  steps, as by default, else the last frame's ``step``); and from :meth:`Recording.contact_events`,
  one per car-to-car contact begun, "car 12 hit car 40 at 8.3 m/s" (closing speed), level INFO, at
  the time it began (``sim_time`` = step · dt; ``step`` = that physics step, or as above).

A shard's recording (``shard=``, one process's block of a larger run, see ``bitshox_ti.runs.shard``)
is made to be merged with the other shards' by ``rerun rrd merge``: it uses the run's recording id
(``recording_id=``), names cars by their global index (``car_<i>``, the events' "car i"), logs its
fleet under ``world/fleet/shard_<K>/{bodies,wheels}`` and its fleet series under
``fleet/<name>/shard_<K>``, so no shard's data covers another's, and logs the same static scene,
annotation classes (those of the whole field) and blueprint (a tab per tracked car of the whole
run) as every other shard, so the merged file holds each once and opens on the whole fleet.

Blueprint (stored as the file's default): left, the 3D view of ``world`` over the event log; right,
one tab per tracked car with a grid of time-series panels (speed, inputs, compression, suspension
force, lateral force, surface, contact force; for a sim car also engine rpm, gear, clutch and
handbrake, slip ratio, slip angle, longitudinal and lateral tire force, three panels a row), and
below it a grid with one panel per fleet series; the time panel on ``sim_time``. The fleet-series
panels are those of the ``fleet_series`` given with the first frame and ``in_contact`` (the file
is opened, with the blueprint, at the first ``log``); a series first given later is recorded but has
no panel of its own.

Modules: this one (the :class:`Recording`: options, frames, events, closing) uses ``scene`` (the
static scene: ``terrain_mesh``, ``route_geometry``, ``box_centers``), ``columns`` (the frame
buffers and their batches), ``blueprint`` (the default layout) and ``names`` (wheel, force and series
names); the constants named above, ``SERIES``, ``SIM_SERIES``, ``CONTACT_SERIES``, ``terrain_mesh``,
``route_geometry`` and ``box_centers`` are importable from here (``__all__``).
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..base.files import part_path
from ..fleet import Fleet
from ..model.terrain import Terrain
from ..state import FleetView
from .blueprint import default_blueprint
from .columns import FORCE_SCALE, SCENE_BYTES_PER_CAR, FleetFrames, FleetSeries, TrackedFrames, ns
from .names import CONTACT_SERIES, SERIES, SIM_SERIES
from .network_scene import LightMarkers, log_network
from .scene import (
    MAX_MESH_VERTICES,
    ROUTE_LIFT,
    body_boxes,
    box_centers,
    log_fleet,
    log_stage,
    log_tracked,
    log_world,
    route_geometry,
    terrain_mesh,
)

__all__ = ["CONTACT_SERIES", "FLUSH_EVERY", "FORCE_SCALE", "LEVELS", "MAX_MESH_VERTICES", "POINTS_ABOVE", "ROUTE_LIFT",
           "SCENE_FLUSH_BYTES", "SERIES",
           "SIM_SERIES", "Recording", "box_centers", "route_geometry", "terrain_mesh"]

FLUSH_EVERY = 64  # frames buffered (at most) between send_columns batches
POINTS_ABOVE = 5000  # [cars] a larger fleet is recorded as points (Rerun draws them far faster than boxes)
POINTS_HZ = 2.0  # [Hz] at most this many of its frames per simulated second (the tracked cars: every frame)
SCENE_FLUSH_BYTES = 4 << 20  # the fleet's boxes and wheels are also written once this much is buffered
LEVELS = ("TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL")
_SERIES_NAME = re.compile(r"^[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)*$")


class Recording:
    """Writes a fleet run to a .rrd file: the static scene when made, then one frame per ``log``.
    The file is written under a temporary name (``path`` + ``.part``) and renamed to ``path`` when
    the recording is closed, so it appears complete or not at all.

    ``Recording(path, fleet, stage=None, track=(0,), class_names=None)``. ``stage`` (duck-typed, may
    be None) has ``.name``, ``.terrain`` and ``.route`` (``.points`` (M, 2) [m], ``.width`` [m],
    ``.closed``; ``.s`` is not needed), and optionally ``start_s(n)`` and ``finish_s`` [m] for the
    markers (as ``bitshox_ti.world.stage.Stage`` has); without one the scene is the fleet's terrain. ``track``: the cars (indices)
    whose transform, force arrows and time series are recorded (keep it to a few). ``class_names``:
    one name per car (e.g. its preset) for the annotation classes; default each car's ``spec.name``.
    ``recording_id``: the Rerun recording id (default a random one). ``shard`` (a
    ``bitshox_ti.runs.shard.Shard`` whose block is this fleet) with ``field_specs`` (one spec per car of
    the whole field) makes a shard's recording (see the module docstring): then ``track`` and
    ``class_names`` are of the whole field (global indices, one name per car of the field).
    The file is created at the first ``log`` (or at ``close``, if none). Use it as a context manager or
    call ``close()`` (idempotent); ``log``/``event`` after it raise RuntimeError. See the module
    docstring for the entity layout.
    """

    def __init__(self, path: str | Path | None, fleet: Fleet, *, stage: Any = None, track: Iterable[int] = (0,),
                 class_names: Sequence[str] | None = None, application_id: str = "bitshox",
                 live: Any = None, flush_every: int | None = None, blueprint: rrb.Blueprint | None = None,
                 recording_id: str | None = None, shard: Any = None, field_specs: Sequence[Any] | None = None):
        field_specs, field_n, self._first = _field(fleet, shard, field_specs)  # _first: the run's index of car 0
        self._part = "" if shard is None else f"/{shard.name}"  # keeps shards' fleet-wide entities apart
        self._set_output(path, live, flush_every, blueprint)
        self.n_cars = fleet.n_cars
        self.stage = stage
        self._set_cars(track, class_names, field_specs, field_n)
        half, box_center = body_boxes(fleet.specs)
        self._set_buffers(fleet, box_center)
        terrain = stage.terrain if stage is not None else fleet.terrain
        network = stage.network if getattr(stage, "is_network", False) else None
        # The route before the file is made, so that a bad route leaves none (a network: its roads).
        route = None if stage is None or network is not None else _route(stage, terrain, field_n)
        self._lights = None if network is None else LightMarkers(network, terrain)
        self._open(application_id, recording_id)
        self._log_scene(fleet, terrain, route, half, box_center)

    # -- making -------------------------------------------------------------------------------

    def _set_output(self, path: str | Path | None, live: Any, flush_every: int | None,
                    blueprint: rrb.Blueprint | None) -> None:
        """Where the stream goes (the file, live sinks), how often it is written, its layout."""
        self._live = [] if live is None else list(live) if isinstance(live, (list, tuple)) else [live]
        if path is None and not self._live:
            raise ValueError("Recording: path=None needs live sinks (live=...) to write to")
        if flush_every is not None and (isinstance(flush_every, bool) or not isinstance(flush_every, int)
                                        or flush_every < 1):
            raise ValueError(f"flush_every={flush_every!r}: must be a positive number of frames")
        self._flush_every = flush_every  # None: the module's FLUSH_EVERY
        self._custom_blueprint = blueprint
        self.path = None if path is None else Path(path)
        self._writing = None if path is None else part_path(self.path)  # renamed to path by close()

    def _set_cars(self, track: Iterable[int], class_names: Sequence[str] | None, field_specs: Sequence[Any],
                  field_n: int) -> None:
        """The tracked cars and the car classes (those of the whole field, for a shard's recording)."""
        n, first = self.n_cars, self._first
        track_ids = _track_list(track, field_n)  # global indices: the blueprint has a tab for each
        self.track = [i - first for i in track_ids if first <= i < first + n]  # this fleet's, recorded here
        if class_names is None:
            class_names = [s.name for s in field_specs]
        elif isinstance(class_names, str) or len(class_names) != field_n:
            got = repr(class_names) if isinstance(class_names, str) else f"{len(class_names)} names"
            raise ValueError(f"class_names: expected one name per car ({field_n}), got {got}")
        field_names = [str(c) for c in class_names]
        self.class_names = tuple(field_names[first:first + n])
        self._track_tabs = [(i, field_names[i], _is_sim(field_specs[i])) for i in track_ids]
        self.classes = list(dict.fromkeys(field_names))  # class id k ↔ self.classes[k] (the whole field's)
        class_of = {name: k for k, name in enumerate(self.classes)}
        self.class_ids = np.array([class_of[c] for c in self.class_names], np.uint16)
        self._class_specs = [field_specs[field_names.index(c)] for c in self.classes]  # their colours

    def _set_buffers(self, fleet: Fleet, box_center: np.ndarray) -> None:
        """The frame buffers, and the counters and times the frames and events read."""
        self._closed = False
        self._frames = 0
        self._fleet_names: list[str] = []
        self._points = self.n_cars > POINTS_ABOVE  # a large fleet: points, at most POINTS_HZ
        self._last_scene = -np.inf
        self._scene_buf = FleetFrames(f"world/fleet{self._part}", box_center, self._points)  # flushed by size too
        self._scene_frames = max(1, min(self._batch(), SCENE_FLUSH_BYTES // (self.n_cars * SCENE_BYTES_PER_CAR)))
        self._tracked_buf = TrackedFrames(fleet.view, self.track, self._first)
        self._fleet_buf = FleetSeries(self._part)
        self._fleet = fleet  # events are stamped with its current time
        self._time, self._step = float(fleet.time), int(fleet.steps)
        self._steps_are_physics = True  # log's step has been fleet.steps so far

    def _open(self, application_id: str, recording_id: str | None) -> None:
        """The Rerun stream, its file sink not attached yet."""
        # Live: Rerun's low-latency batching (8 ms rather than 200 ms) for what goes through stream.log.
        self.stream = rr.RecordingStream(application_id, recording_id=recording_id,
                                         batcher_config=rr.ChunkBatcherConfig.LOW_LATENCY() if self._live else None)
        self.recording_id = str(self.stream.get_recording_id())
        self.stream.set_log_time_enabled(False)
        self.stream.set_log_tick_enabled(False)
        # The file sink (with the blueprint) is attached at the first frame, when the fleet series'
        # names are known; until then Rerun buffers the static scene in memory.
        self._saved = False
        self._set_time()

    def _log_scene(self, fleet: Fleet, terrain: Terrain, route: dict[str, Any] | None, half: np.ndarray,
                   box_center: np.ndarray) -> None:
        """The static scene (see ``scene``): the world, the stage, the fleet, the tracked cars."""
        log = self.stream.log
        log_world(log, terrain, self.classes, self._class_specs)
        if route is not None:
            log_stage(log, str(self.stage.name), route)
        if self._lights is not None:
            log_network(log, self.stage.network, terrain)
        log_fleet(log, f"world/fleet{self._part}", fleet.specs, self.class_ids, half, self._points)
        sim = fleet.view.sim
        for i in self.track:
            g = self._first + i  # the car's index in the run: its name in the recording
            log_tracked(log, g, f"car {g} ({self.class_names[i]})", fleet.specs[i], half[i], box_center[i],
                        bool(sim[i]))

    # -- per frame ----------------------------------------------------------------------------

    def _batch(self) -> int:
        return FLUSH_EVERY if self._flush_every is None else self._flush_every

    def _save(self) -> None:
        title = f"stage {self.stage.name}" if self.stage is not None else "fleet"
        blueprint = self._custom_blueprint or default_blueprint(title, self._track_tabs, self._fleet_names)
        if self._live:  # the live sinks and the file get one stream (the scene logged so far included)
            sinks = self._live + ([rr.FileSink(str(self._writing))] if self.path is not None else [])
            self.stream.set_sinks(*sinks)
            # Made active, not only the default: a viewer still showing an earlier session's layout
            # switches to this one.
            self.stream.send_blueprint(blueprint, make_active=True, make_default=True)
        else:
            self.stream.save(self._writing, default_blueprint=blueprint)
        self._saved = True

    def _set_time(self) -> None:
        self.stream.set_time("sim_time", duration=ns(self._time))
        self.stream.set_time("step", sequence=self._step)

    def log(self, fleet: Fleet, *, step: int | None = None, controls: Any = None,
            fleet_series: dict[str, float] | None = None) -> None:
        """One frame of the fleet at ``fleet.time`` (timeline ``sim_time``) and ``step`` (timeline
        ``step``; default ``fleet.steps``). ``controls``: (N, 3) throttle, brake, steer for the
        tracked cars' input series (default the fleet's current controls). ``fleet_series``:
        name → value, one scalar series ``fleet/<name>`` each; the recording adds its own,
        ``fleet/in_contact`` (``CONTACT_SERIES``): the cars touching another car now."""
        if self._closed:
            raise RuntimeError(f"Recording {self.path}: log() after close()")
        if fleet.n_cars != self.n_cars:
            raise ValueError(f"fleet has {fleet.n_cars} cars, the recording {self.n_cars}")
        view = fleet.view
        inputs = self._inputs(view, controls)
        series = _series(fleet_series)
        # The recording's own fleet series: the cars touching another car (unless the caller names one so).
        series.setdefault(CONTACT_SERIES, float(np.count_nonzero(view.car_contacts > 0)))
        self._time = float(fleet.time)
        self._step = int(fleet.steps if step is None else step)
        self._steps_are_physics &= self._step == fleet.steps
        if self._lights is not None:  # the lights that changed, at this frame's time
            self._set_time()
            self._lights.update(self.stream.log, self._time)
        # Per frame only float32 copies of the fields recorded (the named views of the fleet's
        # buffers); everything derived from them is computed per batch, vectorised over the frames.
        if not self._points or self._time >= self._last_scene + 1.0 / POINTS_HZ - 1e-9:
            self._scene_buf.add(self._time, self._step, view)
            self._last_scene = self._time
        if self.track:
            self._tracked_buf.add(self._time, self._step, view, inputs)
        self._fleet_buf.add(self._time, self._step, series)
        if not self._saved:
            self._fleet_names = list(series)
            self._save()
        self._frames += 1
        if len(self._scene_buf) >= self._scene_frames:
            self._flush_scene()
        batch = self._batch()
        if len(self._tracked_buf) >= batch or self._frames % batch == 0:
            self._flush_series()

    def _inputs(self, view: FleetView, controls: Any) -> np.ndarray:
        """(T, 3) the tracked cars' throttle, brake and steer: of ``controls`` (N, 3), else the fleet's."""
        if controls is None:
            return view.controls[self.track, :3]  # the controls' first columns: throttle, brake, steer
        controls = np.asarray(controls, dtype=np.float64)
        if controls.shape != (self.n_cars, 3):
            raise ValueError(f"controls: shape {controls.shape}, expected ({self.n_cars}, 3) throttle, brake, steer")
        return controls[self.track]

    def log_entity(self, entity: str, archetype: Any, *, static: bool = False) -> None:
        """Log any Rerun archetype to ``entity`` at the last frame's time (``sim_time``, ``step``),
        or ``static``; for what a caller adds to the scene (e.g. ``bitshox drive``'s chase camera)."""
        if self._closed:
            raise RuntimeError(f"Recording {self.path}: log_entity() after close()")
        self._set_time()
        self.stream.log(entity, archetype, static=static)

    def event(self, text: str, *, car: int | None = None, level: str = "INFO") -> None:
        """A ``TextLog`` entry on ``events`` at the fleet's current time (also between frames);
        ``car`` prefixes it with the car (index and class). ``level``: TRACE, DEBUG, INFO, WARN (or
        WARNING), ERROR, CRITICAL (any case)."""
        if self._closed:
            raise RuntimeError(f"Recording {self.path}: event() after close()")
        lvl = str(level).upper()
        lvl = "WARN" if lvl == "WARNING" else lvl
        if lvl not in LEVELS:
            raise ValueError(f"level={level!r}: must be one of {', '.join(LEVELS)}")
        if car is not None:
            if isinstance(car, bool) or not isinstance(car, (int, np.integer)) or not 0 <= car < self.n_cars:
                raise ValueError(f"car={car!r}: must be a car index in [0, {self.n_cars})")
            text = f"car {self._first + int(car)} ({self.class_names[car]}): {text}"
        self._time = float(self._fleet.time)
        if self._steps_are_physics:
            self._step = int(self._fleet.steps)
        self._set_time()
        self.stream.log("events", rr.TextLog(str(text), level=lvl))

    def contact_events(self, dt: float, car: Any, other: Any, step: Any, speed: Any) -> None:
        """The car-to-car contacts begun (``fleet.contact_events`` after a ``step`` call: arrays of
        car, other car, the physics step it began at and the closing speed [m/s]): one ``TextLog``
        entry on ``events`` each, "car 12 hit car 40 at 8.3 m/s" (the cars' indices in the run),
        level INFO, at ``sim_time`` = step · ``dt`` [s] and ``step`` = that step (where ``log`` is
        given physics steps, as by default, else the last frame's ``step``)."""
        if self._closed:
            raise RuntimeError(f"Recording {self.path}: contact_events() after close()")
        car, other, step, speed = _contacts(self.n_cars, dt, car, other, step, speed)
        if len(car) == 0:
            return
        first = self._first
        texts = [f"car {first + int(a)} hit car {first + int(b)} at {float(v):.1f} m/s"
                 for a, b, v in zip(car, other, speed)]
        steps = step if self._steps_are_physics else np.full(len(step), self._step, np.int64)
        indexes = [rr.TimeColumn("sim_time", duration=ns(step * float(dt))),
                   rr.TimeColumn("step", sequence=steps)]
        self.stream.send_columns("events", indexes=indexes,
                                 columns=rr.TextLog.columns(text=texts, level=["INFO"] * len(texts)))

    # -- finishing ----------------------------------------------------------------------------

    def _flush_scene(self) -> None:
        self._scene_buf.write(self.stream.send_columns)

    def _flush_series(self) -> None:
        send = self.stream.send_columns
        self._tracked_buf.write(send)
        self._fleet_buf.write(send)

    def close(self) -> None:
        """Write the buffered time series, flush and finish the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if not self._saved:
            self._save()
        self._flush_scene()
        self._flush_series()
        try:
            self.stream.flush()
        except RuntimeError:  # a live sink has gone (a viewer closed): the file still gets everything
            if not self._live:
                raise
        self.stream.disconnect()
        if self.path is not None:
            os.replace(self._writing, self.path)

    def __enter__(self) -> "Recording":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _field(fleet: Fleet, shard: Any, field_specs: Sequence[Any] | None) -> tuple[Sequence[Any], int, int]:
    """The field a recording's fleet is part of: (one spec per car, its size, the run's index of the
    fleet's car 0); a shard's needs ``field_specs`` of the whole field."""
    n = fleet.n_cars
    if shard is None:
        return fleet.specs, n, 0
    if shard.size != n:
        raise ValueError(f"shard {shard.index}/{shard.count}: {shard.size} cars, the fleet has {n}")
    if field_specs is None or len(field_specs) != shard.cars:
        got = "none" if field_specs is None else len(field_specs)
        raise ValueError(f"field_specs: a shard's recording needs one spec per car of the field "
                         f"({shard.cars}), got {got}")
    return field_specs, shard.cars, shard.first


def _route(stage: Any, terrain: Terrain, field_n: int) -> dict[str, Any]:
    """The stage's road and markers (``route_geometry``), the start line that of ``field_n`` cars."""
    start = stage.start_s(field_n) if callable(getattr(stage, "start_s", None)) else 0.0
    return route_geometry(stage.route, terrain, float(start), getattr(stage, "finish_s", None))


def _contacts(n: int, dt: float, car: Any, other: Any, step: Any,
              speed: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``contact_events``' arguments checked: car and other car indices in [0, ``n``), steps
    (int64) and speeds (float64), one of each per contact; ``dt`` a positive number of seconds."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.number)) or not 0 < float(dt) < np.inf:
        raise ValueError(f"dt={dt!r}: must be a positive number of seconds")
    arrays = [np.asarray(a).reshape(-1) for a in (car, other, step, speed)]
    if len({len(a) for a in arrays}) != 1:
        raise ValueError(f"contact_events: car, other, step and speed differ in length "
                         f"({', '.join(str(len(a)) for a in arrays)})")
    car, other = (a.astype(np.int64) for a in arrays[:2])
    bad = (car < 0) | (car >= n) | (other < 0) | (other >= n)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"contact_events: car {car[k]}, other {other[k]}: must be car indices in [0, {n})")
    return car, other, arrays[2].astype(np.int64), arrays[3].astype(np.float64)


def _series(fleet_series: dict[str, float] | None) -> dict[str, float]:
    """The fleet series given to ``log``, their names checked, their values floats."""
    series = {}
    for k, v in (fleet_series or {}).items():
        if not isinstance(k, str) or not _SERIES_NAME.match(k):
            raise ValueError(f"fleet_series: name {k!r} must be letters, digits, '_', '-', '.' (parts joined by '/')")
        series[k] = float(v)
    return series


def _is_sim(spec: Any) -> bool:
    return getattr(spec, "model", "classic") == "sim"  # CarModel is a str enum


def _track_list(track: Iterable[int], n: int) -> list[int]:
    out: list[int] = []
    for i in track:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < n:
            raise ValueError(f"track: {i!r} is not a car index in [0, {n})")
        if int(i) not in out:
            out.append(int(i))
    return out
