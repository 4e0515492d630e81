"""world/paths.py: many routes as one set of arrays, against each Route on its own (bit for bit for
the first route, whose offset is 0), and PathTracker against RouteTracker."""

import numpy as np
import pytest

from bitshox_ti.world.paths import Paths, PathTracker
from bitshox_ti.world.route import Route, RouteTracker

RNG = np.random.default_rng(8)
LOOP = Route.from_waypoints([[0, 0], [120, 10], [150, 90], [40, 120], [-20, 60]], width=8.0, closed=True,
                            speed_limits=[[30.0, 90.0, 12.0]])
ROAD = Route.from_waypoints([[300, 0], [400, 50], [420, 200], [350, 300]], width=6.0)


@pytest.mark.parametrize("route", [LOOP, ROAD])
def test_one_route_is_that_route_to_the_bit(route):
    paths = Paths([route])
    n = 500
    r = np.zeros(n, np.int64)
    s = RNG.uniform(-50.0, route.length + 50.0, n)
    for a, b in zip(paths.locate(r, s), route.locate(s)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(paths.at(r, s), route.at(s)):
        np.testing.assert_array_equal(a, b)
    field = np.stack([route.curvature, route.speed_limit], axis=1)
    np.testing.assert_array_equal(paths.sample(field, r, s), route.sample(field, s))
    x, y = route.at(s)[0].T + RNG.normal(0, 3.0, (2, n))
    for a, b in zip(paths.project(r, x, y, None), route.project(x, y)):
        np.testing.assert_array_equal(a, b)
    hint = route.project(x, y)[2]
    hint = np.clip(hint + RNG.integers(-20, 20, n), 0, len(route.points) - 1)
    for a, b in zip(paths.project(r, x, y, hint, window=6), route.project(x, y, hint, window=6)):
        np.testing.assert_array_equal(a, b)


def test_each_car_looks_up_its_own_route():
    paths = Paths([LOOP, ROAD])
    n = 400
    r = RNG.integers(0, 2, n)
    s = RNG.uniform(-20.0, 600.0, n)
    points, heading, index = paths.at(r, s)
    for k, route in enumerate((LOOP, ROAD)):
        on = r == k
        p, h, i = route.at(s[on])
        np.testing.assert_allclose(points[on], p, atol=1e-9)
        np.testing.assert_allclose(heading[on], h, atol=1e-12)
        np.testing.assert_array_equal(index[on] - paths.first[k], i)
        np.testing.assert_array_equal(paths.sample(paths.speed_limit, r, s)[on], route.sample(route.speed_limit, s[on]))
    x, y = points.T + RNG.normal(0, 2.0, (2, n))
    ps, pl, pi = paths.project(r, x, y, index, window=6)
    for k, route in enumerate((LOOP, ROAD)):
        on = r == k
        rs, rl, ri = route.project(x[on], y[on], index[on] - paths.first[k], window=6)
        np.testing.assert_allclose(ps[on], rs, atol=1e-9)
        np.testing.assert_allclose(pl[on], rl, atol=1e-9)
        np.testing.assert_array_equal(pi[on] - paths.first[k], ri)


def test_segment_of_is_a_binary_search_of_the_global_arc_length():
    """segment_of finds each segment from the sample spacing and steps to it: the result must be
    the binary search's (the last sample at or before base + s, clipped to the route), on many
    routes, at samples exactly, beyond the ends and at NaN."""
    routes = [LOOP, ROAD] + [Route.from_waypoints(RNG.uniform(0, 400, (5, 2)), width=6.0, closed=bool(k % 2))
                             for k in range(6)]
    paths = Paths(routes)
    n = 4000
    r = RNG.integers(0, len(routes), n)
    s = RNG.uniform(-0.2, 1.2, n) * paths.length[r]
    exact = RNG.random(n) < 0.2  # at a sample exactly
    s[exact] = paths.s[paths.first[r[exact]] + RNG.integers(0, 3, exact.sum())]
    s[:4] = [np.nan, np.inf, -np.inf, 0.0]
    length = paths.length[r]
    with np.errstate(invalid="ignore"):
        s = np.where(paths.closed[r], np.mod(s, length), np.clip(s, 0.0, length))
    first = paths.first[r]
    want = np.clip(np.searchsorted(paths.global_s, paths.base[r] + s, side="right") - 1,
                   first, first + paths.segments[r] - 1)
    np.testing.assert_array_equal(paths.segment_of(r, s), want)


def test_path_tracker_is_route_tracker_on_one_route_and_unwraps_laps():
    n = 50
    s0 = np.linspace(0, LOOP.length, n, endpoint=False)
    rt, pt = RouteTracker(LOOP, 0.0), PathTracker(Paths([LOOP]), np.zeros(n, int), 0.0)
    still = np.zeros(n, bool)
    still[::7] = True
    for k, t in enumerate(np.arange(0.0, 120.0, 0.5)):
        x, y = LOOP.at(s0 + 5.0 * t)[0].T  # 5 m/s: 600 m, more than a lap
        ref = rt.update(t, x, y, still if k else None)
        got = pt.update(t, x, y, still if k else None)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])
        if k == 0:
            still = np.zeros(n, bool)
    assert ref[0].max() > LOOP.length  # a lap was unwrapped
