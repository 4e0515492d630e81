"""``bitshox traffic-report``: plots and tables of a trajectory file (``bitshox run --trajectory``):
time–space diagrams, virtual loop detectors, the fundamental diagram and travel times per route
(the analysis: ``bitshox_ti/outputs/traffic_report.py``)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..args import PROG, UsageError, positive_float

ROUTES_SHOWN = 20  # routes in the printed table, those with most trips; all are in travel_times.csv


def detector_place(text: str) -> tuple[int, float]:
    """--detector ROAD:S → (road id, s [m])."""
    road, sep, s = text.partition(":")
    try:
        place = int(road), float(s)
    except ValueError:
        place = None
    if not sep or place is None or not math.isfinite(place[1]):
        raise argparse.ArgumentTypeError(f"--detector {text!r}: must be ROAD:S, a road id and s [m], e.g. 0:115")
    return place


def add_parser(sub) -> None:
    """The traffic-report subcommand."""
    p = sub.add_parser("traffic-report", help="a trajectory file's traffic: time-space, detectors, flow-density, "
                                              "travel times",
                       description="Read a trajectory file (bitshox run --trajectory) and write time-space diagrams "
                                   "per road, virtual loop detectors' flow, speed and density per interval, the "
                                   "fundamental diagram and travel times per route (PNGs, CSVs, report.json).")
    p.add_argument("trajectory", metavar="TRAJ.parquet", help="a trajectory file written by bitshox run --trajectory")
    p.add_argument("-o", "--out", metavar="DIR", help="the report's folder (default: <stem>_report beside the file)")
    p.add_argument("--interval", type=positive_float("--interval", 86400.0), default=60.0, metavar="S",
                   help="the detectors' aggregation interval [s] (default 60)")
    p.add_argument("--detector", action="append", type=detector_place, metavar="ROAD:S",
                   help="a virtual loop detector at s [m] on road ROAD (repeatable; default: one in the middle of "
                        "each road)")
    p.add_argument("--quiet", action="store_true", help="no report on the terminal, only errors")


def cmd_traffic_report(args) -> int:
    from ...outputs.traffic_report import write_report

    trajectory = Path(args.trajectory)
    out = Path(args.out) if args.out else trajectory.with_name(f"{trajectory.stem}_report")
    if args.out is not None:
        if out.exists() and not out.is_dir():
            raise UsageError(f"--out {args.out!r}: is a file, not a folder")
        if not out.parent.is_dir():
            raise UsageError(f"--out {args.out!r}: folder {str(out.parent)!r} does not exist")
    report = write_report(trajectory, out, detectors=args.detector, interval=args.interval)
    if not args.quiet:
        print_report(report, out)
    return 0


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def print_report(report: dict, out: Path) -> None:
    """The run in one line, travel times per route as a table, and the capacity seen: the highest
    flow of any detector in any interval."""
    from rich.console import Console
    from rich.table import Table

    console = Console(highlight=False)
    meta = report["meta"]
    console.print(f"{meta.get('stage', 'trajectory')}: {report['cars']} cars, {report['t_to'] - report['t_from']:.1f} s "
                  f"sampled at {meta['hz']:g} Hz; roads: {len(meta['roads'])}, routes: {len(meta['routes'])} "
                  f"-> {out}", markup=False, soft_wrap=True)
    routes = sorted(report["routes"], key=lambda r: -r["trips"])
    table = Table("route", "m", "cars", "trips", "mean", "median", "p10", "p90", "v m/s",
                  title="travel times per route, s (m: its length, v: mean speed)", caption=(f"{len(routes) - ROUTES_SHOWN} more routes in travel_times.csv"
                                                 if len(routes) > ROUTES_SHOWN else None))
    for r in routes[:ROUTES_SHOWN]:
        table.add_row(str(r["route"]), f"{r['length_m']:.1f}", str(r["cars_seen"]), str(r["trips"]),
                      *(_fmt(r[k], ".1f") for k in ("mean_s", "median_s", "p10_s", "p90_s")),
                      _fmt(r["mean_speed_mps"], ".2f"))
    console.print(table)
    cap = report["capacity"]
    if cap is None:
        console.print("capacity seen: no detector counted a car")
    else:
        console.print(f"capacity seen: {cap['flow_veh_h_lane']:.0f} cars/h/lane at detector {cap['detector']} "
                      f"(road {cap['road']}, s {cap['s']:.1f} m) in {cap['t_from']:.0f}-{cap['t_to']:.0f} s: "
                      f"{cap['density_veh_km_lane']:.1f} cars/km/lane at {3.6 * cap['speed_mps']:.1f} km/h",
                      markup=False, soft_wrap=True)
    skipped = report["time_space"]["skipped_roads"]
    if skipped:
        print(f"{PROG}: note: time-space diagrams of the {len(report['time_space']['roads'])} busiest roads only; "
              f"{len(skipped)} roads left out", file=sys.stderr)
    thinned = report["time_space"]["every_kth_car"]
    if thinned:
        print(f"{PROG}: note: time-space diagrams of crowded roads draw every k-th car only: "
              + ", ".join(f"road {road}: every {k}" for road, k in thinned.items()), file=sys.stderr)
