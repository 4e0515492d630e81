"""The optimiser: CMA-ES (the ``cma`` package) over the range parameters in the unit cube, one
fleet run per generation, the variants out of the race or refused ranked after the rest."""

from __future__ import annotations

import numpy as np

from .params import params_of

OUT_PENALTY = 1e12  # cmaes fitness offset for variants out of the race / refused (ranked last)


def cmaes(cma, params, samples, popsize, tolerance, seed, direction, done, rows, evaluate) -> list[dict]:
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
            if v["variant"] in done and params_of(done[v["variant"]], params) != v["params"]:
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

