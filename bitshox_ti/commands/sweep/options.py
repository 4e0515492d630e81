"""How a sweep goes: :class:`SweepOptions`, every setting of ``sweep(stage, base_spec, vary, ...)``
besides those three, keyword-only, in SI units, checked (and its defaults resolved) by
``validate()`` before anything is run or written."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .batch import driver_config
from .errors import need
from .objectives import parse_objective
from .params import MAX_VARIANTS, Param, parse_grid

METHODS = ("grid", "random", "sobol", "cmaes")
DEFAULT_SAMPLES = 256
DEFAULT_BATCH_CARS = 1024  # cars per fleet run (in one process)


def check_int(name: str, v, lo: int, hi: int) -> None:
    """ValueError unless ``v`` is an integer in [lo, hi] (a bool is not one)."""
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ValueError(f"{name}={v!r}: must be an integer in [{lo}, {hi:,}]")


@dataclasses.dataclass(kw_only=True)
class SweepOptions:
    """Everything about a sweep but its stage, base spec and varied parameters (the defaults are
    ``sweep()``'s; see its docstring)."""

    method: str | None = None  # grid, random, sobol or cmaes (None: grid, or random when samples is given)
    samples: int | None = None  # [variants] for random/sobol, the budget for cmaes (None: DEFAULT_SAMPLES)
    grid: str | int | Sequence[int] | None = None  # points per range parameter; validate(): the counts
    repeats: int = 4  # runs per variant, at the autopilot paces of repeats 0, 1, ...
    objective: str = "stage_time"  # an OBJECTIVES name, or NAME:min / NAME:max; the mean over the repeats
    seconds: float = 120.0  # [s] simulated time per run at most, in (0, 86400]
    seed: int = 0  # samples, optimiser, autopilot paces and spawn jitter; >= 0
    hz: float = 200.0  # [Hz] physics rate, in [50, 10000]
    driver: Any = "autopilot"  # "autopilot", an AutopilotDriver, a ConstantDriver or a ScriptDriver
    out: str | Path | None = None  # the outputs' folder; one holding this same sweep is continued
    ray: str | None = None  # None: this process; "local" or a cluster address: Ray tasks
    batch_cars: int = DEFAULT_BATCH_CARS  # [cars] per fleet run
    popsize: int | None = None  # cmaes: [variants] per generation (None: CMA-ES's default)
    tolerance: float | None = None  # cmaes: stop when a generation's objective spread is below it
    record_best: int = 3  # [variants] of each end re-run into best_worst.rrd, in [0, 100]
    plots: bool = True  # PNG plots (needs matplotlib)
    progress: bool | Callable[[dict], None] = False  # True: a bar on stderr; a callable: a dict per batch
    crash_worker: tuple[str, int] | None = None  # tests: (marker file, n): the first Ray task's worker dies n times

    @property
    def objective_name(self) -> str:
        return parse_objective(self.objective)[0]

    @property
    def direction(self) -> str:
        """The better side of the objective: "min" (lower is better) or "max"."""
        return parse_objective(self.objective)[1]

    @property
    def dt(self) -> float:
        """[s] the physics step."""
        return 1.0 / float(self.hz)

    def validate(self, params: Sequence[Param]) -> SweepOptions:
        """ValueError naming the first setting that is not allowed; otherwise these options with
        the method, samples, grid point counts and popsize resolved."""
        parse_objective(self.objective)
        method = self.method
        if method is None:
            method = "grid" if self.samples is None else "random"
        if method not in METHODS:
            raise ValueError(f"method={method!r}: must be one of {', '.join(METHODS)}")
        self._check_numbers()
        resolved = dataclasses.replace(self, method=method, **self._method_settings(method, params))
        resolved._check_extras()
        driver_config(self.driver)
        return resolved

    def _check_numbers(self) -> None:
        check_int("repeats", self.repeats, 1, 10_000)
        check_int("batch_cars", self.batch_cars, 1, 10_000_000)
        check_int("record_best", self.record_best, 0, 100)
        seconds, hz, seed = self.seconds, self.hz, self.seed
        if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and 0 < seconds <= 86400):
            raise ValueError(f"seconds={seconds!r}: must be in (0, 86400]")
        if not (isinstance(hz, (int, float)) and math.isfinite(hz) and 50 <= hz <= 10000):
            raise ValueError(f"hz={hz!r}: the physics rate must be in [50, 10000] Hz")
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
            raise ValueError(f"seed={seed!r}: must be an integer >= 0")

    def _method_settings(self, method: str, params: Sequence[Param]) -> dict:
        """The grid's point counts, or the samples (and cmaes's popsize), checked for ``method``."""
        samples, popsize, tolerance = self.samples, self.popsize, self.tolerance
        if method == "grid":
            if samples is not None:
                raise ValueError("samples: the grid method takes grid=..., not samples (or use method random/sobol/cmaes)")
            counts = parse_grid(self.grid, params, what="grid")
        else:
            if self.grid is not None:
                raise ValueError(f"grid: only for the grid method, not {method!r} (which takes samples)")
            samples = DEFAULT_SAMPLES if samples is None else samples
            check_int("samples", samples, 1, MAX_VARIANTS)
        if method == "cmaes":
            need("cma", "method 'cmaes'")
            lists = [p.name for p in params if not p.is_range]
            if lists:
                raise ValueError(f"method 'cmaes' varies ranges only; {lists[0]} is a list of values")
            if popsize is None:
                popsize = 4 + int(3 * math.log(len(params)))  # CMA-ES's default
            check_int("popsize", popsize, 2, 100_000)
            if samples < popsize:
                raise ValueError(f"samples={samples}: the budget must hold at least one generation (popsize={popsize})")
            if tolerance is not None and not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance)
                                              and tolerance >= 0):
                raise ValueError(f"tolerance={tolerance!r}: must be a number >= 0")
        elif popsize is not None or tolerance is not None:
            raise ValueError("popsize and tolerance are for method 'cmaes'")
        return {"samples": samples, "grid": counts if method == "grid" else None, "popsize": popsize}

    def _check_extras(self) -> None:
        """The optional packages this sweep needs are importable, and ``ray`` is an address."""
        if self.method == "sobol":
            need("scipy", "method 'sobol'")
        if self.plots and self.out is not None:
            need("matplotlib", "plots", alternative=" (or --no-plots / plots=False)")
        if self.ray is not None:
            if not isinstance(self.ray, str):
                raise ValueError(f"ray={self.ray!r}: must be 'local' or a Ray cluster address")
            try:
                import ray as _  # noqa: F401
            except ImportError:
                raise ValueError("--ray needs Ray: pip install 'bitshox_ti[ray]'") from None
