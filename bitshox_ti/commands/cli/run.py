"""``bitshox run`` (a fleet on a stage: the main job) and ``bitshox merge-summaries`` (a sharded
run's summaries as one)."""

from __future__ import annotations

import sys
import warnings

from ..args import (
    MAX_CARS,
    PROG,
    UsageError,
    add_collisions_argument,
    add_control_arguments,
    check_output,
    check_physics_hz,
    fleet_specs,
    make_driver,
    one_line,
    parse_track,
    positive_float,
    positive_int,
    start_threads,
)


def add_parser(sub) -> None:
    """The run and merge-summaries subcommands."""
    r = sub.add_parser("run", help="run a fleet on a stage", description="Run a fleet of cars along a stage.")
    r.add_argument("stage", nargs="?",
                   help="a stage TOML file or the name of a bundled stage (see 'bitshox stages'); not with --resume")
    r.add_argument("--cars", type=positive_int("--cars", MAX_CARS), default=100, help="fleet size (default 100)")
    r.add_argument("--car", action="append", metavar="PRESET|FILE.toml",
                   help="car type(s): a preset name or a car TOML file; several are used in turn (default rally)")
    r.add_argument("--mix", metavar="NAME=FRACTION,...",
                   help="fleet composition by fraction, e.g. rally=0.5,family=0.5 (names: presets or --car files' stems)")
    r.add_argument("--seconds", type=positive_float("--seconds", 86400.0), default=60.0,
                   help="simulated seconds at most (default 60; the run ends early when every car has finished)")
    r.add_argument("--hz", type=positive_float("--hz", 10000.0), default=200.0,
                   help="physics rate [Hz] (default 200, i.e. a 5 ms step; at least 50)")
    r.add_argument("--driver", default="autopilot", metavar="autopilot|traffic[:FILE.toml]|constant|script:FILE|replay:FILE",
                   help="who drives (default autopilot; traffic: IDM car-following, its parameters from FILE)")
    add_control_arguments(r)
    r.add_argument("--laps", type=positive_int("--laps"), default=1, help="laps on a closed route (default 1)")
    r.add_argument("--start", choices=("grid", "spread"),
                   help="grid: the stage's start field (in waves if the field is larger); spread: the whole field "
                        "along the road's lanes, moving (default: the stage's [spawn] layout)")
    r.add_argument("--density", type=positive_float("--density", 1e6), metavar="CARS_PER_KM_PER_LANE",
                   help="with --start spread: cars this dense in each lane (default: the field spread evenly)")
    r.add_argument("--seed", type=int, default=0, help="seed for spawn jitter and per-car pace (default 0)")
    add_collisions_argument(r)
    r.add_argument("--record", metavar="OUT.rrd", help="write a Rerun recording")
    r.add_argument("--record-hz", type=positive_float("--record-hz", 1000.0), default=30.0,
                   help="recorded frames per simulated second (default 30)")
    r.add_argument("--track", default="0", metavar="0,3,7", help="cars with detailed telemetry (default 0)")
    r.add_argument("--summary", metavar="OUT.json", help="write the JSON summary of every car's run")
    r.add_argument("--trajectory", metavar="OUT.parquet",
                   help="write every car's trajectory (time, car, position, speed, road, lane, ...) as Parquet")
    r.add_argument("--trajectory-hz", type=positive_float("--trajectory-hz", 1000.0), default=1.0,
                   help="trajectory samples per simulated second (default 1; at most the control rate)")
    r.add_argument("--log-controls", metavar="OUT.npz", help="save the applied controls (for --driver replay:FILE)")
    r.add_argument("--checkpoint-every", type=positive_float("--checkpoint-every", 86400.0), metavar="S",
                   help="save the whole run every S simulated seconds to --checkpoint")
    r.add_argument("--checkpoint", metavar="FILE.npz", default="checkpoint.npz",
                   help="where --checkpoint-every saves (default checkpoint.npz)")
    r.add_argument("--resume", metavar="FILE.npz",
                   help="continue a checkpointed run (its stage, cars and driver) up to --seconds in all")
    r.add_argument("--threads", type=positive_int("--threads"), help="CPU threads (default: all cores)")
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


# The options a resumed run takes from its checkpoint (the CLI stores them there).
RUN_SETUP = ("stage", "cars", "car", "mix", "hz", "driver", "throttle", "brake", "steer", "control_hz", "laps", "seed",
             "start", "density")
SINCE = {"start": None, "density": None}  # settings newer than some checkpoints: their defaults


def cmd_run(args) -> int:
    from ...runs.checkpoint import load_checkpoint
    from ...runs.run import run
    from ...world.stage import Stage

    saved = None
    if args.resume:
        check_output("--resume", args.resume, ".npz")
        if args.stage is not None:
            raise UsageError("give either STAGE or --resume FILE: a resumed run continues its own stage")
        saved = load_checkpoint(args.resume)
        try:
            setup = saved["run"]["meta"]["cli"]
            for key in RUN_SETUP:
                setattr(args, key, setup[key] if key in setup or key not in SINCE else SINCE[key])
            args.stage = str(saved["run"]["stage"])  # the resolved path, whatever the working folder
            args.cars = int(args.cars)
        except (KeyError, TypeError, ValueError):
            raise UsageError(f"--resume {args.resume!r}: not a checkpoint written by 'bitshox run' "
                             f"(its run settings are missing or damaged)") from None
    elif args.stage is None:
        raise UsageError("the following arguments are required: STAGE (or --resume FILE)")
    check_physics_hz(args.hz)
    check_output("--record", args.record, ".rrd")
    check_output("--summary", args.summary, ".json")
    check_output("--trajectory", args.trajectory, ".parquet")
    check_output("--log-controls", args.log_controls, ".npz")
    if args.checkpoint_every is not None:
        check_output("--checkpoint", args.checkpoint, ".npz")
    track = parse_track(args.track, args.cars)
    shard = None
    if args.shard is not None:
        from ...runs.shard import Shard

        if args.resume or args.checkpoint_every is not None:
            raise UsageError(f"--shard {args.shard}: a shard does not checkpoint or resume "
                             f"(--checkpoint-every, --resume); run the shard again instead")
        shard = Shard.parse(args.shard, args.cars)
    if args.recording_id is not None and not args.recording_id.strip():
        raise UsageError("--recording-id '': must not be empty")
    specs, names = (None, None) if saved else fleet_specs(args.cars, args.car, args.mix)
    driver = make_driver(args.driver, args)
    stage = Stage.load(args.stage)
    if args.density is not None and args.start != "spread" and stage.spawn_layout != "spread":
        raise UsageError(f"--density {args.density:g}: only with --start spread (stage {stage.name} starts in a "
                         f"{stage.spawn_layout})")
    started = stage.with_start(args.start, args.density)
    if started.spawn_layout == "spread":
        started.lane_spacing(args.cars)  # a field that does not fit: refused before the run starts
    start_threads(args.threads)
    progress = None if args.quiet else ProgressBar(args.seconds)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = run(stage, specs, names=names, seconds=args.seconds, driver=driver, dt=1.0 / args.hz, seed=args.seed,
                     record=args.record, record_hz=args.record_hz, track=track, summary=args.summary,
                     control_log=args.log_controls, laps=args.laps, progress=progress,
                     checkpoint=args.checkpoint if args.checkpoint_every else None,
                     checkpoint_every=args.checkpoint_every, resume=args.resume,
                     meta={"cli": {key: getattr(args, key) for key in RUN_SETUP}},
                     shard=shard, recording_id=args.recording_id, collisions=args.collisions,
                     trajectory=args.trajectory, trajectory_hz=args.trajectory_hz, start=args.start,
                     density=args.density)
    finally:
        if progress is not None:
            progress.close()
    if not args.quiet:
        for w in caught:
            print(f"{PROG}: warning: {one_line(str(w.message))}", file=sys.stderr)
    if not args.quiet:
        report(result, args)
    return 130 if result["interrupted"] else 0


class ProgressBar:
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
        from ...runs.run import COMPILING

        status = COMPILING if p.get("compiling") else ""
        self.progress.update(self.task, completed=p["sim_time"], sim=p["sim_time"], rtf=p["real_time_factor"],
                             finished=p["finished"], rolled=p["rolled"], cars=p["cars"], status=status,
                             refresh=bool(status))  # shown now: the compile may hold the refresh thread off

    def close(self) -> None:
        self.progress.stop()


def report(result: dict, args) -> None:
    agg = result["aggregates"]
    state = "interrupted" if result["interrupted"] else "done"
    sh = result.get("shard")
    part = (f" (shard {sh['index']}/{sh['count']}: cars {sh['first_car']}-{sh['first_car'] + sh['cars'] - 1} "
            f"of {sh['field_cars']})" if sh else "")
    print(f"{result['stage']['name']}: {result['cars']} cars{part}, {result['sim_seconds']:.1f} s simulated in "
          f"{result['wall_seconds']:.1f} s ({state}); {agg['finished']} finished, {agg['rolled']} rolled, "
          f"{agg['off_terrain']} left the terrain, {agg['collisions']} collisions")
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
    if args.trajectory:
        print(f"  trajectories: {args.trajectory}   (plots: bitshox traffic-report {args.trajectory})")


def cmd_merge_summaries(args) -> int:
    from ...base.files import write_json
    from ...runs.summary import load_summary, merge_summaries

    check_output("--output", args.output, ".json")
    merged = merge_summaries([load_summary(p) for p in args.summaries], sources=list(args.summaries))
    write_json(args.output, merged)
    if not args.quiet:
        agg = merged["aggregates"]
        print(f"{merged['stage']['name']}: {merged['cars']} cars from {len(merged['shards'])} shards, "
              f"{merged['sim_seconds']:.1f} s simulated; {agg['finished']} finished, {agg['rolled']} rolled, "
              f"{agg['off_terrain']} left the terrain -> {args.output}")
    return 0
