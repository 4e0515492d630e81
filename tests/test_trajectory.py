"""Trajectories out (outputs/trajectory.py, runs/trajectory.py): the Parquet file's rows, columns,
row groups and metadata, written as a run goes, against the run's own state and the route."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

import bitshox_ti as bs
from bitshox_ti.outputs import trajectory as out
from bitshox_ti.runs.run import run
from bitshox_ti.runs.traffic import TrafficDriver

RING = bs.Stage.load("ring_road")


def columns(n, seed):
    r = np.random.default_rng(seed)
    return {name: (r.normal(size=n) if out.COLUMNS[name] != np.bool_ else r.random(n) < 0.5)
            for name in out.PER_CAR}


def test_writer_streams_row_groups_and_appears_only_when_closed(tmp_path, monkeypatch):
    monkeypatch.setattr(out, "ROW_GROUP", 10)  # a row group every 10 rows (2 samples of 6 cars)
    path = tmp_path / "t.parquet"
    w = out.TrajectoryWriter(path, ["rally", "family", "rally", "sports", "rally", "family"], first=100,
                             meta={"stage": "x", "hz": 1.0, "cars": 200, "roads": [], "routes": []})
    samples = [(float(k), np.arange(6) if k % 2 == 0 else np.array([1, 4]), columns(6, k)) for k in range(7)]
    for t, cars, cols in samples:
        w.sample(t, cars, **cols)
    assert not path.exists() and (tmp_path / "t.parquet.part").exists()
    w.close()
    w.close()  # idempotent
    assert path.exists() and not (tmp_path / "t.parquet.part").exists()
    f = pq.ParquetFile(path)
    assert f.metadata.num_row_groups == 3  # rows 6+2+6 | 2+6+2 | 6: a group once 10 are buffered
    table = f.read()
    meta = json.loads(table.schema.metadata[b"bitshox"])
    assert meta["format"] == "bitshox-trajectory" and meta["version"] == 1 and meta["cars"] == 200
    got = table.to_pydict()
    want_cars = np.concatenate([c for _, c, _ in samples])
    assert got["car"] == (want_cars + 100).tolist()
    assert got["time"] == np.concatenate([np.full(len(c), t) for t, c, _ in samples]).tolist()
    names = np.array(["rally", "family", "rally", "sports", "rally", "family"])
    assert got["preset"] == names[want_cars].tolist()
    for name in out.PER_CAR:
        want = np.concatenate([cols[name][c] for _, c, cols in samples]).astype(out.COLUMNS[name])
        np.testing.assert_array_equal(np.array(got[name], dtype=out.COLUMNS[name]), want)
    assert table.schema.field("lane").type == "int16" and table.schema.field("s").type == "float"


def test_writer_refuses_a_sample_without_a_column(tmp_path):
    w = out.TrajectoryWriter(tmp_path / "t.parquet", ["a"], meta={})
    cols = columns(1, 0)
    del cols["lane"]
    with pytest.raises(ValueError, match="missing column.*lane"):
        w.sample(0.0, np.array([0]), **cols)
    w.close()


def test_a_ring_run_writes_each_car_at_each_sample(tmp_path):
    """8 cars for 6 s at 2 Hz: 13 samples (t = 0 included) of every car, whose columns agree with
    the route (s and lateral are the projection of x, y) and with each other (distance grows by
    the speed's trapezoid between samples, to a few per cent at these accelerations)."""
    path = tmp_path / "ring.parquet"
    run(RING, [bs.CarSpec.preset("family")] * 8, seconds=6.0, driver=TrafficDriver(desired_speed=8.0),
           laps=50, trajectory=path, trajectory_hz=2.0)
    t = pq.read_table(path).to_pydict()
    time, car = np.array(t["time"]), np.array(t["car"])
    assert len(time) == 13 * 8
    np.testing.assert_array_equal(np.unique(time), np.arange(13) * 0.5)
    np.testing.assert_array_equal(car.reshape(13, 8), np.tile(np.arange(8), (13, 1)))
    x, y = np.array(t["x"], float), np.array(t["y"], float)
    s, lateral, _ = RING.route.project(x, y)
    ds = np.abs(s - np.array(t["s"]))
    assert np.minimum(ds, RING.route.length - ds).max() < 1e-3 and np.abs(lateral - t["lateral"]).max() < 1e-3
    assert (np.array(t["lane"]) == 0).all() and (np.array(t["road"]) == 0).all()
    distance = np.array(t["distance"]).reshape(13, 8)
    assert np.abs(distance[0]).max() < 1e-3  # a spread start: each car from its own place
    speed = np.array(t["speed"], float).reshape(13, 8)
    driven = 0.25 * (speed[1:] + speed[:-1])  # trapezoid over 0.5 s
    assert distance[-1].min() > 5.0
    np.testing.assert_allclose(np.diff(distance, axis=0).sum(axis=0), driven.sum(axis=0), rtol=0.05)
    assert speed[0].min() > 1.0  # a spread start moves from the first step
    meta = json.loads(pq.read_schema(path).metadata[b"bitshox"])
    assert meta["hz"] == 2.0 and meta["roads"][0]["length"] == pytest.approx(RING.route.length)


def test_waiting_cars_are_not_on_the_road(tmp_path):
    """A grid start larger than its slots: the cars still waiting have no rows."""
    stage = bs.Stage.load("proving_ground")
    n = stage.start_slots + 3
    path = tmp_path / "g.parquet"
    run(stage, [bs.CarSpec.preset("family")] * n, seconds=0.5, driver=bs.AutopilotDriver(),
           trajectory=path, trajectory_hz=10.0)
    t = pq.read_table(path, columns=["time", "car", "distance", "acceleration"]).to_pydict()
    time = np.array(t["time"])
    first = np.array(t["car"])[time == 0.0]
    np.testing.assert_array_equal(first, np.arange(stage.start_slots))
    assert max(t["distance"]) < 0.0  # the grid stands behind the start line
    front = (time > 0.2) & (np.array(t["car"]) == 0)
    assert np.array(t["acceleration"])[front].min() > 0.5  # the front row pulls away from rest


def test_the_sample_rate_is_at_most_the_control_rate(tmp_path):
    with pytest.raises(ValueError, match=r"trajectory_hz=100.0: must be in \(0, 50\] Hz"):
        run(RING, [bs.CarSpec.preset("family")], seconds=1.0, driver=TrafficDriver(),
               trajectory=tmp_path / "t.parquet", trajectory_hz=100.0)
    assert not list(tmp_path.iterdir())
