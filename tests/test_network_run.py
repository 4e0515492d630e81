"""The traffic driver on road networks (runs/junctions.py, runs/lanes.py): whole runs on the test
stages crossroads (lights) and t_junction (a yield road), checked from their trajectories: no car
enters on red, the yield road waits for a gap, left turners take the left lane, nobody collides."""

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import bitshox_ti as bs
from bitshox_ti.runs.junctions import GAP_ACCEPT
from bitshox_ti.runs.run import run
from bitshox_ti.runs.traffic import TrafficDriver

STAGES = Path(__file__).parent / "stages"
CARS, SECONDS = 70, 80.0


def drive(name, tmp_path_factory):
    stage = bs.Stage.load(STAGES / f"{name}.toml")
    path = tmp_path_factory.mktemp(name) / "t.parquet"
    result = run(stage, [bs.CarSpec.preset("family")] * CARS, seconds=SECONDS, driver=TrafficDriver(),
                 trajectory=path, trajectory_hz=10.0, stop_when_finished=False)
    t = pq.read_table(path).to_pydict()
    cols = {k: np.array(v) for k, v in t.items() if k != "preset"}
    order = np.lexsort((cols["time"], cols["car"]))  # each car's samples in time order
    return stage, result, {k: v[order] for k, v in cols.items()}


@pytest.fixture(scope="module")
def crossroads(tmp_path_factory):
    return drive("crossroads", tmp_path_factory)


@pytest.fixture(scope="module")
def t_junction(tmp_path_factory):
    return drive("t_junction", tmp_path_factory)


def crossings(cols, along, line, sign):
    """(rows a, times) of each car's passing of a stop line: the coordinate ``along`` (x or y) of
    its centre going from before ``line`` to past it, in the direction ``sign`` (+1: increasing),
    between two consecutive samples; the time interpolated."""
    q = sign * cols[along]
    same = cols["car"][1:] == cols["car"][:-1]
    a = np.flatnonzero(same & (q[:-1] < sign * line) & (q[1:] >= sign * line))
    f = (sign * line - q[a]) / (q[a + 1] - q[a])
    return a, cols["time"][a] + f * (cols["time"][a + 1] - cols["time"][a])


def test_nobody_collides(crossroads, t_junction):
    for _, result, cols in (crossroads, t_junction):
        assert result["aggregates"]["collisions"] == 0 and not cols["in_contact"].any()
        assert result["aggregates"]["rolled"] == 0


def test_no_car_enters_the_crossing_on_red(crossroads):
    """Each approach's stop line lies half the crossing road's width + 3 m before the junction's
    point (200, 200): the avenue's (14 m wide, crossed by the 8 m street) at x = 193 eastbound and
    207 westbound, the street's at y = 190 northbound and 210 southbound. Every car's centre that
    passes one does so while its road has green (amber included: the last seconds of green)."""
    stage, _, cols = crossroads
    (cross,) = stage.network.junctions
    avenue, street = stage.network.road_index("avenue"), stage.network.road_index("street")
    passed = 0
    for along, line, sign, road in (("x", 193.0, 1, avenue), ("x", 207.0, -1, avenue),
                                    ("y", 190.0, 1, street), ("y", 210.0, -1, street)):
        side = ("y", 200.0, -1) if along == "x" else ("x", 200.0, 1)  # keep right: the approach's half
        rows, times = crossings(cols, along, line, sign)
        approaching = sign * (cols[side[0]][rows] - side[1]) * (1 if along == "y" else -1) > 0
        for t in times[approaching]:
            assert road in cross.phases[cross.phase(t)], f"a car passed the {along} = {line} line on red at t = {t:.2f} s"
        passed += approaching.sum()
    assert passed > 20  # the lights let traffic through (the test sees crossings)


def test_a_car_waits_at_red(crossroads):
    """Cars stand still before the street's northbound stop line while the street has red."""
    stage, _, cols = crossroads
    (cross,) = stage.network.junctions
    street = stage.network.road_index("street")
    near = (np.abs(cols["x"] - 202.0) < 1.0) & (cols["y"] > 170.0) & (cols["y"] < 190.0)
    red = np.array([street not in cross.phases[cross.phase(t)] for t in cols["time"]])
    assert (near & red & (cols["speed"] < 0.2)).sum() > 50  # > 5 car-seconds at 10 Hz


def test_left_turners_take_the_left_lane(crossroads):
    """Route east_north turns left from the avenue: over the 10 m before its turn begins (its path
    leaves the avenue at the last waypoint before the stop line, x ≈ 190) its cars drive in lane 0,
    the leftmost of the two eastbound lanes (or stand, waiting to change into it); straight-on cars
    there use both lanes."""
    stage, _, cols = crossroads
    names = [r.name for r in stage.network.routes]
    last = (cols["x"] > 178.0) & (cols["x"] < 188.0) & (cols["y"] < 200.0) & (cols["y"] > 193.0)
    turning = last & (cols["route"] == names.index("east_north"))
    assert turning.sum() > 10
    assert ((cols["lane"][turning] == 0) | (cols["speed"][turning] < 0.5)).all()
    assert (cols["lane"][turning] == 0).mean() > 0.8
    assert set(cols["lane"][last & (cols["route"] == names.index("east"))]) == {0, 1}


def test_the_yield_road_waits_for_a_gap(t_junction):
    """The street ends at the avenue (priority): a street car passes its stop line (y = 190) only
    when no avenue car is about to reach the junction: each avenue car's time to x = 200 (its
    distance over its speed) is over half the accepted gap then, or it has passed. Some street cars
    do wait for a gap (stand at the line)."""
    stage, _, cols = t_junction
    rows, times = crossings(cols, "y", 190.0, 1)
    street_cars = rows[np.abs(cols["x"][rows] - 202.0) < 1.5]
    assert len(street_cars) >= 3
    main = np.abs(cols["y"] - 200.0) < 7.0
    for t in times[np.isin(rows, street_cars)]:
        at = main & (np.abs(cols["time"] - t) < 0.051)
        heading = np.sign(np.cos(cols["yaw"][at]))
        to_go = (200.0 - cols["x"][at]) * heading
        eta = to_go / np.maximum(cols["speed"][at], 1.0)
        assert ((eta > 0.5 * GAP_ACCEPT) | (to_go < -5.0)).all(), f"t = {t:.2f} s: a street car cut in"
    waited = (np.abs(cols["x"] - 202.0) < 1.0) & (cols["y"] > 175.0) & (cols["y"] < 190.0) & (cols["speed"] < 0.2)
    assert waited.any()


def test_a_network_field_that_does_not_fit_is_refused():
    stage = bs.Stage.load(STAGES / "crossroads.toml")
    with pytest.raises(ValueError, match=r"stage crossroads: 5000 cars do not fit: its [\d.]+ lane-km that routes "
                                         r"drive hold at most \d+"):
        stage.lane_spacing(5000)
    with pytest.raises(ValueError, match="start='grid': stage crossroads is a road network"):
        stage.with_start("grid")
    dense = stage.with_start("spread", density=100.0)
    with pytest.raises(ValueError, match=r"do not fit at density=100 cars/km/lane"):
        dense.lane_spacing(1000)
    route, s = dense.start_plan(50, seed=1)
    assert len(route) == 50 and set(route) <= set(range(len(stage.network.routes)))


def test_the_lights_table_is_each_junctions_phase():
    """world/lights.py (every light at once, as arrays) against Junction.phase and green: the first
    ALL_RED seconds of every phase red for every road, the last amber ones yellow for its green roads."""
    from bitshox_ti.world.lights import ALL_RED, GREEN, RED, YELLOW, Lights

    stage = bs.Stage.load(STAGES / "crossroads.toml")
    lights = Lights(stage.network)
    (cross,) = stage.network.junctions
    starts = np.r_[0.0, np.cumsum(cross.durations)]
    amber = lights.amber[0]
    assert amber == pytest.approx(max(3.0, 13.9 / 7.0))
    seen = set()
    for t in np.random.default_rng(3).uniform(-50.0, 500.0, 400):
        state = lights.state(t)[0]
        into = (t - cross.offset) % cross.cycle - starts[cross.phase(t)]
        left = cross.durations[cross.phase(t)] - into
        for k, road in enumerate(cross.roads):
            green = cross.green(road, t) and into >= ALL_RED
            want = (YELLOW if left < amber else GREEN) if green else RED
            assert state[k] == want
            seen.add(want)
    assert seen == {GREEN, YELLOW, RED}


def test_a_network_recording_has_its_roads_and_lights(tmp_path):
    """The recording of a network run: every road's strip and the junctions (static), and the
    crossroads' lights logged each time they change, in the colours of their states then."""
    import rerun.chunk as rc

    from bitshox_ti.outputs.network_scene import LIGHT_COLORS
    from bitshox_ti.world.lights import Lights

    stage = bs.Stage.load(STAGES / "crossroads.toml")
    path = tmp_path / "r.rrd"
    run(stage, [bs.CarSpec.preset("family")] * 6, seconds=45.0, driver=TrafficDriver(), record=path, record_hz=10.0,
        stop_when_finished=False)
    chunks = {}
    for chunk in rc.RrdReader(path).store().stream():
        chunks.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    roads = chunks["/world/stage/roads"][0]
    assert roads.column("LineStrips3D:labels").to_pylist()[0] == ["avenue", "street"]
    assert "/world/stage/junctions" in chunks
    times, colors = [], []
    for b in chunks["/world/lights/cross"]:
        times += [t.total_seconds() for t in b.column("sim_time").to_pylist()]
        colors += b.column("Points3D:colors").to_pylist()
    lights = Lights(stage.network)
    changes = [t for t in np.arange(0.0, 45.0, 0.1).round(1) if t == 0 or (lights.state(t) != lights.state(t - 0.1)).any()]
    assert len(times) == len(changes) and np.allclose(sorted(times), changes, atol=0.11)
    for t, c in zip(times, colors):
        state = lights.state(t)[0]
        want = [int.from_bytes(bytes([*LIGHT_COLORS[s], 255]), "big") for s in np.repeat(state, 2)]  # RGBA
        assert list(c) == want


def test_routes_given_from_python_put_each_car_on_its_own_route(tmp_path):
    """run(routes=...): each car drives the route it is given (by name or index), starting on a
    slot of that route (on its path, in a lane), no two cars on one slot; bad routes are refused
    with the route named, before anything is written."""
    stage = bs.Stage.load(STAGES / "t_junction.toml")
    names = [r.name for r in stage.network.routes]
    wanted = [names[k % 3] if k % 2 else k % 4 for k in range(24)]  # names and indices mixed
    index = np.array([names.index(r) if isinstance(r, str) else r for r in wanted])
    path = tmp_path / "t.parquet"
    run(stage, [bs.CarSpec.preset("family")] * len(wanted), seconds=0.5, driver=TrafficDriver(), routes=wanted,
        trajectory=path, trajectory_hz=10.0, stop_when_finished=False)
    t = pq.read_table(path).to_pydict()
    first = np.array(t["time"]) == min(t["time"])
    car, route = np.array(t["car"])[first], np.array(t["route"])[first]
    np.testing.assert_array_equal(route[np.argsort(car)], index)
    assert (np.abs(np.array(t["lateral"])[first]) < stage.paths.width[route] / 2).all()
    x, y = np.array(t["x"])[first], np.array(t["y"])[first]
    apart = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :]) + 1e9 * np.eye(len(x))
    assert apart.min() > 3.0  # not on one slot: in neighbouring lanes at least (3.5 m apart, staggered)
    assert not np.array(t["in_contact"]).any()
    out = tmp_path / "never.json"
    for routes, match in (([0, "nowhere"], r"routes\[1\]='nowhere': stage t_junction has no such route"),
                          ([0, 9], r"routes\[1\]=9"), ([0, 1, 2], "3 given for a field of 2 cars")):
        with pytest.raises(ValueError, match=match):
            run(stage, [bs.CarSpec.preset("family")] * 2, seconds=0.5, driver=TrafficDriver(), routes=routes,
                summary=out)
        assert not out.exists()
    with pytest.raises(ValueError, match="routes: 40 cars drive route .east., whose lanes have"):
        run(stage, [bs.CarSpec.preset("family")] * 40, seconds=0.5, driver=TrafficDriver(), routes=["east"] * 40,
            density=40.0)
    with pytest.raises(ValueError, match="routes: stage ring_road is one road"):
        run(bs.Stage.load("ring_road"), [bs.CarSpec.preset("family")] * 2, seconds=0.5, driver=TrafficDriver(),
            routes=[0, 0])


def test_nobody_drives_into_a_car_in_the_junction():
    """The junction rules: a car of the street still in the crossing (past its stop line) when the
    avenue's light is green holds the avenue's cars at their stop line; with the crossing clear,
    or with an avenue car in it (the same road, either way), they go."""
    from bitshox_ti.runs.junctions import JunctionRules
    from bitshox_ti.world.lights import GREEN

    stage = bs.Stage.load(STAGES / "crossroads.toml")
    rules = JunctionRules(stage.network, stage.carriageways)
    names = [r.name for r in stage.network.roads]
    avenue, street = 2 * names.index("avenue") + 1, 2 * names.index("street") + 1
    e_avenue = np.flatnonzero(rules.key == avenue)[0]
    e_street = np.flatnonzero(rules.key == street)[0]
    green = next(t for t in np.arange(0.0, 40.0, 0.5)
                 if rules.lights.state(t)[rules.junction[e_avenue], rules.slot[e_avenue]] == GREEN)

    def avenue_car_stops(other_key, other_pos):
        key = np.array([avenue, other_key])
        pos = np.array([rules.pos[e_avenue] - rules.reach[e_avenue] - 20.0, other_pos])
        present = np.ones(2, bool)
        gaps = rules.stop_gaps(green, key, pos, np.array([10.0, 1.0]), present, np.zeros(2, np.int64),
                               np.zeros(2, np.int64), np.ones(2, bool))
        return np.isfinite(gaps[0])

    in_crossing = rules.pos[e_street] - 0.5 * rules.reach[e_street]  # past the street's stop line
    assert avenue_car_stops(street, in_crossing)
    assert avenue_car_stops(street, rules.pos[e_street] + 0.5 * rules.reach[e_street])  # past the point
    assert not avenue_car_stops(street, rules.pos[e_street] - rules.reach[e_street] - 5.0)  # waiting at its line
    assert not avenue_car_stops(street, rules.pos[e_street] + rules.reach[e_street] + 5.0)  # through
    assert not avenue_car_stops(avenue ^ 1, rules.pos[rules.opposite[e_avenue]])  # oncoming, in the crossing


def test_a_closed_route_finds_its_leg_ends_on_every_lap():
    """On a closed route a car's progress counts laps (negative before the start line): the lane
    choice measures to its leg's end round the loop, so a car on its second lap, or one started
    before the line, wants the turn's lane (left turns round an anticlockwise block: lane 0) as on
    its first; the corner into the first leg, at the path's end, is the first leg's."""
    from bitshox_ti.runs.lanes import TURN_LANE_DISTANCE, LaneChoice
    from bitshox_ti.world.network import Network

    side = [[0, 0], [100, 0], [200, 0]], [[200, 0], [200, 100], [200, 200]], [[0, 200], [100, 200], [200, 200]], \
        [[0, 0], [0, 100], [0, 200]]
    roads = [{"name": name, "waypoints": pts, "road_width": 14.0, "lanes": 2}
             for name, pts in zip(("south", "east", "north", "west"), side)]
    corners = [{"name": f"c{k}", "at": at, "roads": pair} for k, (at, pair) in enumerate(
        [([200, 0], ["south", "east"]), ([200, 200], ["east", "north"]), ([0, 200], ["north", "west"]),
         ([0, 0], ["west", "south"])])]
    net = Network.from_tables(roads, corners, [{"name": "block", "roads": ["south", "east", "-north", "-west"],
                                                "closed": True}])
    choice = LaneChoice(net, None)
    route = net.routes[0]
    length = route.path.length
    ends = route.leg_end_s
    s = ends[1] - 0.5 * TURN_LANE_DISTANCE  # on leg 1, before its left turn
    for lap in (-1, 0, 1, 2):
        to_end = choice.to_leg_end(np.array([0]), np.array([1]), np.array([s + lap * length]))
        assert to_end[0] == pytest.approx(0.5 * TURN_LANE_DISTANCE)
        want, _ = choice.wanted(np.array([0]), np.array([1]), np.array([s + lap * length]), np.array([1]),
                                np.array([1]))
        assert want[0] == 0
    corner = choice.to_leg_end(np.array([0]), np.array([0]), np.array([length - 1.0]))
    assert corner[0] == pytest.approx(ends[0] + 1.0)
