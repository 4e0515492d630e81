"""The sweep's PNG plots (matplotlib, Agg): the objective against each parameter, a heatmap for two
range parameters, and the progress (best so far; for CMA-ES best and median per generation)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .errors import need
from .params import Param
from .results import SweepResult, objective_label


def write_plots(result: SweepResult, params: Sequence[Param], out: Path) -> list[Path]:
    """objective_vs_<param>.png for each parameter, heatmap.png for two range parameters, and
    progress.png (best so far over the variants; for CMA-ES best and median per generation)."""
    mpl = need("matplotlib", "plots", alternative=" (or --no-plots / plots=False)")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    label = objective_label(result)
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
