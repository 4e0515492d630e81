"""The main job: a fleet driven along a stage, with outcomes, a Rerun recording and a JSON summary.

``run(stage, specs, ...)`` is what ``bitshox run`` calls. Output files appear complete or not at
all: they are written under a temporary name and renamed when finished. Ctrl-C (KeyboardInterrupt)
ends the run cleanly: the recording and the summary still cover what ran, and the summary is marked
``interrupted`` with the simulated time reached.

``run(..., shard=Shard(K, N, cars))`` (``bitshox run ... --shard K/N``) runs one shard of a field:
``specs`` and ``names`` are the whole field's, the process simulates only the shard's block of cars
and writes their outcomes under their global indices (see ``bitshox_ti.runs.shard``).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .. import __version__
from ..base.files import part_path, read_npz, write_atomic
from ..fleet import Fleet, FleetState
from ..kernels import runtime
from ..model.spec import CarSpec
from .drivers import AutopilotDriver, ControlLog, Driver
from .outcomes import Outcomes, aggregates, per_preset
from .shard import Shard
from .shard import recording_id as derive_recording_id
from .summary import SUMMARY_SCHEMA


def write_json(path: str | Path, data: dict) -> None:
    """Write JSON atomically (temporary file, then rename)."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def run(stage, specs: Sequence[CarSpec] | None, *, seconds: float, driver: Driver, dt: float | None = None,
        seed: int = 0, names: Sequence[str] | None = None, record: str | Path | None = None,
        record_hz: float = 30.0, track: Sequence[int] = (0,), summary: str | Path | None = None,
        control_log: str | Path | None = None, laps: int = 1, stop_when_finished: bool = True,
        checkpoint: str | Path | None = None, checkpoint_every: float | None = None,
        resume: str | Path | None = None, meta: dict | None = None,
        progress: Callable[[dict], None] | None = None, shard: Shard | tuple[int, int] | None = None,
        recording_id: str | None = None) -> dict:
    """Run ``specs`` (one per car) on ``stage`` for ``seconds`` of simulated time; returns the
    summary dict (also written to ``summary`` if given). ``progress`` is called about every
    0.1 s of wall time with a dict of sim_time, wall_time, real_time_factor, finished, rolled,
    cars and compiling (True in a call made just before the first step compiles the kernels: the
    wait that follows is the compile, seconds to a minute, once per machine).

    ``checkpoint``/``checkpoint_every``: save the whole run (fleet, driver, outcomes, start queue)
    to that .npz every so many simulated seconds (at a control step, where everything is consistent). ``resume``: continue such a
    checkpoint (``specs``, ``names``, ``dt``, ``seed`` and ``laps`` come from it) up to ``seconds``
    in all, bit-identically to a run that never stopped; a recording covers the resumed part.
    ``meta``: JSON-ready facts stored in checkpoints (the CLI keeps its arguments there).

    ``shard``: a ``Shard`` or ``(K, N)`` (shard K, 0-based, of N): ``specs`` and ``names`` (and
    ``track``: global indices) are the whole field's; only the shard's block of cars is simulated,
    with the positions, specs, names, paces and seeds they have in the whole run (the driver is
    ``driver.for_cars(block, field)``), and the summary holds their results under their global
    indices, with ``shard`` set (see ``bitshox_ti.runs.shard`` for what differs from an unsharded run).
    A shard's recording has the run's ``recording_id`` (default: derived from the run's settings,
    the same in every shard) and entity paths of its own, for ``rerun rrd merge``. Not with
    ``resume`` or ``checkpoint_every``. ``recording_id``: the recording's Rerun recording id
    (default for an unsharded run: a random one)."""
    if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds={seconds!r}: must be a positive number of simulated seconds")
    if not (isinstance(record_hz, (int, float)) and math.isfinite(record_hz) and 0 < record_hz <= 1000):
        raise ValueError(f"record_hz={record_hz!r}: must be in (0, 1000] Hz")
    if checkpoint_every is not None and not (math.isfinite(checkpoint_every) and checkpoint_every > 0):
        raise ValueError(f"checkpoint_every={checkpoint_every!r}: must be a positive number of simulated seconds")
    if shard is not None:
        if specs is None or resume:
            raise ValueError("shard: a sharded run cannot resume a checkpoint (run the shard again)")
        if checkpoint_every is not None:
            raise ValueError("shard: a sharded run does not write checkpoints (checkpoint_every must be None)")
        specs = list(specs)
        if not isinstance(shard, Shard):
            try:
                k, count = shard
            except (TypeError, ValueError):
                raise ValueError(f"shard={shard!r}: must be a Shard or (K, N), shard K (0-based) of N") from None
            shard = Shard(k, count, len(specs))
        if shard.cars != len(specs):
            raise ValueError(f"shard {shard.index}/{shard.count} is of a field of {shard.cars} cars; "
                             f"specs has {len(specs)} (give the whole field's specs)")
    runtime.ensure_init()
    saved = load_checkpoint(resume) if resume else None
    if saved is not None:
        if saved["driver_type"] != type(driver).__name__:
            raise ValueError(f"{resume}: the checkpoint was driven by {saved['driver_type']}, "
                             f"not {type(driver).__name__}")
        fleet = saved["fleet"]
        run_state = saved["run"]
        names, seed, laps = run_state["names"], run_state["seed"], run_state["laps"]
        x, y, yaw = run_state["spawn_x"], run_state["spawn_y"], run_state["spawn_yaw"]
        slot_mate, waiting = run_state["slot_mate"], run_state["waiting"]
    else:
        specs = list(specs)
        names = list(names) if names is not None else [s.name for s in specs]
        if len(names) != len(specs):
            raise ValueError(f"names: {len(names)} names for {len(specs)} cars (one per car)")
        block = shard.range if shard is not None else range(len(specs))
        field_specs, field_names = specs, names
        names = names[block.start:block.stop]
        fleet = Fleet(stage.terrain, list(specs[block.start:block.stop]), dt=dt)
        # A shard's cars stand where they stand in the whole field's start layout.
        x, y, yaw = (a[block.start:block.stop] for a in stage.spawn(len(specs), seed=seed))
        fleet.place(x, y, yaw)
        # A field larger than the start area starts in waves: later cars wait, parked on their slots.
        # (A shard's car whose slot mate is in another shard has none here: it starts at once.)
        slot_mate = np.arange(fleet.n_cars) - getattr(stage, "start_slots", fleet.n_cars)  # car before on the slot
        waiting = slot_mate >= 0
        if waiting.any():
            fleet.park(np.flatnonzero(waiting))
    n = fleet.n_cars
    field = shard.cars if shard is not None else n
    first = shard.first if shard is not None else 0
    track = list(track)
    bad = [i for i in track if not 0 <= i < field]
    if bad:
        raise ValueError(f"track: car {bad[0]} does not exist; the fleet has cars 0-{field - 1}")
    outcomes = Outcomes(stage, n, laps=laps, field=field)
    if shard is not None:
        if not callable(getattr(driver, "for_cars", None)):
            raise ValueError(f"driver {type(driver).__name__}: cannot drive a shard (it has no for_cars)")
        driver = driver.for_cars(shard.range, field)
    if isinstance(driver, AutopilotDriver):
        driver.reset(fleet, stage, tracker=outcomes.tracker)  # one route projection per step for both
    else:
        driver.reset(fleet, stage)
    if saved is not None:
        try:
            outcomes.load_state_dict(saved["outcomes"])
            driver.load_state_dict(saved["driver"])
        except (KeyError, TypeError, IndexError, AttributeError, ValueError) as e:
            raise ValueError(f"{resume}: damaged or incompatible run checkpoint: {_describe(e)}") from None
    else:
        outcomes.start_time[waiting] = np.nan

    def save_checkpoint() -> None:
        run_state = {"names": names, "seed": seed, "laps": laps, "spawn_x": x, "spawn_y": y, "spawn_yaw": yaw,
                     "slot_mate": slot_mate, "waiting": waiting, "stage": str(stage.path), "meta": meta or {}}
        write_checkpoint(checkpoint, fleet, run_state, type(driver).__name__, driver.state_dict(),
                         outcomes.state_dict())

    next_checkpoint = (fleet.time + checkpoint_every) if checkpoint and checkpoint_every else math.inf
    per_control = max(1, round(1.0 / (driver.control_hz * fleet.dt)))
    per_frame = max(1, round(1.0 / (record_hz * fleet.dt)))
    total = int(math.ceil(seconds / fleet.dt - 1e-9))
    log = ControlLog() if control_log else None

    recording = None
    if record:
        from ..outputs.telemetry import Recording

        record = Path(record)
        if shard is not None:
            if recording_id is None:
                recording_id = derive_recording_id(_run_facts(stage, field_specs, field_names, seed, seconds, fleet.dt,
                                                              laps, driver, record_hz, track, shard.count))
            recording = Recording(part_path(record), fleet, stage=stage, track=track, class_names=field_names,
                                  recording_id=recording_id, shard=shard, field_specs=field_specs)
        else:
            recording = Recording(part_path(record), fleet, stage=stage, track=track, class_names=names,
                                  recording_id=recording_id)
    interrupted = False
    wall0 = time.perf_counter()
    compiled_at = None
    last_progress = 0.0
    controls = None
    try:
        state = fleet.state()
        if saved is None:
            outcomes.update(fleet.time, state)
        if progress is not None and not fleet.kernels_compiled:
            progress(_progress(fleet, outcomes, time.perf_counter() - wall0, seconds, compiling=True))
        while fleet.steps < total:
            if fleet.steps % per_control == 0 and fleet.time >= next_checkpoint - 1e-9:
                save_checkpoint()
                next_checkpoint += checkpoint_every
            if fleet.steps % per_control == 0:
                controls = driver.controls(fleet.time, state)
                fleet.set_controls(*controls)
                if log is not None:
                    log.append(fleet.time, *fleet.ctrl[:, :3].T)
            if recording is not None and fleet.steps % per_frame == 0:
                recording.log(fleet, step=fleet.steps, controls=fleet.ctrl[:, :3], fleet_series=_series(state, outcomes))
            k = fleet.steps
            n_steps = min(per_control - k % per_control, per_frame - k % per_frame, total - k)
            fleet.step(n_steps)
            if compiled_at is None:
                compiled_at = (time.perf_counter(), fleet.steps)
            if fleet.steps % per_control == 0 or fleet.steps == total:
                state = after_control_step(fleet, stage, outcomes, waiting, slot_mate, (x, y, yaw), recording)
            else:
                state = fleet.state()
            now = time.perf_counter()
            if progress is not None and now - last_progress > 0.1:
                last_progress = now
                progress(_progress(fleet, outcomes, now - wall0, seconds))
            if stop_when_finished and outcomes.finished.all():
                break
        if recording is not None:
            recording.log(fleet, step=fleet.steps, controls=fleet.ctrl[:, :3], fleet_series=_series(state, outcomes))
    except KeyboardInterrupt:
        interrupted = True
    wall = time.perf_counter() - wall0
    if recording is not None:
        if interrupted:
            recording.event(f"run interrupted at t = {fleet.time:.2f} s", level="WARN")
        recording.close()
        os.replace(part_path(record), record)
    if log is not None:
        log.save(control_log)
    if progress is not None:
        progress(_progress(fleet, outcomes, wall, seconds))
    timed_steps = fleet.steps - compiled_at[1] if compiled_at else 0
    timed_wall = time.perf_counter() - compiled_at[0] if compiled_at else 0.0
    records = outcomes.records(names, first=first)
    result = {
        "schema": SUMMARY_SCHEMA,
        "bitshox_version": __version__,
        "stage": {"name": stage.name, "path": str(stage.path), "route_length_m": round(stage.route.length, 3),
                  "closed": bool(stage.route.closed), "laps": laps if stage.route.closed else None},
        "seed": seed,
        "driver": type(driver).__name__,
        "dt_s": fleet.dt,
        "physics_hz": 1.0 / fleet.dt,
        "control_hz": driver.control_hz,
        "cars": n,
        "presets": {name: names.count(name) for name in dict.fromkeys(names)},
        "sim_seconds": round(fleet.time, 6),
        "requested_seconds": seconds,
        "wall_seconds": round(wall, 3),
        "car_steps_per_second": round(timed_steps * n / timed_wall) if timed_wall > 0 else None,
        "real_time_factor": round(fleet.time / wall, 3) if wall > 0 else None,
        "interrupted": interrupted,
        "resumed_from": str(resume) if resume else None,
        "checkpoint": str(checkpoint) if checkpoint else None,
        "recording": str(record) if record else None,
        "recording_id": recording.recording_id if recording is not None else None,
        "shard": shard.to_json() if shard is not None else None,
        "aggregates": aggregates(records),
        "per_preset": per_preset(records),
        "car_results": records,
    }
    if summary:
        write_json(summary, result)
    return result


RUN_CHECKPOINT_SCHEMA = "bitshox.run-checkpoint/1"


def _flatten(prefix: str, d: dict, arrays: dict, plain: dict) -> None:
    """Arrays of a nested state dict under "prefix/key" names; everything else JSON-ready."""
    for key, value in d.items():
        if isinstance(value, np.ndarray):
            arrays[f"{prefix}/{key}"] = value
        elif isinstance(value, dict) and key != "meta":
            sub: dict = {}
            _flatten(f"{prefix}/{key}", value, arrays, sub)
            plain[key] = sub
        else:
            plain[key] = value


def _unflatten(prefix: str, plain: dict, arrays: dict) -> dict:
    out = {}
    for key, value in plain.items():
        out[key] = _unflatten(f"{prefix}/{key}", value, arrays) if isinstance(value, dict) and key != "meta" else value
    for name, value in arrays.items():
        head, _, key = name.rpartition("/")
        if head == prefix:
            out[key] = value
    return out


def write_checkpoint(path, fleet: Fleet, run_state: dict, driver: str, driver_state: dict, outcomes: dict) -> None:
    """Save a whole run (see ``run``) to a .npz, atomically; data only (no pickles)."""
    arrays = {f"fleet/{k}": v for k, v in fleet.checkpoint_arrays().items()}
    plain: dict = {"schema": RUN_CHECKPOINT_SCHEMA, "driver_type": driver}
    for prefix, d in (("run", run_state), ("driver", driver_state), ("outcomes", outcomes)):
        sub: dict = {}
        _flatten(prefix, d, arrays, sub)
        plain[prefix] = sub
    arrays["meta"] = np.array(json.dumps(plain, allow_nan=True))

    def write(tmp: Path) -> None:
        with tmp.open("wb") as fh:
            np.savez_compressed(fh, **arrays)

    write_atomic(path, write)


def load_checkpoint(path) -> dict:
    """The parts of a run checkpoint: fleet (a Fleet), run, driver and outcomes state dicts,
    driver_type."""
    data = read_npz(path, "run checkpoint")
    try:
        plain = json.loads(str(data.pop("meta")))
    except (KeyError, ValueError) as e:
        raise ValueError(f"{path}: not a Bit Shox run checkpoint: {e}") from None
    if plain.get("schema") != RUN_CHECKPOINT_SCHEMA:
        raise ValueError(f"{path}: checkpoint schema {plain.get('schema')!r}; this version reads {RUN_CHECKPOINT_SCHEMA!r}")
    try:
        fleet_arrays = {k[len("fleet/"):]: v for k, v in data.items() if k.startswith("fleet/")}
        out = {"fleet": Fleet.from_checkpoint_arrays(fleet_arrays, source=str(path)),
               "driver_type": str(plain["driver_type"])}
        for prefix in ("run", "driver", "outcomes"):
            out[prefix] = _unflatten(prefix, plain[prefix], data)
        run_state = out["run"]
        n = out["fleet"].n_cars
        for key in ("spawn_x", "spawn_y", "spawn_yaw", "slot_mate", "waiting"):
            if np.shape(run_state[key]) != (n,):
                raise ValueError(f"run/{key} does not have one value per car")
        if len(run_state["names"]) != n:
            raise ValueError("run/names does not have one name per car")
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as e:
        if isinstance(e, ValueError) and str(e).startswith(str(path)):
            raise  # already names the file
        raise ValueError(f"{path}: damaged or incompatible run checkpoint: {_describe(e)}") from None
    return out


def _describe(e: Exception) -> str:
    return f"missing {e}" if isinstance(e, KeyError) else str(e)


def after_control_step(fleet: Fleet, stage, outcomes: Outcomes, waiting: np.ndarray, slot_mate: np.ndarray,
                       spawn: tuple, recording) -> FleetState:
    """After a control step's physics: the outcomes updated, waiting cars released onto the
    slots that cleared, the events recorded. Returns the fleet's state from then."""
    state = fleet.state()
    events = outcomes.update(fleet.time, state)
    if waiting.any():
        events += _release(fleet, stage, outcomes, waiting, slot_mate, spawn)
        state = fleet.state()
    if recording is not None:
        for car, text in events:
            recording.event(text, car=car)
    return state


def _release(fleet: Fleet, stage, outcomes: Outcomes, waiting: np.ndarray, slot_mate: np.ndarray,
             spawn: tuple[np.ndarray, np.ndarray, np.ndarray]) -> list[tuple[int, str]]:
    """Start the waiting cars whose slot is clear: the car before them on it has crossed the start
    line (by a car length), or is out of the race (rolled, off the terrain, diverged)."""
    mate = np.maximum(slot_mate, 0)
    clear = (outcomes.position[mate] > outcomes.start_s + START_CLEARANCE) | outcomes.out[mate]
    go = np.flatnonzero(waiting & ~waiting[mate] & clear)
    if len(go) == 0:
        return []
    x, y, yaw = spawn
    fleet.place(x[go], y[go], yaw[go], cars=go)
    waiting[go] = False
    t = fleet.time
    outcomes.start_time[go] = t
    return [(int(i), f"started at t = {t:.2f} s") for i in go]


START_CLEARANCE = 5.0  # [m] past the start line before the next car takes the slot


def _series(state, outcomes: Outcomes) -> dict[str, float]:
    return {
        "mean_speed": float(np.linalg.norm(state.velocity, axis=1).mean()),
        "finished": float(outcomes.finished.sum()),
        "rolled": float(state.rolled.sum()),
        "off_road": float(outcomes.off_road.sum()),
    }


# What a progress bar shows while run's first step compiles the kernels (its progress dict's
# ``compiling``): seconds with Taichi's offline cache warm, up to a minute with it empty.
COMPILING = "compiling kernels…"


def _progress(fleet: Fleet, outcomes: Outcomes, wall: float, seconds: float, compiling: bool = False) -> dict:
    return {"sim_time": fleet.time, "seconds": seconds, "wall_time": wall,
            "real_time_factor": fleet.time / wall if wall > 0 else 0.0,
            "finished": int(outcomes.finished.sum()), "rolled": int(outcomes.rolled.sum()), "cars": fleet.n_cars,
            "compiling": compiling}


def _run_facts(stage, specs, names, seed, seconds, dt, laps, driver, record_hz, track, shards) -> dict:
    """What makes a run the run it is, for the recording id its shards share."""
    presets = {name: names.count(name) for name in dict.fromkeys(names)}
    return {"stage": [stage.name, str(stage.path), round(stage.route.length, 3)], "cars": len(specs),
            "presets": presets, "specs": {name: repr(specs[names.index(name)]) for name in presets},
            "seed": seed, "seconds": seconds, "dt": dt, "laps": laps, "driver": type(driver).__name__,
            "control_hz": driver.control_hz, "record_hz": record_hz, "track": list(track), "shards": shards}
