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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(Path(__file__).resolve().parent.parent / "stages"))
    args = p.parse_args()
    out = Path(args.out)
    for name, make in (("motorway", motorway),):
        (out / f"{name}.toml").write_text(make(), encoding="utf-8")
        print(f"wrote {out / f'{name}.toml'}")


if __name__ == "__main__":
    main()
