"""Rerun recordings: what a fleet run writes, read back with rerun.chunk.RrdReader."""

import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun.chunk as rc
from simcar import sim_spec

import bitshox_ti as bs
from bitshox_ti.base.files import part_path
from bitshox_ti.base.quat import rotate as _rotate
from bitshox_ti.outputs import telemetry
from bitshox_ti.outputs.telemetry import FORCE_SCALE, ROUTE_LIFT, Recording, terrain_mesh

RERUN = Path(sys.executable).parent / "rerun"


def _chunks(path):
    """{(entity path, is_static): [record batches]} of the file's recording."""
    out = {}
    for chunk in rc.RrdReader(path).store().stream():
        out.setdefault((chunk.entity_path, chunk.is_static), []).append(chunk.to_record_batch())
    return out


def _table(chunks, entity, static=False):
    """One entity's rows (all its chunks), temporal ones sorted by the step timeline."""
    batches = chunks[(entity, static)]
    names = sorted(set().union(*(b.schema.names for b in batches)))
    tables = []
    for b in batches:  # chunks of one entity may hold different components: align the columns
        t = pa.Table.from_batches([b])
        for n in names:
            if n not in t.column_names:
                t = t.append_column(n, pa.nulls(len(t), type=_type_of(batches, n)))
        tables.append(t.select(names))
    table = pa.concat_tables(tables)
    return table if static else table.sort_by("step")


def _type_of(batches, name):
    return next(b.schema.field(name).type for b in batches if name in b.schema.names)


def _column(table, name):
    col = [c for c in table.column_names if c.endswith(name)]
    assert col, (name, table.column_names)
    return table.column(col[0]).to_pylist()


def _static(chunks, entity, name):
    """The value of one static component of an entity (of whichever chunk holds it)."""
    values = [v for v in _column(_table(chunks, entity, static=True), name) if v is not None]
    assert len(values) == 1, (entity, name, values)
    return values[0]


def _times(table):
    return np.array(table.column("sim_time").cast(pa.int64()).to_pylist()) / 1e9


def _fleet(terrain=None, presets=("rally", "family", "sports")):
    terrain = terrain or bs.Terrain.flat(size=(60.0, 40.0), cell=2.0, surface="gravel")
    fleet = bs.Fleet(terrain, [bs.CarSpec.preset(p) for p in presets])
    fleet.place(np.linspace(10.0, 40.0, len(presets)), 20.0, 0.0)
    return fleet


def test_fleet_boxes_wheels_transforms_and_tracked_series_match_the_state(tmp_path, monkeypatch):
    monkeypatch.setattr(telemetry, "FLUSH_EVERY", 4)  # 10 frames: two full batches and a rest at close
    fleet = _fleet()
    fleet.set_controls(throttle=[1.0, 0.5, 0.0], brake=[0.0, 0.0, 1.0], steer=[0.3, 0.0, 0.0])
    path = tmp_path / "run.rrd"
    states, steps, controls = [], [], []
    with Recording(path, fleet, track=[0, 2]) as rec:
        for k in range(10):
            fleet.step(20)
            ctrl = np.array([[1.0, 0.0, 0.3], [0.5, 0.0, 0.0], [0.0, 1.0, 0.0]]) * (k + 1) / 10
            rec.log(fleet, step=1000 + k, controls=ctrl if k % 2 else None)
            states.append(fleet.state())
            steps.append(1000 + k)
            controls.append(ctrl if k % 2 else fleet.ctrl[:, :3].astype(np.float64))
        rec.event("done")  # steps given are not physics steps: the event keeps the last frame's
    chunks = _chunks(path)
    events = _table(chunks, "/events")
    assert events.column("step").to_pylist() == [1009]
    np.testing.assert_allclose(_times(events), [fleet.time], atol=1e-9)
    specs = fleet.specs
    box_center = np.array([(-s.com_offset, 0.0, s.body_height / 2 - s.com_height) for s in specs])

    bodies = _table(chunks, "/world/fleet/bodies")
    assert bodies.column("step").to_pylist() == steps
    np.testing.assert_allclose(_times(bodies), [s.time for s in states], atol=1e-9)
    for frame, s in zip(_column(bodies, "centers"), states):
        np.testing.assert_allclose(frame, s.position + _rotate(s.orientation, box_center), atol=1e-5)
    for frame, s in zip(_column(bodies, "quaternions"), states):
        np.testing.assert_allclose(frame, s.orientation, atol=1e-7)
    np.testing.assert_allclose(_static(chunks, "/world/fleet/bodies", "half_sizes"),
                               [(s.body_length / 2, s.body_width / 2, s.body_height / 2) for s in specs], rtol=1e-6)
    wheels = _table(chunks, "/world/fleet/wheels")
    for frame, s in zip(_column(wheels, "positions"), states):
        np.testing.assert_allclose(frame, s.wheel_center.reshape(-1, 3), atol=1e-6)

    # The car on full throttle moved; the braked one did not: the frames differ where they should.
    assert states[-1].position[0, 0] - states[0].position[0, 0] > 0.5
    assert abs(states[-1].position[2, 0] - states[0].position[2, 0]) < 0.01

    for j, i in enumerate((0, 2)):
        base = f"/telemetry/car_{i}"
        series = {name: _table(chunks, f"{base}/{name}") for name in telemetry.SERIES}
        for name, table in series.items():
            assert table.column("step").to_pylist() == steps, name  # one row per logged frame
        np.testing.assert_allclose([v[0] for v in _column(series["speed"], "scalars")],
                                   [np.linalg.norm(s.velocity[i]) for s in states], rtol=1e-6)
        np.testing.assert_allclose(_column(series["inputs"], "scalars"), [c[i] for c in controls], atol=1e-7)
        np.testing.assert_allclose(_column(series["compression"], "scalars"),
                                   [s.wheel_compression[i] for s in states], atol=1e-7)
        np.testing.assert_allclose(_column(series["suspension_force"], "scalars"),
                                   [np.linalg.norm(s.suspension_force[i], axis=1) for s in states], rtol=1e-6)
        np.testing.assert_allclose(_column(series["lateral_force"], "scalars"),
                                   [np.linalg.norm(s.lateral_force[i], axis=1) for s in states], rtol=1e-6, atol=1e-6)
        assert _column(series["surface"], "scalars") == [list(s.wheel_surface[i].astype(float)) for s in states]
        assert all(v == [float(bs.Surface.GRAVEL)] * 4 for v in _column(series["surface"], "scalars"))

        transform = _table(chunks, f"/world/tracked/car_{i}")
        np.testing.assert_allclose([v[0] for v in _column(transform, "translation")],
                                   [s.position[i] for s in states], atol=1e-6)
        np.testing.assert_allclose([v[0] for v in _column(transform, "quaternion")],
                                   [s.orientation[i] for s in states], atol=1e-7)
        assert ("/world/tracked/car_%d/box" % i, True) in chunks
        for kind, field in (("suspension", "suspension_force"), ("lateral", "lateral_force"),
                            ("throttle", "throttle_force")):
            arrows = _table(chunks, f"/world/forces/car_{i}/{kind}")
            assert arrows.column("step").to_pylist() == steps
            for frame, s in zip(_column(arrows, "vectors"), states):
                np.testing.assert_allclose(frame, getattr(s, field)[i] * FORCE_SCALE, atol=1e-6)
            for frame, s in zip(_column(arrows, "origins"), states):
                np.testing.assert_allclose(frame, s.wheel_center[i], atol=1e-6)
    # The rally car's suspension carries its weight (≈ m·g in all); the throttle arrow points forward.
    total = sum(np.linalg.norm(states[-1].suspension_force[0], axis=1))
    assert total == pytest.approx(specs[0].mass * 9.81, rel=0.2)
    throttle = _column(_table(chunks, "/world/forces/car_0/throttle"), "vectors")[-1]
    assert sum(v[0] for v in throttle) > 0.1
    assert ("/telemetry/car_1/speed", False) not in chunks  # only tracked cars get plots
    assert ("/world/tracked/car_1", False) not in chunks


def test_static_scene_fleet_series_events_blueprint_and_verify(tmp_path):
    fleet = _fleet(presets=("rally", "rally", "family"))
    fleet.set_controls(throttle=1.0)
    path = tmp_path / "run.rrd"
    rec = Recording(path, fleet, track=[1], class_names=["fast", "fast", "slow"])
    rec.event("start of the run")  # before the first frame: at the fleet's time (0)
    given = {"mean_speed": [], "finished": []}
    for k in range(6):
        fleet.step(10)
        mean = float(np.linalg.norm(fleet.state().velocity, axis=1).mean())
        given["mean_speed"].append(mean)
        given["finished"].append(float(k // 2))
        rec.log(fleet, fleet_series={"mean_speed": mean, "finished": k // 2})
        if k == 3:
            rec.event("rolled over", car=2, level="warn")
    fleet.step(5)
    rec.event("between frames")  # at the fleet's time, not the last frame's
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(RuntimeError):
        rec.log(fleet)
    with pytest.raises(RuntimeError):
        rec.event("late")

    chunks = _chunks(path)
    assert _static(chunks, "/world", "xyz") == [[3, 5, 1]]  # rerun's code for right-handed Z up (FLU)
    assert len(_static(chunks, "/world/terrain", "vertex_positions")) == fleet.terrain.shape[0] * fleet.terrain.shape[1]
    context = _static(chunks, "/world", "context")
    labels = {d["class_id"]: d["class_description"]["info"]["label"] for d in context[0]}
    assert labels == {0: "fast", 1: "slow"}
    assert _static(chunks, "/world/fleet/bodies", "class_ids") == [0, 0, 1]
    assert len(_static(chunks, "/world/fleet/wheels", "radii")) == 12

    for name, values in given.items():
        table = _table(chunks, f"/fleet/{name}")
        np.testing.assert_allclose([v[0] for v in _column(table, "scalars")], values, rtol=1e-12)
        np.testing.assert_allclose(_times(table), 0.05 * np.arange(1, 7), atol=1e-9)
    assert given["mean_speed"][-1] > given["mean_speed"][0] > 0  # the fleet accelerates

    events = _table(chunks, "/events")
    texts = [t[0] for t in _column(events, "text")]
    assert texts == ["start of the run", "car 2 (slow): rolled over", "between frames"]
    assert [v[0] for v in _column(events, "level")] == ["INFO", "WARN", "INFO"]
    np.testing.assert_allclose(_times(events), [0.0, 0.2, 0.325], atol=1e-9)
    assert events.column("step").to_pylist() == [0, 40, 65]

    blueprints = rc.RrdReader(path).blueprints()
    assert len(blueprints) == 1
    views = {}
    for chunk in rc.RrdReader(path).store(store=blueprints[0]).stream():
        b = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in b.schema.names:
            kind = b.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
            views[b.column("ViewBlueprint:space_origin").to_pylist()[0][0]] = kind
    assert views["world"] == "3D" and views["events"] == "TextLog"
    assert views["fleet/mean_speed"] == views["fleet/finished"] == "TimeSeries"
    for name in telemetry.SERIES:
        assert views[f"telemetry/car_1/{name}"] == "TimeSeries"
    assert not any(o.startswith("telemetry/car_0") for o in views)

    done = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True,
                          env={"RERUN_ANALYTICS": "false", "PATH": ""})
    assert done.returncode == 0, done.stderr


def test_contacts_are_events_a_fleet_series_and_the_tracked_cars_contact_force(tmp_path):
    # Two cars head on at 10 m/s each, 1 m of gap between their bumpers: they meet within ~0.1 s.
    terrain = bs.Terrain.flat((300.0, 60.0), cell=1.0)
    fleet = bs.Fleet(terrain, [bs.CarSpec.preset("family")] * 2)
    fleet.place([100.0, 105.5], 30.0, [0.0, np.pi], speed=10.0)
    path = tmp_path / "contact.rrd"
    states, begun = [], []
    with Recording(path, fleet, track=[0, 1]) as rec:
        for _ in range(30):
            fleet.step(1)  # a frame a step: the contact lasts a few steps
            events = fleet.contact_events
            rec.contact_events(fleet.dt, *events)
            begun += list(zip(*(a.tolist() for a in events)))
            rec.log(fleet, fleet_series={"mean_speed": 0.0})
            states.append(fleet.state())
    assert len(begun) == 1  # one contact, the pair once
    car, other, step, speed = begun[0]
    assert (car, other) == (0, 1) and 10 < step < 30 and speed == pytest.approx(20.0, abs=1.0)
    chunks = _chunks(path)

    events = _table(chunks, "/events")
    assert [t[0] for t in _column(events, "text")] == [f"car 0 hit car 1 at {speed:.1f} m/s"]
    assert [v[0] for v in _column(events, "level")] == ["INFO"]
    assert events.column("step").to_pylist() == [step]
    np.testing.assert_allclose(_times(events), [step * fleet.dt], atol=1e-9)

    touching = np.array([np.count_nonzero(s.car_contacts > 0) for s in states], float)
    assert touching.max() == 2 and touching[0] == touching[-1] == 0
    in_contact = _table(chunks, "/fleet/in_contact")
    assert in_contact.column("step").to_pylist() == list(range(1, 31))
    np.testing.assert_allclose([v[0] for v in _column(in_contact, "scalars")], touching)

    for i in (0, 1):
        force = np.array([v[0] for v in _column(_table(chunks, f"/telemetry/car_{i}/contact_force"), "scalars")])
        expected = [np.linalg.norm(s.car_contact_force[i]) for s in states]
        np.testing.assert_allclose(force, expected, rtol=1e-6)
        assert force[:step - 1].max() == 0.0  # nothing before they met
        assert force[step - 1] > 1e4  # [N]: stopping a car from 10 m/s within a few steps
    origins = set(_blueprint_values(path, "ViewBlueprint:space_origin"))
    assert {"fleet/in_contact", "fleet/mean_speed", "telemetry/car_0/contact_force",
            "telemetry/car_1/contact_force"} <= origins


def test_contact_events_given_directly_name_the_runs_cars_and_check_their_arguments(tmp_path):
    fleet = _fleet()
    path = tmp_path / "events.rrd"
    with Recording(path, fleet, track=()) as rec:
        rec.contact_events(0.005, [], [], [], [])  # none begun: nothing logged
        rec.contact_events(0.005, np.array([0, 1]), np.array([2, 2]), np.array([40, 1661]),
                           np.array([8.26, 0.04], np.float32))
        rec.log(fleet)
        with pytest.raises(ValueError, match="dt"):
            rec.contact_events(0.0, [0], [1], [1], [1.0])
        with pytest.raises(ValueError, match="length"):
            rec.contact_events(0.005, [0, 1], [1], [1], [1.0])
        with pytest.raises(ValueError, match="car indices"):
            rec.contact_events(0.005, [0], [3], [1], [1.0])
    with pytest.raises(RuntimeError):
        rec.contact_events(0.005, [0], [1], [1], [1.0])
    events = _table(_chunks(path), "/events")
    assert [t[0] for t in _column(events, "text")] == ["car 0 hit car 2 at 8.3 m/s", "car 1 hit car 2 at 0.0 m/s"]
    assert events.column("step").to_pylist() == [40, 1661]
    np.testing.assert_allclose(_times(events), [0.2, 8.305], atol=1e-9)
    in_contact = _table(_chunks(path), "/fleet/in_contact")  # the recording's own series, without being asked
    assert [v[0] for v in _column(in_contact, "scalars")] == [0.0]


def _stage(terrain, points, width, closed):
    points = np.asarray(points, float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    return types.SimpleNamespace(name="test stage", terrain=terrain,
                                 route=types.SimpleNamespace(points=points, width=width, closed=closed, s=s))


def test_stage_route_strips_markers_and_lift(tmp_path):
    # A slope (z = 0.1·x) so that lines drawn at a constant height would leave the ground.
    nx, ny = 41, 21
    heights = 0.1 * 2.0 * np.arange(nx)[:, None] * np.ones((1, ny))
    terrain = bs.Terrain.from_heights(heights, cell=2.0)
    fleet = _fleet(terrain, presets=("rally",))
    path = tmp_path / "stage.rrd"
    with Recording(path, fleet, stage=_stage(terrain, [[5, 20], [75, 20]], 8.0, False)) as rec:
        rec.log(fleet)
    chunks = _chunks(path)
    center = np.array(_static(chunks, "/world/stage/centerline", "strips")[0])
    assert len(center) >= 70 / 2  # resampled to the terrain cell, so that it follows the ground
    np.testing.assert_allclose(center[:, 2], terrain.height(center[:, 0], center[:, 1]) + ROUTE_LIFT, atol=1e-5)
    np.testing.assert_allclose(center[[0, -1], :2], [[5, 20], [75, 20]], atol=1e-5)
    left, right = (np.array(s) for s in _static(chunks, "/world/stage/edges", "strips"))
    np.testing.assert_allclose(left[:, 1], 24.0, atol=1e-5)  # width/2 to the left of +x is +y
    np.testing.assert_allclose(right[:, 1], 16.0, atol=1e-5)
    np.testing.assert_allclose(left[:, 2], terrain.height(left[:, 0], left[:, 1]) + ROUTE_LIFT, atol=1e-5)
    assert _static(chunks, "/world/stage/markers", "labels") == ["start", "finish"]
    markers = np.array(_static(chunks, "/world/stage/markers", "positions"))
    np.testing.assert_allclose(markers[:, :2], [[5, 20], [75, 20]], atol=1e-5)
    assert len(_static(chunks, "/world/stage/marker_lines", "strips")) == 2

    # A stage that places its start and finish lines (as bitshox_ti.world.stage.Stage does): markers there.
    stage = _stage(terrain, [[5, 20], [75, 20]], 8.0, False)
    stage.start_s = lambda n: 10.0 + n  # the field's size moves the start line
    stage.finish_s = 60.0
    path = tmp_path / "lines.rrd"
    with Recording(path, fleet, stage=stage) as rec:
        rec.log(fleet)
    chunks = _chunks(path)
    markers = np.array(_static(chunks, "/world/stage/markers", "positions"))
    np.testing.assert_allclose(markers[:, :2], [[16, 20], [65, 20]], atol=1e-5)
    lines = [np.array(s) for s in _static(chunks, "/world/stage/marker_lines", "strips")]
    for line, x in zip(lines, (16, 65)):
        np.testing.assert_allclose(line[:, 0], x, atol=1e-5)  # across the road, its full width
        np.testing.assert_allclose([line[:, 1].max(), line[:, 1].min()], [24, 16], atol=1e-5)

    # A closed route: drawn closed, one start/finish marker and line.
    square = [[10, 10], [50, 10], [50, 30], [10, 30]]
    path = tmp_path / "loop.rrd"
    with Recording(path, fleet, stage=_stage(terrain, square, 4.0, True), track=()) as rec:
        rec.log(fleet)
    chunks = _chunks(path)
    center = np.array(_static(chunks, "/world/stage/centerline", "strips")[0])
    np.testing.assert_allclose(center[0], center[-1], atol=1e-6)
    length = np.linalg.norm(np.diff(center[:, :2], axis=0), axis=1).sum()
    assert length == pytest.approx(120.0, rel=1e-6)
    assert _static(chunks, "/world/stage/markers", "labels") == ["start/finish"]
    assert len(_static(chunks, "/world/stage/marker_lines", "strips")) == 1
    assert not any(e.startswith("/telemetry") for e, _ in chunks)


def test_large_terrain_mesh_is_decimated_and_still_covers_the_grid():
    rng = np.random.default_rng(1)
    terrain = bs.Terrain.from_heights(rng.uniform(0, 3, (601, 701)), cell=0.5, origin=(-10.0, 5.0))
    mesh = terrain_mesh(terrain)
    vertices = mesh.vertex_positions.as_arrow_array().to_numpy(zero_copy_only=False)
    vertices = np.array(vertices.tolist()) if vertices.dtype == object else vertices.reshape(-1, 3)
    assert telemetry.MAX_MESH_VERTICES / 4 < len(vertices) <= telemetry.MAX_MESH_VERTICES < 601 * 701
    (x0, x1), (y0, y1) = terrain.extent
    assert vertices[:, 0].min() == x0 and vertices[:, 0].max() == x1
    assert vertices[:, 1].min() == y0 and vertices[:, 1].max() == y1
    np.testing.assert_allclose(vertices[:, 2], terrain.height(vertices[:, 0], vertices[:, 1]), atol=1e-5)
    triangles = np.array(mesh.triangle_indices.as_arrow_array().to_pylist())
    assert triangles.max() == len(vertices) - 1
    small = bs.Terrain.flat(size=(20.0, 10.0), cell=1.0)
    assert len(terrain_mesh(small).vertex_positions.as_arrow_array()) == 21 * 11  # exact below the limit


def test_bad_arguments_are_errors(tmp_path):
    fleet = _fleet()
    with pytest.raises(ValueError, match="track"):
        Recording(tmp_path / "a.rrd", fleet, track=[3])
    with pytest.raises(ValueError, match="class_names"):
        Recording(tmp_path / "b.rrd", fleet, class_names=["rally"])
    with Recording(tmp_path / "c.rrd", fleet) as rec:
        with pytest.raises(ValueError, match="controls"):
            rec.log(fleet, controls=np.zeros((2, 3)))
        with pytest.raises(ValueError, match="fleet_series"):
            rec.log(fleet, fleet_series={"mean speed": 1.0})
        with pytest.raises(ValueError, match="level"):
            rec.event("x", level="LOUD")
        with pytest.raises(ValueError, match="car"):
            rec.event("x", car=3)


def test_tracked_wheels_have_transforms_in_the_car_frame(tmp_path):
    """Each tracked wheel: one Transform3D row per frame, translation = the wheel centre in the
    car frame, rotation = steer about Z then spin about Y."""
    from bitshox_ti.base import quat

    terrain = bs.Terrain.flat(size=(60.0, 40.0), cell=2.0)
    fleet = bs.Fleet(terrain, bs.CarSpec.preset("sports"))
    fleet.place(15.0, 20.0, 0.3, speed=3.0)
    fleet.set_controls(steer=0.5)
    path = tmp_path / "w.rrd"
    expected = []
    with Recording(path, fleet, track=[0]) as rec:
        for _ in range(3):
            fleet.step(10)
            rec.log(fleet)
            s = fleet.state()
            local = quat.rotate(quat.conjugate(s.orientation[0]), s.wheel_center[0] - s.position[0])
            q = quat.multiply(quat.about_axis(2, s.wheel_steer[0]), quat.about_axis(1, s.wheel_spin[0]))
            expected.append((local, q))
    chunks = _chunks(path)
    assert ("/world/tracked/car_0/wheel_fl/tire", True) in chunks
    for k, wheel in enumerate(("fl", "fr", "rl", "rr")):
        table = _table(chunks, f"/world/tracked/car_0/wheel_{wheel}")
        translation = _column(table, "translation")
        quaternion = _column(table, "quaternion")
        assert len(translation) == 3
        for frame, (local, q) in enumerate(expected):
            np.testing.assert_allclose(translation[frame][0], local[k], atol=1e-4)
            np.testing.assert_allclose(quaternion[frame][0], q[k], atol=1e-5)


def _blueprint_values(path, component):
    """Every value of one component (e.g. 'ViewBlueprint:class_identifier') in a file's blueprint."""
    reader = rc.RrdReader(path)
    out = []
    for chunk in reader.stream(store=reader.blueprints()[0]):
        b = chunk.to_record_batch()
        if component in b.schema.names:
            out += [v for row in b.column(component).to_pylist() for v in (row or [])]
    return out


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # read while still being written
def test_live_sinks_get_the_file_stream_frames_go_out_at_once_and_extras_log_at_the_frame(tmp_path):
    import rerun as rr
    import rerun.blueprint as rrb

    fleet = _fleet()
    path, mirror = tmp_path / "a.rrd", tmp_path / "b.rrd"
    rec = Recording(path, fleet, track=[0], live=rr.FileSink(str(mirror)), flush_every=1,
                    blueprint=rrb.Blueprint(rrb.TextLogView(origin="events", name="only events")))
    for _ in range(3):
        fleet.step(10)
        rec.log(fleet)
    rec.log_entity("world/extra", rr.Points3D([[1.0, 2.0, 3.0]]))
    rec.stream.flush()
    # flush_every=1: every frame is written already, before close (the file under its part name
    # until then: it appears at its own name complete or not at all)
    assert not path.exists()
    for p in (part_path(path), mirror):
        rows = sum(c.num_rows for c in rc.RrdReader(p).stream() if c.entity_path == "/telemetry/car_0/speed"
                   and not c.is_static)
        assert rows == 3
    rec.close()
    assert path.exists() and not part_path(path).exists()
    a, b = _chunks(path), _chunks(mirror)
    assert set(a) == set(b)  # the live sink saw what the file holds, the scene logged before it included
    assert ("/world/terrain", True) in b
    extra = _table(a, "/world/extra")
    assert _times(extra).tolist() == [pytest.approx(fleet.time)] and extra.column("step").to_pylist() == [30]
    assert _blueprint_values(path, "ViewBlueprint:class_identifier") == ["TextLog"]  # the given layout
    # no file: live sinks only; neither: nothing to write to
    only = tmp_path / "only.rrd"
    with Recording(None, fleet, live=[rr.FileSink(str(only))]) as rec:
        rec.log(fleet)
    assert ("/world/fleet/bodies", False) in _chunks(only)
    with pytest.raises(ValueError, match="path=None needs live sinks"):
        Recording(None, fleet)
    with pytest.raises(ValueError, match="flush_every=0"):
        Recording(path, fleet, flush_every=0)


def test_tracked_sim_cars_record_engine_gear_clutch_handbrake_and_each_tires_slip_and_forces(tmp_path, monkeypatch):
    monkeypatch.setattr(telemetry, "FLUSH_EVERY", 4)  # 12 frames: three batches
    terrain = bs.Terrain.flat(size=(300.0, 40.0), cell=2.0, surface="tarmac")
    sim = sim_spec()
    fleet = bs.Fleet(terrain, [bs.CarSpec.preset("rally"), sim, bs.CarSpec.preset("family"), sim])
    fleet.place(20.0, [5.0, 15.0, 25.0, 35.0], 0.0)
    # Cars 1 and 3 are sim rows 0 and 1; car 3 holds second gear with a quarter of handbrake.
    fleet.set_controls(throttle=1.0, handbrake=[0, 0, 0, 0.25], gear=[0, 0, 0, 2])
    path = tmp_path / "sim.rrd"
    states = []
    with Recording(path, fleet, track=[0, 1, 3]) as rec:
        for _ in range(12):
            fleet.step(50)  # 0.25 s
            rec.log(fleet)
            states.append(fleet.state())
    chunks = _chunks(path)
    series = {i: {name: np.array(_column(_table(chunks, f"/telemetry/car_{i}/{name}"), "scalars"), float)
                  for name in telemetry.SIM_SERIES} for i in (1, 3)}
    for i, by_name in series.items():  # each series is the state's field, frame by frame
        np.testing.assert_allclose(by_name["engine_rpm"][:, 0], [s.engine_rpm[i] for s in states], rtol=1e-6)
        np.testing.assert_allclose(by_name["clutch"][:, 0], [s.clutch[i] for s in states], atol=1e-7)
        np.testing.assert_array_equal(by_name["gear"][:, 0], [s.gear[i] for s in states])
        for name in ("slip_ratio", "slip_angle", "tire_force_long", "tire_force_lat"):
            np.testing.assert_allclose(by_name[name], [getattr(s, name)[i] for s in states], rtol=1e-6, atol=1e-6)
    car1, car3 = series[1], series[3]
    # Sane values: on full throttle in a straight line the engine runs between idle and the limiter,
    # car 1 (automatic) pulls away in first gear and shifts up, the tires drive (κ > 0, F_x > 0) with
    # no slip angle or side force; car 3 holds second gear, as requested, and has its handbrake on.
    assert np.all((car1["engine_rpm"] > 0.9 * sim.idle_rpm) & (car1["engine_rpm"] < 1.02 * sim.redline_rpm))
    engaged = car1["gear"][:, 0]
    assert engaged[0] == 1 and engaged.max() >= 2 and np.all(car1["gear"][:, 1] == 0)
    assert np.all((engaged >= 1) | (car1["clutch"][:, 0] == 0))  # neutral only while a shift has the clutch open
    driving = car1["clutch"][:, 0] == 1
    assert driving.sum() >= 6
    assert np.all((car1["slip_ratio"][driving] > 0) & (car1["slip_ratio"][driving] < 0.3))
    assert np.all(car1["tire_force_long"][driving] > 500.0)  # four-wheel drive: every tire pushes
    assert np.all(np.abs(car1["slip_angle"]) < 0.01) and np.all(np.abs(car1["tire_force_lat"]) < 100.0)
    assert np.all(car1["handbrake"][:, 0] == 0)
    assert np.all(car3["gear"][:, 1] == 2) and set(car3["gear"][:, 0]) <= {0, 1, 2} and car3["gear"][-1, 0] == 2
    assert np.all(car3["handbrake"][:, 0] == 0.25)
    # A classic car gets none of them; sim cars' plots are in the blueprint.
    assert not any(e.startswith("/telemetry/car_0/") and e.rsplit("/", 1)[1] in telemetry.SIM_SERIES
                   for e, _ in chunks)
    assert {e for e, static in chunks if e.startswith("/telemetry/car_0/")} == {
        f"/telemetry/car_0/{name}" for name in telemetry.SERIES}
    origins = set(_blueprint_values(path, "ViewBlueprint:space_origin"))
    assert {f"telemetry/car_{i}/{name}" for i in (1, 3) for name in ("engine_rpm", "gear", "slip_ratio")} <= origins
    assert "telemetry/car_0/engine_rpm" not in origins


def test_a_large_fleet_is_recorded_as_points_at_a_lower_rate(tmp_path, monkeypatch):
    """Beyond POINTS_ABOVE cars (here lowered to 2) the fleet is ``world/fleet/points``: the box
    centres the boxes would have, at most POINTS_HZ frames per simulated second; no boxes, no
    wheels; the tracked car keeps every frame."""
    monkeypatch.setattr(telemetry, "POINTS_ABOVE", 2)
    fleet = _fleet()
    path = tmp_path / "points.rrd"
    frames = 0
    with Recording(path, fleet, track=[0]) as rec:
        for _ in range(30):  # 30 frames 0.05 s apart: 1.5 s simulated
            fleet.set_controls(throttle=0.4)
            fleet.step(10)
            rec.log(fleet)
            frames += 1
    chunks = _chunks(path)
    assert ("/world/fleet/bodies", False) not in chunks and ("/world/fleet/wheels", False) not in chunks
    points = _table(chunks, "/world/fleet/points")
    times = _times(points)
    assert len(times) == 3 and np.allclose(np.diff(times), 1.0 / telemetry.POINTS_HZ)  # 0.05, 0.55, 1.05 s
    last = np.array(_column(points, "positions")[-1])
    assert last.shape == (3, 3) and np.allclose(last[:, 2], fleet.view.position[:, 2], atol=1.0)
    assert len(_static(chunks, "/world/fleet/points", "radii")) == 3
    assert len(_times(_table(chunks, "/world/tracked/car_0"))) == frames
