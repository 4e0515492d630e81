"""`bitshox traffic-report` and bitshox_ti.outputs.traffic_report on synthetic trajectory files:
closed-form flows, densities and lap times on a ring, the detector's edge cases, the one-line
errors and the files the command writes."""

import csv
import json
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from bitshox_ti.commands import cli
from bitshox_ti.outputs import traffic_report as tr


def road(rid=0, length=200.0, closed=True, lanes=1):
    return {"id": rid, "name": f"road{rid}", "length": length, "closed": closed, "lanes": lanes}


RING = (road(),)  # one closed 200 m road, one lane


def write_trajectory(path, samples, *, roads=RING, routes=None, hz=1.0, drop=(), meta=True):
    """A trajectory file in the format bitshox run --trajectory writes: ``samples`` maps the
    columns time, car, s, speed, distance (and optionally road, route) to per-row arrays, sorted
    by time then car; the other columns are filled in. Several row groups, preset dictionary-encoded."""
    n = len(samples["time"])
    routes = routes or [{"id": r["id"], "roads": [r["id"]], "length": r["length"], "closed": r["closed"]} for r in roads]
    cols = {"time": np.asarray(samples["time"], np.float64), "car": np.asarray(samples["car"], np.int32),
            "preset": pa.array(["rally"] * n).dictionary_encode(),
            "route": np.asarray(samples.get("route", np.zeros(n)), np.int32),
            "road": np.asarray(samples.get("road", np.zeros(n)), np.int32), "lane": np.zeros(n, np.int16),
            "s": np.asarray(samples["s"], np.float32), "distance": np.asarray(samples["distance"], np.float64),
            **{k: np.zeros(n, np.float32) for k in ("x", "y", "z", "yaw")},
            "speed": np.asarray(samples["speed"], np.float32), "acceleration": np.zeros(n, np.float32),
            "in_contact": np.zeros(n, bool)}
    table = pa.table({k: v for k, v in cols.items() if k not in drop})
    if meta:
        info = {"format": "bitshox-trajectory", "version": 1, "stage": "test_ring", "hz": hz,
                "cars": int(np.unique(cols["car"]).size), "roads": list(roads), "routes": routes}
        table = table.replace_schema_metadata({"bitshox": json.dumps(info)})
    pq.write_table(table, path, row_group_size=max(1, n // 3))
    return path


def ring(n=10, length=200.0, v=10.0, seconds=600, hz=1.0):
    """n cars evenly spaced on a closed road, all at constant speed v, sampled at hz from t = 0 to
    ``seconds`` inclusive; offset by a quarter of the spacing so that no car is exactly at the
    middle of the road at a sample time."""
    t = np.repeat(np.arange(int(seconds * hz) + 1) / hz, n)
    car = np.tile(np.arange(n), int(seconds * hz) + 1)
    s = (car * length / n + 0.25 * length / n + v * t) % length
    return {"time": t, "car": car, "s": s, "speed": np.full(t.shape, v), "distance": v * t}


def combine(*parts):
    """Several sample sets (with the same columns) as one, sorted by time then car (as the format
    has it)."""
    merged = {k: np.concatenate([np.asarray(p[k], float) for p in parts]) for k in parts[0]}
    order = np.lexsort((merged["car"], merged["time"]))
    return {k: v[order] for k, v in merged.items()}


def analysed(path, detectors=None, interval=60.0):
    """The report's numbers without its files (write_report: these, then the plots and tables)."""
    cols, meta = tr.read_trajectory(path)
    return tr.analyse(cols, meta, tr.detector_places(path, meta, detectors), interval)


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("v", [10.0, 12.5])
def test_ring_at_constant_speed_matches_the_closed_form(tmp_path, v):
    """N cars evenly spaced on a ring of length L, all at speed v: each car passes a fixed point once
    per lap, every L/v seconds, so the point sees N·v/L cars per second: q = (N/L)·v·3600 cars/h.
    The density is N/L cars per metre = 1000·N/L cars/km, and q = k·v holds with v in km/h. A lap
    takes L/v; in T seconds each car completes floor(v·T/L) laps. At v = 12.5 a 60 s interval holds
    37.5 crossings on average, so one interval's count is within one crossing of the closed form."""
    n, length, seconds = 10, 200.0, 600
    path = write_trajectory(tmp_path / "ring.parquet", ring(n, length, v, seconds))
    report = analysed(path, interval=60.0)
    q, k = n / length * v * 3600.0, n / length * 1000.0
    rows = report["detectors"]
    assert len(rows) == seconds // 60 and {r["s"] for r in rows} == {length / 2}
    for row in rows:
        assert row["flow_veh_h_lane"] == pytest.approx(q, abs=3600.0 / 60.0)
        assert row["speed_mps"] == pytest.approx(v, rel=1e-5)
        assert row["density_veh_km_lane"] == pytest.approx(row["flow_veh_h_lane"] / (3.6 * v), rel=1e-5)
    if v == 10.0:  # 30 crossings in every 60 s: exactly the closed form
        assert [r["flow_veh_h_lane"] for r in rows] == pytest.approx([q] * len(rows))
        assert [r["density_veh_km_lane"] for r in rows] == pytest.approx([k] * len(rows), rel=1e-5)
    total = sum(r["crossings"] for r in rows)
    assert total == pytest.approx(n * v * seconds / length, abs=n)
    for row in report["roads"][0]["intervals"]:  # the road average: every car on the road all the time
        assert row["density_veh_km_lane"] == pytest.approx(k)
        assert row["flow_veh_h_lane"] == pytest.approx(q, rel=1e-6)
        assert row["speed_mps"] == pytest.approx(v, rel=1e-6)
    (route,) = report["routes"]
    assert route["trips"] == n * int(v * seconds // length) and route["cars_seen"] == n
    for key in ("mean_s", "median_s", "p10_s", "p90_s"):
        assert route[key] == pytest.approx(length / v, rel=1e-9)
    assert route["mean_speed_mps"] == pytest.approx(v, rel=1e-9)


def test_a_parked_car_changes_only_the_density(tmp_path):
    """A car standing still at the detector's position for the whole run: it never crosses the
    detector (its s never goes from below to at or above), so the flows, speeds and trips stay;
    the road holds one more car, +1000/L cars/km, and it is one more car seen."""
    n, length = 10, 200.0
    moving = ring(n, length, 10.0, 300)
    times = np.unique(moving["time"])
    parked = {"time": times, "car": np.full(times.shape, n), "s": np.full(times.shape, length / 2),
              "speed": np.zeros(times.shape), "distance": np.zeros(times.shape)}
    base = analysed(write_trajectory(tmp_path / "a.parquet", moving))
    more = analysed(write_trajectory(tmp_path / "b.parquet", combine(moving, parked)))
    assert base["detectors"] == more["detectors"]
    for a, b in zip(base["roads"][0]["intervals"], more["roads"][0]["intervals"]):
        assert b["density_veh_km_lane"] == pytest.approx(a["density_veh_km_lane"] + 1000.0 / length)
        assert b["flow_veh_h_lane"] == pytest.approx(a["flow_veh_h_lane"])
    assert more["routes"][0]["trips"] == base["routes"][0]["trips"]
    assert more["routes"][0]["mean_s"] == pytest.approx(base["routes"][0]["mean_s"])
    assert more["routes"][0]["cars_seen"] == base["routes"][0]["cars_seen"] + 1


def test_a_crossing_across_the_wrap_counts_once(tmp_path):
    """One car on a closed 200 m road samples s = 190 then 10 (it drove 20 m across the end): a
    detector at 5 m, 195 m or 0 m sees it once, at the interpolated time and speed; one at 100 m not.
    On an open road the same drop in s is no crossing, and neither is driving backwards."""
    cols = {"time": np.array([0.0, 1.0, 2.0]), "s": np.array([190.0, 10.0, 30.0]), "speed": np.array([20.0, 24.0, 24.0])}
    a, b = np.array([0, 1]), np.array([1, 2])
    for s_d, fraction in ((5.0, 0.75), (195.0, 0.25), (0.0, 0.5), (20.0, 0.5)):
        t, v = tr.crossings(cols, a, b, s_d, 200.0, True)
        start = 1.0 if s_d == 20.0 else 0.0
        assert t == pytest.approx([start + fraction]) and v == pytest.approx([cols["speed"][int(start)] +
                                                                               fraction * (24.0 - cols["speed"][int(start)])])
    assert len(tr.crossings(cols, a, b, 100.0, 200.0, True)[0]) == 0
    at = {"time": np.array([0.0, 1.0, 2.0]), "s": np.array([90.0, 100.0, 110.0]), "speed": np.full(3, 10.0)}
    for closed in (True, False):  # a sample exactly on the detector: counted once, then
        assert tr.crossings(at, a, b, 100.0, 200.0, closed)[0] == pytest.approx([1.0])
    assert len(tr.crossings(cols, a[:1], b[:1], 5.0, 200.0, False)[0]) == 0
    for s in ([110.0, 90.0], [5.0, 195.0]):  # backwards, and backwards across the road's end
        back = {"time": np.array([0.0, 1.0]), "s": np.array(s), "speed": np.array([5.0, 5.0])}
        assert len(tr.crossings(back, np.array([0]), np.array([1]), 100.0, 200.0, True)[0]) == 0

    # Through the whole report: a car lapping a 200 m ring at 20 m/s past a detector at 5 m.
    t = np.arange(31.0)
    path = write_trajectory(tmp_path / "wrap.parquet", {"time": t, "car": np.zeros(31), "s": (190.0 + 20 * t) % 200,
                                                         "speed": np.full(31, 20.0), "distance": 20 * t})
    (row,) = analysed(path, detectors=[(0, 5.0)], interval=30.0)["detectors"]
    assert row["crossings"] == 3  # at 0.75 s, 10.75 s and 20.75 s: one per lap


def test_space_mean_speed_is_the_harmonic_mean(tmp_path):
    """Two cars pass the detector in one interval at 10 and 30 m/s: v_s = 2 / (1/10 + 1/30) = 15 m/s
    (the arithmetic mean, 20, would overstate it: slow cars stay longer over a stretch), q = 2 per
    10 s = 720 cars/h, k = q / v_s = 13.3 cars/km."""
    t = np.repeat(np.arange(11.0), 2)
    car = np.tile([0, 1], 11)
    speed = np.where(car == 0, 10.0, 30.0)
    s = np.where(car == 0, 45.0, 5.0) + speed * t  # open road: car 0 passes 100 m at 5.5 s, car 1 at ~3.2 s
    path = write_trajectory(tmp_path / "two.parquet", {"time": t, "car": car, "s": s, "speed": speed,
                                                       "distance": speed * t}, roads=(road(0, 400.0, False),))
    (row,) = analysed(path, detectors=[(0, 100.0)], interval=10.0)["detectors"]
    assert row["crossings"] == 2 and row["speed_mps"] == pytest.approx(15.0)
    assert row["flow_veh_h_lane"] == pytest.approx(720.0)
    assert row["density_veh_km_lane"] == pytest.approx(720.0 / (3.6 * 15.0))


def test_time_space_lines_break_at_the_wrap_and_at_missing_samples(tmp_path):
    """A car lapping a 100 m ring at 10 m/s: the pair across the road's end is left out (no line
    back down across the diagram), and so is the pair around a missing sample."""
    t = np.delete(np.arange(13.0), 5)  # t = 5 missing
    cols = {"time": t, "car": np.zeros(12, np.int64), "s": (10.0 * t) % 100, "speed": np.full(12, 10.0)}
    a, b = np.arange(11), np.arange(1, 12)
    segments, speed, every = tr.time_space_lines(cols, a, b, road(0, 100.0), 1.0)
    # s = 0 ... 40, (gap) 60 ... 90, (wrap) 0, 10, 20
    assert segments[:, 0, 0].tolist() == [0.0, 1.0, 2.0, 3.0, 6.0, 7.0, 8.0, 10.0, 11.0] and every == 1
    assert np.all(segments[:, 1, 1] > segments[:, 0, 1])  # s rises along every piece
    assert speed == pytest.approx([36.0] * 9)  # km/h


def test_a_crossing_at_an_interval_edge_belongs_to_the_interval_it_ends(tmp_path):
    """Crossings are counted in (t_from, t_to]: a car reaching the detector exactly at t = 10 s, on a
    sample, is in the interval (0, 10], not (10, 20]."""
    t = np.arange(21.0)
    path = write_trajectory(tmp_path / "edge.parquet", {"time": t, "car": np.zeros(21), "s": 10 * t,
                                                        "speed": np.full(21, 10.0), "distance": 10 * t},
                            roads=(road(0, 400.0, False),))
    rows = analysed(path, detectors=[(0, 100.0)], interval=10.0)["detectors"]
    assert [(r["t_from"], r["t_to"], r["crossings"]) for r in rows] == [(0.0, 10.0, 1), (10.0, 20.0, 0)]


def test_a_car_leaving_the_road_is_not_counted_there(tmp_path):
    """Between a sample on road 0 at 95 m and one on road 1 at 150 m the car is on neither road for
    the detectors at 100 m on road 0 and 120 m on road 1; its samples on road 1 alone cross road 1's
    detector at 165 m."""
    roads = (road(0, 100.0, False), road(1, 200.0, False))
    t = np.arange(6.0)
    samples = {"time": t, "car": np.zeros(6), "road": [0, 0, 1, 1, 1, 1], "s": [85.0, 95.0, 150, 160, 170, 180],
               "speed": np.full(6, 10.0), "distance": 10 * t}
    path = write_trajectory(tmp_path / "net.parquet", samples, roads=roads,
                            routes=[{"id": 0, "roads": [0, 1], "length": 300.0, "closed": False}])
    rows = analysed(path, detectors=[(0, 100.0), (1, 120.0), (1, 165.0)], interval=5.0)["detectors"]
    assert [r["crossings"] for r in rows] == [0, 0, 1]


def test_open_route_trips_and_a_car_that_began_before_the_file(tmp_path):
    """On an open 100 m route at 5 m/s a trip takes 20 s (distance reaches 100 m between samples:
    interpolated); a car whose first sample is already 50 m along began before the file did, so its
    trip is incomplete and not counted; nothing counts twice past the route's end."""
    t = np.arange(41.0)
    first = {"time": t, "car": np.zeros(41), "s": np.minimum(5 * t + 1.5, 99), "speed": np.full(41, 5.0),
             "distance": 5 * t + 1.5}
    late = {"time": t, "car": np.ones(41), "s": np.minimum(50 + 5 * t, 99), "speed": np.full(41, 5.0),
            "distance": 50 + 5 * t}
    path = write_trajectory(tmp_path / "open.parquet", combine(first, late), roads=(road(0, 100.0, False),))
    (route,) = analysed(path)["routes"]
    assert route["cars_seen"] == 2 and route["trips"] == 1
    assert route["mean_s"] == pytest.approx((100 - 1.5) / 5)


def test_a_grid_start_trip_begins_at_the_start_line(tmp_path):
    """A car of a grid start stands 12 m behind the start line (distance −12 m) for 5 s, then
    drives at 4 m/s: its trip runs from distance 0 (t = 5 + 3 s) to the route's 100 m (t = 5 + 28 s),
    25 s; the wait and the run-up to the line are not in it."""
    t = np.arange(61.0)
    d = np.where(t < 5, -12.0, -12.0 + 4.0 * (t - 5))
    car = {"time": t, "car": np.zeros(61), "s": np.clip(d + 20, 0, 120), "speed": np.where(t < 5, 0.0, 4.0),
           "distance": d}
    routes = [{"id": 0, "roads": [0], "length": 100.0, "closed": False}]
    path = write_trajectory(tmp_path / "grid.parquet", car, roads=(road(0, 140.0, False),), routes=routes)
    (route,) = analysed(path)["routes"]
    assert route["trips"] == 1 and route["mean_s"] == pytest.approx(25.0)


@pytest.mark.parametrize("case, message", [
    ("missing_column", "no column 's'"),
    ("not_parquet", "not a Parquet file"),
    ("no_metadata", "no 'bitshox' metadata"),
    ("missing_file", "trajectory file not found"),
])
def test_bad_files_give_one_line_errors_naming_the_file(tmp_path, case, message):
    path = tmp_path / f"{case}.parquet"
    if case == "not_parquet":
        path.write_text("time,car\n0,0\n")
    elif case != "missing_file":
        write_trajectory(path, ring(2, seconds=5), drop=("s",) if case == "missing_column" else (),
                         meta=case != "no_metadata")
    with pytest.raises(ValueError) as e:
        tr.read_trajectory(path)
    assert str(path) in str(e.value) and message in str(e.value) and "\n" not in str(e.value)


def test_no_matplotlib_fails_before_anything_is_written(tmp_path, monkeypatch):
    path = write_trajectory(tmp_path / "ring.parquet", ring(3, seconds=20))
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(ValueError, match=r"pip install 'bitshox_ti\[report\]'"):
        tr.write_report(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_cli_writes_the_report(tmp_path, capsys):
    """bitshox traffic-report: default folder <stem>_report, every file report.json lists (and no
    .part left), the report on stdout with the capacity seen; --detector and --interval apply."""
    path = write_trajectory(tmp_path / "ring.parquet", ring(10, 200.0, 10.0, 120))
    assert cli.main(["traffic-report", str(path)]) == 0
    out = capsys.readouterr().out
    folder = tmp_path / "ring_report"
    report = json.loads((folder / "report.json").read_text())
    assert sorted(report["files"]) == sorted(p.name for p in folder.iterdir())
    assert {"time_space_road0.png", "fundamental_diagram.png", "travel_times.png", "detectors.csv",
            "travel_times.csv", "report.json"} <= set(report["files"])
    assert f"capacity seen: {report['capacity']['flow_veh_h_lane']:.0f} cars/h/lane" in out
    assert report["capacity"]["flow_veh_h_lane"] == pytest.approx(1800.0)
    assert read_csv(folder / "travel_times.csv")[0]["trips"] == str(report["routes"][0]["trips"])

    code = cli.main(["traffic-report", str(path), "-o", str(tmp_path / "other"), "--detector", "0:50",
                     "--detector", "0:150", "--interval", "30", "--quiet"])
    assert code == 0 and capsys.readouterr().out == ""
    rows = read_csv(tmp_path / "other" / "detectors.csv")
    assert {float(r["s"]) for r in rows} == {50.0, 150.0} and len(rows) == 2 * 120 // 30


@pytest.mark.parametrize("extra, message", [
    (["--detector", "zero"], "--detector 'zero': must be ROAD:S"),
    (["--detector", "7:10"], "detector 7:10: no road 7"),
    (["--detector", "0:250"], "s must be in [0, 200]"),
    (["--interval", "0"], "--interval 0: must be in (0, 86400]"),
    (["-o", "/no/such/dir/out"], "folder '/no/such/dir' does not exist"),
])
def test_cli_bad_arguments_give_one_line_errors(tmp_path, capsys, extra, message):
    path = write_trajectory(tmp_path / "ring.parquet", ring(3, seconds=20))
    assert cli.main(["traffic-report", str(path), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bitshox: error:") and message in err[0], err


def test_time_space_diagrams_per_road_busiest_first(tmp_path):
    """One PNG per road with samples, coloured lines on it (not a blank axes); with max_roads=1
    only the busier road is drawn and the other is named as left out."""
    roads = (road(0, 200.0), road(1, 100.0))
    slow = ring(3, 100.0, 2.0, 60)
    slow["car"] = slow["car"] + 10
    slow["road"] = np.ones_like(slow["time"])
    fast = ring(10, 200.0, 10.0, 60)
    fast["road"] = np.zeros_like(fast["time"])
    path = write_trajectory(tmp_path / "two.parquet", combine(fast, slow), roads=roads)
    report = tr.write_report(path, tmp_path / "out")
    assert report["time_space"]["roads"] == [0, 1] and report["time_space"]["skipped_roads"] == []
    for rid in (0, 1):
        png = tmp_path / "out" / f"time_space_road{rid}.png"
        assert png.stat().st_size > 10_000
        pixels = np.asarray(Image.open(png).convert("RGB")).astype(int)
        pixels = pixels[:, : pixels.shape[1] * 3 // 4]  # the axes, not the colour bar at the right
        coloured = (np.abs(pixels[..., 0] - pixels[..., 1]) > 60).sum()  # red or green, not grey
        assert coloured > 1000
    cols, meta = tr.read_trajectory(path)
    one = tr.time_space(cols, meta, tmp_path, tr.pairs_by_road(cols, tr.sample_pairs(cols)), max_roads=1)
    assert one["roads"] == [0] and one["skipped_roads"] == [1] and one["files"] == ["time_space_road0.png"]
