"""What a sweep found: :class:`SweepResult` (the table, the ranking, the best spec), the best spec's
description, and the text report (report.txt, and what ``bitshox sweep`` prints)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ...model.spec import CarSpec
from .journal import TEXT_COLUMNS
from .objectives import UNITS
from .params import Param, expand, params_of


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
        if name in TEXT_COLUMNS:
            return np.array(values, dtype=object)
        return np.array([np.nan if v is None else v for v in values], dtype=float)

    @property
    def sign(self) -> float:
        """+1 when lower objectives are better, −1 when higher are."""
        return 1.0 if self.direction == "min" else -1.0

    def row(self, variant: int) -> dict:
        return next(r for r in self.rows if r["variant"] == variant)


def objective_label(result: SweepResult) -> str:
    """The objective with its unit and direction, e.g. "stage_time [s], lower is better"."""
    better = "lower" if result.direction == "min" else "higher"
    return f"{result.objective} [{UNITS[result.objective]}], {better} is better"


def best_description(best: dict, params: Sequence[Param], stage, objective: str) -> str:
    """best.toml's description: which variant, on which stage, its objective and parameters."""
    values = ", ".join(f"{p.name}={best[p.name]:.6g}" if p.is_range else f"{p.name}={best[p.name]}" for p in params)
    return (f"Best variant {best['variant']} of a bitshox sweep on {stage.name} ({objective} "
            f"{best['objective']:.6g}): {values}")


def tuned_spec(base: CarSpec, best: dict, params: Sequence[Param], stage, objective: str) -> CarSpec:
    """The base spec with the best variant's parameters (best.toml), named and described as such."""
    fields = {p.name: p.fields for p in params}
    return base.replace(**expand(params_of(best, params), fields),
                        name=f"{base.name}-tuned", description=best_description(best, params, stage, objective))


def report(result: SweepResult, params: Sequence[Param], wall: float | None = None) -> str:
    """A short text report: the sweep, counts, the best and worst variants, each parameter's
    correlation with the objective."""
    d = result.definition
    rows = result.rows
    status = {s: sum(r["status"] == s for r in rows) for s in ("ok", "out", "invalid")}
    lines = [f"bitshox sweep on {d['stage']}: {d['method']}, {len(rows)} variants × {d['repeats']} repeats, "
             f"{d['seconds']:g} s each, objective {objective_label(result)} (mean over the repeats), seed {d['seed']}",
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
