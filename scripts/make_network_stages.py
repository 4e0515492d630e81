"""Write the bundled road-network stages (stages/motorway.toml, stages/hill_town.toml) from their
design here: the roads' waypoints, the junctions where they meet (computed on the roads' splines, so
every junction lies on its roads) and the routes. Deterministic: the files in the repository are
this script's output.

    python scripts/make_network_stages.py [--out stages]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bitshox_ti.world.route import Route


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.2f}".rstrip("0").rstrip(".") if abs(v - round(v)) > 1e-9 else f"{v:.1f}"
    return str(v)


def table(name: str, rows: list[dict]) -> str:
    return "".join(f"\n[[{name}]]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in row.items()) for row in rows)


def point_on(waypoints, width, x=None, y=None, offset=0.0) -> list[float]:
    """The point of a road's centreline (its spline) at coordinate x (or y), moved ``offset`` metres
    to its right: where a ramp or a side road meets it."""
    route = Route.from_waypoints(waypoints, width=width)
    k = np.argmin(np.abs(route.points[:, 0] - x) if x is not None else np.abs(route.points[:, 1] - y))
    h = route.heading[k]
    p = route.points[k] + offset * np.array([np.sin(h), -np.cos(h)])
    return [round(float(p[0]), 2), round(float(p[1]), 2)]


def motorway() -> str:
    """Five kilometres of three-lane motorway each way (two one-way carriageways 30 m apart) over
    gentle hills, an on-ramp merging into the eastbound carriageway at x = 2 km and an off-ramp
    leaving it at x = 3.6 km: between them the merge's extra traffic is a bottleneck."""
    east = [[150.0, 700.0], [1200.0, 712.0], [2400.0, 698.0], [3600.0, 690.0], [4800.0, 704.0], [5850.0, 700.0]]
    west = [[x, y + 30.0] for x, y in reversed(east)]
    width = 11.0  # three 3.67 m lanes
    # The ramps run beside the carriageway (their centre 9.5 m from its centre: clear of its right
    # lane) and meet it just beyond its edge: 6.3 m from its centre, within its half width + 1 m.
    merge = point_on(east, width, x=2000.0, offset=width / 2 + 0.8)
    diverge = point_on(east, width, x=3600.0, offset=width / 2 + 0.8)
    on_ramp = [[1300.0, 520.0], [1650.0, 630.0], point_on(east, width, x=1850.0, offset=9.5),
               point_on(east, width, x=1930.0, offset=9.5), merge]
    off_ramp = [diverge, point_on(east, width, x=3670.0, offset=9.5), point_on(east, width, x=3750.0, offset=9.5),
                [3950.0, 630.0], [4300.0, 520.0]]
    roads = [
        {"name": "east", "waypoints": east, "road_width": width, "lanes": 3, "one_way": True, "speed_limit": 33.3,
         "priority": 2},
        {"name": "west", "waypoints": west, "road_width": width, "lanes": 3, "one_way": True, "speed_limit": 33.3,
         "priority": 2},
        {"name": "on_ramp", "waypoints": on_ramp, "road_width": 5.0, "lanes": 1, "one_way": True, "speed_limit": 22.0},
        {"name": "off_ramp", "waypoints": off_ramp, "road_width": 5.0, "lanes": 1, "one_way": True,
         "speed_limit": 22.0},
    ]
    junctions = [{"name": "merge", "at": merge, "roads": ["east", "on_ramp"], "control": "merge"},
                 {"name": "diverge", "at": diverge, "roads": ["east", "off_ramp"]}]
    routes = [{"name": "east", "roads": ["east"], "weight": 3.0}, {"name": "west", "roads": ["west"], "weight": 3.0},
              {"name": "on_east", "roads": ["on_ramp", "east"], "weight": 1.0},
              {"name": "east_off", "roads": ["east", "off_ramp"], "weight": 1.0},
              {"name": "on_off", "roads": ["on_ramp", "east", "off_ramp"], "weight": 0.5}]
    head = '''# Bit Shox stage: a motorway (issue #19), written by scripts/make_network_stages.py.
name = "motorway"
description = """Five kilometres of three-lane motorway each way over gentle grassy hills, 120 km/h: an \\
on-ramp merges into the eastbound carriageway at 2 km and an off-ramp leaves it at 3.6 km (the merge \\
and the weave between them: the bottleneck). Cars start spread along every lane, on five routes."""

[terrain]
kind = "procedural"
size = [6000.0, 1300.0]
cell = 2.0
surface = "grass"
seed = 21
hill_amplitude = 6.0
hill_wavelength = 900.0
bump_amplitude = 0.05

[spawn]
layout = "spread"
spacing = 9.0
'''
    return head + table("roads", roads) + table("junctions", junctions) + table("routes", routes)


def hill_town(side: float = 8800.0, block: float = 125.0, margin: float = 300.0, loops: int = 300) -> str:
    """A town on a hillside: a square grid of two-way streets ``block`` metres apart over ``side``
    metres (east–west streets have priority over north–south ones, which yield at every crossing),
    two four-lane arterials crossing at the centre (lights where they cross each other and every
    street), and a four-lane outer ring road that every street and arterial ends at (they yield
    to it). Routes: the ring both ways; strips, so that a route drives every street both ways
    from the first grid line to the last (a spread start fills them all): for each pair of
    neighbouring lines, the rectangle between them across the whole grid, and the whole grid's
    rectangle both ways for the directions the strips leave out; and ``loops`` closed rectangles
    around blocks of the grid (drawn from a seeded generator; clockwise ones turn right,
    anticlockwise ones left)."""
    rng = np.random.default_rng(19)
    n = int(round(side / block)) + 1
    lines = margin + np.arange(n) * block  # grid line coordinates [m]
    mid = n // 2
    size = side + 2 * margin
    ring_at = margin - 60.0  # the ring road 60 m outside the outermost streets
    lo, hi = ring_at, margin + side + 60.0
    roads, names = [], {}

    def line_road(kind, k):
        arterial = k == mid
        name = ("arterial_" if arterial else "street_") + ("ew" if kind == "ew" else "ns") + f"_{k}"
        c = float(lines[k])
        pts = ([[lo, c], [float(lines[mid]), c], [hi, c]] if kind == "ew" else [[c, lo], [c, float(lines[mid])], [c, hi]])
        roads.append({"name": name, "waypoints": pts, "road_width": 14.0 if arterial else 8.0,
                      "lanes": 2 if arterial else 1, "speed_limit": 16.7 if arterial else 13.9,
                      "priority": 2 if arterial else (1 if kind == "ew" else 0)})
        names[(kind, k)] = name

    for k in range(n):
        line_road("ew", k)
        line_road("ns", k)
    ring = [[lo, lo], [hi, lo], [hi, hi], [lo, hi]]
    ring = [[float(x), float(y)] for x, y in _rounded_square(ring, 40.0)]
    roads.append({"name": "ring", "waypoints": ring, "road_width": 14.0, "lanes": 2, "speed_limit": 22.2,
                  "priority": 3, "closed": True})
    junctions = []
    for i in range(n):
        for j in range(n):
            ew, ns = names[("ew", i)], names[("ns", j)]
            row = {"name": f"x_{i}_{j}", "at": [float(lines[j]), float(lines[i])], "roads": [ew, ns]}
            if i == mid or j == mid:  # an arterial: lights, the arterial's phase longer
                first, second = (ew, ns) if i == mid else (ns, ew)
                row.update(control="lights", phases=[[first], [second]], durations=[30.0, 20.0],
                           offset=float((7 * i + 11 * j) % 50))
            junctions.append(row)
    for k in range(n):  # every line ends at the ring at both ends
        c = float(lines[k])
        for kind, at in (("ew", [lo, c]), ("ew", [hi, c]), ("ns", [c, lo]), ("ns", [c, hi])):
            junctions.append({"name": f"ring_{kind}_{k}_{'a' if at[0] == lo or at[1] == lo else 'b'}",
                              "at": at, "roads": ["ring", names[(kind, k)]]})
    routes = [{"name": "ring", "roads": ["ring"], "closed": True, "weight": 20.0},
              {"name": "ring_back", "roads": ["-ring"], "closed": True, "weight": 20.0}]

    def rectangle(i0, j0, i1, j1, clockwise):
        """The closed route round grid lines ew i0 (south), ns j0 (west), ew i1, ns j1."""
        s, w, no, e = names[("ew", i0)], names[("ns", j0)], names[("ew", i1)], names[("ns", j1)]
        if clockwise:  # seen from above: east along the north side, right turns
            return [no, f"-{e}", f"-{s}", w]
        return [s, e, f"-{no}", f"-{w}"]  # anticlockwise: east along the south side, left turns

    for k in range(n - 1):  # ew line k east and k + 1 west; ns line k north and k + 1 south
        routes.append({"name": f"strip_ew_{k}", "roads": rectangle(k, 0, k + 1, n - 1, False), "closed": True})
        routes.append({"name": f"strip_ns_{k}", "roads": rectangle(0, k, n - 1, k + 1, True), "closed": True})
    # The directions the strips leave out: the last ew line east, the first west (clockwise round
    # the grid); the last ns line north, the first south (anticlockwise).
    routes += [{"name": f"grid_{way}", "roads": rectangle(0, 0, n - 1, n - 1, way == "clockwise"), "closed": True}
               for way in ("clockwise", "anticlockwise")]
    for m in range(loops):
        i0, j0 = rng.integers(0, n - 1, 2)
        i1 = min(n - 1, i0 + rng.integers(1, 8))
        j1 = min(n - 1, j0 + rng.integers(1, 8))
        routes.append({"name": f"loop_{m}", "roads": rectangle(i0, j0, i1, j1, rng.random() < 0.5), "closed": True})
    head = f'''# Bit Shox stage: a hillside town (issue #19), written by scripts/make_network_stages.py.
name = "hill_town"
description = """A town on a hillside: a {n} × {n} grid of two-way streets {block:g} m apart over \\
{side / 1000:g} km, east–west streets with priority, two four-lane arterials crossing at the centre with \\
lights at every crossing, and a four-lane 80 km/h ring road round it all; about 2,700 lane-km, room \\
for 100,000 cars at 50 cars/km/lane. Cars start spread on routes round strips and blocks of the grid \\
and on the ring."""

[terrain]
kind = "procedural"
size = [{size:.1f}, {size:.1f}]
cell = 3.0
surface = "grass"
seed = 5
slope = [0.02, 0.035]
hill_amplitude = 12.0
hill_wavelength = 1500.0
bump_amplitude = 0.05

[spawn]
layout = "spread"
spacing = 9.0
'''
    return head + table("roads", roads) + table("junctions", junctions) + table("routes", routes)


def _rounded_square(corners, radius, step=100.0):
    """A closed polygon's corners each replaced by two points ``radius`` along its sides (the
    spline rounds them off), and points every ``step`` metres between (so the sides stay straight)."""
    out = []
    k = len(corners)
    for i in range(k):
        p, b = np.array(corners[i], float), np.array(corners[(i + 1) % k], float)
        a = np.array(corners[i - 1], float)
        out.append(p + radius * (a - p) / np.linalg.norm(a - p))
        start, end = p + radius * (b - p) / np.linalg.norm(b - p), b + radius * (p - b) / np.linalg.norm(p - b)
        pieces = max(1, int(np.linalg.norm(end - start) // step))
        out.extend(start + (end - start) * t for t in np.arange(pieces) / pieces)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(Path(__file__).resolve().parent.parent / "stages"))
    args = p.parse_args()
    out = Path(args.out)
    for name, make in (("motorway", motorway), ("hill_town", hill_town)):
        (out / f"{name}.toml").write_text(make(), encoding="utf-8")
        print(f"wrote {out / f'{name}.toml'}")


if __name__ == "__main__":
    main()
