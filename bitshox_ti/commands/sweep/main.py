"""``sweep()``: the sweep as its algorithm. Check the inputs (the varied parameters, then
:class:`SweepOptions`), claim the output folder and read back what it holds, evaluate the grid's or
the samples' variants (or CMA-ES's generations) in batches, rank the rows, write the outputs."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ...model.spec import CarSpec
from .batch import driver_config
from .errors import SweepError, need
from .evaluate import Evaluator
from .journal import open_journal, sweep_definition, table_columns
from .objectives import rank
from .optimise import cmaes
from .options import DEFAULT_BATCH_CARS, SweepOptions
from .outputs import write_outputs
from .params import Param, grid_points, make_params, params_of, unit_samples
from .results import SweepResult, tuned_spec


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

    ``out``: a folder for the outputs (see the ``bitshox_ti.commands.sweep`` docstring); a folder
    holding this same sweep is continued. ``ray``: None runs in this process; "local" starts a local
    Ray runtime (or uses the one this process already started), anything else is a cluster address
    to join. ``batch_cars``: cars per fleet run. ``record_best``: variants of each end in the
    recording (0: none). ``plots``: PNG plots (needs matplotlib). ``progress``: True for a progress
    bar on stderr, or a callable given a dict after every batch. (``_crash_worker``, for tests:
    (marker file, n): the first Ray task's worker kills its own process n times.) The settings are
    those of :class:`SweepOptions`.
    """
    t_start = time.perf_counter()
    stage, base = load_stage(stage), base_car(base_spec)
    params = make_params(base, vary or {}, what="vary")
    opts = SweepOptions(method=method, samples=samples, grid=grid, repeats=repeats, objective=objective,
                        seconds=seconds, seed=seed, hz=hz, driver=driver, out=out, ray=ray, batch_cars=batch_cars,
                        popsize=popsize, tolerance=tolerance, record_best=record_best, plots=plots,
                        progress=progress, crash_worker=_crash_worker).validate(params)
    definition = sweep_definition(stage, base, params, opts)
    columns = table_columns(params)
    out = None if opts.out is None else Path(opts.out)
    journal, done = open_journal(out, definition, columns)
    job = job_settings(base, params, opts)
    ev = Evaluator(stage, job, opts, journal, done)
    generations = evaluate_all(ev, params, opts)
    result = collect(ev, stage, base, params, opts, generations, columns, definition, out)
    if out is not None:
        write_outputs(result, journal, stage, base, params, job, opts, t_start)
    return result


def load_stage(stage):
    """A Stage, loaded when given as a file or a bundled stage's name."""
    from ...world.stage import Stage

    return Stage.load(stage) if isinstance(stage, (str, Path)) else stage


def base_car(base_spec: CarSpec | str) -> CarSpec:
    """The base spec: a CarSpec, or a preset's by name."""
    base = CarSpec.preset(base_spec) if isinstance(base_spec, str) else base_spec
    if not isinstance(base, CarSpec):
        raise ValueError(f"base_spec={base_spec!r}: must be a CarSpec or a preset name")
    return base


def job_settings(base: CarSpec, params: Sequence[Param], opts: SweepOptions) -> dict:
    """What every batch carries besides its variants (``batch.run_batch``'s job; picklable for Ray)."""
    return {"base": base, "fields": {p.name: p.fields for p in params}, "repeats": opts.repeats,
            "seconds": float(opts.seconds), "dt": opts.dt, "seed": opts.seed, "driver": driver_config(opts.driver),
            "objective": opts.objective_name}


def evaluate_all(ev: Evaluator, params: Sequence[Param], opts: SweepOptions) -> list[dict]:
    """Evaluate every variant (CMA-ES: its generations, returned), then close the evaluator. Ctrl-C
    and a batch Ray gave up on end the sweep saying what is saved."""
    generations: list[dict] = []
    interrupted = False
    try:
        generations = propose_and_evaluate(ev, params, opts)
    except KeyboardInterrupt:
        interrupted = True
    except SweepError as e:
        journal = ev.journal  # None without an out folder: nothing is saved to mention
        saved = (f"; {len(ev.rows)} finished variants are saved in {journal.path}: run the same sweep again to "
                 "continue" if journal else "")
        raise SweepError(f"{e}{saved}") from None
    finally:
        ev.close()
    if interrupted:
        raise KeyboardInterrupt(f"sweep interrupted: {len(ev.rows)} variants done"
                                + (f" and saved in {ev.journal.path}; run the same sweep again to continue"
                                   if ev.journal else ""))
    return generations


def propose_and_evaluate(ev: Evaluator, params: Sequence[Param], opts: SweepOptions) -> list[dict]:
    """The grid's points or the samples, every one not in the resumed table evaluated; or CMA-ES."""
    if opts.method == "cmaes":
        ev.start(opts.samples)
        return cmaes(need("cma", "method 'cmaes'"), params, opts.samples, opts.popsize, opts.tolerance, opts.seed,
                     opts.direction, ev.done, ev.rows, ev.evaluate)
    if opts.method == "grid":
        points = grid_points(params, opts.grid)
    else:
        u = unit_samples(opts.method, opts.samples, len(params), opts.seed)
        points = [{p.name: p.value(x) for p, x in zip(params, row)} for row in u]
    ev.start(len(points))
    variants = [{"variant": k, "generation": 0, "params": p} for k, p in enumerate(points)]
    for v in variants:
        if v["variant"] in ev.done and params_of(ev.done[v["variant"]], params) != v["params"]:
            raise ValueError(f"{ev.journal.path}: variant {v['variant']} has other parameters than this sweep's")
    ev.evaluate([v for v in variants if v["variant"] not in ev.done])
    return []


def collect(ev: Evaluator, stage, base: CarSpec, params: Sequence[Param], opts: SweepOptions,
            generations: list[dict], columns: list[str], definition: dict, out: Path | None) -> SweepResult:
    """The result: the rows by variant, ranked, the best in the race as a spec."""
    rows = ev.rows
    table = [rows[k] for k in sorted(rows)]
    ranking = rank(table, opts.direction)
    best = next((rows[k] for k in ranking if rows[k]["status"] == "ok"), None)
    best_spec = None if best is None else tuned_spec(base, best, params, stage, opts.objective_name)
    return SweepResult(rows=table, columns=columns, params=[p.name for p in params], objective=opts.objective_name,
                       direction=opts.direction, ranking=ranking, best=best, best_spec=best_spec,
                       generations=generations, evaluated=ev.evaluated, out=out, definition=definition,
                       batches=ev.batches, processes=ev.processes)
