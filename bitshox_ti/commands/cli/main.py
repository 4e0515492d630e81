"""The ``bitshox`` command's entry point: the parser, built from each command's module, and the
dispatch to the command, with bad input reported in one line (exit 2) and Ctrl-C or SIGTERM ending
a run cleanly (exit 130)."""

from __future__ import annotations

import argparse
import os
import signal
import sys

from ..args import PROG, Parser, UsageError, one_line
from . import catalog, drive, report, run


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog=PROG, description="Bit Shox: fleets of raycast cars on rally stages, as Taichi kernels.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    run.add_parser(sub)
    catalog.add_parser(sub)
    drive.add_parser(sub)
    report.add_parser(sub)
    from ..bench import add_arguments as add_bench_arguments

    add_bench_arguments(sub.add_parser(
        "bench", help="the benchmark of record: step rates vs NumPy, memory, cold start, recording cost",
        description="Measure this machine: car-steps/s of the full model for each fleet size and thread count, "
                    "the NumPy step's rate on the same cars, memory per car, cold start and the cost of recording "
                    "(see docs/benchmarks.md). The full default run takes about half an hour."))
    from ..sweep import add_parser as add_sweep_parser

    add_sweep_parser(sub, Parser)
    return parser




def _terminate(signum, frame):
    raise KeyboardInterrupt  # SIGTERM ends a run like Ctrl-C: cleanly, recording and summary written


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    try:
        args = build_parser().parse_args(argv)
        if args.command == "bench":
            from ..bench import main_args

            return main_args(args)
        if args.command == "sweep":
            from ..sweep import cmd_sweep

            return cmd_sweep(args)
        return {"run": run.cmd_run, "stages": catalog.cmd_stages, "cars": catalog.cmd_cars, "view": catalog.cmd_view,
                "drive": drive.cmd_drive, "merge-summaries": run.cmd_merge_summaries,
                "traffic-report": report.cmd_traffic_report}[args.command](args)
    except (UsageError, ValueError) as e:  # bad arguments; bad input files and values, named by the loaders
        print(f"{PROG}: error: {one_line(str(e))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our output left (bitshox cars | head): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 1

