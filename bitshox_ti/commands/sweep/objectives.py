"""What a sweep ranks by: the objectives (with their units and default directions), the per-variant
metrics and counts of the results table, and the ranking of variants."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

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


def parse_objective(objective: str, what: str = "objective=") -> tuple[str, str]:
    """``NAME`` or ``NAME:min``/``NAME:max`` -> (name, direction); ``what`` prefixes the errors."""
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


def rank(rows: Iterable[dict], direction: str) -> list[int]:
    """Variant ids best first: those that ran, the ones out of the race after the rest."""
    sign = 1.0 if direction == "min" else -1.0
    ran = [r for r in rows if r["status"] in ("ok", "out")]
    return [r["variant"] for r in sorted(ran, key=lambda r: (r["status"] != "ok", sign * r["objective"], r["variant"]))]
