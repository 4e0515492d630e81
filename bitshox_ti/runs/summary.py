"""Run summaries (JSON, schema ``bitshox.run-summary/1``): the summary of a run, reading one back,
and merging the summaries of a run's shards into the summary of the whole run."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from .. import __version__
from .outcomes import aggregates, per_preset
from .shard import Shard

SUMMARY_SCHEMA = "bitshox.run-summary/1"


def preset_counts(names: Sequence[str]) -> dict[str, int]:
    """How many cars of each class name, in order of first appearance."""
    return {name: names.count(name) for name in dict.fromkeys(names)}


def run_summary(stage, fleet, driver, records: list[dict], *, names: Sequence[str], seed: int, laps: int,
                seconds: float, wall: float, rate: float | None, interrupted: bool, resume, checkpoint,
                record, recording_id: str | None, shard: Shard | None) -> dict:
    """The summary of a run: its facts, the aggregates and per-preset figures of its cars'
    ``records`` (outcomes.records), and the records themselves. ``wall`` [s] the run's wall time,
    ``rate`` [car-steps/s] measured after the first step's compile (None if nothing was timed)."""
    n = fleet.n_cars
    return {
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
        "presets": preset_counts(names),
        "sim_seconds": round(fleet.time, 6),
        "requested_seconds": seconds,
        "wall_seconds": round(wall, 3),
        "car_steps_per_second": rate,
        "real_time_factor": round(fleet.time / wall, 3) if wall > 0 else None,
        "interrupted": interrupted,
        "resumed_from": str(resume) if resume else None,
        "checkpoint": str(checkpoint) if checkpoint else None,
        "recording": str(record) if record else None,
        "recording_id": recording_id,
        "shard": shard.to_json() if shard is not None else None,
        "aggregates": aggregates(records),
        "per_preset": per_preset(records),
        "car_results": records,
    }


def run_facts(stage, specs, names, seed, seconds, dt, laps, driver, record_hz, track, shards) -> dict:
    """What makes a run the run it is, for the recording id its shards share."""
    presets = preset_counts(names)
    return {"stage": [stage.name, str(stage.path), round(stage.route.length, 3)], "cars": len(specs),
            "presets": presets, "specs": {name: repr(specs[names.index(name)]) for name in presets},
            "seed": seed, "seconds": seconds, "dt": dt, "laps": laps, "driver": type(driver).__name__,
            "control_hz": driver.control_hz, "record_hz": record_hz, "track": list(track), "shards": shards}


def _shard_part(src: str, s: dict) -> tuple[Shard, str, dict]:
    """(shard, source, summary) of one shard's summary, checked to hold its block of cars."""
    shard = s.get("shard")
    if not isinstance(shard, dict):
        raise ValueError(f"{src}: not a shard's summary (it was run without --shard)")
    try:
        sh = Shard(shard["index"], shard["count"], shard["field_cars"])
    except (KeyError, TypeError):
        raise ValueError(f"{src}: damaged shard entry {shard!r}") from None
    except ValueError as e:
        raise ValueError(f"{src}: {e}") from None
    cars = [c.get("car") if isinstance(c, dict) else None for c in s.get("car_results", [])]
    if shard.get("first_car") != sh.first or cars != list(sh.range) or s.get("cars") != sh.size:
        raise ValueError(f"{src}: shard {sh.index}/{sh.count} of {sh.cars} cars should hold cars "
                         f"{sh.first}-{sh.stop - 1}; its car_results do not")
    return sh, src, s


def _check_one_run(parts: list[tuple[Shard, str, dict]]) -> None:
    """ValueError unless the parts are all the shards of one run, each once."""
    ref_sh, ref_src, ref = parts[0]
    for sh, src, s in parts[1:]:
        if (sh.count, sh.cars) != (ref_sh.count, ref_sh.cars):
            raise ValueError(f"{src}: shard of {sh.count} shards of {sh.cars} cars; {ref_src} is of "
                             f"{ref_sh.count} shards of {ref_sh.cars} cars: not the same run")
        for key in _SAME:
            if s.get(key) != ref.get(key):
                raise ValueError(f"{src}: {key} {s.get(key)!r} differs from {ref_src}'s {ref.get(key)!r}: "
                                 f"not shards of the same run")
    ids = {s.get("recording_id"): src for _, src, s in parts if s.get("recording_id") is not None}
    if len(ids) > 1:
        (a, src_a), (b, src_b) = list(ids.items())[:2]
        raise ValueError(f"{src_b}: recording id {b!r} differs from {src_a}'s {a!r}: not shards of the same run "
                         f"(their recordings would not merge into one)")
    seen: dict[int, str] = {}
    for sh, src, _ in parts:
        if sh.index in seen:
            raise ValueError(f"{src}: shard {sh.index}/{sh.count} given twice (also {seen[sh.index]})")
        seen[sh.index] = src
    missing = [k for k in range(ref_sh.count) if k not in seen]
    if missing:
        raise ValueError(f"shard{'s' if len(missing) > 1 else ''} {', '.join(f'{k}/{ref_sh.count}' for k in missing)} "
                         f"missing: all {ref_sh.count} shards' summaries are needed")


# Facts of the run every shard's summary must agree on (stage, field, driver, times, version).
_SAME = ("schema", "bitshox_version", "stage", "seed", "driver", "dt_s", "physics_hz", "control_hz",
         "requested_seconds")


def load_summary(path: str | Path) -> dict:
    """A run summary (JSON) from a file; ValueError naming the file if it is not one."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such summary file") from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{path}: not a JSON run summary: {e}") from None
    if not isinstance(data, dict) or data.get("schema") != SUMMARY_SCHEMA:
        got = data.get("schema") if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{path}: schema {got!r}; expected a Bit Shox run summary ({SUMMARY_SCHEMA!r})")
    return data


def merge_summaries(summaries: Sequence[dict], sources: Sequence[str] | None = None) -> dict:
    """The summary of the whole run from the summaries of all its shards (any order): car results
    in global order; ``cars``, ``presets``, ``aggregates`` and ``per_preset`` computed from them by
    the code an unsharded run uses (``bitshox_ti.runs.outcomes``); ``sim_seconds`` the longest shard's,
    ``wall_seconds`` the longest shard's (shards run in parallel), ``car_steps_per_second`` their
    sum, ``interrupted`` if any was; ``shard`` null and ``shards`` listing each shard's part. Checks
    that they are the shards of one run: same stage, field size, seed, driver, physics and control
    rates, requested time, version and recording id, each shard of the count present exactly once,
    each with its block of cars. ValueError (naming the file) otherwise."""
    sources = list(sources) if sources is not None else [f"summary {i + 1}" for i in range(len(summaries))]
    if len(sources) != len(summaries):
        raise ValueError("merge_summaries: one source name per summary")
    if not summaries:
        raise ValueError("merge_summaries: no summaries given")
    parts = [_shard_part(src, s) for src, s in zip(sources, summaries)]
    _check_one_run(parts)
    return _merged(sorted(parts, key=lambda p: p[0].index), ref=parts[0][2])


def _merged(parts: list[tuple[Shard, str, dict]], ref: dict) -> dict:
    """The whole run's summary from its shards' (in shard order), keys in ``ref``'s order."""
    records = [c for _, _, s in parts for c in s["car_results"]]
    names = [c["preset"] for c in records]
    sim = max(s["sim_seconds"] for _, _, s in parts)
    wall = max(s["wall_seconds"] for _, _, s in parts)
    rates = [s.get("car_steps_per_second") for _, _, s in parts]
    facts = {
        "cars": len(records),
        "presets": preset_counts(names),
        "sim_seconds": sim,
        "wall_seconds": wall,
        "car_steps_per_second": sum(rates) if all(r is not None for r in rates) else None,
        "real_time_factor": round(sim / wall, 3) if wall > 0 else None,
        "interrupted": any(s["interrupted"] for _, _, s in parts),
        "resumed_from": None,
        "checkpoint": None,
        "recording": None,
        "shard": None,
        "aggregates": aggregates(records),
        "per_preset": per_preset(records),
        "car_results": records,
    }
    merged = {}
    for key, value in ref.items():  # the run's facts, in the order an unsharded summary has them
        merged[key] = facts.get(key, value)
        if key == "shard":
            merged["shards"] = [{**s["shard"], "summary": src, "recording": s.get("recording"),
                                 "sim_seconds": s["sim_seconds"], "wall_seconds": s["wall_seconds"],
                                 "car_steps_per_second": s.get("car_steps_per_second"),
                                 "interrupted": s["interrupted"]} for _, src, s in parts]
    return merged
