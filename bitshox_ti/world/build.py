"""Building a stage's terrain from its checked tables: the base terrain (flat, procedural or a
heightmap inside the stage's folder, plus the slope plane), the checks that the route, its jumps and
the ``[[paint]]`` shapes fit on it and that the road stays within the building limits, then the road
graded into the terrain, its jumps raised and its surfaces and the paint laid on the cells (steps 1
to 5 of "Terrain building" in ``bitshox_ti.world.stage``).
"""

from __future__ import annotations

import math
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from ..model.terrain import Terrain
from . import checks
from .route import CHUNK, SAMPLE_SPACING, Route, moving_average

CENTRELINE_SMOOTHING = 20.0  # [m] moving average of the graded road's height: keeps crests
EDGE_MARGIN = 20.0  # [m] the route's least distance from the terrain edge
NEAR_WINDOW = 10  # [samples] the same when building the road, whose hints are the nearest samples
MAX_ROAD_CELLS = 200_000_000  # grid-point visits building the road (~10 s here); see check_road_cells


def base_terrain(t: dict[str, Any], kind: str, folder: Path) -> Terrain:
    """The terrain before the road: the chosen kind, plus the slope plane, off-road surface."""
    if kind == "flat":
        base = Terrain.flat(t["size"], t["cell"], surface=t["surface"], height=t["height"])
    elif kind == "procedural":
        keys = ("hill_amplitude", "hill_wavelength", "bump_amplitude", "bump_wavelength")
        noise = {k: t[k] for k in keys if t[k] is not None}
        base = Terrain.procedural(t["size"], t["cell"], seed=t["seed"], surface=t["surface"], **noise)
    else:
        path = _inside(folder, t["file"])
        try:
            base = Terrain.from_image(path, t["cell"], t["height_scale"], surfaces=t["surface"])
        except ValueError as e:
            raise ValueError(f"file={t['file']!r}: {e}") from None
    if t["slope"] == (0.0, 0.0):
        return base
    nx, ny = base.shape
    plane = t["slope"][0] * base.cell * np.arange(nx)[:, None] + t["slope"][1] * base.cell * np.arange(ny)[None, :]
    return Terrain.from_heights(base.heights + plane, base.cell, base.origin, base.surfaces)


def _inside(folder: Path, name: str) -> Path:
    """`name` as a path inside `folder`; absolute paths and escapes (..) are errors."""
    if "\0" in name:
        raise ValueError(f"file={name!r}: not a valid file name (it contains a NUL character)")
    if PurePath(name).is_absolute() or Path(name).anchor:
        raise ValueError(f"file={name!r}: must be a path relative to the stage file's folder, not absolute")
    path = (folder / name).resolve()
    if not path.is_relative_to(folder.resolve()):
        raise ValueError(f"file={name!r}: must lie inside the stage file's folder {folder}")
    if not path.is_file():
        raise ValueError(f"file={name!r}: no such file in the stage file's folder {folder}")
    return path


def check_margin(route: Route, terrain: Terrain) -> None:
    """Refuse a route that comes closer than EDGE_MARGIN to the terrain's edge."""
    (x0, x1), (y0, y1) = terrain.extent
    x, y = route.points[:, 0], route.points[:, 1]
    margin = np.minimum.reduce([x - x0, x1 - x, y - y0, y1 - y])
    k = int(margin.argmin())
    if margin[k] < EDGE_MARGIN:
        raise ValueError(
            f"waypoints: the route comes {margin[k]:.1f} m from the terrain's edge at ({x[k]:.1f}, {y[k]:.1f}) "
            f"(s = {route.s[k]:.0f} m); it must stay >= {EDGE_MARGIN:g} m inside x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}]"
        )


def check_jumps(value: Any, length: float) -> list[list[float]]:
    """The [route] jumps rows [s, height, length], checked, each s on the route."""
    rows = checks.rows("jumps", value,
                       (("s", checks.number(ge=0)), ("height", checks.number()), ("length", checks.number(gt=0))))
    for k, (s, _, _) in enumerate(rows):
        if s > length:
            raise ValueError(f"jumps[{k}]={rows[k]!r}: s must be <= the route's length {length:.1f} m")
    return rows


def _window(reach: float, cell: float) -> int:
    """Half-width [cells] of the window of grid points _near_road looks at around each sample."""
    return int(math.ceil((reach + SAMPLE_SPACING + cell) / cell))


def check_road_cells(route: Route, terrain: Terrain, shoulder: float) -> None:
    """Refuse a road whose building would visit more than MAX_ROAD_CELLS grid points."""
    r = _window(route.width / 2 + shoulder, terrain.cell)
    cells = len(route.points) * (2 * r + 1) ** 2
    if cells > MAX_ROAD_CELLS:
        raise ValueError(
            f"road_width={route.width:g} m with shoulder={shoulder:g} m reaches {r} cells of {terrain.cell:g} m either "
            f"side of the route's {len(route.points)} samples: {cells} grid-point visits to build, at most "
            f"{MAX_ROAD_CELLS} allowed; use a narrower road or shoulder, or a coarser cell"
        )


def _near_road(route: Route, terrain: Terrain, reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, nearest route sample) of the grid points within ~reach of the route.

    Each route sample looks at the grid points in a window around it (broadcast over the window
    offsets, in batches of samples); each grid point keeps the nearest sample seen, a hint for
    Route.project_within. Padded by a sample spacing and a cell, so that no point within reach of the
    centreline polyline (or whose cell centre is) is missed."""
    cell, (ox, oy), (nx, ny) = terrain.cell, terrain.origin, terrain.shape
    radius = reach + SAMPLE_SPACING + cell
    r = _window(reach, cell)
    di, dj = (a.ravel() for a in np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij"))
    # Per grid point the least key: float32 distance² bits (ordered like the distances, as they
    # are >= 0) above the sample index, so one minimum finds the nearest sample.
    best = np.full(nx * ny, np.iinfo(np.uint64).max, dtype=np.uint64)
    batch = max(1, CHUNK // len(di))
    for k0 in range(0, len(route.points), batch):
        p = route.points[k0 : k0 + batch]
        i = np.rint((p[:, 0] - ox) / cell).astype(np.int64)[:, None] + di
        j = np.rint((p[:, 1] - oy) / cell).astype(np.int64)[:, None] + dj
        d2 = (ox + i * cell - p[:, :1]) ** 2 + (oy + j * cell - p[:, 1:]) ** 2
        ok = (i >= 0) & (i < nx) & (j >= 0) & (j < ny) & (d2 <= radius * radius)
        sample = np.broadcast_to(np.arange(k0, k0 + len(p), dtype=np.uint64)[:, None], ok.shape)[ok]
        key = (d2[ok].astype(np.float32).view(np.uint32).astype(np.uint64) << np.uint64(32)) | sample
        np.minimum.at(best, i[ok] * ny + j[ok], key)
    near = np.flatnonzero(best != np.iinfo(np.uint64).max)
    i, j = np.divmod(near, ny)
    return i, j, (best[near] & np.uint64(0xFFFFFFFF)).astype(np.int64)


def _paint_mask(paint: tuple[str, dict[str, Any]], x: np.ndarray, y: np.ndarray) -> np.ndarray:
    shape, p = paint
    dx, dy = x - p["center"][0], y - p["center"][1]
    if shape == "circle":
        r = np.hypot(dx, dy)
        return r <= p["radius"] if p["width"] is None else np.abs(r - p["radius"]) <= p["width"] / 2
    c, s = math.cos(math.radians(p["angle"])), math.sin(math.radians(p["angle"]))
    return (np.abs(c * dx + s * dy) <= p["size"][0] / 2) & (np.abs(-s * dx + c * dy) <= p["size"][1] / 2)


def check_paint_inside(paint: tuple[str, dict[str, Any]], terrain: Terrain) -> None:
    """Refuse a [[paint]] shape (shape, checked table) that does not lie wholly on the terrain."""
    shape, p = paint
    if shape == "circle":
        half = (p["radius"] + (p["width"] or 0.0) / 2,) * 2
    else:
        c, s = abs(math.cos(math.radians(p["angle"]))), abs(math.sin(math.radians(p["angle"])))
        sx, sy = p["size"]
        half = ((c * sx + s * sy) / 2, (s * sx + c * sy) / 2)
    (x0, x1), (y0, y1) = terrain.extent
    (cx, cy) = p["center"]
    if not (x0 <= cx - half[0] and cx + half[0] <= x1 and y0 <= cy - half[1] and cy + half[1] <= y1):
        raise ValueError(
            f"center={list(p['center'])!r}: the {shape} must lie on the terrain x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}]"
        )


def build_terrain(base: Terrain, route: Route, r: dict[str, Any], jumps: list, paints: list) -> Terrain:
    """The base terrain with the road graded, its jumps raised and its surfaces painted."""
    heights, surfaces = base.heights.copy(), base.surfaces.copy()
    grade_road(base, heights, surfaces, route, r, jumps)
    paint_surfaces(base, surfaces, paints)
    return Terrain.from_heights(heights, base.cell, base.origin, surfaces)


def grade_road(terrain: Terrain, heights: np.ndarray, surfaces: np.ndarray, route: Route, r: dict[str, Any],
               jumps: list) -> None:
    """Grade one road into ``heights`` (float32) and ``surfaces`` (int32), in place, the grid points
    near it only: graded towards its smoothed centreline over ``terrain`` (r["grade"]), fading out
    across the shoulder, its jumps raised, its cells given its surfaces. Each changed height is
    computed in float64 and rounded to float32 once."""
    half = route.width / 2
    reach = half + r["shoulder"]
    i, j, hint = _near_road(route, terrain, reach)
    gx, gy = terrain.origin[0] + i * terrain.cell, terrain.origin[1] + j * terrain.cell
    s, lateral, _ = route.project_within(gx, gy, hint, NEAR_WINDOW)
    distance = np.abs(lateral)
    # 1 on the road, fading linearly to 0 across the shoulder.
    weight = np.clip((reach - distance) / r["shoulder"], 0.0, 1.0) if r["shoulder"] > 0 else (distance <= half) * 1.0
    near = heights[i, j].astype(np.float64)
    if r["grade"]:
        centre = moving_average(terrain.height(route.points[:, 0], route.points[:, 1]), CENTRELINE_SMOOTHING,
                                route.length / len(route.points), route.closed)
        near += weight * (route.sample(centre, s) - near)
    for s_jump, height, length in jumps:
        ds = s - s_jump
        if route.closed:  # the shorter way round
            ds = (ds + route.length / 2) % route.length - route.length / 2
        near += weight * height * np.where(np.abs(ds) < length / 2, np.cos(np.pi * ds / length) ** 2, 0.0)
    with np.errstate(over="ignore"):  # beyond float32: Terrain.from_heights reports it, naming the cell
        heights[i, j] = near
    # Surfaces: by cell centre, each road cell taking the surface of its nearest route sample.
    cs, clat, _ = route.project_within(gx + terrain.cell / 2, gy + terrain.cell / 2, hint, NEAR_WINDOW)
    index, t = route.locate(cs)
    nearest = (index + (t >= 0.5)) % len(route.points)
    road = np.abs(clat) <= half
    surfaces[i[road], j[road]] = route.surface[nearest[road]]


def paint_surfaces(terrain: Terrain, surfaces: np.ndarray, paints: list) -> None:
    """The stage's painted areas into ``surfaces`` (int32, the terrain's grid), in place."""
    if paints:
        nx, ny = terrain.shape
        cx = terrain.origin[0] + (np.arange(nx)[:, None] + 0.5) * terrain.cell
        cy = terrain.origin[1] + (np.arange(ny)[None, :] + 0.5) * terrain.cell
        for paint in paints:
            surfaces[_paint_mask(paint, cx, cy)] = paint[1]["surface"]


def build_network_terrain(base: Terrain, network, paints: list) -> Terrain:
    """The base terrain with every road of a network graded and surfaced (``grade_road`` road by
    road), roads of higher priority first: a road built later is graded from the terrain the
    earlier ones left, so a side road meets the main road at the main road's height; the paint last.
    One pair of grids is graded in place (``Terrain.over`` lets each road read the heights so far)."""
    order = sorted(range(len(network.roads)), key=lambda i: -network.roads[i].priority)
    heights, surfaces = base.heights.copy(), base.surfaces.copy()
    for i in order:
        road = network.roads[i]
        so_far = Terrain.over(heights, surfaces, base.cell, base.origin)
        grade_road(so_far, heights, surfaces, road.route, {"grade": road.grade, "shoulder": road.shoulder}, [])
    paint_surfaces(base, surfaces, paints)
    return Terrain.from_heights(heights, base.cell, base.origin, surfaces)
