"""Rally stages: a terrain, a road over it, a spawn layout and a description, read from a TOML file.

A stage file is data only: nothing in it is evaluated. ``Stage.load(path)`` reads any stage file,
``Stage.load(name)`` a bundled one (``stages()`` lists them). A file a stage refers to (a heightmap)
is named relative to the stage file's folder and must lie inside it. Every error is a
``ValueError`` naming the file, the table and the key, e.g.
``stages/x.toml: [route] road_width=-3.0: must be > 0``; unknown keys are errors too (with the
closest allowed key suggested), so a typo is never silently ignored.

Schema (SI units; positions [x, y] in metres in the terrain's frame, grid point (0, 0) at the
origin)::

    name = "gravel_forest"        # required
    description = "..."           # optional
    [terrain]                     # required
    kind = "procedural"           # required: "flat" | "procedural" | "heightmap"
    cell = 1.0                    # required: grid spacing [m], at most MAX_CELL (1000 m)
    surface = "grass"             # required: the off-road surface (a Surface name)
    slope = [0.0, 0.0]            # optional: a plane dz/dx, dz/dy added to the heights (climbs)
    size = [1200.0, 900.0]        # flat, procedural: required [m]
    height = 0.0                  # flat: optional [m]
    seed = 11                     # procedural: required; hill_amplitude, hill_wavelength,
                                  #   bump_amplitude, bump_wavelength optional (Terrain.procedural)
    file = "snow_pass.png"        # heightmap: required, 8/16-bit greyscale PNG (Terrain.from_image)
    height_scale = 120.0          # heightmap: required, height [m] at full scale
    [route]                       # required
    waypoints = [[x, y], ...]     # required [m]: >= 2 (open) or >= 3 (closed), >= 1 m apart
    road_width = 8.0              # required [m], at most MAX_ROAD_WIDTH (100 m)
    surface = "gravel"            # required: the road surface
    closed = false                # optional: a circuit; its last waypoint joins the first
    grade = true                  # optional: flatten the road's cross-section (a graded road)
    shoulder = 4.0                # optional [m]: where a graded road fades into the terrain (<= 100 m)
    speed_limits = [[s_from, s_to, limit], ...]   # optional [m, m, m/s]; overlaps: the lowest
    patches = [[s_from, s_to, "tarmac"], ...]     # optional road-surface patches, later ones win
    jumps = [[s, height, length], ...]            # optional [m]: a cos² bump (crest) in the road
    [[paint]]                     # optional, any number: shapes painted after the road, in order
    shape = "circle"              # center, radius, surface; optional width: a ring (else a disc)
    shape = "rect"                # center, size = [sx, sy], surface; optional angle [deg] (ccw)
    [spawn]                       # required
    layout = "grid"               # required: "grid" | "queue" | "spread"
    spacing = 9.0                 # optional [m]: between grid rows / queued cars
    lanes = 2                     # optional, grid and spread only; each lane >= 2.5 m wide

A road network replaces ``[route]`` by ``[[roads]]``, ``[[junctions]]`` and ``[[routes]]`` (their keys:
``bitshox_ti.world.network``'s ROAD, JUNCTION and ROUTE schemas, documented in docs/stages.md);
``[spawn]`` is then optional (layout "spread" only, its spacing). ``Stage.route`` is the first
route's path; ``Stage.network``, ``Stage.paths`` and ``Stage.carriageways`` hold them all (a one-road
stage is a network of one road). Every road is checked against the edge and the building limits and
graded, higher priority first; a spread start fills slots along the lanes (world/placement.py).

Route: the waypoints are joined by a centripetal Catmull-Rom spline (through every waypoint, no
cusps or self-intersections within a segment; open ends extended by mirrored waypoints) and
resampled every ~2 m. ``s`` is the arc length along the polyline of those samples from the first
waypoint; a closed route does not repeat its first sample and its length includes the closing
segment. Positive lateral offsets and curvatures are to the left of the direction of travel.

Start and finish (``Stage.start_s(n)``, ``Stage.finish_s``):

* closed route: the start/finish line is at s = 0; the field lines up behind it (wrapping to the
  end of the lap) and a lap is complete each time a car crosses s = 0 going forward;
* open route: the field stands on the road's first stretch and the start line is at
  s = rows·spacing + 10 m, just ahead of the front row; the finish is a flying finish 100 m (or
  15% of a shorter road) before the road's end, leaving room to stop;
* ``spread`` (traffic rather than a race): start_s = 0, cars evenly along the whole route.

Layouts: ``grid`` is a staggered grid, car k in row k // lanes and lane k % lanes (lane 0 on the
left, in front), at s = start − spacing·(row + (lane + 0.5)/lanes) in the middle of its lane;
``queue`` is single file on the centreline, s = start − spacing·(k + 0.5); ``spread`` puts car k
at an even share of the route (closed: from s = 0; open: between 10 m from either end), lanes
taken in turn. Every car faces along the route and gets a small seeded jitter. A grid or queue
holds at most ``start_slots`` cars (a quarter of the route's length); a larger field starts in
waves on the same slots (``Stage.waves``): the run releases each waiting car once the car before
it on its slot has crossed the start line, as cars leave the start of a real rally stage.

Terrain building (NumPy, vectorised, deterministic):

1. The base terrain: ``Terrain.flat``, ``Terrain.procedural`` or ``Terrain.from_image``, plus the
   ``slope`` plane; the off-road surface everywhere.
2. The grid points near the road: for each route sample, the grid points in a small window
   around it (broadcast over window offsets), each keeping its nearest sample as a hint for an
   exact ``Route.project_within`` (O(road area · window), never O(grid · route)).
3. Grading (``grade = true``): the centreline height is the base height along the route smoothed
   by a ~20 m moving average along s (crests stay, small bumps go); points within road_width/2
   take it, and across the shoulder the blend fades linearly to the base height.
4. Jumps: height·cos²(π·(s − s_jump)/length) within length/2 of s_jump, faded across the shoulder
   like the grading.
5. Surfaces, per cell (a cell takes the surface of its lower-left grid point, so the test uses
   the cell centre): the road surface (with its patches) within road_width/2 of the centreline,
   then the ``[[paint]]`` shapes.

The route must keep >= 20 m from the terrain's edge. Limits, so that no file can make loading run
out of memory or take hours: the waypoints' polyline is at most ``MAX_ROUTE_LENGTH`` (200 km) long;
the road and its shoulders cover at most ``MAX_ROAD_CELLS`` grid-point visits while being built
(route samples × the window of cells around each, ~(2·(road_width/2 + shoulder)/cell)²), which a
road of normal width on any terrain up to the largest grid stays far below.

The code: this module holds ``Stage`` (loading, start, finish, waves and spawning) and the stage
file's schema; the route geometry (``Route``, ``RouteTracker``, ``MAX_ROUTE_LENGTH``) is in
``bitshox_ti.world.route``, the terrain building (``MAX_ROAD_CELLS``) in ``bitshox_ti.world.build``
and the value checkers in ``bitshox_ti.world.checks``.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..base.files import read_toml
from ..model.terrain import Terrain
from .build import (
    base_terrain,
    build_network_terrain,
    build_terrain,
    check_jumps,
    check_margin,
    check_paint_inside,
    check_road_cells,
)
from .checks import REQUIRED, Schema, as_is, boolean, integer, number, pair, read, read_kind, show, surface, text, where
from .network import Network
from .paths import FINISH_RUNOFF, Carriageways, Paths
from .placement import assign_routes, driven_lane_length, slot_count, slots
from .route import Route

START_FIELD_SHARE = 0.25  # the start field takes at most this share of the route
START_MARGIN = 10.0  # [m] road kept behind the back of the field / at the ends for traffic
MIN_LANE_WIDTH = 2.5  # [m] a car (~1.8 m wide) with room on both sides
SPAWN_JITTER = (0.25, 0.1)  # [m] along, across the road: small next to any spacing or lane
MAX_ROAD_WIDTH = 100.0  # [m] road_width
MAX_CELL = 1000.0  # [m] terrain cell: keeps every coordinate and distance² far inside float range
MAX_SHOULDER = 100.0  # [m] shoulder


# --- the stage file's tables ------------------------------------------------------------------

_TOP: Schema = {
    "name": (text, REQUIRED),
    "description": (text, ""),
    "terrain": (as_is, REQUIRED),
    "route": (as_is, None),
    "roads": (as_is, None),
    "junctions": (as_is, []),
    "routes": (as_is, []),
    "paint": (as_is, []),
    "spawn": (as_is, None),
}
_TERRAIN_COMMON: Schema = {
    "kind": (as_is, REQUIRED),
    "cell": (number(gt=0, le=MAX_CELL), REQUIRED),
    "surface": (surface, REQUIRED),
    "slope": (pair(), (0.0, 0.0)),
}
_TERRAIN: dict[str, Schema] = {
    "flat": _TERRAIN_COMMON | {"size": (pair(gt=0), REQUIRED), "height": (number(), 0.0)},
    # None: leave the parameter to Terrain.procedural's default.
    "procedural": _TERRAIN_COMMON | {
        "size": (pair(gt=0), REQUIRED),
        "seed": (integer(ge=0), REQUIRED),
        "hill_amplitude": (number(ge=0), None),
        "hill_wavelength": (number(gt=0), None),
        "bump_amplitude": (number(ge=0), None),
        "bump_wavelength": (number(gt=0), None),
    },
    "heightmap": _TERRAIN_COMMON | {"file": (text, REQUIRED), "height_scale": (number(gt=0), REQUIRED)},
}
_ROUTE: Schema = {
    "waypoints": (as_is, REQUIRED),
    "road_width": (number(gt=0, le=MAX_ROAD_WIDTH), REQUIRED),
    "surface": (surface, REQUIRED),
    "closed": (boolean, False),
    "grade": (boolean, True),
    "shoulder": (number(ge=0, le=MAX_SHOULDER), 4.0),
    "speed_limits": (as_is, []),
    "patches": (as_is, []),
    "jumps": (as_is, []),
}
_PAINT_COMMON: Schema = {"shape": (as_is, REQUIRED), "center": (pair(), REQUIRED), "surface": (surface, REQUIRED)}
_PAINT: dict[str, Schema] = {
    "circle": _PAINT_COMMON | {"radius": (number(gt=0), REQUIRED), "width": (number(gt=0), None)},
    "rect": _PAINT_COMMON | {"size": (pair(gt=0), REQUIRED), "angle": (number(), 0.0)},
}
_SPAWN_QUEUE: Schema = {"layout": (as_is, REQUIRED), "spacing": (number(gt=0), 9.0)}
_SPAWN: dict[str, Schema] = {
    "grid": _SPAWN_QUEUE | {"lanes": (integer(ge=1), 2)},
    "queue": _SPAWN_QUEUE,
    "spread": _SPAWN_QUEUE | {"lanes": (integer(ge=1), 2)},
}


# --- stages ------------------------------------------------------------------------------------


def _stage_folder() -> Path:
    """The bundled stages: bitshox_ti/stages when installed, else the repository's stages/."""
    package = Path(__file__).parent.parent
    installed = package / "stages"
    return installed if installed.is_dir() else package.parent / "stages"


def stages() -> list[str]:
    """Names of the bundled stages, sorted."""
    return sorted(p.stem for p in _stage_folder().glob("*.toml"))


def _paints(value: Any, base: Terrain, path: Path) -> list:
    """The [[paint]] shapes, checked, each on the terrain."""
    with where(path, "[[paint]] "):
        if not isinstance(value, list):
            raise ValueError(f"must be an array of tables [[paint]], got {value!r}")
    paints = []
    for k, table in enumerate(value):
        with where(path, f"[[paint]] #{k + 1} "):
            paints.append(read_kind(table, "shape", _PAINT))
            check_paint_inside(paints[-1], base)
    return paints


@dataclasses.dataclass(frozen=True, eq=False)
class Stage:
    """A loaded stage (see the module docstring): the built terrain, the route and the spawn."""

    name: str
    description: str
    path: Path
    terrain: Terrain
    route: Route
    spawn_layout: str  # "grid" | "queue" | "spread"
    spawn_spacing: float  # [m]
    spawn_lanes: int  # 1 for "queue"
    spawn_density: float | None = None  # [cars/km/lane] a spread start's density (None: even over the road)
    network: Network | None = None  # the roads, junctions and routes (None: the route as a one-road network)
    spawn_routes: tuple[int, ...] | None = None  # each car's route (indices into network.routes; None: drawn)

    def __post_init__(self) -> None:
        if self.network is None:
            object.__setattr__(self, "network", Network.single(self.route, self.spawn_lanes))

    @functools.cached_property
    def paths(self) -> Paths:
        """The paths of the network's routes, for per-car lookups (``bitshox_ti.world.paths``)."""
        return Paths([r.path for r in self.network.routes])

    @functools.cached_property
    def carriageways(self) -> Carriageways:
        """Which carriageway of which road each route's path is on (``bitshox_ti.world.paths``)."""
        return Carriageways(self.network, self.paths)

    @classmethod
    def load(cls, path_or_name: str | Path) -> "Stage":
        """A stage from a TOML file, or a bundled stage by name (see ``stages()``): a str with
        neither folder nor suffix is a name, anything else a path."""
        path = Path(path_or_name)
        if isinstance(path_or_name, str) and path.suffix == "" and len(path.parts) == 1:
            names = stages()
            if path_or_name not in names:
                close = difflib.get_close_matches(path_or_name, names, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ValueError(f"stage={path_or_name!r}: no bundled stage of that name{hint}; bundled: {', '.join(names)}")
            path = _stage_folder() / f"{path_or_name}.toml"
        return cls._from_dict(read_toml(path, "stage file"), path)

    @classmethod
    def _from_dict(cls, data: dict[str, Any], path: Path) -> "Stage":
        with where(path, ""):
            top = read(data, _TOP)
            if (top["route"] is None) == (top["roads"] is None):
                raise ValueError("give [route] (a stage of one road) or [[roads]] (a road network), "
                                 + ("not both" if top["route"] is not None else "one of them"))
        with where(path, "[terrain] "):
            kind, t = read_kind(top["terrain"], "kind", _TERRAIN)
            base = base_terrain(t, kind, path.parent)
        paints = _paints(top["paint"], base, path)
        if top["roads"] is not None:
            return cls._network_stage(top, base, paints, path)
        with where(path, "[route] "):
            r = read(top["route"], _ROUTE)
            route = Route.from_waypoints(r["waypoints"], width=r["road_width"], closed=r["closed"], surface=r["surface"],
                                         speed_limits=r["speed_limits"], patches=r["patches"])
            check_margin(route, base)
            jumps = check_jumps(r["jumps"], route.length)
        with where(path, "[spawn] "):
            if top["spawn"] is None:
                raise ValueError("missing required table [spawn]")
            layout, sp = read_kind(top["spawn"], "layout", _SPAWN)
            lanes = sp.get("lanes", 1)
            if lanes > route.width / MIN_LANE_WIDTH:  # (int vs float: exact, even for a huge lanes)
                wide = f"{route.width / lanes:.2f} m" if lanes < 2**53 else "next to nothing"
                raise ValueError(f"lanes={show(lanes)}: road_width={route.width:g} m gives lanes {wide} "
                                 f"wide; each must be >= {MIN_LANE_WIDTH:g} m")
        with where(path, "[route] "):
            check_road_cells(route, base, r["shoulder"])
            try:
                terrain = build_terrain(base, route, r, jumps, paints)
            except ValueError as e:  # e.g. jumps raising heights beyond float32
                raise ValueError(f"the graded road and its jumps give an invalid terrain: {e}") from None
        return cls(top["name"], top["description"], path, terrain, route, layout, sp["spacing"], lanes)

    @classmethod
    def _network_stage(cls, top: dict[str, Any], base: Terrain, paints: list, path: Path) -> "Stage":
        """A stage of [[roads]], [[junctions]] and [[routes]]: every road checked and graded, a spread start."""
        with where(path, ""):
            network = Network.from_tables(top["roads"], top["junctions"], top["routes"])
        for road in network.roads:
            with where(path, f"[[roads]] {road.name!r} "):
                check_margin(road.route, base)
                check_road_cells(road.route, base, road.shoulder)
        with where(path, "[spawn] "):
            _, sp = read_kind(top["spawn"] or {"layout": "spread"}, "layout", {"spread": _SPAWN_QUEUE})
        with where(path, "[[roads]] "):
            try:
                terrain = build_network_terrain(base, network, paints)
            except ValueError as e:
                raise ValueError(f"the graded roads give an invalid terrain: {e}") from None
        return cls(top["name"], top["description"], path, terrain, network.routes[0].path, "spread", sp["spacing"], 1,
                   network=network)

    # --- start, finish and spawning ---

    def with_start(self, start: str | None = None, density: float | None = None) -> "Stage":
        """This stage with another start (``bitshox run --start grid|spread --density D``): ``grid``
        is the stage's grid or queue (a grid of its [spawn] lanes if its layout is spread);
        ``spread`` the whole field along the road's lanes, evenly or, with ``density``
        [cars/km/lane], that far apart (the field then takes as much road as it needs)."""
        if start not in (None, "grid", "spread"):
            raise ValueError(f"start={start!r}: must be 'grid' or 'spread'")
        if start == "grid" and self.is_network:
            raise ValueError(f"start='grid': stage {self.name} is a road network; its field starts spread "
                             f"along its lanes (start='spread')")
        if density is not None:
            if start == "grid" or (start is None and self.spawn_layout != "spread"):
                raise ValueError(f"density={density:g}: only for a spread start (start='spread')")
            if isinstance(density, bool) or not (isinstance(density, (int, float)) and math.isfinite(density)
                                                 and density > 0):
                raise ValueError(f"density={density!r}: must be a positive number of cars per km per lane")
        layout = self.spawn_layout
        if start == "spread":
            layout = "spread"
        elif start == "grid" and layout == "spread":
            layout = "grid"
        return dataclasses.replace(self, spawn_layout=layout, spawn_density=None if density is None else float(density))

    def with_routes(self, routes) -> "Stage":
        """This road network with each car's route given (``run(..., routes=[...])``): one per car
        of the field, each a route's name (its [[routes]] name) or index. A spread start puts each
        car on a slot its route drives (``placement.assign_routes``). ValueError naming the first
        route that is not the stage's."""
        if not self.is_network:
            raise ValueError(f"routes: stage {self.name} is one road; routes are for road networks ([[roads]])")
        names = [r.name for r in self.network.routes]
        index = {name: i for i, name in enumerate(names)}
        out = []
        for k, r in enumerate(routes):
            if isinstance(r, str) and r in index:
                out.append(index[r])
            elif isinstance(r, (int, np.integer)) and not isinstance(r, bool) and 0 <= r < len(names):
                out.append(int(r))
            else:
                close = difflib.get_close_matches(str(r), names, n=3)
                hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
                raise ValueError(f"routes[{k}]={r!r}: stage {self.name} has no such route (a [[routes]] name or an "
                                 f"index 0..{len(names) - 1}){hint}")
        return dataclasses.replace(self, spawn_routes=tuple(out))

    def start_s(self, n: int) -> float:
        """[m] arc length of the start line for a field of n cars (see the module docstring)."""
        if self.spawn_layout == "spread" or self.route.closed:
            return 0.0
        return self._rows(min(n, self.start_slots)) * self.spawn_spacing + START_MARGIN

    def check_room(self, specs) -> None:
        """Refuse, with a one-line ValueError naming the stage, the spacing and the car, a start
        layout whose slots would overlap these cars' boxes (with the spawn jitter): cars in one lane
        ``spacing`` apart need it longer than the longest box; cars in neighbouring lanes, if the
        lanes are narrower than the widest box, need their stagger (spacing / lanes) longer too."""
        longest = max(specs, key=lambda s: s.body_length)
        widest = max(specs, key=lambda s: s.body_width)
        room = self.spawn_spacing - 2 * SPAWN_JITTER[0]
        if room < longest.body_length:
            raise ValueError(f"stage {self.name}: [spawn] spacing={self.spawn_spacing:g} m leaves {room:.2f} m "
                             f"between cars in a lane, less than car {longest.name!r} is long "
                             f"({longest.body_length:g} m); give spacing >= {longest.body_length + 2 * SPAWN_JITTER[0]:g}")
        lane = self.route.width / self.spawn_lanes - 2 * SPAWN_JITTER[1]
        stagger = self.spawn_spacing / self.spawn_lanes - 2 * SPAWN_JITTER[0]
        if self.spawn_lanes > 1 and lane < widest.body_width and stagger < longest.body_length:
            raise ValueError(f"stage {self.name}: [spawn] lanes={self.spawn_lanes} are {lane:.2f} m wide, narrower "
                             f"than car {widest.name!r} ({widest.body_width:g} m), and spacing={self.spawn_spacing:g} m "
                             f"staggers them by {stagger:.2f} m only; give fewer lanes or spacing >= "
                             f"{self.spawn_lanes * (longest.body_length + 2 * SPAWN_JITTER[0]):g}")

    @property
    def start_slots(self) -> int:
        """How many cars the start field holds at once (grid and queue layouts): as many rows as
        fit in a quarter of the route (at least one). Larger fields start in waves (``waves``)."""
        # Capped (far above any fleet) so that a tiny spacing cannot make the count inf.
        rows = max(1, int(min(START_FIELD_SHARE * self.route.length // self.spawn_spacing, 2**40)))
        return rows * self.spawn_lanes

    def waves(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(slot (n,), wave (n,)): car k stands on start slot k mod start_slots, in wave
        k // start_slots. Wave 0 starts at once; a later car waits, parked on its slot, until the
        car before it on that slot has crossed the start line (see ``bitshox_ti.runs.run``). The
        ``spread`` layout has one wave."""
        k = np.arange(n)
        if self.spawn_layout == "spread":
            return k, np.zeros(n, int)
        return k % self.start_slots, k // self.start_slots

    @property
    def finish_s(self) -> float:
        """[m] arc length of the finish line: on open routes a flying finish ``finish_runoff``
        before the road's end, leaving room to stop; on closed routes the start line again after
        each lap (s = length ≡ 0)."""
        if self.route.closed:
            return self.route.length
        return self.route.length - self.finish_runoff

    @property
    def finish_runoff(self) -> float:
        """[m] road past the finish of an open route: 100 m, or 15% of a shorter road."""
        return 0.0 if self.route.closed else min(FINISH_RUNOFF, 0.15 * self.route.length)

    def _rows(self, n: int) -> int:
        return -(-n // self.spawn_lanes)

    def spawn(self, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, yaw) (n,) of n cars per the layout (see the module docstring), on the road and
        facing along it. Deterministic: the jitter of car k depends only on (seed, k)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n={n!r}: must be an integer >= 0")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
            raise ValueError(f"seed={seed!r}: must be an integer >= 0 and < 2**64")
        k = np.arange(n)
        lane = k % self.spawn_lanes
        # Philox is counter-based: car k always gets draws 2k, 2k + 1 of the seed's stream.
        jitter = np.random.Generator(np.random.Philox(key=int(seed))).uniform(-1.0, 1.0, size=(n, 2))
        if self.is_network:
            route, s, lateral = self.network_start(n, seed)
            points, yaw, _ = self.paths.at(route, s + SPAWN_JITTER[0] * jitter[:, 0])
        else:
            if self.spawn_layout == "spread":
                s = self.spread_s(n)
            else:  # later waves stand on the slots of the first (waves())
                slot = self.waves(n)[0]
                s = self._field(min(n, self.start_slots), lane[: self.start_slots])[slot]
            lateral = self.route.width * (0.5 - (lane + 0.5) / self.spawn_lanes)  # lane 0 on the left
            points, yaw, _ = self.route.at(s + SPAWN_JITTER[0] * jitter[:, 0])
        lateral = lateral + SPAWN_JITTER[1] * jitter[:, 1]
        return points[:, 0] - np.sin(yaw) * lateral, points[:, 1] + np.cos(yaw) * lateral, yaw

    @property
    def is_network(self) -> bool:
        """Whether the stage is a road network ([[roads]]) rather than one road ([route])."""
        return not self.network.one_road

    def start_plan(self, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(route (n,), s (n,) [m]) each car's route and its position along it at a spread start
        (before the jitter); every car on the one route of a one-road stage."""
        if self.is_network:
            route, s, _ = self.network_start(n, seed)
            return route, s
        return np.zeros(n, np.int64), self.spread_s(n)

    def network_start(self, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(route, s, lateral) (n,) of a network's spread start: its slots (world/placement.py) at
        ``lane_spacing(n)``, a field at a density filling them in order (each road from its start),
        an even field spread over all of them; with routes given (``with_routes``), each car on a
        slot of its own route."""
        cache = self.__dict__.setdefault("_starts", {})
        if (n, seed) not in cache and self.spawn_routes is not None:
            if len(self.spawn_routes) != n:
                raise ValueError(f"routes: {len(self.spawn_routes)} given for a field of {n} cars (one per car)")
            cache[(n, seed)] = self._routes_start(n, seed)
        if (n, seed) not in cache:
            spacing = self.lane_spacing(n)
            sl = slots(self.network, spacing, seed)
            pick = np.arange(n) if self.spawn_density is not None else (np.arange(n) * len(sl.route)) // max(n, 1)
            cache[(n, seed)] = (sl.route[pick], sl.s[pick], sl.lateral[pick])
        return cache[(n, seed)]

    def _routes_start(self, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """network_start with each car's route given: the field's spacing, or, without a density,
        closer (down to [spawn] spacing) until every route's lanes hold its cars."""
        names = [r.name for r in self.network.routes]
        wanted = np.asarray(self.spawn_routes, np.int64)
        spacing = self.lane_spacing(n)
        while True:
            try:
                return assign_routes(slots(self.network, spacing, seed, every_route=True), wanted, names, spacing)
            except ValueError:
                if self.spawn_density is not None or spacing <= self.spawn_spacing:
                    raise
                spacing = max(0.9 * spacing, self.spawn_spacing)

    def _field(self, n: int, lane: np.ndarray) -> np.ndarray:
        """Arc lengths of a grid or queue of n cars behind the start line."""
        spacing = self.spawn_spacing
        row = np.arange(n) // self.spawn_lanes
        return self.start_s(n) - spacing * (row + (lane + 0.5) / self.spawn_lanes)

    def lane_spacing(self, n: int) -> float:
        """[m] a spread start's distance between consecutive cars in one lane, for n cars: the
        road shared evenly, or 1000 / density (``spawn_density``). ValueError, naming the stage,
        the density and what the road holds, if the field does not fit or is denser than the
        stage's [spawn] spacing allows."""
        if self.is_network:
            return self._network_spacing(n)
        closed, length, lanes = self.route.closed, self.route.length, self.spawn_lanes
        usable = length if closed else length - 2 * START_MARGIN
        densest = 1000.0 / self.spawn_spacing  # [cars/km/lane]
        holds = int(usable // self.spawn_spacing) * lanes
        road = f"{usable:.0f} m of road × {lanes} lane{'s' if lanes > 1 else ''}"
        if self.spawn_density is None:
            spacing = lanes * usable / max(n, 1)
            if spacing < self.spawn_spacing:
                raise ValueError(f"stage {self.name}: {n} cars spread over {road} are {spacing:.2f} m apart in a lane; "
                                 f"[spawn] spacing={self.spawn_spacing:g} m allows at most {holds} cars "
                                 f"({densest:.0f} cars/km/lane)")
            return spacing
        self._check_density(densest)
        spacing = 1000.0 / self.spawn_density
        capacity = int(usable // spacing) * lanes
        if n > capacity:
            raise ValueError(f"stage {self.name}: {n} cars do not fit at density={self.spawn_density:g} cars/km/lane: "
                             f"{road} holds {capacity} at that density (at most {holds} at {densest:.0f})")
        return spacing

    def _check_density(self, densest: float) -> None:
        if self.spawn_density is not None and self.spawn_density > densest:
            raise ValueError(f"density={self.spawn_density:g}: stage {self.name}'s [spawn] spacing="
                             f"{self.spawn_spacing:g} m allows at most {densest:.0f} cars/km/lane")

    def _network_spacing(self, n: int) -> float:
        """lane_spacing of a network: its slots (world/placement.py) counted at a spacing."""
        densest = 1000.0 / self.spawn_spacing
        lane_km = driven_lane_length(self.network) / 1000.0
        holds = slot_count(self.network, self.spawn_spacing)
        where = f"its {lane_km:.1f} lane-km that routes drive"
        if self.spawn_density is not None:
            self._check_density(densest)
            spacing = 1000.0 / self.spawn_density
            capacity = slot_count(self.network, spacing)
            if n > capacity:
                raise ValueError(f"stage {self.name}: {n} cars do not fit at density={self.spawn_density:g} "
                                 f"cars/km/lane: {where} hold {capacity} at that density (at most {holds} at "
                                 f"{densest:.0f})")
            return spacing
        if n > holds:
            raise ValueError(f"stage {self.name}: {n} cars do not fit: {where} hold at most {holds} "
                             f"([spawn] spacing={self.spawn_spacing:g} m, {densest:.0f} cars/km/lane)")
        spacing = max(lane_km * 1000.0 / max(n, 1), self.spawn_spacing)
        while slot_count(self.network, spacing) < n:  # junctions and ends take some room
            spacing = max(0.97 * spacing, self.spawn_spacing)
        return spacing

    def spread_s(self, n: int) -> np.ndarray:
        """(n,) [m] arc lengths of a spread start (before the jitter): car k in lane k mod lanes, one
        car every lane_spacing / lanes along the road (the lanes staggered), from s = 0 on a closed
        road, from START_MARGIN on an open one; evenly spread, the field fills the road."""
        gap = self.lane_spacing(n) / self.spawn_lanes
        k = np.arange(n)
        return k * gap if self.route.closed else START_MARGIN + (k + 0.5) * gap
