"""Rerun recordings (.rrd) of a fleet run: what ``bitshox run`` writes.

A :class:`Recording` logs the static scene when it is made, then one frame per
:meth:`Recording.log`, and stores a default blueprint, so that ``rerun FILE`` opens on a 3D view,
the tracked cars' plots, the fleet plots and the event log.

Writing: everything per frame is buffered in memory as copies of the fleet's float32 buffers and
written with ``send_columns`` in batches (one row per logged frame, all derived values computed per
batch): the fleet's boxes and wheels every ``SCENE_FLUSH_BYTES`` (4 MiB) of them or ``FLUSH_EVERY``
(64) frames, whichever comes first, the tracked cars and fleet series every ``FLUSH_EVERY`` frames,
and whatever is left at ``close``. Rerun's file sink streams each batch to disk, so memory stays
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
  - ``surface``: 4 series, the surface id under each wheel (−1 in the air), drawn as steps.

  Tracked sim-model cars (``model = "sim"``) have these too (classic cars' recordings have none of
  them), from the kernel's outputs of the last step (``FleetState``'s sim fields) and the controls:

  - ``engine_rpm`` [rpm]; ``clutch``: engagement in [0, 1]; ``handbrake``: the control in [0, 1];
  - ``gear``: 2 series, drawn as steps: ``engaged`` (−1 reverse, 0 neutral or shifting, 1..n) and
    ``requested`` (the gear control: 0 automatic, −1 reverse, 1..n a held gear);
  - ``slip_ratio`` (κ), ``slip_angle`` [rad] (α), ``tire_force_long`` [N] (along the rolling
    direction, drive > 0) and ``tire_force_lat`` [N] (to the wheel's left): 4 series each.

- ``fleet/<name>``: one scalar series per key of the ``fleet_series`` dict given to ``log``
  (e.g. ``mean_speed``, ``finished``, ``rolled``, ``off_road``), one row per frame it was given in,
  batched like the tracked series.
- ``events``: ``TextLog`` entries from :meth:`Recording.event`, at the recorded fleet's current
  time (``sim_time`` = ``fleet.time``; ``step`` = ``fleet.steps`` where ``log`` is given physics
  steps, as by default, else the last frame's ``step``).

A shard's recording (``shard=``, one process's block of a larger run, see ``bitshox_ti.runs.shard``)
is made to be merged with the other shards' by ``rerun rrd merge``: it uses the run's recording id
(``recording_id=``), names cars by their global index (``car_<i>``, the events' "car i"), logs its
fleet under ``world/fleet/shard_<K>/{bodies,wheels}`` and its fleet series under
``fleet/<name>/shard_<K>``, so no shard's data covers another's, and logs the same static scene,
annotation classes (those of the whole field) and blueprint (a tab per tracked car of the whole
run) as every other shard, so the merged file holds each once and opens on the whole fleet.

Blueprint (stored as the file's default): left, the 3D view of ``world`` over the event log; right,
one tab per tracked car with a grid of time-series panels (speed, inputs, compression, suspension
force, lateral force, surface; for a sim car also engine rpm, gear, clutch and handbrake, slip ratio,
slip angle, longitudinal and lateral tire force, three panels a row), and below it a grid with one panel per fleet series; the time panel
on ``sim_time``. The fleet-series panels are those of the ``fleet_series`` given with the first
frame (the file is opened, with the blueprint, at the first ``log``); a series first given later is
recorded but has no panel of its own.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..base import quat
from ..fleet import Fleet
from ..model.surfaces import COLOR
from ..model.terrain import Terrain
from ..physics import layout as L

WHEELS = ("fl", "fr", "rl", "rr")
INPUTS = ("throttle", "brake", "steer")
FORCES = ("suspension", "lateral", "throttle")
FORCE_SCALE = 1.0 / 5000.0  # [m/N] force arrows: 1 m per 5 kN
FORCE_COLORS = {"suspension": (60, 200, 80), "lateral": (230, 60, 50), "throttle": (60, 120, 240)}
MAX_MESH_VERTICES = 250_000  # terrain meshes over this are decimated by striding the grid
MAX_ROUTE_POINTS = 100_000  # resampled route points per strip, at most
ROUTE_LIFT = 0.05  # [m] route lines drawn this far above the terrain
FLUSH_EVERY = 64  # frames buffered (at most) between send_columns batches
SCENE_FLUSH_BYTES = 4 << 20  # the fleet's boxes and wheels are also written once this much is buffered
SCENE_BYTES_PER_CAR = 4 * (7 + 4 * 3)  # float32 position, quaternion and 4 wheel centres per frame
TRACK_COLOR = (255, 220, 0)  # tracked cars' wireframe boxes
AXLE_FROM_Z = (-math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))  # −90° about X: a cylinder's Z axis onto Y
SERIES = ("speed", "inputs", "compression", "suspension_force", "lateral_force", "surface")  # telemetry/car_<i>/…
SIM_SERIES = ("engine_rpm", "gear", "clutch", "handbrake", "slip_ratio", "slip_angle", "tire_force_long",
              "tire_force_lat")  # telemetry/car_<i>/…, tracked sim-model cars only
SIM_WHEEL_SERIES = {"slip_ratio": L.SLIP_RATIO, "slip_angle": L.SLIP_ANGLE, "tire_force_long": L.F_LONG,
                    "tire_force_lat": L.F_LAT}  # per-wheel series: their simw_o columns
LEVELS = ("TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL")
assert L.QUAT == L.POS + 3  # the pose (position, quaternion) is one 7-column slice of the body buffer
_SERIES_NAME = re.compile(r"^[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)*$")


def _grid_stride(nx: int, ny: int, max_vertices: int) -> tuple[int, np.ndarray, np.ndarray]:
    """The smallest stride k whose strided grid (every k-th row/column plus the last) fits."""
    k = max(1, int(math.sqrt(nx * ny / max_vertices)))
    while True:
        ix = np.unique(np.append(np.arange(0, nx, k), nx - 1))
        iy = np.unique(np.append(np.arange(0, ny, k), ny - 1))
        if len(ix) * len(iy) <= max_vertices or (len(ix) <= 2 and len(iy) <= 2):
            return k, ix, iy
        k += 1


def terrain_mesh(terrain: Terrain, max_vertices: int = MAX_MESH_VERTICES) -> rr.Mesh3D:
    """The heightfield's triangulation (diagonal (i, j)–(i+1, j+1)) as a Rerun mesh, coloured by
    surface. A grid over ``max_vertices`` points keeps every k-th row and column (and the last
    ones), the smallest k that fits; smaller grids are exact (one vertex per grid point)."""
    nx, ny = terrain.shape
    _, ix, iy = _grid_stride(nx, ny, max_vertices)
    ox, oy = terrain.origin
    x = ox + ix * terrain.cell
    y = oy + iy * terrain.cell
    h = terrain.heights[np.ix_(ix, iy)].astype(np.float64)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    vertices = np.stack([gx, gy, h], -1).reshape(-1, 3).astype(np.float32)
    mx, my = len(ix), len(iy)
    hx, hy = np.gradient(h, x, y)
    normals = np.stack([-hx, -hy, np.ones_like(h)], -1)
    normals = (normals / np.linalg.norm(normals, axis=-1, keepdims=True)).reshape(-1, 3).astype(np.float32)
    idx = np.arange(mx * my, dtype=np.uint32).reshape(mx, my)
    v00, v10, v01, v11 = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    lower = np.stack([v00, v10, v11], -1).reshape(-1, 3)
    upper = np.stack([v00, v11, v01], -1).reshape(-1, 3)
    colors = COLOR[terrain.surfaces[np.ix_(ix, iy)].reshape(-1)]
    return rr.Mesh3D(vertex_positions=vertices, triangle_indices=np.concatenate([lower, upper]),
                     vertex_normals=normals, vertex_colors=colors)


def box_centers(position: np.ndarray, orientation: np.ndarray, box_center: np.ndarray) -> np.ndarray:
    """(..., 3) [m] world body-box centres: position + rotate(orientation, box_center), the
    quaternions (x, y, z, w); broadcasts, computes in the inputs' precision."""
    x, y, z, w = (orientation[..., k] for k in range(4))
    cx, cy, cz = (box_center[..., k] for k in range(3))
    tx, ty, tz = 2 * (y * cz - z * cy), 2 * (z * cx - x * cz), 2 * (x * cy - y * cx)  # t = 2 u × c
    return position + np.stack([cx + w * tx + (y * tz - z * ty),  # c + w t + u × t
                                cy + w * ty + (z * tx - x * tz),
                                cz + w * tz + (x * ty - y * tx)], axis=-1)


def _hex_rgb(color: str) -> tuple[int, int, int]:
    return int(color[1:3], 16), int(color[3:5], 16), int(color[5:7], 16)


def _ground(terrain: Terrain, xy: np.ndarray) -> np.ndarray:
    """Terrain height under points (…, 2), points off the grid taking the nearest edge's height."""
    (x0, x1), (y0, y1) = terrain.extent
    return terrain.height(np.clip(xy[..., 0], x0, x1), np.clip(xy[..., 1], y0, y1))


def route_geometry(route: Any, terrain: Terrain, start_s: float = 0.0,
                   finish_s: float | None = None) -> dict[str, Any]:
    """Centreline, left and right edges (each (K, 3) [m], lifted ``ROUTE_LIFT`` above the terrain)
    and the start/finish marker positions and cross-road lines of a route (``.points`` (M, 2),
    ``.width``, ``.closed``). The polyline is resampled so that no segment is longer than one
    terrain cell (the lines follow the ground), with at most ``MAX_ROUTE_POINTS`` points.
    Markers: at arc length ``start_s`` and ``finish_s`` (default the route's end) along the
    polyline; a closed route has one, the start/finish line, at ``start_s``."""
    pts = np.asarray(route.points, dtype=np.float64).reshape(-1, 2)
    closed = bool(route.closed)
    width = float(route.width)
    keep = np.ones(len(pts), bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9  # drop repeated points
    pts = pts[keep]
    if closed and len(pts) > 2 and np.linalg.norm(pts[-1] - pts[0]) <= 1e-9:
        pts = pts[:-1]
    if len(pts) < 2:
        raise ValueError(f"stage.route: needs at least 2 distinct points, got {len(pts)}")
    poly = np.vstack([pts, pts[:1]]) if closed else pts
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    spacing = max(terrain.cell, seg.sum() / MAX_ROUTE_POINTS)
    pieces = np.maximum(1, np.ceil(seg / spacing).astype(int))
    t = np.concatenate([np.arange(p) / p for p in pieces])
    start = np.repeat(np.arange(len(seg)), pieces)
    line = poly[start] + t[:, None] * (poly[start + 1] - poly[start])
    line = np.vstack([line, poly[-1:]])  # closed: ends where it began
    # Tangents by central differences (wrapping around a closed route), left normals from them.
    if closed:
        ring = line[:-1]
        tangent = np.roll(ring, -1, axis=0) - np.roll(ring, 1, axis=0)
        tangent = np.vstack([tangent, tangent[:1]])
    else:
        tangent = np.gradient(line, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    half = width / 2

    def lift(xy):
        return np.column_stack([xy, _ground(terrain, xy) + ROUTE_LIFT])

    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    at = [start_s] if closed else [start_s, cum[-1] if finish_s is None else finish_s]
    at = np.clip(np.mod(at, cum[-1]) if closed else np.asarray(at, dtype=np.float64), 0.0, cum[-1])
    seg_of = np.clip(np.searchsorted(cum, at, side="right") - 1, 0, len(line) - 2)
    where = np.stack([np.interp(at, cum, line[:, 0]), np.interp(at, cum, line[:, 1])], axis=1)
    along = line[seg_of + 1] - line[seg_of]
    along /= np.maximum(np.linalg.norm(along, axis=1, keepdims=True), 1e-12)
    side = np.stack([-along[:, 1], along[:, 0]], axis=1) * half
    n_across = max(2, int(np.ceil(width / terrain.cell)) + 1)
    across = [lift(np.linspace(p + d, p - d, n_across)) for p, d in zip(where, side)]
    return {
        "centerline": lift(line),
        "left": lift(line + normal * half),
        "right": lift(line - normal * half),
        "markers": lift(where),
        "marker_labels": ["start/finish"] if closed else ["start", "finish"],
        "marker_lines": across,
    }


class Recording:
    """Writes a fleet run to a .rrd file: the static scene when made, then one frame per ``log``.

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
        n = fleet.n_cars
        if shard is None:
            field_specs, field_n, first = fleet.specs, n, 0
        else:
            if shard.size != n:
                raise ValueError(f"shard {shard.index}/{shard.count}: {shard.size} cars, the fleet has {n}")
            if field_specs is None or len(field_specs) != shard.cars:
                got = "none" if field_specs is None else len(field_specs)
                raise ValueError(f"field_specs: a shard's recording needs one spec per car of the field "
                                 f"({shard.cars}), got {got}")
            field_n, first = shard.cars, shard.first
        self._first = first  # global index of the fleet's car 0
        self._part = "" if shard is None else f"/{shard.name}"  # keeps shards' fleet-wide entities apart
        self._live = [] if live is None else list(live) if isinstance(live, (list, tuple)) else [live]
        if path is None and not self._live:
            raise ValueError("Recording: path=None needs live sinks (live=...) to write to")
        if flush_every is not None and (isinstance(flush_every, bool) or not isinstance(flush_every, int)
                                        or flush_every < 1):
            raise ValueError(f"flush_every={flush_every!r}: must be a positive number of frames")
        self._flush_every = flush_every  # None: the module's FLUSH_EVERY
        self._custom_blueprint = blueprint
        self.path = None if path is None else Path(path)
        self.n_cars = n
        self.stage = stage
        track_ids = _track_list(track, field_n)  # global indices: the blueprint has a tab for each
        self.track = [i - first for i in track_ids if first <= i < first + n]  # this fleet's, recorded here
        # Tracked sim cars: their rows in the fleet's sim buffers (sim_idx is in fleet order).
        self._sim_track = [j for j, i in enumerate(self.track) if fleet.flags[i] & L.SIM]
        self._sim_rows = np.searchsorted(fleet.sim_idx, [self.track[j] for j in self._sim_track]).astype(np.int64)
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
        specs = fleet.specs
        car_colors = np.array([_hex_rgb(s.color) for s in specs], np.uint8)
        class_colors = [_hex_rgb(field_specs[field_names.index(c)].color) for c in self.classes]
        self._box_center = np.array([(-s.com_offset, 0.0, s.body_height / 2 - s.com_height) for s in specs])
        self._box_center32 = self._box_center.astype(np.float32)
        half = np.array([(s.body_length / 2, s.body_width / 2, s.body_height / 2) for s in specs], np.float32)
        radii = np.array([[s.tire_radius_front] * 2 + [s.tire_radius_rear] * 2 for s in specs], np.float32)

        self._closed = False
        self._frames = 0
        self._fleet_names: list[str] = []
        self._scene_buf = _ColumnBuffer()  # fleet boxes and wheels, flushed by size (SCENE_FLUSH_BYTES)
        self._scene_frames = max(1, min(self._batch(), SCENE_FLUSH_BYTES // (n * SCENE_BYTES_PER_CAR)))
        self._tracked_buf = _ColumnBuffer()
        self._fleet_buf: dict[str, _ColumnBuffer] = {}
        self._fleet = fleet  # events are stamped with its current time
        self._time, self._step = float(fleet.time), int(fleet.steps)
        self._steps_are_physics = True  # log's step has been fleet.steps so far

        terrain = stage.terrain if stage is not None else fleet.terrain
        route = None
        if stage is not None:  # before the file is made, so that a bad route leaves none
            start = stage.start_s(field_n) if callable(getattr(stage, "start_s", None)) else 0.0
            route = route_geometry(stage.route, terrain, float(start), getattr(stage, "finish_s", None))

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
        log = self.stream.log
        log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        log("world", rr.AnnotationContext([
            rr.AnnotationInfo(id=k, label=name, color=class_colors[k])
            for k, name in enumerate(self.classes)]), static=True)
        log("world/terrain", terrain_mesh(terrain), static=True)
        if route is not None:
            self._log_stage(str(stage.name), route)
        log(f"world/fleet{self._part}/bodies", rr.Boxes3D.from_fields(
            half_sizes=half, colors=car_colors, class_ids=self.class_ids,
            fill_mode=rr.components.FillMode.Solid), static=True)
        log(f"world/fleet{self._part}/wheels", rr.Points3D.from_fields(
            radii=radii.reshape(-1), colors=np.array([25, 25, 25], np.uint8),
            class_ids=np.repeat(self.class_ids, 4)), static=True)
        for i in self.track:
            g = first + i  # the car's index in the run: its name in the recording
            log(f"world/tracked/car_{g}/box", rr.Boxes3D(
                half_sizes=[half[i]], centers=[self._box_center[i].astype(np.float32)], colors=[TRACK_COLOR],
                radii=0.03, labels=[f"car {g} ({self.class_names[i]})"], show_labels=True,
                fill_mode=rr.components.FillMode.MajorWireframe), static=True)
            spec = fleet.specs[i]
            for w, wheel in enumerate(WHEELS):
                axle = "front" if w < 2 else "rear"
                log(f"world/tracked/car_{g}/wheel_{wheel}/tire", rr.Cylinders3D(
                    lengths=[spec.axle("tire_width", axle)], radii=[spec.axle("tire_radius", axle)],
                    quaternions=[AXLE_FROM_Z], colors=[(30, 30, 30)], fill_mode=rr.components.FillMode.Solid),
                    static=True)
            for kind in FORCES:
                log(f"world/forces/car_{g}/{kind}", rr.Arrows3D.from_fields(
                    colors=np.array([FORCE_COLORS[kind]], np.uint8), radii=0.03), static=True)
            base = f"telemetry/car_{g}"
            log(f"{base}/speed", rr.SeriesLines(names="speed"), static=True)
            log(f"{base}/inputs", rr.SeriesLines(names=list(INPUTS), colors=[(60, 200, 80), (230, 60, 50), (60, 120, 240)]),
                static=True)
            for name in ("compression", "suspension_force", "lateral_force"):
                log(f"{base}/{name}", rr.SeriesLines(names=list(WHEELS)), static=True)
            log(f"{base}/surface", rr.SeriesLines(names=list(WHEELS),
                                                  interpolation_mode=rr.components.InterpolationMode.StepAfter),
                static=True)
            if fleet.flags[i] & L.SIM:
                log(f"{base}/engine_rpm", rr.SeriesLines(names="rpm"), static=True)
                log(f"{base}/gear", rr.SeriesLines(names=["engaged", "requested"],
                                                   interpolation_mode=rr.components.InterpolationMode.StepAfter),
                    static=True)
                log(f"{base}/clutch", rr.SeriesLines(names="clutch"), static=True)
                log(f"{base}/handbrake", rr.SeriesLines(names="handbrake", colors=[(230, 60, 50)]), static=True)
                for name in SIM_WHEEL_SERIES:
                    log(f"{base}/{name}", rr.SeriesLines(names=list(WHEELS)), static=True)

    # -- static scene -------------------------------------------------------------------------

    def _log_stage(self, name: str, g: dict[str, Any]) -> None:
        log = self.stream.log
        log("world/stage/centerline", rr.LineStrips3D([g["centerline"].astype(np.float32)], radii=0.15,
                                                      colors=[(255, 255, 255)], labels=[name]), static=True)
        log("world/stage/edges", rr.LineStrips3D([g["left"].astype(np.float32), g["right"].astype(np.float32)],
                                                 radii=0.1, colors=[(255, 200, 40)],
                                                 labels=["left edge", "right edge"], show_labels=False), static=True)
        log("world/stage/markers", rr.Points3D(g["markers"].astype(np.float32) + np.float32([0, 0, 1.0]), radii=0.6,
                                               colors=[(40, 220, 60), (230, 40, 40)][:len(g["markers"])],
                                               labels=g["marker_labels"], show_labels=True), static=True)
        log("world/stage/marker_lines", rr.LineStrips3D([a.astype(np.float32) for a in g["marker_lines"]], radii=0.3,
                                                        colors=[(240, 240, 240)]), static=True)

    def _blueprint(self) -> rrb.Blueprint:
        name = f"stage {self.stage.name}" if self.stage is not None else "fleet"
        left = rrb.Vertical(rrb.Spatial3DView(origin="world", name=name),
                            rrb.TextLogView(origin="events", name="events"), row_shares=[4, 1])
        cars = []
        for i, class_name, sim in self._track_tabs:  # every tracked car of the run (a shard's file: all shards')
            base = f"telemetry/car_{i}"
            views = [
                rrb.TimeSeriesView(origin=f"{base}/speed", name=f"car {i}: speed [m/s]"),
                rrb.TimeSeriesView(origin=f"{base}/inputs", name=f"car {i}: throttle, brake, steer"),
                rrb.TimeSeriesView(origin=f"{base}/compression", name=f"car {i}: compression [m]"),
                rrb.TimeSeriesView(origin=f"{base}/suspension_force", name=f"car {i}: suspension force [N]"),
                rrb.TimeSeriesView(origin=f"{base}/lateral_force", name=f"car {i}: lateral force [N]"),
                rrb.TimeSeriesView(origin=f"{base}/surface", name=f"car {i}: surface id"),
            ]
            if sim:
                views += [
                    rrb.TimeSeriesView(origin=f"{base}/engine_rpm", name=f"car {i}: engine [rpm]"),
                    rrb.TimeSeriesView(origin=f"{base}/gear", name=f"car {i}: gear engaged, requested"),
                    rrb.TimeSeriesView(origin=base, contents=["$origin/clutch", "$origin/handbrake"],
                                       name=f"car {i}: clutch, handbrake"),
                    rrb.TimeSeriesView(origin=f"{base}/slip_ratio", name=f"car {i}: slip ratio"),
                    rrb.TimeSeriesView(origin=f"{base}/slip_angle", name=f"car {i}: slip angle [rad]"),
                    rrb.TimeSeriesView(origin=f"{base}/tire_force_long", name=f"car {i}: tire force, longitudinal [N]"),
                    rrb.TimeSeriesView(origin=f"{base}/tire_force_lat", name=f"car {i}: tire force, lateral [N]"),
                ]
            cars.append(rrb.Grid(*views, grid_columns=3 if sim else 2, name=f"car {i} ({class_name})"))
        fleet_views = [rrb.TimeSeriesView(origin=f"fleet/{k}", name=k) for k in self._fleet_names]
        fleet = rrb.Grid(*(fleet_views or [rrb.TimeSeriesView(origin="fleet", name="fleet")]), name="fleet")
        right = rrb.Vertical(rrb.Tabs(*cars, name="tracked cars"), fleet, row_shares=[2, 1]) if cars else fleet
        return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[3, 2]),
                             rrb.TimePanel(timeline="sim_time"), collapse_panels=False)

    # -- per frame ----------------------------------------------------------------------------

    def _batch(self) -> int:
        return FLUSH_EVERY if self._flush_every is None else self._flush_every

    def _save(self) -> None:
        blueprint = self._custom_blueprint or self._blueprint()
        if self._live:  # the live sinks and the file get one stream (the scene logged so far included)
            sinks = self._live + ([rr.FileSink(str(self.path))] if self.path is not None else [])
            self.stream.set_sinks(*sinks)
            # Made active, not only the default: a viewer still showing an earlier session's layout
            # switches to this one.
            self.stream.send_blueprint(blueprint, make_active=True, make_default=True)
        else:
            self.stream.save(self.path, default_blueprint=blueprint)
        self._saved = True

    def _set_time(self) -> None:
        self.stream.set_time("sim_time", duration=_ns(self._time))
        self.stream.set_time("step", sequence=self._step)

    def log(self, fleet: Fleet, *, step: int | None = None, controls: Any = None,
            fleet_series: dict[str, float] | None = None) -> None:
        """One frame of the fleet at ``fleet.time`` (timeline ``sim_time``) and ``step`` (timeline
        ``step``; default ``fleet.steps``). ``controls``: (N, 3) throttle, brake, steer for the
        tracked cars' input series (default the fleet's current controls). ``fleet_series``:
        name → value, one scalar series ``fleet/<name>`` each."""
        if self._closed:
            raise RuntimeError(f"Recording {self.path}: log() after close()")
        if fleet.n_cars != self.n_cars:
            raise ValueError(f"fleet has {fleet.n_cars} cars, the recording {self.n_cars}")
        t = self.track
        if controls is None:
            inputs = fleet.ctrl[t][:, [L.THROTTLE, L.BRAKE, L.STEER]]
        else:
            controls = np.asarray(controls, dtype=np.float64)
            if controls.shape != (self.n_cars, 3):
                raise ValueError(f"controls: shape {controls.shape}, expected ({self.n_cars}, 3) throttle, brake, steer")
            inputs = controls[t]
        series = {}
        for k, v in (fleet_series or {}).items():
            if not isinstance(k, str) or not _SERIES_NAME.match(k):
                raise ValueError(f"fleet_series: name {k!r} must be letters, digits, '_', '-', '.' (parts joined by '/')")
            series[k] = float(v)
        self._time = float(fleet.time)
        self._step = int(fleet.steps if step is None else step)
        self._steps_are_physics &= self._step == fleet.steps
        # Per frame only copies of the fleet's own buffers (float32, what state() reads); everything
        # derived from them is computed per batch, vectorised over the frames, when it is written.
        body, wheel_o = fleet.body, fleet.wheel_o
        self._scene_buf.append(self._time, self._step, {
            "pose": body[:, L.POS:L.POS + 7].copy(),  # position, quaternion (x, y, z, w)
            "wheels": wheel_o[:, :, L.CENTER:L.CENTER + 3].copy(),
        })
        if t:
            row = {"body": body[t], "wheel": wheel_o[t], "inputs": inputs, "spin": fleet.wheel_s[t][:, :, L.SPIN]}
            if self._sim_track:
                rows = self._sim_rows
                row.update(sim_o=fleet.sim_o[rows], simw_o=fleet.simw_o[rows],
                           sim_ctrl=fleet.ctrl[[t[j] for j in self._sim_track]][:, [L.HANDBRAKE, L.GEAR]])
            self._tracked_buf.append(self._time, self._step, row)
        for k, v in series.items():
            self._fleet_buf.setdefault(k, _ColumnBuffer()).append(self._time, self._step, {"value": v})
        if not self._saved:
            self._fleet_names = list(series)
            self._save()
        self._frames += 1
        if len(self._scene_buf) >= self._scene_frames:
            self._flush_scene()
        batch = self._batch()
        if len(self._tracked_buf) >= batch or self._frames % batch == 0:
            self._flush_series()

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

    # -- finishing ----------------------------------------------------------------------------

    def _flush_scene(self) -> None:
        if not self._scene_buf:
            return
        indexes, cols = self._scene_buf.take()
        pose = cols["pose"]  # (frames, N, 7) float32
        frames, n = pose.shape[:2]
        # float32, as the state is: the offset's rounding (~1e-7 m) is far below the position's.
        centers = box_centers(pose[..., :3], pose[..., 3:], self._box_center32)
        send = self.stream.send_columns
        send(f"world/fleet{self._part}/bodies", indexes=indexes, columns=rr.Boxes3D.columns(
            centers=centers.reshape(-1, 3), quaternions=pose[..., 3:].reshape(-1, 4),
        ).partition(np.full(frames, n)))
        send(f"world/fleet{self._part}/wheels", indexes=indexes, columns=rr.Points3D.columns(
            positions=cols["wheels"].reshape(-1, 3)).partition(np.full(frames, 4 * n)))

    def _flush_series(self) -> None:
        send = self.stream.send_columns
        if self._tracked_buf:
            indexes, cols = self._tracked_buf.take()
            b = cols["body"].astype(np.float64)  # (frames, T, BODY)
            w = cols["wheel"].astype(np.float64)  # (frames, T, 4, WHEEL_O)
            frames = len(b)
            vec = lambda a, col: a[..., col:col + 3]  # noqa: E731
            values = {
                "speed": np.linalg.norm(vec(b, L.VEL), axis=-1),
                "inputs": cols["inputs"].astype(np.float64),
                "compression": w[..., L.COMPRESSION],
                "suspension_force": np.linalg.norm(vec(w, L.F_SUSPENSION), axis=-1),
                "lateral_force": np.linalg.norm(vec(w, L.F_LATERAL), axis=-1),
                "surface": w[..., L.SURFACE],
            }
            arrows = {"suspension": L.F_SUSPENSION, "lateral": L.F_LATERAL, "throttle": L.F_THROTTLE}
            for j, i in enumerate(self.track):
                i += self._first  # named by the car's index in the run
                send(f"world/tracked/car_{i}", indexes=indexes, columns=rr.Transform3D.columns(
                    translation=cols["body"][:, j, L.POS:L.POS + 3], quaternion=cols["body"][:, j, L.QUAT:L.QUAT + 4]))
                pos, q_body = b[:, j, None, L.POS:L.POS + 3], b[:, j, None, L.QUAT:L.QUAT + 4]
                local = quat.rotate(quat.conjugate(q_body), vec(w[:, j], L.CENTER) - pos)  # car frame
                wheel_q = quat.multiply(quat.about_axis(2, w[:, j, :, L.STEER_ANGLE]), quat.about_axis(1, cols["spin"][:, j]))
                for k, wheel in enumerate(WHEELS):
                    send(f"world/tracked/car_{i}/wheel_{wheel}", indexes=indexes, columns=rr.Transform3D.columns(
                        translation=local[:, k].astype(np.float32), quaternion=wheel_q[:, k].astype(np.float32)))
                origins = cols["wheel"][:, j, :, L.CENTER:L.CENTER + 3].reshape(-1, 3)
                for kind in FORCES:
                    vectors = (vec(w[:, j], arrows[kind]) * FORCE_SCALE).reshape(-1, 3).astype(np.float32)
                    send(f"world/forces/car_{i}/{kind}", indexes=indexes, columns=rr.Arrows3D.columns(
                        origins=origins, vectors=vectors).partition(np.full(frames, 4)))
                for key in SERIES:
                    send(f"telemetry/car_{i}/{key}", indexes=indexes,
                         columns=rr.Scalars.columns(scalars=values[key][:, j]))
            for r, j in enumerate(self._sim_track):
                base = f"telemetry/car_{self.track[j] + self._first}"
                so = cols["sim_o"][:, r].astype(np.float64)  # (frames, SIM_O)
                swo = cols["simw_o"][:, r].astype(np.float64)  # (frames, 4, SIMW_O)
                ctrl = cols["sim_ctrl"][:, r].astype(np.float64)  # (frames, 2) handbrake, gear request
                sim_values = {"engine_rpm": so[:, L.RPM], "clutch": so[:, L.CLUTCH], "handbrake": ctrl[:, 0],
                              "gear": np.stack([so[:, L.GEAR_O], ctrl[:, 1]], axis=1)}
                sim_values.update({name: swo[:, :, col] for name, col in SIM_WHEEL_SERIES.items()})
                for key in SIM_SERIES:
                    send(f"{base}/{key}", indexes=indexes, columns=rr.Scalars.columns(scalars=sim_values[key]))
        for name, buf in self._fleet_buf.items():
            if buf:
                indexes, cols = buf.take()
                send(f"fleet/{name}{self._part}", indexes=indexes, columns=rr.Scalars.columns(scalars=cols["value"]))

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

    def __enter__(self) -> "Recording":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _ColumnBuffer:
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
        indexes = [rr.TimeColumn("sim_time", duration=_ns(np.array(self.times))),
                   rr.TimeColumn("step", sequence=np.array(self.steps, np.int64))]
        cols = {k: np.array(v) for k, v in self.rows.items()}
        self.times, self.steps, self.rows = [], [], {}
        return indexes, cols


def _ns(seconds: Any) -> np.timedelta64 | np.ndarray:
    """Seconds as nanosecond durations, rounded (Rerun truncates float seconds: 1.025 → 1.024999999)."""
    return np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype("timedelta64[ns]")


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
