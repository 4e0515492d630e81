"""The ``bitshox`` command.

    bitshox run STAGE [--cars N] [--car PRESET|FILE.toml ...] [--mix rally=0.5,family=0.5]
                      [--seconds T] [--hz PHYSICS_HZ] [--driver autopilot|constant|script:FILE|replay:FILE]
                      [--seed S] [--record out.rrd] [--record-hz 30] [--track 0,3,7] [--summary out.json]
                      [--threads K] [--quiet] [--checkpoint-every S [--checkpoint FILE.npz]]
    bitshox run --resume FILE.npz [--seconds T] [--record ...] [--summary ...]
    bitshox run STAGE ... --shard K/N [--recording-id ID]     (one shard of the field; see bitshox_ti/shard.py)
    bitshox merge-summaries A.json B.json ... -o all.json     (the shards' summaries as one)
    bitshox stages
    bitshox cars
    bitshox view run.rrd [--web]
    bitshox drive STAGE [--car PRESET|FILE.toml] [--cars N] [--record out.rrd] [--no-viewer]
    bitshox sweep STAGE --car rally --vary FIELD=LOW:HIGH ... [--samples N | --grid 16x16]
                  [--method grid|random|sobol|cmaes] [--repeats 4] [--objective stage_time] [--out DIR]
                  [--ray [ADDRESS]]   (see bitshox_ti/sweep.py and bitshox sweep --help)

Bad arguments or files give a one-line error naming what is wrong and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import shutil
import signal
import subprocess
import sys
import warnings
from pathlib import Path

PROG = "bitshox"


class UsageError(Exception):
    """A bad argument or input file: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _positive_int(name, maximum=None):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} {text!r}: must be an integer") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"{name} {text}: must be at least 1")
        if maximum is not None and v > maximum:
            raise argparse.ArgumentTypeError(f"{name} {text}: must be at most {maximum:,}")
        return v
    return parse


MAX_CARS = 10_000_000  # ~1 KB of state per car: 10 GB, the most this tool plans for


def _positive_float(name, maximum=math.inf):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} {text!r}: must be a number") from None
        if not (math.isfinite(v) and 0 < v <= maximum):
            raise argparse.ArgumentTypeError(f"{name} {text}: must be in (0, {maximum:g}]")
        return v
    return parse


def _unit(name, low=0.0):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} {text!r}: must be a number") from None
        if not (math.isfinite(v) and low <= v <= 1.0):
            raise argparse.ArgumentTypeError(f"{name} {text}: must be in [{low:g}, 1]")
        return v
    return parse


def add_control_arguments(p: argparse.ArgumentParser) -> None:
    """The constant driver's inputs and the drivers' update rate (bitshox run and sweep)."""
    p.add_argument("--throttle", type=_unit("--throttle"), default=0.5, help="constant driver: throttle (default 0.5)")
    p.add_argument("--brake", type=_unit("--brake"), default=0.0, help="constant driver: brake (default 0)")
    p.add_argument("--steer", type=_unit("--steer", -1.0), default=0.0, help="constant driver: steer, +1 = full left")
    p.add_argument("--control-hz", type=_positive_float("--control-hz", 1000.0), default=50.0,
                   help="driver update rate [Hz] (default 50)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Bit Shox: fleets of raycast cars on rally stages, as Taichi kernels.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run a fleet on a stage", description="Run a fleet of cars along a stage.")
    r.add_argument("stage", nargs="?",
                   help="a stage TOML file or the name of a bundled stage (see 'bitshox stages'); not with --resume")
    r.add_argument("--cars", type=_positive_int("--cars", MAX_CARS), default=100, help="fleet size (default 100)")
    r.add_argument("--car", action="append", metavar="PRESET|FILE.toml",
                   help="car type(s): a preset name or a car TOML file; several are used in turn (default rally)")
    r.add_argument("--mix", metavar="NAME=FRACTION,...",
                   help="fleet composition by fraction, e.g. rally=0.5,family=0.5 (names: presets or --car files' stems)")
    r.add_argument("--seconds", type=_positive_float("--seconds", 86400.0), default=60.0,
                   help="simulated seconds at most (default 60; the run ends early when every car has finished)")
    r.add_argument("--hz", type=_positive_float("--hz", 10000.0), default=200.0,
                   help="physics rate [Hz] (default 200, i.e. a 5 ms step; at least 50)")
    r.add_argument("--driver", default="autopilot", metavar="autopilot|constant|script:FILE|replay:FILE",
                   help="who drives (default autopilot)")
    add_control_arguments(r)
    r.add_argument("--laps", type=_positive_int("--laps"), default=1, help="laps on a closed route (default 1)")
    r.add_argument("--seed", type=int, default=0, help="seed for spawn jitter and per-car pace (default 0)")
    r.add_argument("--record", metavar="OUT.rrd", help="write a Rerun recording")
    r.add_argument("--record-hz", type=_positive_float("--record-hz", 1000.0), default=30.0,
                   help="recorded frames per simulated second (default 30)")
    r.add_argument("--track", default="0", metavar="0,3,7", help="cars with detailed telemetry (default 0)")
    r.add_argument("--summary", metavar="OUT.json", help="write the JSON summary of every car's run")
    r.add_argument("--log-controls", metavar="OUT.npz", help="save the applied controls (for --driver replay:FILE)")
    r.add_argument("--checkpoint-every", type=_positive_float("--checkpoint-every", 86400.0), metavar="S",
                   help="save the whole run every S simulated seconds to --checkpoint")
    r.add_argument("--checkpoint", metavar="FILE.npz", default="checkpoint.npz",
                   help="where --checkpoint-every saves (default checkpoint.npz)")
    r.add_argument("--resume", metavar="FILE.npz",
                   help="continue a checkpointed run (its stage, cars and driver) up to --seconds in all")
    r.add_argument("--threads", type=_positive_int("--threads"), help="CPU threads (default: all cores)")
    r.add_argument("--quiet", action="store_true", help="no progress bar or report, only errors")
    r.add_argument("--shard", metavar="K/N",
                   help="simulate only shard K (0-based) of N of the field: a contiguous block of its cars, as "
                        "they are in the whole run; merge the shards with 'rerun rrd merge' and "
                        "'bitshox merge-summaries'")
    r.add_argument("--recording-id", metavar="ID",
                   help="the recording's Rerun recording id (default: a shard's is derived from the run's "
                        "settings, the same in every shard; an unsharded run's is random)")
    m = sub.add_parser("merge-summaries", help="merge the summaries of a sharded run's shards into one",
                       description="Check that the summaries are all the shards of one run (same stage, cars, seed, "
                                   "driver, settings; each shard once) and write the whole run's summary: car results "
                                   "in global order, aggregates recomputed as an unsharded run computes them.")
    m.add_argument("summaries", nargs="+", metavar="SHARD.json", help="the shards' summaries (--summary of each shard)")
    m.add_argument("-o", "--output", required=True, metavar="OUT.json", help="where to write the merged summary")
    m.add_argument("--quiet", action="store_true", help="no report line")
    sub.add_parser("stages", help="list the bundled stages")
    sub.add_parser("cars", help="list the car presets with key figures")
    v = sub.add_parser("view", help="open a recording in the Rerun viewer")
    v.add_argument("recording", help="a .rrd file")
    v.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead of a native window")
    d = sub.add_parser("drive", help="drive the cars yourself (gamepad or keyboard), live in the Rerun viewer",
                       description="Drive with a gamepad (right trigger throttle, left trigger brake, left stick "
                                   "steering, right stick camera) or the keyboard (W, S, A/D, arrow keys); every car "
                                   "gets the same input. Sim-model cars also take the handbrake (Space; pad A) and "
                                   "manual shifts (E up, Q down, G back to automatic; pad bumpers, Y). Esc or closing "
                                   'the window ends it. Needs pygame: pip install "bitshox_ti[drive]".')
    d.add_argument("stage", help="a stage TOML file or the name of a bundled stage (see 'bitshox stages')")
    d.add_argument("--car", action="append", metavar="PRESET|FILE.toml",
                   help="car type: a preset name or a car TOML file; several are used in turn (default rally)")
    d.add_argument("--cars", type=_positive_int("--cars", MAX_CARS), default=1,
                   help="how many cars (default 1); all answer the same input; car 0 has the chase view")
    d.add_argument("--record", metavar="OUT.rrd", help="also save the session to a Rerun recording")
    d.add_argument("--no-viewer", action="store_true", help="no live viewer (e.g. headless, with --record)")
    d.add_argument("--port", type=_positive_int("--port", 65535), default=9876,
                   help="the viewer's port (default 9876; a viewer already listening there is used)")
    d.add_argument("--seconds", type=_positive_float("--seconds", 86400.0),
                   help="end after this many simulated seconds (default: when you quit)")
    d.add_argument("--hz", type=_positive_float("--hz", 10000.0), default=200.0,
                   help="physics rate [Hz] (default 200; at least 50)")
    d.add_argument("--record-hz", type=_positive_float("--record-hz", 1000.0), default=30.0,
                   help="frames per simulated second to the viewer and the recording (default 30)")
    d.add_argument("--seed", type=int, default=0, help="seed for spawn jitter (default 0)")
    d.add_argument("--threads", type=_positive_int("--threads"), help="CPU threads (default: all cores)")
    from .bench import add_arguments as add_bench_arguments

    add_bench_arguments(sub.add_parser(
        "bench", help="the benchmark of record: step rates vs NumPy, memory, cold start, recording cost",
        description="Measure this machine: car-steps/s of the full model for each fleet size and thread count, "
                    "the NumPy step's rate on the same cars, memory per car, cold start and the cost of recording "
                    "(see docs/benchmarks.md). The full default run takes about half an hour."))
    from .sweep import add_parser as add_sweep_parser

    add_sweep_parser(sub, _Parser)
    return parser


def _load_car(ref: str):
    from ..model.spec import CarSpec, presets

    if ref.endswith(".toml") or Path(ref).exists():
        return CarSpec.from_toml(ref)
    if ref in presets():
        return CarSpec.preset(ref)
    raise UsageError(f"--car {ref!r}: not a preset ({', '.join(presets())}) nor a car .toml file")


def fleet_specs(cars: int, car_refs: list[str] | None, mix: str | None):
    """(specs, names): one CarSpec per car and its class name, from --car and --mix."""
    refs = car_refs or ["rally"]
    kinds = {}
    for ref in refs:
        spec = _load_car(ref)
        key = Path(ref).stem if ref.endswith(".toml") else ref
        kinds[key] = spec
    if mix is None:
        order = [list(kinds)[i % len(kinds)] for i in range(cars)]
    else:
        fractions = {}
        for item in mix.split(","):
            name, sep, frac = item.partition("=")
            name = name.strip()
            if not sep:
                raise UsageError(f"--mix {item!r}: expected NAME=FRACTION")
            try:
                value = float(frac)
            except ValueError:
                raise UsageError(f"--mix {name}={frac!r}: the fraction must be a number") from None
            if not (math.isfinite(value) and 0 < value <= 1):
                raise UsageError(f"--mix {name}={frac}: the fraction must be in (0, 1]")
            if name not in kinds:
                kinds[name] = _load_car(name)
            fractions[name] = value
        total = sum(fractions.values())
        if abs(total - 1.0) > 1e-6:
            raise UsageError(f"--mix fractions add up to {total:g}; they must add up to 1")
        # Largest-remainder counts, then interleaved so every stretch of the fleet is mixed.
        raw = {k: v * cars for k, v in fractions.items()}
        counts = {k: int(math.floor(v)) for k, v in raw.items()}
        for k in sorted(raw, key=lambda k: raw[k] - counts[k], reverse=True)[: cars - sum(counts.values())]:
            counts[k] += 1
        keyed = [((j + 0.5) / c, i, k) for i, (k, c) in enumerate(counts.items()) for j in range(c)]
        order = [k for _, _, k in sorted(keyed)]
    return [kinds[k] for k in order], order


def make_driver(text: str, args):
    from ..runs import drivers

    hz = args.control_hz
    if text == "autopilot":
        return drivers.AutopilotDriver(seed=args.seed, control_hz=hz)
    if text == "constant":
        return drivers.ConstantDriver(args.throttle, args.brake, args.steer, control_hz=hz)
    kind, sep, path = text.partition(":")
    if sep and path and kind == "script":
        return drivers.ScriptDriver.load(path, control_hz=hz)
    if sep and path and kind == "replay":
        return drivers.ReplayDriver.load(path, control_hz=hz)
    raise UsageError(f"--driver {text!r}: must be autopilot, constant, script:FILE or replay:FILE")


def _parse_track(text: str, cars: int) -> list[int]:
    try:
        track = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UsageError(f"--track {text!r}: must be car indices separated by commas, e.g. 0,3,7") from None
    bad = [t for t in track if not 0 <= t < cars]
    if bad:
        raise UsageError(f"--track {bad[0]}: no such car; cars are 0-{cars - 1}")
    return track


def _check_output(option: str, path: str | None, suffix: str) -> None:
    if path is None:
        return
    p = Path(path)
    if p.suffix != suffix:
        raise UsageError(f"{option} {path!r}: must end in {suffix}")
    if not p.parent.exists():
        raise UsageError(f"{option} {path!r}: folder {str(p.parent)!r} does not exist")
    if p.is_dir():
        raise UsageError(f"{option} {path!r}: is a folder")


# The options a resumed run takes from its checkpoint (the CLI stores them there).
_RUN_SETUP = ("stage", "cars", "car", "mix", "hz", "driver", "throttle", "brake", "steer", "control_hz", "laps", "seed")


def cmd_run(args) -> int:
    from ..kernels import runtime
    from ..runs.run import load_checkpoint, run
    from ..world.stage import Stage

    saved = None
    if args.resume:
        _check_output("--resume", args.resume, ".npz")
        if args.stage is not None:
            raise UsageError("give either STAGE or --resume FILE: a resumed run continues its own stage")
        saved = load_checkpoint(args.resume)
        try:
            setup = saved["run"]["meta"]["cli"]
            for key in _RUN_SETUP:
                setattr(args, key, setup[key])
            args.stage = str(saved["run"]["stage"])  # the resolved path, whatever the working folder
            args.cars = int(args.cars)
        except (KeyError, TypeError, ValueError):
            raise UsageError(f"--resume {args.resume!r}: not a checkpoint written by 'bitshox run' "
                             f"(its run settings are missing or damaged)") from None
    elif args.stage is None:
        raise UsageError("the following arguments are required: STAGE (or --resume FILE)")
    if args.hz < 50:
        raise UsageError(f"--hz {args.hz:g}: the physics rate must be at least 50 Hz (a step of at most 20 ms)")
    _check_output("--record", args.record, ".rrd")
    _check_output("--summary", args.summary, ".json")
    _check_output("--log-controls", args.log_controls, ".npz")
    if args.checkpoint_every is not None:
        _check_output("--checkpoint", args.checkpoint, ".npz")
    track = _parse_track(args.track, args.cars)
    shard = None
    if args.shard is not None:
        from ..runs.shard import Shard

        if args.resume or args.checkpoint_every is not None:
            raise UsageError(f"--shard {args.shard}: a shard does not checkpoint or resume "
                             f"(--checkpoint-every, --resume); run the shard again instead")
        shard = Shard.parse(args.shard, args.cars)
    if args.recording_id is not None and not args.recording_id.strip():
        raise UsageError("--recording-id '': must not be empty")
    specs, names = (None, None) if saved else fleet_specs(args.cars, args.car, args.mix)
    driver = make_driver(args.driver, args)
    stage = Stage.load(args.stage)
    try:
        runtime.init(args.threads)
    except RuntimeError as e:
        raise UsageError(f"--threads {args.threads}: {e}") from None
    progress = None if args.quiet else _ProgressBar(args.seconds)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = run(stage, specs, names=names, seconds=args.seconds, driver=driver, dt=1.0 / args.hz, seed=args.seed,
                     record=args.record, record_hz=args.record_hz, track=track, summary=args.summary,
                     control_log=args.log_controls, laps=args.laps, progress=progress,
                     checkpoint=args.checkpoint if args.checkpoint_every else None,
                     checkpoint_every=args.checkpoint_every, resume=args.resume,
                     meta={"cli": {key: getattr(args, key) for key in _RUN_SETUP}},
                     shard=shard, recording_id=args.recording_id)
    finally:
        if progress is not None:
            progress.close()
    if not args.quiet:
        for w in caught:
            print(f"{PROG}: warning: {_one_line(str(w.message))}", file=sys.stderr)
    if not args.quiet:
        _report(result, args)
    return 130 if result["interrupted"] else 0


class _ProgressBar:
    """A rich progress bar over simulated time: wall time, real-time factor, finished, rolled."""

    def __init__(self, seconds: float):
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(
            TextColumn("{task.fields[status]}"), TextColumn("[bold]sim {task.fields[sim]:>7.1f} / {task.total:g} s"),
            BarColumn(),
            TimeElapsedColumn(), TextColumn("×{task.fields[rtf]:.1f} real time"),
            TextColumn("finished {task.fields[finished]}/{task.fields[cars]}  rolled {task.fields[rolled]}"),
            console=Console(stderr=True), transient=False,
        )
        self.task = self.progress.add_task("run", total=seconds, sim=0.0, rtf=0.0, finished=0, rolled=0, cars=0,
                                           status="")
        self.progress.start()

    def __call__(self, p: dict) -> None:
        # The first step compiles the kernels: say so, or the bar would sit at 0 s for up to a minute.
        from ..runs.run import COMPILING

        status = COMPILING if p.get("compiling") else ""
        self.progress.update(self.task, completed=p["sim_time"], sim=p["sim_time"], rtf=p["real_time_factor"],
                             finished=p["finished"], rolled=p["rolled"], cars=p["cars"], status=status,
                             refresh=bool(status))  # shown now: the compile may hold the refresh thread off

    def close(self) -> None:
        self.progress.stop()


def _report(result: dict, args) -> None:
    agg = result["aggregates"]
    state = "interrupted" if result["interrupted"] else "done"
    sh = result.get("shard")
    part = (f" (shard {sh['index']}/{sh['count']}: cars {sh['first_car']}-{sh['first_car'] + sh['cars'] - 1} "
            f"of {sh['field_cars']})" if sh else "")
    print(f"{result['stage']['name']}: {result['cars']} cars{part}, {result['sim_seconds']:.1f} s simulated in "
          f"{result['wall_seconds']:.1f} s ({state}); {agg['finished']} finished, {agg['rolled']} rolled, "
          f"{agg['off_terrain']} left the terrain")
    for name, p in result["per_preset"].items():
        best = f"best {p['best_stage_time_s']:.2f} s" if p["best_stage_time_s"] is not None else "no finisher"
        print(f"  {name:10s} {p['cars']:6d} cars  {p['finished']:6d} finished  {best}  "
              f"mean progress {100 * p['mean_progress']:5.1f}%")
    rate = result["car_steps_per_second"]
    if rate:
        print(f"  {rate / 1e6:.2f} M car-steps/s, ×{result['real_time_factor']:.1f} real time")
    if args.record:
        print(f"  recording: {args.record}   (open it: bitshox view {args.record})")
    if args.summary:
        print(f"  summary:   {args.summary}")


def cmd_merge_summaries(args) -> int:
    from ..runs.run import write_json
    from ..runs.summary import load_summary, merge_summaries

    _check_output("--output", args.output, ".json")
    merged = merge_summaries([load_summary(p) for p in args.summaries], sources=list(args.summaries))
    write_json(args.output, merged)
    if not args.quiet:
        agg = merged["aggregates"]
        print(f"{merged['stage']['name']}: {merged['cars']} cars from {len(merged['shards'])} shards, "
              f"{merged['sim_seconds']:.1f} s simulated; {agg['finished']} finished, {agg['rolled']} rolled, "
              f"{agg['off_terrain']} left the terrain -> {args.output}")
    return 0


def cmd_stages(args) -> int:
    from ..world.stage import Stage, stages

    for name in stages():
        st = Stage.load(name)
        kind = "closed" if st.route.closed else "open"
        print(f"{name:16s} {st.route.length / 1000:5.2f} km {kind:6s}  {st.description}")
    return 0


def cmd_cars(args) -> int:
    from ..model.spec import CarSpec, presets

    print(f"{'preset':12s} {'model':7s} {'drive':5s} {'mass':>7s} {'wheelbase':>9s} {'0-100 km/h':>10s} {'brake':>6s} "
          f"{'ride Hz f/r':>11s} {'power':>7s} {'torque':>8s}  description")
    for name in presets():
        s = CarSpec.preset(name)
        f = car_figures(s)
        t100 = "-" if f["t100"] is None else f"{'~' if s.model == 'sim' else ''}{f['t100']:.1f} s"
        power = "-" if f["power_kw"] is None else f"{f['power_kw']:.0f} kW"
        torque = "-" if f["torque_nm"] is None else f"{f['torque_nm']:.0f} N·m"
        print(f"{name:12s} {s.model.value:7s} {s.drive.value:5s} {s.mass:5.0f} kg {s.wheelbase:7.2f} m {t100:>10s} "
              f"{f['brake_g']:4.2f} g {f['ride_hz'][0]:5.2f}/{f['ride_hz'][1]:4.2f} {power:>7s} {torque:>8s}  "
              f"{s.description}")
    return 0


RPM = 2 * math.pi / 60  # [rad/s] per rpm


def car_figures(s) -> dict:
    """The key figures ``bitshox cars`` lists for a CarSpec: ``brake_g`` (4·brake_force/(m·g); a
    sim car's at most its dry-tarmac grip, Magic Formula D × friction on the static loads),
    ``ride_hz`` (front, rear: √(s_k·g/static wheel load)/2π), ``t100`` [s] 0-100 km/h, and for a
    sim car ``power_kw``, ``power_rpm``, ``torque_nm``, ``torque_rpm`` (the torque curve's peaks,
    linear between its points and flat up to the redline, as the engine model reads it; None for
    a classic car).

    0-100 km/h: classic, 100 km/h / (Σ powered throttle_force / m) (the spec's constant drive force,
    nothing else); sim, ``sim_sprint`` (an estimate: see there)."""
    import numpy as np

    from ..fleet import axle_loads
    from ..physics.body import GRAVITY

    ride = tuple(math.sqrt(s.axle("spring", ax) * GRAVITY / load) / (2 * math.pi)
                 for ax, load in zip(("front", "rear"), axle_loads(s)))
    out = {"brake_g": 4 * s.brake_force / (s.mass * GRAVITY), "ride_hz": ride,
           "power_kw": None, "power_rpm": None, "torque_nm": None, "torque_rpm": None}
    if s.model != "sim":
        out["t100"] = 100 / 3.6 / (sum(s.drive.powered) * s.throttle_force / s.mass)
        return out
    from ..model.surfaces import MAGIC_FORMULA, Surface

    # A sim car's brakes lock beyond the grip: at most the dry-tarmac peak (D × friction, static loads).
    front, rear = axle_loads(s)
    grip = float(MAGIC_FORMULA[Surface.TARMAC][2]) * (s.friction_front * front + s.friction_rear * rear) * 2
    out["brake_g"] = min(out["brake_g"], grip / (s.mass * GRAVITY))
    rpm = np.unique(np.concatenate([np.linspace(s.engine_rpm[0], s.redline_rpm, 2001),
                                    [r for r in s.engine_rpm if r <= s.redline_rpm]]))
    torque = np.interp(rpm, s.engine_rpm, s.engine_torque)
    power = torque * rpm * RPM
    k, j = int(np.argmax(power)), int(np.argmax(torque))
    out.update(power_kw=float(power[k]) / 1000, power_rpm=float(rpm[k]), torque_nm=float(torque[j]),
               torque_rpm=float(rpm[j]), t100=sim_sprint(s))
    return out


def sim_sprint(s, speed: float = 100 / 3.6, dt: float = 0.002, limit: float = 60.0) -> float | None:
    """[s] from rest to ``speed`` [m/s] at full throttle on level dry tarmac, for a sim CarSpec, by a
    point-mass estimate of its powertrain (None if not reached within ``limit`` s): the engine's
    curve through the gearbox (the automatic's shift_up_rpm, no drive for shift_time per shift),
    η·G·T/r at the driven wheels, limited by traction at the tarmac Magic Formula peak (D ×
    friction_*) on the static wheel loads plus downforce (an open centre differential splits by
    centre_split); the clutch slipping at the engine speed where its capacity meets the engine's
    torque until the wheels catch up; drag, rolling resistance, and the wheels' and (clutch closed)
    the engine's inertia. No load transfer (which helps a rear-driven car and hurts a front-driven
    one), no load sensitivity, no wheel spin. Against the simulation's full-throttle sprint on flat
    tarmac (measured for the sim presets and the tests' AWD car): within 10% (sports_sim 8% slower
    than simulated, family_sim 4% faster)."""
    import numpy as np

    from ..fleet import axle_loads
    from ..model.surfaces import MAGIC_FORMULA, ROLLING_RESISTANCE, Surface
    from ..physics.aero import AIR_DENSITY
    from ..physics.body import GRAVITY

    xs, ys = np.asarray(s.engine_rpm, float) * RPM, np.asarray(s.engine_torque, float)

    def curve(w):
        return float(np.interp(w, xs, ys))

    idle, launch, redline = s.idle_rpm * RPM, s.launch_rpm * RPM, s.redline_rpm * RPM
    w_slip = None  # the clutch slips while the engine turns slower than where c(ω)·T_clutch = T(ω)
    if s.clutch_torque >= curve(launch):
        lo, hi = idle, launch
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if (mid - idle) / (launch - idle) * s.clutch_torque < curve(mid) else (lo, mid)
        w_slip = hi
    powered = s.drive.powered
    radii = (s.tire_radius_front,) * 2 + (s.tire_radius_rear,) * 2
    r = float(np.mean([x for x, p in zip(radii, powered) if p]))
    peak = float(MAGIC_FORMULA[Surface.TARMAC][2])
    c_rr = float(ROLLING_RESISTANCE[Surface.TARMAC])
    front, rear = axle_loads(s)
    m = s.mass
    m_wheels = 2 * s.wheel_inertia_front / s.tire_radius_front ** 2 + 2 * s.wheel_inertia_rear / s.tire_radius_rear ** 2
    v = t = shift_left = 0.0
    gear = 1
    while v < speed:
        if t > limit:
            return None
        down = 0.5 * AIR_DENSITY * s.downforce_area * v * v
        grip_f = 2 * s.friction_front * peak * (front + s.downforce_front * down / 2)
        grip_r = 2 * s.friction_rear * peak * (rear + (1 - s.downforce_front) * down / 2)
        if s.drive.value == "awd":
            split = min(max(s.centre_split, 1e-6), 1 - 1e-6)
            grip = min(grip_f / split, grip_r / (1 - split)) if s.diff_centre.value == "open" else grip_f + grip_r
        else:
            grip = grip_f if s.drive.value == "fwd" else grip_r
        ratio = s.gear_ratios[gear - 1] * s.final_drive
        w_engine = v / r * ratio
        mass = m + m_wheels
        drive = 0.0
        if shift_left > 0:
            shift_left -= dt
        elif w_engine > s.shift_up_rpm * RPM and gear < len(s.gear_ratios):
            gear, shift_left = gear + 1, s.shift_time
            continue
        else:
            if w_slip is not None and w_engine < w_slip:
                torque = curve(w_slip)
            else:
                torque = min(curve(w_engine), s.clutch_torque) if w_engine <= redline else 0.0
                mass += s.engine_inertia * (ratio / r) ** 2
            drive = min(s.drivetrain_efficiency * ratio * torque / r, grip)
        v += (drive - 0.5 * AIR_DENSITY * s.drag_area * v * v - c_rr * m * GRAVITY) / mass * dt
        t += dt
    return t


def cmd_view(args) -> int:
    path = Path(args.recording)
    if not path.is_file():
        raise UsageError(f"{args.recording!r}: no such recording")
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(exe).exists() and shutil.which(exe) is None:
        raise UsageError("the Rerun viewer ('rerun', installed with rerun-sdk) was not found on PATH")
    cmd = [exe, str(path)]
    if args.web:
        cmd = [exe, "--web-viewer", "--bind", "127.0.0.1", str(path)]
    return subprocess.call(cmd)


def cmd_drive(args) -> int:
    from ..kernels import runtime
    from ..world.stage import Stage
    from . import drive

    try:
        drive.import_pygame()
    except drive.PygameMissing as e:
        raise UsageError(str(e)) from None
    if args.hz < 50:
        raise UsageError(f"--hz {args.hz:g}: the physics rate must be at least 50 Hz (a step of at most 20 ms)")
    _check_output("--record", args.record, ".rrd")
    specs, names = fleet_specs(args.cars, args.car, None)
    stage = Stage.load(args.stage)
    try:
        runtime.init(args.threads)
    except RuntimeError as e:
        raise UsageError(f"--threads {args.threads}: {e}") from None

    def say(text):
        print(f"{PROG}: {_one_line(text)}", file=sys.stderr)

    viewer = None
    if not args.no_viewer:
        try:
            viewer = drive.Viewer(args.port)
        except drive.ViewerError as e:
            raise UsageError(str(e)) from None
    source = drive.PygameInput(title=f"Bit Shox drive: {stage.name}", on_message=say)
    try:
        result = drive.drive(stage, specs, names=names, source=source, viewer=viewer, record=args.record,
                             seconds=args.seconds, dt=1.0 / args.hz, seed=args.seed, record_hz=args.record_hz,
                             on_message=say)
    finally:
        source.close()
    car = result["car0"]
    pace = ("real time kept" if not result["times_behind"] else
            f"fell behind real time {result['times_behind']} times, {result['seconds_lost']:.1f} s lost")
    done = f", finished in {car['stage_time_s']:.2f} s" if car["finished"] else ""
    print(f"{result['stage']}: drove {result['sim_seconds']:.1f} s ({result['ended']}; {pace}); car 0 ({car['preset']}): "
          f"{car['distance_m']:.0f} m, top speed {car['max_speed_mps'] * 3.6:.0f} km/h{done}"
          f"{', rolled' if car['rolled'] else ''}")
    if args.record:
        print(f"  recording: {args.record}   (open it: bitshox view {args.record})")
    return 130 if result["interrupted"] else 0


def _one_line(text: str) -> str:
    """Messages stay on one line even when they quote a file name with a newline in it."""
    return " ".join(text.replace("\r", "\n").split("\n"))


def _terminate(signum, frame):
    raise KeyboardInterrupt  # SIGTERM ends a run like Ctrl-C: cleanly, recording and summary written


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    try:
        args = build_parser().parse_args(argv)
        if args.command == "bench":
            from .bench import main_args

            return main_args(args)
        if args.command == "sweep":
            from .sweep import cmd_sweep

            return cmd_sweep(args)
        return {"run": cmd_run, "stages": cmd_stages, "cars": cmd_cars, "view": cmd_view,
                "drive": cmd_drive, "merge-summaries": cmd_merge_summaries}[args.command](args)
    except (UsageError, ValueError) as e:  # bad arguments; bad input files and values, named by the loaders
        print(f"{PROG}: error: {_one_line(str(e))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
