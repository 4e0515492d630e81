"""Road networks (world/network.py): roads, lanes, junctions, lights and the paths of routes, and the
one-line errors for networks that do not hold together (issue #19 §7)."""

import numpy as np
import pytest

from bitshox_ti.world.network import MEET_TOLERANCE, TURN_TRIM, Network
from bitshox_ti.world.route import Route

# A crossroads: a two-way 14 m avenue west–east with 2 lanes each way and a limit, a two-way 8 m
# street south–north, lights at the crossing.
ROADS = [
    {"name": "avenue", "waypoints": [[50, 200], [200, 200], [350, 200]], "road_width": 14.0, "lanes": 2,
     "speed_limit": 13.9, "priority": 1},
    {"name": "street", "waypoints": [[200, 50], [200, 200], [200, 350]], "road_width": 8.0},
]
LIGHTS = {"name": "cross", "at": [200, 200], "roads": ["avenue", "street"], "control": "lights",
          "phases": [["avenue"], ["street"]], "durations": [30, 20], "offset": 5.0}
ROUTES = [{"name": "west_north", "roads": ["avenue", "street"]}, {"name": "south_west", "roads": ["street", "-avenue"]}]


def crossroads(roads=ROADS, junctions=(LIGHTS,), routes=ROUTES):
    return Network.from_tables(list(roads), list(junctions), list(routes))


def test_roads_lanes_and_junction_positions():
    net = crossroads()
    avenue, street = net.roads
    assert avenue.carriageway == 7.0 and avenue.lane_width == 3.5 and street.lane_width == 4.0
    assert avenue.offset(+1) == -3.5 and avenue.offset(-1) == 3.5  # keep right
    assert net.lane_km == pytest.approx(0.3 * 4 + 0.3 * 2)
    (cross,) = net.junctions
    assert cross.roads == (0, 1) and cross.s == pytest.approx((150.0, 150.0))


def test_light_phases_cycle_from_their_offset():
    (cross,) = crossroads().junctions
    assert cross.cycle == 50.0
    # offset 5 s: phase 0 (avenue green) over [5, 35), phase 1 over [35, 55), then again.
    assert [cross.phase(t) for t in (5.0, 34.9, 35.0, 54.9, 55.0, 4.9)] == [0, 0, 1, 1, 0, 1]
    assert cross.green(0, 10.0) and not cross.green(1, 10.0) and cross.green(1, 40.0)


def test_a_route_path_keeps_right_and_turns_before_the_junction():
    west_north, south_west = crossroads().routes
    assert west_north.legs == ((0, 1, 0.0, 150.0), (1, 1, 150.0, 300.0))
    assert south_west.legs == ((1, 1, 0.0, 150.0), (0, -1, 150.0, 0.0))
    path = west_north.path
    np.testing.assert_allclose(path.points[0], [50.0, 196.5])  # the avenue's eastbound carriageway
    np.testing.assert_allclose(path.points[-1], [202.0, 348.0], atol=1.0)  # the street's northbound one
    gaps = np.hypot(*np.diff(path.points, axis=0).T)
    assert gaps.max() < 2.5 and gaps.min() > 1.5  # one continuous path, ~2 m samples
    # The stop line: where the path leaves the avenue, half the street's width + TURN_TRIM before it.
    assert west_north.leg_end_s[0] == pytest.approx(150.0 - 4.0 - TURN_TRIM, abs=2.0)
    end = west_north.path.at(west_north.leg_end_s[:1])[0][0]
    assert end[0] < 200.0 - 4.0 and end[1] == pytest.approx(196.5, abs=0.3)  # the corner begins
    assert np.isfinite(path.speed_limit).any() and np.nanmin(path.speed_limit) == 13.9  # the avenue's limit


def test_on_road_maps_path_positions_to_road_positions():
    """Away from the corner a path sample lies on its road's carriageway centre: the road's point
    at the mapped s, offset to that carriageway, is the path's point."""
    net = crossroads()
    for route in net.routes:
        s = np.arange(5.0, route.path.length - 5.0, 3.0)
        leg, road, road_s = route.on_road(s)
        stop = route.leg_end_s[leg]
        straight = (s < stop - 1.0) & (s > np.r_[-20.0, route.leg_end_s][leg] + 25.0)  # off the corners
        for i in np.flatnonzero(straight):
            r, d, *_ = route.legs[leg[i]]
            centre, heading, _ = net.roads[r].route.at(np.array([road_s[i]]))
            off = net.roads[r].offset(d)
            want = centre[0] + off * np.array([-np.sin(heading[0]), np.cos(heading[0])])
            np.testing.assert_allclose(route.path.at(np.array([s[i]]))[0][0], want, atol=0.05)
        assert (np.diff(road_s[leg == leg[0]]) * route.legs[leg[0]][1] > 0).all()  # along the road's way


def test_without_routes_each_road_each_way_is_a_route():
    net = crossroads(routes=())
    assert [r.name for r in net.routes] == ["avenue", "avenue-", "street", "street-"]
    assert net.routes[1].legs == ((0, -1, 300.0, 0.0),)


def test_single_road_network_is_the_route_itself():
    net = crossroads(junctions=(), routes=[{"name": "a", "roads": ["avenue"]}])
    route = Route.from_waypoints([[0, 0], [100, 0]], width=8.0)
    single = Network.single(route, lanes=2)
    assert single.routes[0].path is route and single.roads[0].lane_width == 4.0
    leg, road, s = single.routes[0].on_road(np.array([10.0, 50.0]))
    np.testing.assert_allclose(s, [10.0, 50.0])
    assert net.routes[0].legs == ((0, 1, 0.0, 300.0),)


@pytest.mark.parametrize("change, message", [
    (lambda r, j, o: (r, [dict(j[0], at=[230, 200])], o),
     r"\[\[junctions\]\] 'cross' at=\[230.0, 200.0\]: road 'street' passes 30.0 m from it; a junction's roads must meet"),
    (lambda r, j, o: ([dict(r[0], lanes=3), r[1]], j, o),
     r"\[\[roads\]\] 'avenue' lanes=3: road_width=14 m gives 6 lanes 2.33 m wide \(lanes is per direction\); each must be >= 2.5 m"),
    (lambda r, j, o: (r, [dict(j[0], durations=[30])], o),
     r"\[\[junctions\]\] 'cross' durations=\[30\]: one duration \[s\] per phase \(2 phases\)"),
    (lambda r, j, o: (r, [dict(j[0], durations=[30, 0])], o), r"durations\[1\]=0: must be > 0"),
    (lambda r, j, o: (r, [dict(j[0], phases=[["avenue"], ["lane"]])], o), r"phases\[1\]: no road named 'lane'"),
    (lambda r, j, o: (r, [], o), r"\[\[routes\]\] 'west_north' roads 'avenue' and 'street' are not joined"),
    (lambda r, j, o: (r, j, [{"name": "x", "roads": ["street", "avenue", "-street"]}]),
     r"'x' roads: the route enters and leaves 'avenue' at the same junction"),
    (lambda r, j, o: (r, j, [{"name": "x", "roads": ["street", "-street"]}]), r"'street' follows itself"),
    (lambda r, j, o: ([r[0], dict(r[1], name="avenue")], j, o), r"\[\[roads\]\] #2 name='avenue': another road has that name"),
    (lambda r, j, o: ([dict(r[0], one_way=True), r[1]], j, [{"name": "x", "roads": ["-avenue"]}]),
     r"'avenue' is one-way; it cannot be driven backward"),
    (lambda r, j, o: (r, [dict(j[0], control="priority")], o), r"phases, durations: only for control='lights'"),
    (lambda r, j, o: (r, [dict(j[0], roads=["avenue"])], o), r"a junction joins two or more different roads"),
])
def test_bad_networks_give_one_line_errors_naming_the_table_and_key(change, message):
    roads, junctions, routes = change(ROADS, [LIGHTS], ROUTES)
    with pytest.raises(ValueError, match=message) as e:
        crossroads(roads, junctions, routes)
    assert "\n" not in str(e.value)


def test_a_junction_road_may_pass_within_its_half_width_and_the_tolerance():
    near = 4.0 + MEET_TOLERANCE - 0.1  # the street's half width + tolerance, just inside
    net = crossroads(junctions=[dict(LIGHTS, at=[200 + near, 200])])
    assert net.junctions[0].s[0] == pytest.approx(150.0 + near)


# --- the bundled network stages ---

BUNDLED_NETWORKS = ["hill_town", "motorway"]


@pytest.fixture(scope="module")
def bundled():
    import time

    from bitshox_ti.world.stage import Stage

    out = {}
    for name in BUNDLED_NETWORKS:
        t0 = time.perf_counter()
        out[name] = (Stage.load(name), time.perf_counter() - t0)
    return out


@pytest.mark.parametrize("name", BUNDLED_NETWORKS)
def test_bundled_network_roads_lie_on_the_terrain_graded_and_surfaced(bundled, name):
    """Every road inside the terrain (20 m from its edge), on its own surface across its width,
    radii >= 12 m and grades <= 15 % over 10 m along it."""
    stage, seconds = bundled[name]
    assert stage.is_network and stage.description and seconds < 90.0  # hill_town: ~40 s
    t = stage.terrain
    (x0, x1), (y0, y1) = t.extent
    for road in stage.network.roads:
        r = road.route
        x, y = r.points.T
        assert min((x - x0).min(), (x1 - x).min(), (y - y0).min(), (y1 - y).min()) >= 20.0
        normal = np.c_[-np.sin(r.heading), np.cos(r.heading)]
        for offset in np.linspace(-(r.width / 2 - t.cell), r.width / 2 - t.cell, 5):
            assert (t.surface_at(*(r.points + offset * normal).T) == r.surface).mean() > 0.95, road.name
        assert 1.0 / np.abs(r.curvature).max() >= 12.0, road.name
        h = t.height(x, y)
        grade = np.abs(np.convolve(np.diff(h) / np.diff(r.s), np.ones(5) / 5, mode="valid")).max()
        assert grade <= 0.15, (road.name, grade)


@pytest.mark.parametrize("name", BUNDLED_NETWORKS)
def test_a_spread_field_stands_in_its_lanes_apart(bundled, name):
    """500 cars spread over the network: each on a lane of its carriageway (its offset from its
    route's path a lane centre, within the jitter), on the road's surface, facing along its path,
    no two closer than the [spawn] spacing's half."""
    stage = bundled[name][0]
    n = 500
    x, y, yaw = stage.spawn(n, seed=2)
    route, s = stage.start_plan(n, seed=2)
    points, heading, _ = stage.paths.at(route, s)
    assert (np.abs((yaw - heading + np.pi) % (2 * np.pi) - np.pi) < 0.1).all()
    assert np.hypot(x - points[:, 0], y - points[:, 1]).max() < 10.0
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :]) + np.eye(n) * 1e9
    assert d.min() >= stage.spawn_spacing / 2
    roads = np.unique(np.concatenate([r.route.surface for r in stage.network.roads]))
    assert np.isin(stage.terrain.surface_at(x, y), roads).all()
    counts = np.bincount(route, minlength=len(stage.network.routes))
    assert (counts > 0).sum() >= min(len(counts), 50)  # spread over the routes (each has cars, or 50 do)
