"""The static scene of a recording, logged once (for all times) when it is made: the world's axes
and car classes, the terrain mesh, the stage's road and markers, the fleet's boxes and wheels (their
sizes and colours; their poses are frames, ``columns``) and the tracked cars' wireframe box, tires,
force-arrow colours and time-series styles. The entity paths are documented in
``bitshox_ti.outputs.telemetry``."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import rerun as rr

from ..model.surfaces import COLOR
from ..model.terrain import Terrain
from .names import FORCES, INPUTS, SIM_WHEEL_SERIES, WHEELS

FORCE_COLORS = {"suspension": (60, 200, 80), "lateral": (230, 60, 50), "throttle": (60, 120, 240)}
MAX_MESH_VERTICES = 250_000  # terrain meshes over this are decimated by striding the grid
MAX_ROUTE_POINTS = 100_000  # resampled route points per strip, at most
ROUTE_LIFT = 0.05  # [m] route lines drawn this far above the terrain
TRACK_COLOR = (255, 220, 0)  # tracked cars' wireframe boxes
AXLE_FROM_Z = (-math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))  # −90° about X: a cylinder's Z axis onto Y
Log = Callable[..., None]  # a RecordingStream's log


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


def body_boxes(specs: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """Each car's body box in its car frame: (N, 3) float32 half sizes and (N, 3) [m] float64 centres
    (−com_offset, 0, body_height/2 − com_height), relative to the centre of mass."""
    half = np.array([(s.body_length / 2, s.body_width / 2, s.body_height / 2) for s in specs], np.float32)
    center = np.array([(-s.com_offset, 0.0, s.body_height / 2 - s.com_height) for s in specs])
    return half, center


def log_world(log: Log, terrain: Terrain, classes: Sequence[str], class_specs: Sequence[Any]) -> None:
    """``world``: Z-up axes and the annotation context (class id k: ``classes[k]``, in the colour of
    ``class_specs[k]``); ``world/terrain``: the terrain mesh."""
    log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    log("world", rr.AnnotationContext([
        rr.AnnotationInfo(id=k, label=name, color=_hex_rgb(class_specs[k].color))
        for k, name in enumerate(classes)]), static=True)
    log("world/terrain", terrain_mesh(terrain), static=True)


def log_stage(log: Log, name: str, g: dict[str, Any]) -> None:
    """``world/stage/…``: the road (``route_geometry``'s) and its start and finish markers."""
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


def log_fleet(log: Log, fleet_path: str, specs: Sequence[Any], class_ids: np.ndarray, half: np.ndarray,
              points: bool = False) -> None:
    """``<fleet_path>/bodies`` and ``/wheels``: what stays of every car's box (half sizes, colour,
    class, solid fill) and wheels (tire radii); a fleet recorded as points (``points``): its
    ``<fleet_path>/points`` instead (radius half the car's length, colour, class)."""
    colors = np.array([_hex_rgb(s.color) for s in specs], np.uint8)
    if points:
        log(f"{fleet_path}/points", rr.Points3D.from_fields(
            radii=half[:, 0].astype(np.float32), colors=colors, class_ids=class_ids), static=True)
        return
    radii = np.array([[s.tire_radius_front] * 2 + [s.tire_radius_rear] * 2 for s in specs], np.float32)
    log(f"{fleet_path}/bodies", rr.Boxes3D.from_fields(
        half_sizes=half, colors=colors, class_ids=class_ids,
        fill_mode=rr.components.FillMode.Solid), static=True)
    log(f"{fleet_path}/wheels", rr.Points3D.from_fields(
        radii=radii.reshape(-1), colors=np.array([25, 25, 25], np.uint8),
        class_ids=np.repeat(class_ids, 4)), static=True)


def log_tracked(log: Log, g: int, label: str, spec: Any, half: np.ndarray, center: np.ndarray, sim: bool) -> None:
    """A tracked car ``car_<g>``: its wireframe box (``half`` sizes, ``center`` in the car frame),
    tires, force arrows' colours and its time series' styles (``sim``: the sim model's too)."""
    log(f"world/tracked/car_{g}/box", rr.Boxes3D(
        half_sizes=[half], centers=[center.astype(np.float32)], colors=[TRACK_COLOR],
        radii=0.03, labels=[label], show_labels=True,
        fill_mode=rr.components.FillMode.MajorWireframe), static=True)
    for w, wheel in enumerate(WHEELS):
        axle = "front" if w < 2 else "rear"
        log(f"world/tracked/car_{g}/wheel_{wheel}/tire", rr.Cylinders3D(
            lengths=[spec.axle("tire_width", axle)], radii=[spec.axle("tire_radius", axle)],
            quaternions=[AXLE_FROM_Z], colors=[(30, 30, 30)], fill_mode=rr.components.FillMode.Solid),
            static=True)
    for kind in FORCES:
        log(f"world/forces/car_{g}/{kind}", rr.Arrows3D.from_fields(
            colors=np.array([FORCE_COLORS[kind]], np.uint8), radii=0.03), static=True)
    log_series_styles(log, f"telemetry/car_{g}", sim)


def log_series_styles(log: Log, base: str, sim: bool) -> None:
    """The names, colours and step drawing of a tracked car's series under ``base``."""
    step = rr.components.InterpolationMode.StepAfter
    log(f"{base}/speed", rr.SeriesLines(names="speed"), static=True)
    log(f"{base}/inputs", rr.SeriesLines(names=list(INPUTS), colors=[(60, 200, 80), (230, 60, 50), (60, 120, 240)]),
        static=True)
    for name in ("compression", "suspension_force", "lateral_force"):
        log(f"{base}/{name}", rr.SeriesLines(names=list(WHEELS)), static=True)
    log(f"{base}/surface", rr.SeriesLines(names=list(WHEELS), interpolation_mode=step), static=True)
    log(f"{base}/contact_force", rr.SeriesLines(names="contact force", colors=[(230, 120, 30)]), static=True)
    if sim:
        log(f"{base}/engine_rpm", rr.SeriesLines(names="rpm"), static=True)
        log(f"{base}/gear", rr.SeriesLines(names=["engaged", "requested"], interpolation_mode=step), static=True)
        log(f"{base}/clutch", rr.SeriesLines(names="clutch"), static=True)
        log(f"{base}/handbrake", rr.SeriesLines(names="handbrake", colors=[(230, 60, 50)]), static=True)
        for name in SIM_WHEEL_SERIES:
            log(f"{base}/{name}", rr.SeriesLines(names=list(WHEELS)), static=True)
