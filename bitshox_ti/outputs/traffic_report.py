"""The traffic report of a trajectory file (``bitshox run --trajectory``, ``bitshox traffic-report``):
time–space diagrams per road, virtual loop detectors, the fundamental diagram and travel times per
route, written as PNGs, CSVs and a JSON summary.

Definitions (Treiber & Kesting, *Traffic Flow Dynamics*, Springer 2013, ch. 2 and 3):

- A **detector** at (road, s_d) counts a car when, between two consecutive samples of that car on
  that road, its s goes from < s_d to >= s_d (on a closed road also across the wrap at the road's
  end); the crossing's time and speed are interpolated linearly between the two samples. Only
  forward passages count, and a car must move less than half a road per sample.
- Per detector and aggregation interval Δt (ch. 3, cross-sectional data): flow q = n / Δt / lanes,
  space-mean speed v_s = the harmonic mean of the n crossing speeds, density k = q / v_s.
- Per road and interval, Edie's generalised definitions over road × interval (ch. 2): density =
  the mean over the sample times of cars on the road / (length · lanes), flow = the mean of
  Σ speeds / (length · lanes), speed = flow / density. On a ring this is the second, spatial
  estimate beside the detector's.
- A **trip** on a route ends when the car's ``distance`` reaches the route's length (interpolated
  between samples), and starts at the car's first sample; on a closed route every further lap ends
  at distance k · length and starts where the previous one ended.

Units: s, m, m/s inside; flows in cars/h/lane and densities in cars/km/lane in the outputs.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..base.files import open_data_file, write_atomic, write_json

FORMAT, VERSION = "bitshox-trajectory", 1
REPORT_FORMAT = "bitshox-traffic-report"
NEEDED = {"time": np.float64, "car": np.int32, "route": np.int32, "road": np.int32, "s": np.float32,
          "distance": np.float64, "speed": np.float32}  # the columns the report reads, as the format has them
EXTRA_HINT = "pip install 'bitshox_ti[report]'"
MIN_CROSSING_SPEED = 0.1  # [m/s] floor of a crossing's speed in the harmonic mean (a creeping car)
MAX_TIME_SPACE_ROADS = 12  # time–space diagrams for at most this many roads, the busiest
MAX_SEGMENTS = 400_000  # line pieces per time–space diagram; beyond, only every k-th car is drawn
MAX_HISTOGRAM_ROUTES = 8  # travel-time histograms for at most this many routes, those with most trips
START_SLACK_M = 1.0  # [m] see route_trips: a first sample further from the start began mid-trip
DETECTOR_FIELDS = ("detector", "road", "s", "lanes", "t_from", "t_to", "crossings", "flow_veh_h_lane",
                   "speed_mps", "density_veh_km_lane")
ROUTE_FIELDS = ("route", "length_m", "closed", "cars_seen", "trips", "mean_s", "median_s", "p10_s", "p90_s",
                "mean_speed_mps")


def read_trajectory(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """(columns, meta): the columns the report needs (``NEEDED``) as NumPy arrays and the file's
    ``bitshox`` metadata. ValueError, naming the file, when it is not a Parquet file, lacks the
    metadata, a road or route's facts, or a needed column."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    with open_data_file(path, "trajectory file") as fh:
        try:
            pf = pq.ParquetFile(fh)
            meta = _file_meta(path, pf.metadata.metadata or {})
            names = set(pf.schema_arrow.names)
            missing = [name for name in NEEDED if name not in names]
            if missing:
                raise ValueError(f"{path}: not a trajectory file: no column {missing[0]!r}")
            table = pf.read(columns=list(NEEDED))
        except (pa.ArrowException, OSError) as e:
            raise ValueError(f"{path}: not a Parquet file ({e})") from None
    cols = {}
    for name, dtype in NEEDED.items():
        column = table.column(name)
        if column.null_count:
            raise ValueError(f"{path}: column {name!r} has {column.null_count} missing values")
        try:
            cols[name] = np.asarray(column.to_numpy(), dtype=dtype)
        except (TypeError, ValueError, pa.ArrowException):
            raise ValueError(f"{path}: column {name!r} is {column.type}, not numbers") from None
    return cols, meta


def _file_meta(path: Path, kv: dict[bytes, bytes]) -> dict:
    """The ``bitshox`` metadata, checked: format, version, hz, each road's and route's facts."""
    if b"bitshox" not in kv:
        raise ValueError(f"{path}: not a Bit Shox trajectory file: no 'bitshox' metadata")
    try:
        meta = json.loads(kv[b"bitshox"].decode("utf-8"))
        if meta["format"] != FORMAT or meta["version"] != VERSION:
            raise ValueError(f"format {meta['format']!r} version {meta['version']!r}, not {FORMAT!r} {VERSION}")
        if not float(meta["hz"]) > 0:
            raise ValueError(f"hz {meta['hz']!r} is not positive")
        for kind, items in (("road", meta["roads"]), ("route", meta["routes"])):
            for item in items:
                lanes = item["lanes"] if kind == "road" else 1
                if not (isinstance(item["id"], int) and isinstance(item["closed"], bool)
                        and float(item["length"]) > 0 and isinstance(lanes, int) and lanes >= 1):
                    raise ValueError(f"{kind} {json.dumps(item)}: needs an integer id, closed true or false, "
                                     f"a length > 0 m" + (" and lanes >= 1" if kind == "road" else ""))
    except KeyError as e:
        raise ValueError(f"{path}: the 'bitshox' metadata lacks {e.args[0]!r}") from None
    except (TypeError, ValueError, UnicodeDecodeError) as e:  # JSONDecodeError is a ValueError
        raise ValueError(f"{path}: bad 'bitshox' metadata: {e}") from None
    return meta


def sample_pairs(cols: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(a, b): row indices of each pair of consecutive samples of one car (rows come sorted by
    time, so a stable sort by car keeps each car's samples in time order)."""
    order = np.argsort(cols["car"], kind="stable")
    same = cols["car"][order[1:]] == cols["car"][order[:-1]]
    return order[:-1][same], order[1:][same]


def group(keys: np.ndarray) -> dict[int, np.ndarray]:
    """{key: the indices of the entries of ``keys`` with that key, in their order}."""
    order = np.argsort(keys, kind="stable")
    ids, starts = np.unique(keys[order], return_index=True)
    ends = np.append(starts[1:], len(order))
    return {int(k): order[i:j] for k, i, j in zip(ids, starts, ends)}


def pairs_by_road(cols: dict[str, np.ndarray], pairs: tuple[np.ndarray, np.ndarray]) -> dict[int, tuple]:
    """{road id: (a, b)}: the sample pairs whose two samples are on the same road (a car that
    leaves or enters a road between samples is on none of them)."""
    a, b = pairs
    road = cols["road"]
    keep = (road[a] == road[b]) & (road[a] >= 0)
    a, b = a[keep], b[keep]
    return {rid: (a[i], b[i]) for rid, i in group(road[a]).items()}


def interval_edges(times: np.ndarray, interval: float) -> np.ndarray:
    """Edges of the aggregation intervals: whole intervals from the first sample time (a tail
    shorter than ``interval`` is left out), or one interval of the whole span if it is shorter."""
    t0, t1 = float(times.min()), float(times.max())
    if not t1 > t0:
        raise ValueError("the trajectory has fewer than two sample times: no intervals to aggregate")
    n = math.floor((t1 - t0) / interval + 1e-9)
    return np.array([t0, t1]) if n == 0 else t0 + interval * np.arange(n + 1)


def crossings(cols: dict[str, np.ndarray], a: np.ndarray, b: np.ndarray, s_d: float, length: float,
              closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """(time, speed) of each forward passage of the position s_d by the sample pairs (a, b) on one
    road, both interpolated linearly; on a closed road a pair whose s falls (rises) by more than half
    the length has wrapped forwards (backwards) past the road's end."""
    t, v = cols["time"], cols["speed"]
    sa, sb = cols["s"][a].astype(np.float64), cols["s"][b].astype(np.float64)
    if closed:
        jump = sb - sa
        sb = np.where(jump < -0.5 * length, sb + length, np.where(jump > 0.5 * length, sb - length, sb))
        target = np.where(sa < s_d, s_d, s_d + length)
    else:
        target = np.full(len(a), s_d)
    hit = (sa < target) & (target <= sb)
    a, b = a[hit], b[hit]
    f = (target[hit] - sa[hit]) / (sb[hit] - sa[hit])
    return t[a] + f * (t[b] - t[a]), v[a] + f * (v[b] - v[a])


def detector_rows(cols: dict[str, np.ndarray], road: dict, s_d: float, by_road: dict, edges: np.ndarray,
                  detector: int) -> list[dict]:
    """One row per interval (``DETECTOR_FIELDS``) of the loop detector at (road, s_d): crossings in
    (t_from, t_to], flow, harmonic-mean speed and density q / v_s (module docstring)."""
    a, b = by_road.get(int(road["id"]), (np.zeros(0, np.int64),) * 2)
    tc, vc = crossings(cols, a, b, s_d, float(road["length"]), bool(road["closed"]))
    k = np.searchsorted(edges, tc, side="left") - 1
    inside = (k >= 0) & (k < len(edges) - 1)
    n = np.bincount(k[inside], minlength=len(edges) - 1)
    inv = np.bincount(k[inside], weights=1.0 / np.maximum(vc[inside], MIN_CROSSING_SPEED), minlength=len(edges) - 1)
    lanes = int(road["lanes"])
    rows = []
    for i in range(len(edges) - 1):
        flow = n[i] / (edges[i + 1] - edges[i]) / lanes * 3600.0
        speed = n[i] / inv[i] if n[i] else math.nan
        rows.append({"detector": detector, "road": int(road["id"]), "s": float(s_d), "lanes": lanes,
                     "t_from": float(edges[i]), "t_to": float(edges[i + 1]), "crossings": int(n[i]),
                     "flow_veh_h_lane": float(flow), "speed_mps": float(speed),
                     "density_veh_km_lane": float(flow / (3.6 * speed)) if n[i] else math.nan})
    return rows


def road_rows(cols: dict[str, np.ndarray], road: dict, rows: np.ndarray, times: np.ndarray,
              edges: np.ndarray) -> list[dict]:
    """The road-average estimate per interval (Edie's definitions, module docstring): the samples
    ``rows`` on the road, ``times`` every sample time of the file (a time without a car on the road
    counts, as density 0); sample times in [t_from, t_to)."""
    ti = np.searchsorted(times, cols["time"][rows])
    scale = float(road["length"]) * int(road["lanes"])
    k_t = np.bincount(ti, minlength=len(times)) / scale * 1000.0  # cars/km/lane at each sample time
    q_t = np.bincount(ti, weights=cols["speed"][rows], minlength=len(times)) / scale * 3600.0  # Σv/L: cars/h/lane
    k = np.searchsorted(edges, times, side="right") - 1
    inside = (k >= 0) & (k < len(edges) - 1)
    count = np.bincount(k[inside], minlength=len(edges) - 1)
    k_mean = np.bincount(k[inside], weights=k_t[inside], minlength=len(edges) - 1) / np.maximum(count, 1)
    q_mean = np.bincount(k[inside], weights=q_t[inside], minlength=len(edges) - 1) / np.maximum(count, 1)
    return [{"road": int(road["id"]), "t_from": float(edges[i]), "t_to": float(edges[i + 1]),
             "density_veh_km_lane": float(k_mean[i]), "flow_veh_h_lane": float(q_mean[i]),
             "speed_mps": float(q_mean[i] / k_mean[i] / 3.6) if k_mean[i] > 0 else math.nan}
            for i in range(len(edges) - 1)]


def route_trips(cols: dict[str, np.ndarray], meta: dict) -> dict[int, dict]:
    """{route id: {"cars_seen", "travel_times" [s]}} for each route of the metadata with samples.
    A trip runs between the times a car's ``distance`` reaches k · length and (k + 1) · length (on
    an open route k = 0 only): distance 0 is its start (the start line of a grid, negative behind
    it, or its own place in a spread start, where its first sample is the start). A car whose first
    sample is further than one sample period's driving (+ ``START_SLACK_M``) past its start was
    under way before the file began: its first, incomplete trip is left out."""
    routes = {int(r["id"]): r for r in meta["routes"]}
    order = np.argsort(cols["car"], kind="stable")  # each car's samples in time order
    hz = float(meta["hz"])
    out = {}
    for rid, rows in group(cols["route"][order]).items():
        if rid not in routes:
            continue
        car, t, d, v = (cols[k][order[rows]] for k in ("car", "time", "distance", "speed"))
        length, closed = float(routes[rid]["length"]), bool(routes[rid]["closed"])
        first = np.r_[True, car[1:] != car[:-1]]
        lap = np.floor(d / length) if closed else np.minimum(np.floor(d / length), 1.0)
        i = np.flatnonzero(~first[1:] & (lap[1:] > lap[:-1]))
        f = ((lap[i] + 1.0) * length - d[i]) / (d[i + 1] - d[i])
        j = np.flatnonzero(first)
        j = j[(d[j] >= 0.0) & (d[j] <= v[j] / hz + START_SLACK_M)]  # behind the line: its crossing of 0 starts it
        who = np.concatenate([car[j], car[i + 1]])
        when = np.concatenate([t[j], t[i] + f * (t[i + 1] - t[i])])
        o = np.lexsort((when, who))
        who, when = who[o], when[o]
        same = who[1:] == who[:-1]
        out[rid] = {"cars_seen": len(np.unique(car)), "travel_times": np.diff(when)[same]}
    return out


def route_table(trips: dict[int, dict], meta: dict) -> list[dict]:
    """One row per route of the metadata (``ROUTE_FIELDS``): cars seen, trips, travel-time
    statistics [s] and the mean speed over the trips (trips · length / their total time)."""
    rows = []
    for route in meta["routes"]:
        rid, length = int(route["id"]), float(route["length"])
        seen = trips.get(rid, {"cars_seen": 0, "travel_times": np.zeros(0)})
        tt = seen["travel_times"]
        stats = ([float(np.mean(tt)), *(float(x) for x in np.percentile(tt, [50, 10, 90])),
                  len(tt) * length / float(tt.sum())] if len(tt) else [math.nan] * 5)
        rows.append(dict(zip(ROUTE_FIELDS, [rid, length, bool(route["closed"]), seen["cars_seen"], len(tt), *stats])))
    return rows


def road_summaries(cols: dict[str, np.ndarray], meta: dict, rows_by_road: dict, road_intervals: dict) -> list[dict]:
    """Per road of the metadata: cars seen, samples, mean speed of its samples, and the road-average
    (Edie) estimate per interval."""
    out = []
    for road in meta["roads"]:
        rid = int(road["id"])
        rows = rows_by_road.get(rid, np.zeros(0, np.int64))
        out.append({"road": rid, "name": road.get("name", ""), "length_m": float(road["length"]),
                    "closed": bool(road["closed"]), "lanes": int(road["lanes"]),
                    "cars_seen": len(np.unique(cols["car"][rows])), "samples": len(rows),
                    "mean_speed_mps": float(cols["speed"][rows].mean(dtype=np.float64)) if len(rows) else math.nan,
                    "intervals": road_intervals.get(rid, [])})
    return out


def _pyplot():
    """matplotlib.pyplot on the Agg backend, or a one-line ValueError saying how to install it."""
    try:
        import matplotlib
    except ImportError:
        raise ValueError(f"the traffic report's plots need matplotlib: {EXTRA_HINT}") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> None:
    """Write the figure as a PNG atomically, and close it."""
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)


def time_space(cols: dict[str, np.ndarray], meta: dict, out_dir: str | Path, by_road: dict, *,
               max_roads: int = MAX_TIME_SPACE_ROADS) -> dict:
    """``time_space_road<ID>.png`` for the ``max_roads`` roads with most sample pairs (``by_road``,
    from ``pairs_by_road``): time [s] across, s [m] up, each car a line coloured by its speed [km/h],
    broken where s wraps on a closed road, where the car leaves or enters the road, or where samples
    are missing. Returns {"files", "roads", "skipped_roads", "every_kth_car": {road: k} where
    only every k-th car is drawn (more than ``MAX_SEGMENTS`` line pieces)}."""
    plt = _pyplot()
    roads = {int(r["id"]): r for r in meta["roads"]}
    ranked = sorted((r for r in by_road if r in roads), key=lambda r: (-len(by_road[r][0]), r))
    vmax = max(1.0, float(cols["speed"].max()) * 3.6)
    span = (float(cols["time"].min()), float(cols["time"].max()))
    result = {"files": [], "roads": ranked[:max_roads], "skipped_roads": ranked[max_roads:], "every_kth_car": {}}
    for rid in result["roads"]:
        segments, speed, every = time_space_lines(cols, *by_road[rid], roads[rid], float(meta["hz"]))
        if every > 1:
            result["every_kth_car"][rid] = every
        path = Path(out_dir) / f"time_space_road{rid}.png"
        _plot_time_space(plt, segments, speed, roads[rid], span, vmax, path)
        result["files"].append(path.name)
    return result


def time_space_lines(cols, a, b, road, hz) -> tuple[np.ndarray, np.ndarray, int]:
    """(segments (n, 2, 2) of (t, s), speed [km/h] of each, k: every k-th car kept) of one road."""
    t, s = cols["time"], cols["s"]
    keep = t[b] - t[a] <= 1.5 / hz  # a missing sample breaks the line
    if road["closed"]:
        keep &= np.abs(s[b] - s[a]) <= 0.5 * float(road["length"])  # the wrap at the road's end
    every = max(1, math.ceil(int(keep.sum()) / MAX_SEGMENTS))
    if every > 1:
        keep &= cols["car"][a] % every == 0
    a, b = a[keep], b[keep]
    segments = np.stack([np.stack([t[a], s[a]], axis=1), np.stack([t[b], s[b]], axis=1)], axis=1)
    return segments, 1.8 * (cols["speed"][a] + cols["speed"][b]), every


def _plot_time_space(plt, segments, speed, road, span, vmax, path: Path) -> None:
    """One road's diagram: the line pieces coloured on one speed scale, 0 to ``vmax`` km/h."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    fig, ax = plt.subplots(figsize=(10, 6), dpi=100)
    lines = LineCollection(segments, cmap="RdYlGn", norm=Normalize(0.0, vmax), linewidths=1.0)
    lines.set_array(speed)
    ax.add_collection(lines)
    ax.set_xlim(*span)
    ax.set_ylim(0.0, float(road["length"]))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("s along the road [m]")
    kind = "closed" if road["closed"] else "open"
    ax.set_title(f"road {road['id']} {road.get('name', '')} ({float(road['length']):.0f} m, {kind}, "
                 f"{road['lanes']} lane{'s' if road['lanes'] != 1 else ''}): time–space")
    fig.colorbar(lines, ax=ax, label="speed [km/h]")
    fig.tight_layout()
    _save(plt, fig, path)


def fundamental_diagram(detector: list[dict], road: list[dict], path: str | Path) -> None:
    """``fundamental_diagram.png``: flow [cars/h/lane] against density [cars/km/lane], one point per
    detector and interval with crossings (circles) and per road and interval (crosses)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 5), dpi=100)
    for rows, style in ((detector, {"marker": "o", "alpha": 0.6, "label": "loop detectors (q, q / v_s)"}),
                        (road, {"marker": "x", "alpha": 0.8, "label": "road average (Edie)"})):
        pts = [(r["density_veh_km_lane"], r["flow_veh_h_lane"]) for r in rows
               if math.isfinite(r["density_veh_km_lane"])]
        if pts:
            ax.scatter(*zip(*pts), s=14, **style)
    ax.set_xlabel("density [cars/km/lane]")
    ax.set_ylabel("flow [cars/h/lane]")
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=0.0)
    ax.set_title("fundamental diagram")
    if ax.collections:
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save(plt, fig, Path(path))


def travel_time_plot(trips: dict[int, dict], path: str | Path) -> None:
    """``travel_times.png``: a histogram of the travel times per route, for the
    ``MAX_HISTOGRAM_ROUTES`` routes with most trips."""
    plt = _pyplot()
    shown = sorted((r for r in trips if len(trips[r]["travel_times"])),
                   key=lambda r: (-len(trips[r]["travel_times"]), r))[:MAX_HISTOGRAM_ROUTES]
    rows = max(1, math.ceil(len(shown) / 2))
    fig, axes = plt.subplots(rows, 2 if len(shown) > 1 else 1, figsize=(10 if len(shown) > 1 else 6, 3 * rows),
                             dpi=100, squeeze=False)
    for ax in axes.flat[len(shown):]:
        ax.set_axis_off()
    if not shown:
        axes[0, 0].text(0.5, 0.5, "no completed trips", ha="center", va="center")
    for ax, rid in zip(axes.flat, shown):
        tt = trips[rid]["travel_times"]
        ax.hist(tt, bins=min(30, max(5, len(tt) // 3)), color="tab:blue", alpha=0.8)
        ax.axvline(float(np.median(tt)), color="k", linestyle="--", linewidth=1, label="median")
        ax.set_title(f"route {rid}: {len(tt)} trips")
        ax.set_xlabel("travel time [s]")
        ax.set_ylabel("trips")
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save(plt, fig, Path(path))


def detector_places(path: Path, meta: dict, detectors: Sequence[tuple[int, float]] | None) -> list[tuple[int, float]]:
    """The detectors as (road id, s [m]): those given, checked against the metadata's roads, or by
    default one in the middle of each road."""
    roads = {int(r["id"]): float(r["length"]) for r in meta["roads"]}
    if detectors is None:
        return [(rid, 0.5 * length) for rid, length in roads.items()]
    places = []
    for rid, s in detectors:
        if int(rid) not in roads:
            raise ValueError(f"{path}: detector {rid}:{s:g}: no road {rid} (roads: "
                             f"{', '.join(str(r) for r in sorted(roads)[:20])})")
        if not 0.0 <= float(s) <= roads[int(rid)]:
            raise ValueError(f"{path}: detector {rid}:{s:g}: s must be in [0, {roads[int(rid)]:g}] m, the road's length")
        places.append((int(rid), float(s)))
    return places


def analyse(cols: dict[str, np.ndarray], meta: dict, places: list[tuple[int, float]], interval: float) -> dict:
    """Everything the report computes, before anything is written: sample pairs by road, the
    detectors' and roads' interval rows, trips per route, per-road summaries."""
    roads = {int(r["id"]): r for r in meta["roads"]}
    edges = interval_edges(cols["time"], interval)
    by_road = pairs_by_road(cols, sample_pairs(cols))
    rows_by_road = group(cols["road"])
    times = np.unique(cols["time"])
    detectors = [row for i, (rid, s) in enumerate(places)
                 for row in detector_rows(cols, roads[rid], s, by_road, edges, i)]
    road_intervals = {rid: road_rows(cols, roads[rid], rows_by_road[rid], times, edges)
                      for rid in roads if rid in rows_by_road}
    trips = route_trips(cols, meta)
    return {"by_road": by_road, "detectors": detectors, "road_intervals": road_intervals, "trips": trips,
            "routes": route_table(trips, meta), "roads": road_summaries(cols, meta, rows_by_road, road_intervals)}


def detector_summary(places: list[tuple[int, float]], rows: list[dict]) -> list[dict]:
    """Per detector: its place, lanes, crossings in all, mean and highest flow over the intervals."""
    out = []
    for i, (rid, s) in enumerate(places):
        mine = [r for r in rows if r["detector"] == i]
        flows = [r["flow_veh_h_lane"] for r in mine]
        out.append({"detector": i, "road": rid, "s": s, "lanes": mine[0]["lanes"],
                    "crossings": sum(r["crossings"] for r in mine), "mean_flow_veh_h_lane": float(np.mean(flows)),
                    "max_flow_veh_h_lane": max(flows)})
    return out


def write_report(path: str | Path, out_dir: str | Path, *, detectors: Sequence[tuple[int, float]] | None = None,
                 interval: float = 60.0) -> dict:
    """Read the trajectory file ``path``, write the report into ``out_dir`` (created if missing)
    and return what ``report.json`` holds. Files: ``time_space_road<ID>.png``,
    ``fundamental_diagram.png``, ``travel_times.png``, ``detectors.csv`` (``DETECTOR_FIELDS``),
    ``travel_times.csv`` (``ROUTE_FIELDS``) and ``report.json``, each written atomically; all is
    computed, and matplotlib found, before the first is written, and ``report.json`` comes last.
    ``detectors``: (road id, s [m]) each; default one in the middle of each road. ``interval``: the
    aggregation interval [s]."""
    path, out = Path(path), Path(out_dir)
    if not (math.isfinite(interval) and interval > 0):
        raise ValueError(f"interval {interval!r}: must be a positive number of seconds")
    cols, meta = read_trajectory(path)
    if not len(cols["time"]):
        raise ValueError(f"{path}: the trajectory has no samples")
    places = detector_places(path, meta, detectors)
    try:
        result = analyse(cols, meta, places, interval)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    _pyplot()  # missing matplotlib fails here, before any file is written
    out.mkdir(exist_ok=True)
    plots = time_space(cols, meta, out, result["by_road"])
    road_points = [row for rows in result["road_intervals"].values() for row in rows]
    fundamental_diagram(result["detectors"], road_points, out / "fundamental_diagram.png")
    travel_time_plot(result["trips"], out / "travel_times.png")
    _write_csv(out / "detectors.csv", DETECTOR_FIELDS, result["detectors"])
    _write_csv(out / "travel_times.csv", ROUTE_FIELDS, result["routes"])
    flowing = [r for r in result["detectors"] if r["crossings"]]
    report = {
        "format": REPORT_FORMAT, "version": 1, "trajectory": str(path), "meta": meta,
        "samples": len(cols["time"]), "cars": len(np.unique(cols["car"])),
        "t_from": float(cols["time"].min()), "t_to": float(cols["time"].max()), "interval_s": float(interval),
        "detectors": detector_summary(places, result["detectors"]),
        "capacity": max(flowing, key=lambda r: r["flow_veh_h_lane"]) if flowing else None,
        "routes": result["routes"], "roads": result["roads"],
        "time_space": {k: v for k, v in plots.items() if k != "files"},
        "files": [*plots["files"], "fundamental_diagram.png", "travel_times.png", "detectors.csv",
                  "travel_times.csv", "report.json"],
    }
    report = _json_ready(report)
    write_json(out / "report.json", report)
    return report


def _write_csv(path: Path, fields: Sequence[str], rows: list[dict]) -> None:
    """A CSV table, atomically; NaN (no value) as an empty cell, floats in shortest round-trip form."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(fields), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if isinstance(v, float) and not math.isfinite(v) else v for k, v in row.items()})
    text = buf.getvalue()
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _json_ready(value):
    """``value`` with NaN and infinities as None and dict keys as strings (JSON has neither)."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
