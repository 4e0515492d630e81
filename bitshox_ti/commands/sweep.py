"""Tuning at fleet scale: drive many variants of one car down a stage and rank them.

``sweep(stage, base_spec, vary={...}, ...)`` (and ``bitshox sweep``) builds variants of a car spec
by a grid, random or Sobol samples or a CMA-ES optimiser, drives each variant ``repeats`` times
and ranks them by an objective. Every car of a fleet run (``bitshox_ti.runs.run.run``) is one variant ×
one repeat, so one fleet run evaluates a whole batch of variants.

Each car drives alone: every car starts from the pole position of the stage (its first start slot,
with the seed's jitter), there are no start waves, and the autopilot does not follow other cars
(the cars never collide anyway). Repeat r of every variant gets the autopilot pace of car r of an
ordinary run with the same seed, so variants meet the same set of driver paces (common random
numbers). A car's run is therefore a function of its variant, its repeat and the sweep's settings
only, never of the batch it ran in: batching, sharding over Ray workers, or resuming does not
change any result (tested to the bit).

Outputs in ``out``: ``results.csv`` (one row per variant, appended as batches finish, sorted by
variant when the sweep completes; ``results.parquet`` too when pyarrow is present, as it is with
rerun-sdk), ``best.toml`` (the best spec), PNG plots, ``best_worst.rrd`` (a Rerun recording of the
best few and the worst few variants, re-run) with its summary ``best_worst.json``, ``report.txt``
and ``sweep.json`` (the sweep's definition). Running the same sweep again with the same ``out``
continues it: variants already in ``results.csv`` are not run again.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import io
import json
import math
import numbers
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..model.spec import AXLE_FIELDS, CarSpec, numeric_fields
from ..physics.body import GRAVITY
from ..runs.drivers import AutopilotDriver, ConstantDriver, Driver, ScriptDriver

SCHEMA = "bitshox.sweep/1"
METHODS = ("grid", "random", "sobol", "cmaes")
DEFAULT_GRID = 8  # points per range parameter when --grid is not given
DEFAULT_SAMPLES = 256
DEFAULT_BATCH_CARS = 1024  # cars per fleet run (in one process)
RAY_MAX_RETRIES = 3  # a batch whose worker dies is run again this many times
OUT_PENALTY = 1e12  # cmaes fitness offset for variants out of the race / refused (ranked last)
EXTRA_HINT = "pip install 'bitshox_ti[sweep]'"

# Objectives: name -> (per-car record key, default direction). "stage_time" of a repeat that did not
# finish counts as seconds × (2 − progress): worse than any finisher, better the further it got.
OBJECTIVES = {
    "stage_time": ("stage_time_s", "min"),
    "distance": ("distance_m", "max"),
    "progress": ("progress", "max"),
    "max_lat_g": ("max_lat_g", "max"),
    "max_speed": ("max_speed_mps", "max"),
    "mean_speed": ("mean_speed_mps", "max"),
    "time_off_road": ("time_off_road_s", "min"),
}
UNITS = {"stage_time": "s", "distance": "m", "progress": "0-1", "max_lat_g": "g", "max_speed": "m/s",
         "mean_speed": "m/s", "time_off_road": "s"}
METRICS = ("stage_time_s", "distance_m", "progress", "max_speed_mps", "mean_speed_mps",
           "max_lateral_acceleration_mps2", "max_lat_g", "time_off_road_s")
COUNTS = ("finished", "rolled", "off_terrain", "diverged")


class SweepError(RuntimeError):
    """A sweep could not finish (e.g. Ray gave up on a batch); the rows that finished are saved."""


# --- the varied parameters ------------------------------------------------------------------------

def varying_fields() -> list[str]:
    """Names ``vary`` accepts: every numeric car field, ``drive`` (a list of values), and the
    per-axle shorthands (``friction`` sets friction_front and friction_rear to one value)."""
    return numeric_fields() + ["drive"] + list(AXLE_FIELDS)


@dataclasses.dataclass(frozen=True)
class Param:
    """One varied parameter: a range [low, high] or a list of values, applied to ``fields``."""

    name: str
    fields: tuple[str, ...]
    low: float | None = None
    high: float | None = None
    values: tuple | None = None  # a list of values instead of a range

    @property
    def is_range(self) -> bool:
        return self.values is None

    def describe(self) -> str:
        return f"{self.low!r}:{self.high!r}" if self.is_range else ",".join(map(str, self.values))

    def value(self, u: float):
        """The value at u in [0, 1] (a list: its floor(u·k)-th value)."""
        if self.is_range:
            return float(min(max(self.low + u * (self.high - self.low), self.low), self.high))
        return self.values[min(int(u * len(self.values)), len(self.values) - 1)]


def parse_vary(text: str) -> tuple[str, Any]:
    """``NAME=LOW:HIGH`` or ``NAME=V1,V2,...`` (the ``--vary`` syntax) -> (name, (low, high) or [values])."""
    name, sep, rhs = text.partition("=")
    name, rhs = name.strip(), rhs.strip()
    if not sep or not name or not rhs:
        raise ValueError(f"--vary {text!r}: expected NAME=LOW:HIGH or NAME=V1,V2,... "
                         f"(e.g. spring_front=20000:80000 or drive=fwd,awd)")
    if ":" in rhs:
        lo, sep2, hi = rhs.partition(":")
        try:
            return name, (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--vary {text!r}: LOW and HIGH must be numbers, e.g. {name}=20000:80000") from None
    values = [v.strip() for v in rhs.split(",")]
    if any(not v for v in values):
        raise ValueError(f"--vary {text!r}: an empty value in the list")
    out = []
    for v in values:
        try:
            out.append(float(v))
        except ValueError:
            out.append(v)
    return name, out


def make_params(base: CarSpec, vary: dict[str, Any], *, what: str = "vary") -> list[Param]:
    """Check ``vary`` ({name: (low, high) or [values]}) against the base spec: the names are car
    fields (or axle shorthands), the ranges are not empty, and each end of a range (each listed
    value) is accepted by the spec with the other varied fields somewhere in theirs. Combinations
    the spec refuses are not errors: the sweep reports them as invalid variants."""
    if not isinstance(vary, dict) or not vary:
        raise ValueError(f"{what}: give at least one parameter to vary, e.g. spring_front=20000:80000")
    allowed = varying_fields()
    params = []
    seen: dict[str, str] = {}
    for name, spec in vary.items():
        label = f"{'--vary ' if what == '--vary' else 'vary '}{name}={_show_range(spec)}"
        if not isinstance(name, str) or name not in allowed:
            close = difflib.get_close_matches(str(name), allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"{label}: unknown car field {name!r}{hint}; fields that can vary: {', '.join(allowed)}")
        fields = (f"{name}_front", f"{name}_rear") if name in AXLE_FIELDS else (name,)
        for f in fields:
            if f in seen:
                raise ValueError(f"{label}: {f} is already varied by {seen[f]}")
            seen[f] = name
        if isinstance(spec, tuple) and len(spec) == 2 and name != "drive":
            lo, hi = spec
            if any(isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) for v in spec):
                raise ValueError(f"{label}: LOW and HIGH must be finite numbers")
            lo, hi = float(lo), float(hi)
            if not lo < hi:
                raise ValueError(f"{label}: empty range; expected LOW:HIGH with LOW < HIGH")
            param = Param(name, fields, low=lo, high=hi)
        elif isinstance(spec, (list, tuple)):
            values = list(spec)
            if not values:
                raise ValueError(f"{label}: an empty list of values")
            if name == "drive":
                bad = [v for v in values if str(v).strip().lower() not in ("fwd", "rwd", "awd")]
                if bad:
                    raise ValueError(f"{label}: drive={bad[0]!r}: must be one of 'fwd', 'rwd', 'awd'")
                values = [str(v).strip().lower() for v in values]
            else:
                bad = [v for v in values if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v)]
                if bad:
                    raise ValueError(f"{label}: {bad[0]!r} is not a finite number")
                values = [float(v) for v in values]
            if len(set(values)) != len(values):
                raise ValueError(f"{label}: a value is listed twice")
            param = Param(name, fields, values=tuple(values))
        else:
            if name == "drive":
                raise ValueError(f"{label}: drive takes a list of values, e.g. drive=fwd,awd")
            raise ValueError(f"{label}: expected a range (LOW, HIGH) or a list of values")
        params.append(param)
    for param in params:
        _check_accepted(base, param, [p for p in params if p is not param], what)
    return params


def _check_accepted(base: CarSpec, param: Param, others: list[Param], what: str) -> None:
    """Each end of a range (each listed value) must be a spec the base accepts with the other
    varied parameters somewhere in theirs (their ends and middles are tried): a value no
    combination can make valid is an error; combinations that fail are reported variants."""
    import itertools

    label = f"{'--vary ' if what == '--vary' else 'vary '}{param.name}={param.describe()}"
    choices = [[o.low, (o.low + o.high) / 2, o.high] if o.is_range else list(o.values) for o in others]
    for v in ([param.low, param.high] if param.is_range else list(param.values)):
        mine = {f: v for f in param.fields}
        reason = None
        for combo in itertools.islice(itertools.product(*choices), 4096):
            try:
                base.replace(**{f: c for o, c in zip(others, combo) for f in o.fields}, **mine)
                break
            except ValueError as e:
                reason = reason or e
        else:
            try:  # the reason with the others at the base spec's values, where that fails too
                base.replace(**mine)
            except ValueError as e:
                reason = e
            text = str(reason)
            own = any(text.startswith(f"{f}=") for f in param.fields)
            raise ValueError(f"{label}: the car spec refuses " + ("it: " if own else f"{_fields_text(param.fields)}={v!r}: ")
                             + text)


def _fields_text(fields: Sequence[str]) -> str:
    return "/".join(fields)


def _show_range(spec: Any) -> str:
    if isinstance(spec, tuple) and len(spec) == 2:
        return f"{spec[0]!r}:{spec[1]!r}"
    if isinstance(spec, (list, tuple)):
        return ",".join(map(str, spec))
    return repr(spec)


def parse_grid(text: str | int | Sequence[int] | None, params: Sequence[Param], *, what: str = "--grid") -> list[int]:
    """Points per range parameter: one count for all (``16``) or one per range parameter in order
    (``16x16``); list parameters always take all their values."""
    ranges = [p for p in params if p.is_range]
    if text is None:
        counts = [DEFAULT_GRID] * len(ranges)
    else:
        if isinstance(text, str):
            try:
                counts = [int(c) for c in text.lower().split("x")]
            except ValueError:
                raise ValueError(f"{what} {text!r}: expected point counts like 16 or 16x16") from None
        elif isinstance(text, int):
            counts = [text]
        else:
            counts = list(text)
        if len(counts) == 1:
            counts = counts * len(ranges)
        if len(counts) != len(ranges):
            names = ", ".join(p.name for p in ranges) or "none"
            raise ValueError(f"{what} {text!r}: {len(counts)} counts for {len(ranges)} range parameter(s) ({names})")
        bad = [c for c in counts if isinstance(c, bool) or not isinstance(c, int) or c < 2]
        if bad:
            raise ValueError(f"{what} {text!r}: each count must be an integer >= 2")
    total = math.prod(counts) * math.prod(len(p.values) for p in params if not p.is_range)
    if total > MAX_VARIANTS:
        raise ValueError(f"{what} {text!r}: {total:,} variants; at most {MAX_VARIANTS:,}")
    return counts


MAX_VARIANTS = 10_000_000


# --- sampling -------------------------------------------------------------------------------------

def grid_points(params: Sequence[Param], counts: Sequence[int]) -> list[dict]:
    """Every combination, the first parameter varying slowest."""
    axes, k = [], 0
    for p in params:
        if p.is_range:
            axes.append([float(v) for v in np.linspace(p.low, p.high, counts[k])])
            k += 1
        else:
            axes.append(list(p.values))
    grids = np.meshgrid(*[np.arange(len(a)) for a in axes], indexing="ij")
    idx = np.stack([g.ravel() for g in grids], axis=1)
    return [{p.name: axes[j][i[j]] for j, p in enumerate(params)} for i in idx]


def unit_samples(method: str, n: int, d: int, seed: int) -> np.ndarray:
    """(n, d) points in [0, 1): uniform random (NumPy, PCG64) or scrambled Sobol (SciPy); the first
    n of a larger draw are the same points."""
    if method == "random":
        return np.random.Generator(np.random.PCG64(seed)).random((n, d))
    try:
        from scipy.stats import qmc
    except ImportError:
        raise ValueError(f"method 'sobol' needs SciPy: {EXTRA_HINT}") from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "balance properties" for n not a power of 2: fine here
        return qmc.Sobol(d, scramble=True, rng=np.random.default_rng(seed)).random(n)


# --- one batch: a fleet run of variants × repeats -------------------------------------------------

class _SoloStage:
    """The stage as a car driving alone sees it: every car on the pole (start slot 0 of a one-car
    field, with the seed's jitter), one start wave. Everything else is the stage's."""

    start_slots = 2**62  # no waves

    def __init__(self, stage):
        self._stage = stage

    def __getattr__(self, name):
        if name.startswith("_"):  # (unpickling looks up hooks before _stage exists)
            raise AttributeError(name)
        return getattr(self._stage, name)

    def start_s(self, n: int) -> float:
        return self._stage.start_s(1)

    def spawn(self, n: int, seed: int = 0):
        x, y, yaw = self._stage.spawn(1, seed)
        return np.repeat(x, n), np.repeat(y, n), np.repeat(yaw, n)


class SoloAutopilot(AutopilotDriver):
    """The autopilot for sweeps: car i drives at the pace of repeat ``repeat[i]`` (car r's pace in
    an ordinary run with the seed) and does not follow other cars: each car drives alone."""

    def __init__(self, repeat, **kwargs):
        super().__init__(**kwargs)
        self.repeat = np.asarray(repeat, np.int64)

    def reset(self, fleet, stage=None, tracker=None):
        from ..base import rng

        super().reset(fleet, stage, tracker=tracker)
        self.pace = rng.uniform(self.seed, 1, self.repeat, 0.85, 1.0)  # as AutopilotDriver: stream 1

    def for_cars(self, cars, field):
        d = super().for_cars(cars, field)
        d.repeat = self.repeat[cars.start:cars.stop]
        return d

    def _follow_speed(self, query, progress, lateral, speed, blocking):
        return np.full(len(query), np.inf)


def _driver_config(driver) -> dict:
    """A picklable description of the sweep's driver (built anew for every batch)."""
    if driver is None or driver == "autopilot":
        return {"kind": "autopilot", "top_speed": 30.0, "control_hz": 50.0}
    if isinstance(driver, AutopilotDriver):
        return {"kind": "autopilot", "top_speed": driver.top_speed, "control_hz": driver.control_hz}
    if isinstance(driver, (ConstantDriver, ScriptDriver)):
        if isinstance(driver, ConstantDriver) and any(np.ndim(v) for v in driver.values):
            raise ValueError("driver: a ConstantDriver for a sweep takes scalar throttle, brake and steer")
        return {"kind": "fixed", "driver": driver}
    raise ValueError(f"driver={driver!r}: a sweep drives with 'autopilot', an AutopilotDriver, a ConstantDriver "
                     f"or a ScriptDriver (the same controls for every car)")


def _make_driver(config: dict, repeat: np.ndarray, seed: int) -> Driver:
    if config["kind"] == "autopilot":
        return SoloAutopilot(repeat, seed=seed, top_speed=config["top_speed"], control_hz=config["control_hz"])
    return config["driver"]


def run_batch(stage, job: dict, progress: Callable[[dict], None] | None = None) -> list[dict]:
    """Run one batch (``job``: variants, base spec, settings) as one fleet run; one table row per
    variant. Pure: the rows depend only on the job's variants and settings."""
    from ..runs.run import run

    variants = job["variants"]
    repeats = job["repeats"]
    specs, repeat = [], []
    for v in variants:
        spec = job["base"].replace(**expand(v["params"], job["fields"]))
        specs += [spec] * repeats
        repeat += list(range(repeats))
    repeat = np.array(repeat)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # near-unstable warnings: one per variant would drown the progress bar
        summary = run(_SoloStage(stage), specs, seconds=job["seconds"], dt=job["dt"], seed=job["seed"],
                      driver=_make_driver(job["driver"], repeat, job["seed"]), names=["variant"] * len(specs),
                      progress=progress)
    if summary["interrupted"]:
        raise KeyboardInterrupt
    records = summary["car_results"]
    return [_row(v, records[k * repeats:(k + 1) * repeats], job) for k, v in enumerate(variants)]


def expand(params: dict, fields: dict[str, tuple[str, ...]]) -> dict:
    """Car-field changes of a variant: a shorthand like ``friction`` sets both axles."""
    return {f: value for name, value in params.items() for f in fields[name]}


def _row(variant: dict, records: list[dict], job: dict) -> dict:
    row = _blank_row(variant)
    key, _ = OBJECTIVES[job["objective"]]
    seconds = job["seconds"]
    values = {m: [] for m in METRICS}
    per_repeat = []
    for r in records:
        r = dict(r, max_lat_g=r["max_lateral_acceleration_mps2"] / GRAVITY)
        for m in METRICS:
            if r.get(m) is not None:
                values[m].append(float(r[m]))
        if key == "stage_time_s" and r["stage_time_s"] is None:
            per_repeat.append(seconds * (2.0 - r["progress"]))
        else:
            per_repeat.append(float(r[key]))
    row["repeats"] = len(records)
    for m in METRICS:
        row[m] = float(np.mean(values[m])) if len(values[m]) == len(records) else None
    for c in COUNTS:
        row[c] = sum(bool(r[c]) for r in records)
    row["objective"] = float(np.mean(per_repeat))
    row["objective_std"] = float(np.std(per_repeat))
    row["status"] = "out" if row["rolled"] or row["off_terrain"] or row["diverged"] else "ok"
    return row


def _blank_row(variant: dict) -> dict:
    return {"variant": variant["variant"], "generation": variant["generation"], "status": "", **variant["params"],
            "objective": None, "objective_std": None, "repeats": 0, **{m: None for m in METRICS},
            **{c: 0 for c in COUNTS}, "error": ""}


def _invalid_row(variant: dict, error: str) -> dict:
    row = _blank_row(variant)
    row.update(status="invalid", error=error)
    return row


def _ray_batch(stage, job: dict) -> tuple[list[dict], int]:
    """A Ray task: its own process, its own Taichi runtime (one thread: Ray gives each task a CPU)."""
    from ..kernels import runtime

    runtime.init(threads=1)
    rows = run_batch(stage, job)
    if job.get("crash"):  # tests: the worker dies `times` times, after the work, before replying
        marker, times = job["crash"]
        died = Path(marker).read_text().count("\n") if os.path.exists(marker) else 0
        if died < times:
            with open(marker, "a") as fh:
                fh.write(f"{os.getpid()}\n")
            os._exit(1)
    return rows, os.getpid()


# --- the results table ----------------------------------------------------------------------------

def table_columns(params: Sequence[Param]) -> list[str]:
    return (["variant", "generation", "status"] + [p.name for p in params] + ["objective", "objective_std", "repeats"]
            + list(METRICS) + list(COUNTS) + ["error"])


_INT_COLUMNS = {"variant", "generation", "repeats", *COUNTS}
_TEXT_COLUMNS = {"status", "error", "drive"}


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # round-trips exactly: a resumed table is the same to the bit
    return str(v)


def _parse_cell(column: str, text: str):
    if column in _TEXT_COLUMNS:
        return text
    if text == "":
        return None
    return int(text) if column in _INT_COLUMNS else float(text)


class Journal:
    """``results.csv``: rows appended (and flushed to disk) as batches finish; read back on resume."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = path, columns

    def load(self) -> dict[int, dict]:
        """Rows already written, by variant; a torn last line (a crash mid-write) is dropped."""
        if not self.path.exists():
            return {}
        text = self.path.read_text(encoding="utf-8")
        complete, _, torn = text.rpartition("\n")
        lines = (complete + "\n") if complete else ""
        reader = csv.reader(io.StringIO(lines))
        try:
            header = next(reader)
        except StopIteration:
            header = []
        if header and header != self.columns:
            raise ValueError(f"{self.path}: its columns {header} are not this sweep's {self.columns}")
        rows = {}
        for k, cells in enumerate(reader, start=2):
            if len(cells) != len(self.columns):
                raise ValueError(f"{self.path}: line {k}: {len(cells)} values for {len(self.columns)} columns")
            try:
                row = {c: _parse_cell(c, t) for c, t in zip(self.columns, cells)}
            except ValueError as e:
                raise ValueError(f"{self.path}: line {k}: {e}") from None
            rows[row["variant"]] = row
        if torn or not header:  # rewrite without the torn line (or with a header)
            self._write(sorted(rows.values(), key=lambda r: r["variant"]), self.path)
        return rows

    def append(self, rows: Iterable[dict]) -> None:
        new = not self.path.exists()
        with self.path.open("a", encoding="utf-8", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            if new:
                w.writerow(self.columns)
            for row in rows:
                w.writerow([_cell(row.get(c)) for c in self.columns])
            fh.flush()
            os.fsync(fh.fileno())

    def finish(self, rows: list[dict]) -> None:
        """Rewrite the table sorted by variant (atomically)."""
        tmp = self.path.with_name(self.path.name + ".part")
        self._write(rows, tmp)
        os.replace(tmp, self.path)

    def _write(self, rows: list[dict], path: Path) -> None:
        with path.open("w", encoding="utf-8", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(self.columns)
            for row in rows:
                w.writerow([_cell(row.get(c)) for c in self.columns])
            fh.flush()
            os.fsync(fh.fileno())


# --- executors: in this process, or Ray tasks -----------------------------------------------------

class _Local:
    workers = 1

    def __init__(self, stage, progress_hook=None):
        self.stage, self.progress_hook = stage, progress_hook
        self.pids = {os.getpid()}

    def map(self, jobs: list[dict]) -> Iterator[tuple[dict, list[dict]]]:
        from ..kernels import runtime

        runtime.ensure_init()
        for job in jobs:
            hook = None if self.progress_hook is None else (lambda p, job=job: self.progress_hook(job, p))
            yield job, run_batch(self.stage, job, progress=hook)

    def close(self):
        pass


class _Ray:
    """Batches as Ray tasks (``max_retries``: a batch whose worker dies runs again elsewhere)."""

    def __init__(self, stage, address: str, crash: tuple[str, int] | None = None):
        try:
            import ray
        except ImportError:
            raise ValueError("--ray needs Ray: pip install 'bitshox_ti[ray]'") from None
        import logging

        self.ray = ray
        self.own = not ray.is_initialized()
        if self.own:
            kwargs = {"include_dashboard": False, "logging_level": logging.WARNING, "configure_logging": True}
            try:
                if address in (None, "", "local"):
                    ray.init(**kwargs)
                else:
                    ray.init(address=address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as e:
                raise ValueError(f"--ray {address}: cannot start or join a Ray cluster: {e}") from None
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.stage_ref = ray.put(stage)
        self.task = ray.remote(max_retries=RAY_MAX_RETRIES, num_cpus=1)(_ray_batch)
        self.crash = crash
        self.pids: set[int] = set()

    def map(self, jobs: list[dict]) -> Iterator[tuple[dict, list[dict]]]:
        ray = self.ray
        pending = {}
        for k, job in enumerate(jobs):
            if self.crash and k == 0:
                job = dict(job, crash=self.crash)
            pending[self.task.remote(self.stage_ref, job)] = job
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    job = pending.pop(ref)
                    try:
                        rows, pid = ray.get(ref)
                    except ray.exceptions.RayError as e:
                        first = _one_line(str(e)).strip()[:300]
                        raise SweepError(f"a Ray task failed (after {RAY_MAX_RETRIES} retries if its worker died): "
                                         f"{type(e).__name__}: {first}") from None
                    self.pids.add(pid)
                    yield job, rows
        finally:
            for ref in pending:  # interrupted: do not leave work running on the cluster
                ray.cancel(ref, force=True)

    def close(self):
        if self.own:
            self.ray.shutdown()


# --- the sweep ------------------------------------------------------------------------------------

@dataclasses.dataclass
class SweepResult:
    """What a sweep found. ``rows``: one dict per variant (the table's columns), by variant id;
    ``ranking``: variant ids best first (variants that ran; those out of the race after the rest);
    ``best``/``best_spec``: the best variant that stayed in the race (None if none did)."""

    rows: list[dict]
    columns: list[str]
    params: list[str]
    objective: str
    direction: str
    ranking: list[int]
    best: dict | None
    best_spec: CarSpec | None
    generations: list[dict]
    evaluated: int  # variants this call ran (the rest came from a resumed table)
    out: Path | None
    definition: dict
    batches: int = 0  # fleet runs this call made
    processes: int = 0  # processes that ran them (this one, or Ray workers)

    def column(self, name: str) -> np.ndarray:
        """A column as an array (numbers: float with NaN for empty cells)."""
        if name not in self.columns:
            raise KeyError(f"{name!r}: not a column; columns: {', '.join(self.columns)}")
        values = [r.get(name) for r in self.rows]
        if name in _TEXT_COLUMNS:
            return np.array(values, dtype=object)
        return np.array([np.nan if v is None else v for v in values], dtype=float)

    @property
    def sign(self) -> float:
        """+1 when lower objectives are better, −1 when higher are."""
        return 1.0 if self.direction == "min" else -1.0

    def row(self, variant: int) -> dict:
        return next(r for r in self.rows if r["variant"] == variant)


def _direction(objective: str, what: str = "objective=") -> tuple[str, str]:
    if not isinstance(objective, str):
        raise ValueError(f"{what}{objective!r}: must be a string, one of {', '.join(OBJECTIVES)}")
    name, _, direction = objective.partition(":")
    if name not in OBJECTIVES:
        close = difflib.get_close_matches(name, OBJECTIVES, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"{what}{objective!r}: unknown{hint}; one of {', '.join(OBJECTIVES)} "
                         f"(optionally NAME:min or NAME:max)")
    direction = direction or OBJECTIVES[name][1]
    if direction not in ("min", "max"):
        raise ValueError(f"{what}{objective!r}: the direction after ':' must be min or max")
    return name, direction


def _rank(rows: Iterable[dict], direction: str) -> list[int]:
    sign = 1.0 if direction == "min" else -1.0
    ran = [r for r in rows if r["status"] in ("ok", "out")]
    return [r["variant"] for r in sorted(ran, key=lambda r: (r["status"] != "ok", sign * r["objective"], r["variant"]))]


def sweep(stage, base_spec: CarSpec | str = "rally", vary: dict[str, Any] | None = None, *,
          method: str | None = None, samples: int | None = None, grid: str | int | Sequence[int] | None = None,
          repeats: int = 4, objective: str = "stage_time", seconds: float = 120.0, seed: int = 0,
          hz: float = 200.0, driver="autopilot", out: str | Path | None = None, ray: str | None = None,
          batch_cars: int = DEFAULT_BATCH_CARS, popsize: int | None = None, tolerance: float | None = None,
          record_best: int = 3, plots: bool = True, progress: bool | Callable[[dict], None] = False,
          _crash_worker: tuple[str, int] | None = None) -> SweepResult:
    """Sweep or optimise ``vary`` ({field: (low, high) or [values]}) of ``base_spec`` on ``stage``.

    ``method``: "grid" (``grid`` points per range parameter, default 8), "random" or "sobol"
    (``samples`` variants), "cmaes" (CMA-ES, ``cma`` package: generations of ``popsize`` variants,
    each one fleet run, until ``samples`` variants are spent, the objective's spread in a
    generation is below ``tolerance`` or CMA-ES stops itself). Default: grid, or random when
    ``samples`` is given. Each variant drives ``repeats`` times (the autopilot at different paces);
    ``objective`` (see ``OBJECTIVES``; ``NAME:min``/``NAME:max`` overrides the direction) is the
    mean over the repeats. ``seconds`` and ``hz``: each run's simulated time and physics rate.
    ``driver``: "autopilot" (or an AutopilotDriver for its top speed and control rate), a
    ConstantDriver or a ScriptDriver.

    ``out``: a folder for the outputs (see the module docstring); a folder holding this same
    sweep is continued. ``ray``: None runs in this process; "local" starts a local Ray runtime (or
    uses the one this process already started), anything else is a cluster address to join.
    ``batch_cars``: cars per fleet run. ``record_best``: variants of each end in the recording
    (0: none). ``plots``: PNG plots (needs matplotlib). ``progress``: True for a progress bar on
    stderr, or a callable given a dict after every batch. (``_crash_worker``, for tests: (marker
    file, n): the first Ray task's worker kills its own process n times.)
    """
    from ..world.stage import Stage

    t_start = time.perf_counter()
    if isinstance(stage, (str, Path)):
        stage = Stage.load(stage)
    base = CarSpec.preset(base_spec) if isinstance(base_spec, str) else base_spec
    if not isinstance(base, CarSpec):
        raise ValueError(f"base_spec={base_spec!r}: must be a CarSpec or a preset name")
    params = make_params(base, vary or {}, what="vary")
    fields = {p.name: p.fields for p in params}
    obj_name, direction = _direction(objective)
    if method is None:
        method = "grid" if samples is None else "random"
    if method not in METHODS:
        raise ValueError(f"method={method!r}: must be one of {', '.join(METHODS)}")
    _check_int("repeats", repeats, 1, 10_000)
    _check_int("batch_cars", batch_cars, 1, 10_000_000)
    _check_int("record_best", record_best, 0, 100)
    if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and 0 < seconds <= 86400):
        raise ValueError(f"seconds={seconds!r}: must be in (0, 86400]")
    if not (isinstance(hz, (int, float)) and math.isfinite(hz) and 50 <= hz <= 10000):
        raise ValueError(f"hz={hz!r}: the physics rate must be in [50, 10000] Hz")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ValueError(f"seed={seed!r}: must be an integer >= 0")
    if method == "grid":
        if samples is not None:
            raise ValueError("samples: the grid method takes grid=..., not samples (or use method random/sobol/cmaes)")
        counts = parse_grid(grid, params, what="grid")
    else:
        if grid is not None:
            raise ValueError(f"grid: only for the grid method, not {method!r} (which takes samples)")
        samples = DEFAULT_SAMPLES if samples is None else samples
        _check_int("samples", samples, 1, MAX_VARIANTS)
    if method == "cmaes":
        cma = _need("cma", "method 'cmaes'")
        lists = [p.name for p in params if not p.is_range]
        if lists:
            raise ValueError(f"method 'cmaes' varies ranges only; {lists[0]} is a list of values")
        if popsize is None:
            popsize = 4 + int(3 * math.log(len(params)))  # CMA-ES's default
        _check_int("popsize", popsize, 2, 100_000)
        if samples < popsize:
            raise ValueError(f"samples={samples}: the budget must hold at least one generation (popsize={popsize})")
        if tolerance is not None and not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance >= 0):
            raise ValueError(f"tolerance={tolerance!r}: must be a number >= 0")
    elif popsize is not None or tolerance is not None:
        raise ValueError("popsize and tolerance are for method 'cmaes'")
    if method == "sobol":
        _need("scipy", "method 'sobol'")
    if plots and out is not None:
        _need("matplotlib", "plots", alternative=" (or --no-plots / plots=False)")
    if ray is not None:
        if not isinstance(ray, str):
            raise ValueError(f"ray={ray!r}: must be 'local' or a Ray cluster address")
        try:
            import ray as _  # noqa: F401
        except ImportError:
            raise ValueError("--ray needs Ray: pip install 'bitshox_ti[ray]'") from None
    drv = _driver_config(driver)
    dt = 1.0 / float(hz)

    definition = {
        "schema": SCHEMA, "bitshox_version": __version__, "stage": stage.name, "stage_digest": _digest(stage),
        "base_spec": base.to_dict(), "vary": {p.name: ([p.low, p.high] if p.is_range else list(p.values)) for p in params},
        "method": method, "grid": counts if method == "grid" else None, "samples": samples if method != "grid" else None,
        "popsize": popsize, "tolerance": tolerance, "repeats": repeats, "objective": obj_name, "direction": direction,
        "seconds": float(seconds), "hz": float(hz), "seed": seed,
        "driver": ({k: v for k, v in drv.items()} if drv["kind"] == "autopilot"
                   else {"kind": type(drv["driver"]).__name__, **_driver_facts(drv["driver"])}),
    }
    columns = table_columns(params)
    journal = None
    done: dict[int, dict] = {}
    if out is not None:
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise ValueError(f"out={str(out)!r}: is a file, not a folder")
        out.mkdir(parents=True, exist_ok=True)
        _claim(out / "sweep.json", definition)
        journal = Journal(out / "results.csv", columns)
        done = journal.load()
    job_base = {"base": base, "fields": fields, "repeats": repeats, "seconds": float(seconds), "dt": dt,
                "seed": seed, "driver": drv, "objective": obj_name}
    bar = _Bar(progress, obj_name, direction) if progress else None
    ex = (_Ray(stage, ray, crash=_crash_worker) if ray is not None
          else _Local(stage, progress_hook=(bar.partial if bar else None)))
    state = {"evaluated": 0, "batches": 0}
    rows = dict(done)

    def record(new_rows: list[dict]) -> None:
        for r in new_rows:
            rows[r["variant"]] = r
        if journal is not None:
            journal.append(new_rows)
        if bar is not None:
            bar.done(len(new_rows), rows)

    def evaluate(variants: list[dict]) -> None:
        """Validate, batch and run these variants; record every row as its batch finishes."""
        todo, invalid = [], []
        for v in variants:
            error = _validate(base, v["params"], fields, dt)
            (invalid.append(_invalid_row(v, error)) if error else todo.append(v))
        if invalid:
            record(invalid)
        if not todo:
            return
        per = max(1, batch_cars // repeats)
        if ex.workers > 1:  # spread the work: a few batches per worker
            per = max(1, min(per, math.ceil(len(todo) / (4 * ex.workers))))
        jobs = [dict(job_base, variants=todo[i:i + per]) for i in range(0, len(todo), per)]
        for job, new_rows in ex.map(jobs):
            state["evaluated"] += len(new_rows)
            state["batches"] += 1
            record(new_rows)

    generations: list[dict] = []
    interrupted = False
    try:
        if method == "cmaes":
            total = samples
        else:
            if method == "grid":
                points = grid_points(params, counts)
            else:
                u = unit_samples(method, samples, len(params), seed)
                points = [{p.name: p.value(x) for p, x in zip(params, row)} for row in u]
            total = len(points)
        if bar is not None:
            bar.start(total, len(done), rows)
        if method == "cmaes":
            generations = _cmaes(cma, params, samples, popsize, tolerance, seed, direction, done, rows, evaluate)
        else:
            variants = [{"variant": k, "generation": 0, "params": p} for k, p in enumerate(points)]
            for v in variants:
                if v["variant"] in done and _params_of(done[v["variant"]], params) != v["params"]:
                    raise ValueError(f"{journal.path}: variant {v['variant']} has other parameters than this sweep's")
            evaluate([v for v in variants if v["variant"] not in done])
    except KeyboardInterrupt:
        interrupted = True
    except SweepError as e:
        saved = f"; {len(rows)} finished variants are saved in {journal.path}: run the same sweep again to continue"
        raise SweepError(f"{e}{saved if journal else ''}") from None
    finally:
        if bar is not None:
            bar.close()
        ex.close()
    if interrupted:
        raise KeyboardInterrupt(f"sweep interrupted: {len(rows)} variants done"
                                + (f" and saved in {journal.path}; run the same sweep again to continue" if journal else ""))

    table = [rows[k] for k in sorted(rows)]
    ranking = _rank(table, direction)
    best = next((rows[k] for k in ranking if rows[k]["status"] == "ok"), None)
    best_spec = None
    if best is not None:
        best_spec = base.replace(**expand(_params_of(best, params), fields),
                                 name=f"{base.name}-tuned", description=_best_description(best, params, stage, obj_name))
    result = SweepResult(rows=table, columns=columns, params=[p.name for p in params], objective=obj_name,
                         direction=direction, ranking=ranking, best=best, best_spec=best_spec, generations=generations,
                         evaluated=state["evaluated"], out=out, definition=definition, batches=state["batches"],
                         processes=len(ex.pids) if state["batches"] else 0)
    if out is not None:
        journal.finish(table)
        _write_parquet(out / "results.parquet", table, columns)
        if best_spec is not None:
            best_spec.to_toml(out / "best.toml")
        if plots:
            write_plots(result, params, out)
        if record_best:
            _record(stage, base, result, params, fields, job_base, out, record_best)
        (out / "report.txt").write_text(report(result, params, wall=time.perf_counter() - t_start), encoding="utf-8")
        _claim(out / "sweep.json", definition, complete=True)
    return result


def _digest(stage) -> str:
    """The stage's content (terrain and route), so that a resumed sweep is on the same stage
    whatever the path it was loaded from."""
    import hashlib

    h = hashlib.sha256()
    t = stage.terrain
    for a in (t.heights, t.surfaces, np.array([t.cell, *t.origin]), stage.route.points,
              np.array([stage.route.width, float(stage.route.closed)]), stage.route.speed_limit, stage.route.surface):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(f"{stage.spawn_layout} {stage.spawn_spacing!r} {stage.spawn_lanes}".encode())
    return h.hexdigest()[:16]


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _check_int(name: str, v, lo: int, hi: int) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ValueError(f"{name}={v!r}: must be an integer in [{lo}, {hi:,}]")


def _need(module: str, what: str, alternative: str = ""):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ValueError(f"{what} needs {module}: {EXTRA_HINT}{alternative}") from None


def _driver_facts(driver) -> dict:
    if isinstance(driver, ConstantDriver):
        return {"values": [float(v) for v in driver.values], "control_hz": driver.control_hz}
    return {"keys": driver.keys.tolist(), "control_hz": driver.control_hz}


def _validate(base: CarSpec, params: dict, fields: dict, dt: float) -> str:
    """'' if the variant is a spec a fleet accepts at dt, else the reason it is refused."""
    from ..fleet import check_stability

    try:
        spec = base.replace(**expand(params, fields))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            check_stability([spec], dt)
    except ValueError as e:
        return str(e)
    return ""


def _params_of(row: dict, params: Sequence[Param]) -> dict:
    return {p.name: row[p.name] for p in params}


def _claim(path: Path, definition: dict, complete: bool = False) -> None:
    """Write the sweep's definition, or check that the folder holds this same sweep."""
    if path.exists() and not complete:
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a sweep definition: {e}") from None
        old.pop("complete", None)
        new = json.loads(json.dumps(definition))
        if old != new:
            diff = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
            raise ValueError(f"{path.parent}: holds a different sweep ({', '.join(diff)} differ); "
                             f"use another --out folder, or delete this one to start over")
        return
    text = json.dumps({**definition, "complete": complete}, indent=2) + "\n"
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _cmaes(cma, params, samples, popsize, tolerance, seed, direction, done, rows, evaluate) -> list[dict]:
    """CMA-ES in the unit cube (x in [0, 1] per parameter); one fleet run per generation. A resumed
    sweep replays the generations it has (same seed, same fitness: the same populations)."""
    d = len(params)
    opts = {"bounds": [0.0, 1.0], "seed": seed % (2**32 - 1) + 1, "popsize": popsize, "verbose": -9}  # seed 0: by clock
    if tolerance is not None:
        opts["tolfun"] = float(tolerance)
    # cma does not optimise in one dimension; a second, ignored coordinate is its documented remedy.
    es = cma.CMAEvolutionStrategy([0.5] * max(d, 2), 0.3, opts)
    sign = 1.0 if direction == "min" else -1.0
    generations = []
    g = 0
    while (g + 1) * popsize <= samples and not es.stop():
        xs = es.ask()
        variants = [{"variant": g * popsize + k, "generation": g,
                     "params": {p.name: p.value(float(x[j])) for j, p in enumerate(params)}} for k, x in enumerate(xs)]
        for v in variants:
            if v["variant"] in done and _params_of(done[v["variant"]], params) != v["params"]:
                raise ValueError(f"variant {v['variant']}: the saved table has other parameters than this sweep "
                                 f"proposes (not the same optimiser run)")
        evaluate([v for v in variants if v["variant"] not in done])
        gen_rows = [rows[v["variant"]] for v in variants]
        # CMA-ES ranks by fitness (lower is better): cars out of the race after every car in it,
        # variants the spec refuses last.
        fitness = [2 * OUT_PENALTY if r["status"] == "invalid"
                   else sign * r["objective"] + (OUT_PENALTY if r["status"] == "out" else 0.0) for r in gen_rows]
        es.tell(xs, fitness)
        ok = [r["objective"] for r in gen_rows if r["status"] == "ok"]
        generations.append({"generation": g, "variants": len(gen_rows), "ok": len(ok),
                            "best": (min if direction == "min" else max)(ok) if ok else None,
                            "median": float(np.median(ok)) if ok else None})
        g += 1
    return generations


def _best_description(best: dict, params: Sequence[Param], stage, objective: str) -> str:
    values = ", ".join(f"{p.name}={best[p.name]:.6g}" if p.is_range else f"{p.name}={best[p.name]}" for p in params)
    return (f"Best variant {best['variant']} of a bitshox sweep on {stage.name} ({objective} "
            f"{best['objective']:.6g}): {values}")


def _write_parquet(path: Path, table: list[dict], columns: list[str]) -> None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # rerun-sdk brings pyarrow; without it the CSV is the table
        return
    data = {c: [r.get(c) for r in table] for c in columns}
    tmp = path.with_name(path.name + ".part")
    pq.write_table(pa.table(data), tmp)
    os.replace(tmp, path)


def _record(stage, base, result: SweepResult, params, fields, job_base, out: Path, k: int) -> None:
    """Re-run the best k and the worst k variants (repeat 0's pace) with a Rerun recording."""
    from ..runs.run import run

    ranking = result.ranking
    best = ranking[:k]
    worst = [v for v in ranking[::-1][:k] if v not in best][::-1]
    picks = [(f"best{i + 1}-v{v}", v) for i, v in enumerate(best)] + \
            [(f"worst{len(worst) - i}-v{v}", v) for i, v in enumerate(worst)]
    if not picks:
        return
    specs = [base.replace(**expand(_params_of(result.row(v), params), fields)) for _, v in picks]
    names = [name for name, _ in picks]
    repeat = np.zeros(len(specs), np.int64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        summary = run(_SoloStage(stage), specs, seconds=job_base["seconds"], dt=job_base["dt"], seed=job_base["seed"],
                      driver=_make_driver(job_base["driver"], repeat, job_base["seed"]), names=names,
                      record=out / "best_worst.rrd", track=list(range(len(specs))))
    if summary["interrupted"]:
        raise KeyboardInterrupt
    summary["variants"] = {name: v for name, v in picks}
    from ..base.files import write_json

    write_json(out / "best_worst.json", summary)


# --- plots and report -----------------------------------------------------------------------------

def write_plots(result: SweepResult, params: Sequence[Param], out: Path) -> list[Path]:
    """objective_vs_<param>.png for each parameter, heatmap.png for two range parameters, and
    progress.png (best so far over the variants; for CMA-ES best and median per generation)."""
    mpl = _need("matplotlib", "plots", alternative=" (or --no-plots / plots=False)")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    label = _label(result)
    ran = [r for r in result.rows if r["status"] in ("ok", "out")]
    ok = [r for r in ran if r["status"] == "ok"]
    written = []
    for p in params:
        fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
        for subset, style, name in ((ok, {"c": "tab:blue"}, "in the race"), ([r for r in ran if r["status"] == "out"],
                                    {"c": "tab:red", "marker": "x"}, "rolled / off / diverged")):
            if not subset:
                continue
            xs = [r[p.name] for r in subset]
            if not p.is_range:
                xs = [list(p.values).index(x) for x in xs]
            ax.scatter(xs, [r["objective"] for r in subset], s=12, alpha=0.7, label=name, **style)
            if subset is ok and len(ok) <= 200 and any(r["objective_std"] for r in ok):  # spread over the repeats
                ax.errorbar(xs, [r["objective"] for r in ok], yerr=[r["objective_std"] for r in ok], fmt="none",
                            ecolor="tab:blue", alpha=0.4, elinewidth=1)
        if not p.is_range:
            ax.set_xticks(range(len(p.values)), [str(v) for v in p.values])
        if result.best is not None:
            bx = result.best[p.name] if p.is_range else list(p.values).index(result.best[p.name])
            ax.scatter([bx], [result.best["objective"]], s=80, facecolors="none", edgecolors="k", label="best")
        ax.set_xlabel(p.name)
        ax.set_ylabel(label)
        ax.set_title(f"{result.objective} against {p.name}")
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"objective_vs_{p.name}.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    ranges = [p for p in params if p.is_range]
    if len(params) == 2 and len(ranges) == 2 and ok:
        written.append(_heatmap(plt, result, ranges, ok, label, out / "heatmap.png"))
    written.append(_progress_plot(plt, result, label, out / "progress.png"))
    return written


def _label(result: SweepResult) -> str:
    better = "lower" if result.direction == "min" else "higher"
    return f"{result.objective} [{UNITS[result.objective]}], {better} is better"


def _heatmap(plt, result, ranges, ok, label, path: Path) -> Path:
    px, py = ranges
    x = np.array([r[px.name] for r in ok])
    y = np.array([r[py.name] for r in ok])
    z = np.array([r["objective"] for r in ok])
    grid = result.definition.get("grid")
    if result.definition["method"] == "grid":
        nx, ny = grid
    else:
        nx = ny = max(4, min(24, int(math.sqrt(len(ok) / 2))))
    ex, ey = np.linspace(px.low, px.high, nx + 1), np.linspace(py.low, py.high, ny + 1)
    if result.definition["method"] == "grid":  # cells centred on the grid points
        hx, hy = (px.high - px.low) / (2 * (nx - 1)), (py.high - py.low) / (2 * (ny - 1))
        ex, ey = np.linspace(px.low - hx, px.high + hx, nx + 1), np.linspace(py.low - hy, py.high + hy, ny + 1)
    total, _, _ = np.histogram2d(x, y, bins=(ex, ey), weights=z)
    count, _, _ = np.histogram2d(x, y, bins=(ex, ey))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / np.where(count > 0, count, 1), np.nan)
    fig, ax = plt.subplots(figsize=(6, 5), dpi=100)
    cmap = "viridis_r" if result.direction == "min" else "viridis"
    mesh = ax.pcolormesh(ex, ey, mean.T, cmap=cmap, shading="flat")
    fig.colorbar(mesh, ax=ax, label=label)
    if result.best is not None:
        ax.plot([result.best[px.name]], [result.best[py.name]], "r*", ms=14, label="best")
        ax.legend(fontsize=8)
    ax.set_xlabel(px.name)
    ax.set_ylabel(py.name)
    ax.set_title(f"{result.objective}: {px.name} × {py.name}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _progress_plot(plt, result, label, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    if result.generations:
        g = [x["generation"] for x in result.generations]
        ax.plot(g, [np.nan if x["best"] is None else x["best"] for x in result.generations], "o-", label="best of generation")
        ax.plot(g, [np.nan if x["median"] is None else x["median"] for x in result.generations], "s--",
                label="median of generation")
        ax.plot(g, np.fmin.accumulate([np.inf if x["best"] is None else result.sign * x["best"]
                                       for x in result.generations]) * result.sign, "k:", label="best so far")
        ax.xaxis.get_major_locator().set_params(integer=True)
        ax.set_xlabel("generation (one fleet run each)")
    else:
        better = min if result.direction == "min" else max
        best, ys = None, []
        for r in result.rows:
            if r["status"] == "ok":
                best = r["objective"] if best is None else better(best, r["objective"])
            ys.append(np.nan if best is None else best)
        ax.plot(np.arange(1, len(ys) + 1), ys, "-", label="best so far")
        ax.set_xlabel("variants (in sweep order)")
    ax.set_ylabel(label)
    ax.set_title(f"sweep progress: {result.objective}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def report(result: SweepResult, params: Sequence[Param], wall: float | None = None) -> str:
    """A short text report: the sweep, counts, the best and worst variants, each parameter's
    correlation with the objective."""
    d = result.definition
    rows = result.rows
    status = {s: sum(r["status"] == s for r in rows) for s in ("ok", "out", "invalid")}
    lines = [f"bitshox sweep on {d['stage']}: {d['method']}, {len(rows)} variants × {d['repeats']} repeats, "
             f"{d['seconds']:g} s each, objective {_label(result)} (mean over the repeats), seed {d['seed']}",
             "varied: " + ", ".join(f"{p.name}={p.describe()}" for p in params),
             f"variants: {status['ok']} in the race, {status['out']} rolled / left the terrain / diverged, "
             f"{status['invalid']} refused by the spec"]
    if wall is not None:
        lines.append(f"this call ran {result.evaluated} variants ({result.evaluated * d['repeats']} car-runs) "
                     f"in {wall:.1f} s of wall time")
    if result.generations:
        lines.append(f"CMA-ES: {len(result.generations)} generations of {d['popsize']}")

    def fmt(r):
        values = "  ".join(f"{p.name}={r[p.name]:.6g}" if p.is_range else f"{p.name}={r[p.name]}" for p in params)
        fin = f"finished {r['finished']}/{r['repeats']}"
        return f"  v{r['variant']:<6d} {result.objective} {r['objective']:.6g} ± {r['objective_std']:.3g}  {fin}  {values}"

    ranked = [result.row(v) for v in result.ranking]
    if result.best is not None:
        lines.append("best (written to best.toml):")
        lines.append(fmt(result.best))
    else:
        lines.append("no variant stayed in the race: no best spec")
    if ranked:
        lines.append("top 5:" if len(ranked) > 5 else "ranking:")
        lines += [fmt(r) for r in ranked[:5]]
        if len(ranked) > 5:
            lines.append("bottom 5:")
            lines += [fmt(r) for r in ranked[max(5, len(ranked) - 5):]]
    ok = [r for r in rows if r["status"] == "ok"]
    corr = []
    for p in params:
        if p.is_range and len(ok) > 2:
            x = np.array([r[p.name] for r in ok])
            y = np.array([r["objective"] for r in ok])
            if x.std() > 0 and y.std() > 0:
                corr.append(f"{p.name} {np.corrcoef(x, y)[0, 1]:+.2f}")
    if corr:
        lines.append("correlation with the objective (variants in the race): " + ", ".join(corr))
    invalid = [r for r in rows if r["status"] == "invalid"]
    if invalid:
        lines.append(f"refused, e.g. v{invalid[0]['variant']}: {invalid[0]['error']}")
    return "\n".join(lines) + "\n"


class _Bar:
    """Progress: a rich bar on stderr (variants done, best so far, ETA), or a callback's dicts."""

    def __init__(self, progress, objective: str, direction: str):
        self.callback = progress if callable(progress) else None
        self.objective, self.direction = objective, direction
        self.progress = None
        self.total, self.count = 0, 0

    def start(self, total: int, already: int, rows: dict) -> None:
        self.total, self.count = total, already
        if self.callback is None:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.progress = Progress(
                TextColumn("{task.fields[status]}"), TextColumn("[bold]variants {task.fields[count]}/{task.total:g}"),
                BarColumn(), TextColumn("best {task.fields[best]}"), TimeElapsedColumn(), TextColumn("ETA"),
                TimeRemainingColumn(), console=Console(stderr=True), transient=False)
            self.task = self.progress.add_task("sweep", total=total, completed=already, count=already, best="-",
                                               status="")
            self.progress.start()
        self.done(0, rows)

    def partial(self, job: dict, p: dict) -> None:
        """In-process: a batch's run is under way (fraction of its simulated time), or its first
        step is about to compile the kernels (run's ``compiling``: said, as `bitshox run` does)."""
        if self.progress is not None:
            frac = min(p["sim_time"] / p["seconds"], 1.0) if p["seconds"] else 0.0
            from ..runs.run import COMPILING

            status = COMPILING if p.get("compiling") else ""
            self.progress.update(self.task, completed=self.count + frac * len(job["variants"]), status=status,
                                 refresh=bool(status))

    def done(self, n: int, rows: dict) -> None:
        self.count += n
        ok = [r for r in rows.values() if r["status"] == "ok"]
        best = (min if self.direction == "min" else max)(ok, key=lambda r: r["objective"]) if ok else None
        if self.progress is not None:
            text = f"{self.objective} {best['objective']:.5g} (v{best['variant']})" if best else "-"
            self.progress.update(self.task, completed=self.count, count=self.count, best=text)
        elif self.callback is not None:
            self.callback({"done": self.count, "total": self.total,
                           "best": None if best is None else best["objective"],
                           "best_variant": None if best is None else best["variant"]})

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()


# --- the command ----------------------------------------------------------------------------------

def add_parser(sub, parser_class) -> None:
    """``bitshox sweep``'s arguments (see the README)."""
    from .args import add_control_arguments, positive_float, positive_int

    s = sub.add_parser("sweep", help="sweep or optimise a car's parameters on a stage",
                       description="Drive many variants of a car down a stage (one fleet run per batch) and rank them.")
    s.add_argument("stage", help="a stage TOML file or the name of a bundled stage")
    s.add_argument("--car", default="rally", metavar="PRESET|FILE.toml", help="the base car (default rally)")
    s.add_argument("--vary", action="append", metavar="FIELD=LOW:HIGH|FIELD=V1,V2",
                   help="a parameter to vary (repeatable): a car field (or an axle shorthand like friction) "
                        "over a range, or a list of values")
    s.add_argument("--samples", type=positive_int("--samples", MAX_VARIANTS), metavar="N",
                   help=f"variants for random/sobol, the budget for cmaes (default {DEFAULT_SAMPLES})")
    s.add_argument("--grid", metavar="16x16", help=f"grid points per range parameter (default {DEFAULT_GRID} each)")
    s.add_argument("--method", choices=METHODS, help="grid (default), random (default with --samples), sobol, cmaes")
    s.add_argument("--repeats", type=positive_int("--repeats", 10_000), default=4,
                   help="runs per variant, the autopilot at different paces (default 4)")
    s.add_argument("--objective", default="stage_time", metavar="|".join(OBJECTIVES),
                   help="what to rank by, mean over repeats; NAME:min or NAME:max overrides the direction "
                        "(default stage_time, lower is better)")
    s.add_argument("--seconds", type=positive_float("--seconds", 86400.0), default=120.0,
                   help="simulated seconds per run at most (default 120)")
    s.add_argument("--hz", type=positive_float("--hz", 10000.0), default=200.0, help="physics rate [Hz] (default 200)")
    s.add_argument("--seed", type=int, default=0, help="seed for samples, optimiser, pace and spawn jitter (default 0)")
    s.add_argument("--driver", default="autopilot", metavar="autopilot|constant|script:FILE",
                   help="who drives (default autopilot); constant uses --throttle/--brake/--steer")
    add_control_arguments(s)
    s.add_argument("--popsize", type=positive_int("--popsize", 100_000), help="cmaes: variants per generation")
    s.add_argument("--tolerance", type=float, metavar="TOL",
                   help="cmaes: stop when a generation's objective spread is below TOL")
    s.add_argument("--out", default="sweep", metavar="DIR",
                   help="output folder (default ./sweep); the same sweep again with the same DIR continues it")
    s.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run batches as Ray tasks: a local Ray runtime, or join the cluster at ADDRESS "
                        "(e.g. auto, or ray://head:10001); needs pip install 'bitshox_ti[ray]'")
    s.add_argument("--batch", type=positive_int("--batch", 10_000_000), default=DEFAULT_BATCH_CARS, metavar="CARS",
                   help=f"cars per fleet run (default {DEFAULT_BATCH_CARS})")
    s.add_argument("--record-best", type=int, default=3, metavar="K",
                   help="record the best K and worst K variants to best_worst.rrd (default 3; 0: none)")
    s.add_argument("--no-plots", action="store_true", help="no PNG plots (they need matplotlib)")
    s.add_argument("--threads", type=positive_int("--threads"), help="CPU threads in this process (default: all)")
    s.add_argument("--quiet", action="store_true", help="no progress bar or report, only errors")


def cmd_sweep(args) -> int:
    """``bitshox sweep``: bad arguments raise ValueError (the CLI prints one line, exit 2)."""
    from ..kernels import runtime
    from ..world.stage import Stage
    from .args import UsageError, load_car, make_driver

    if not args.vary:
        raise UsageError("give at least one --vary FIELD=LOW:HIGH (e.g. --vary spring_front=20000:80000)")
    base = load_car(args.car)
    vary: dict[str, Any] = {}
    for text in args.vary:
        name, spec = parse_vary(text)
        if name in vary:
            raise UsageError(f"--vary {text!r}: {name} is given twice")
        vary[name] = spec
    params = make_params(base, vary, what="--vary")  # the --vary errors first, with the CLI's names
    method = args.method or ("grid" if args.samples is None else "random")
    if method == "grid" and args.samples is not None:
        raise UsageError("--samples is for --method random, sobol or cmaes; the grid takes --grid")
    if method != "grid" and args.grid is not None:
        raise UsageError(f"--grid is for --method grid, not {method} (which takes --samples)")
    grid = parse_grid(args.grid, params) if method == "grid" else None
    if args.driver == "autopilot":
        driver = AutopilotDriver(seed=args.seed, control_hz=args.control_hz)
    elif args.driver.startswith("replay:"):
        raise UsageError("--driver replay:FILE replays one run's cars; a sweep takes autopilot, constant or script:FILE")
    else:
        driver = make_driver(args.driver, args)
    if args.record_best < 0 or args.record_best > 100:
        raise UsageError(f"--record-best {args.record_best}: must be in [0, 100]")
    if args.tolerance is not None and not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        raise UsageError(f"--tolerance {args.tolerance}: must be a number >= 0")
    _direction(args.objective, what="--objective ")
    if args.hz < 50:
        raise UsageError(f"--hz {args.hz:g}: the physics rate must be at least 50 Hz (a step of at most 20 ms)")
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be >= 0")
    stage = Stage.load(args.stage)
    if args.ray is None:
        try:
            runtime.init(args.threads)
        except RuntimeError as e:
            raise UsageError(f"--threads {args.threads}: {e}") from None
    elif args.threads is not None:
        raise UsageError("--threads is for a sweep in this process; Ray tasks run one thread each")
    t0 = time.perf_counter()
    try:
        result = sweep(stage, base, vary, method=method, samples=args.samples, grid=grid, repeats=args.repeats,
                       objective=args.objective, seconds=args.seconds, seed=args.seed, hz=args.hz, driver=driver,
                       out=args.out, ray=args.ray, batch_cars=args.batch, popsize=args.popsize,
                       tolerance=args.tolerance, record_best=args.record_best, plots=not args.no_plots,
                       progress=not args.quiet)
    except KeyboardInterrupt as e:  # Ctrl-C / SIGTERM: what finished is in results.csv
        print(f"bitshox: {e or 'interrupted'}", file=sys.stderr)
        return 130
    except SweepError as e:
        print(f"bitshox: error: {e}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(report(result, params, wall=time.perf_counter() - t0), end="")
        print(f"outputs in {args.out}/: results.csv, best.toml, report.txt"
              + (", plots (*.png)" if not args.no_plots else "")
              + (f", best_worst.rrd (open it: bitshox view {args.out}/best_worst.rrd)" if args.record_best else ""))
    return 0
