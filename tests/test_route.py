"""bitshox_ti.world.route on its own: routes through given waypoints (spline, length, heading and
curvature, projection against brute force, interpolation) and their argument checks. The routes of
the bundled stages are tested in test_stage.py."""

import numpy as np
import pytest

from bitshox_ti.model.surfaces import Surface
from bitshox_ti.world.route import Route


def circle(radius=50.0, center=(100.0, 100.0), n=24, clockwise=False):
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False) * (-1 if clockwise else 1)
    return np.c_[center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)]


WIGGLE = [[20.0, 20.0], [80.0, 30.0], [120.0, 90.0], [90.0, 150.0], [160.0, 170.0], [220.0, 120.0]]


def brute_project(route, x, y):
    """Per point, every segment's (distance, s of the foot); the plain definition."""
    pts = route.points
    ends = np.roll(pts, -1, axis=0) if route.closed else pts[1:]
    starts = pts if route.closed else pts[:-1]
    out = []
    for px, py in zip(x, y):
        d = ends - starts
        t = np.clip(((px - starts[:, 0]) * d[:, 0] + (py - starts[:, 1]) * d[:, 1]) / (d**2).sum(1), 0, 1)
        foot = starts + t[:, None] * d
        out.append((np.hypot(px - foot[:, 0], py - foot[:, 1]), route.s[: len(starts)] + t * np.hypot(d[:, 0], d[:, 1])))
    return out


# --- routes ---


def test_circle_route_length_heading_and_curvature_sign():
    for clockwise, sign in ((False, 1.0), (True, -1.0)):
        route = Route.from_waypoints(circle(clockwise=clockwise), width=8.0, closed=True)
        assert route.length == pytest.approx(2 * np.pi * 50.0, rel=2e-3)
        assert np.allclose(route.curvature, sign / 50.0, rtol=0.03)  # + = turning left
        # Samples ~2 m apart, not repeating the first; s from 0, heading along the travel.
        assert route.s[0] == 0.0 and np.allclose(np.diff(route.s), route.length / len(route.s), rtol=1e-3)
        assert np.hypot(*(route.points[-1] - route.points[0])) == pytest.approx(route.length / len(route.s), rel=1e-3)
        assert abs(route.heading[0] - sign * np.pi / 2) < 0.02  # starts at angle 0, going ±y
        assert route.closed and route.width == 8.0
        assert (route.speed_limit == np.inf).all() and (route.surface == Surface.TARMAC).all()


def test_spline_passes_through_the_waypoints():
    route = Route.from_waypoints(WIGGLE, width=6.0)
    s, lateral, _ = route.project(*np.array(WIGGLE).T)
    assert np.abs(lateral).max() < 0.1  # the 2 m chords' sagitta on the sharpest bend
    assert s[0] == 0.0 and s[-1] == pytest.approx(route.length) and (np.diff(s) > 0).all()


@pytest.mark.parametrize("closed", [False, True])
def test_project_matches_brute_force(closed):
    route = Route.from_waypoints(circle(n=9) if closed else WIGGLE, width=6.0, closed=closed)
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-20.0, 240.0, (2, 400))
    s, lateral, index = route.project(x, y)
    for k, (dist, s_all) in enumerate(brute_project(route, x, y)):
        assert abs(lateral[k]) == pytest.approx(dist.min(), abs=1e-9)
        gap = np.abs(s_all[dist <= dist.min() + 1e-9] - s[k])  # any of the (tied) nearest feet
        assert np.minimum(gap, route.length - gap if closed else gap).min() < 1e-6
    assert ((s >= 0) & (s < route.length + 1e-9)).all()
    assert ((route.s[index] <= s + 1e-9)).all()
    # The sign: + on the left of the direction of travel.
    pts, heading, _ = route.at(s)
    left = -np.sin(heading) * (x - pts[:, 0]) + np.cos(heading) * (y - pts[:, 1])
    clear = np.abs(lateral) > 0.5
    assert (np.sign(left[clear]) == np.sign(lateral[clear])).all()


def test_at_and_sample():
    route = Route.from_waypoints(WIGGLE, width=6.0, speed_limits=[[50.0, 100.0, 15.0]])
    pts, heading, index = route.at(route.s)
    assert np.allclose(pts, route.points) and np.allclose(heading, route.heading)
    mid = 0.5 * (route.s[10] + route.s[11])
    p, _, i = route.at([mid])
    assert np.allclose(p[0], 0.5 * (route.points[10] + route.points[11])) and i[0] == 10
    assert np.allclose(route.at([-5.0])[0], route.points[:1]) and np.allclose(route.at([1e6])[0], route.points[-1:])
    assert route.sample(route.curvature, [mid])[0] == pytest.approx(0.5 * (route.curvature[10] + route.curvature[11]))
    limit = route.sample(route.speed_limit, [10.0, 75.0, 200.0])
    assert limit[0] == np.inf and limit[1] == 15.0 and limit[2] == np.inf
    with pytest.raises(ValueError, match=r"field: shape \(3,\) must be"):
        route.sample(np.zeros(3), [1.0])
    closed = Route.from_waypoints(circle(), width=8.0, closed=True)
    a, ha, _ = closed.at([10.0, 10.0 + closed.length, 10.0 - closed.length])
    assert np.allclose(a[0], a[1]) and np.allclose(a[0], a[2]) and np.allclose(ha[0], ha[1:])
    # Between the last sample and the first: the closing segment.
    end = 0.5 * (closed.s[-1] + closed.length)
    assert np.allclose(closed.at([end])[0][0], 0.5 * (closed.points[-1] + closed.points[0]))
    assert closed.sample(np.arange(len(closed.s), dtype=float), [end])[0] == pytest.approx(0.5 * (len(closed.s) - 1))


def test_route_arguments_are_checked():
    with pytest.raises(ValueError, match="waypoints: 1 given; an open route needs at least 2"):
        Route.from_waypoints([[0.0, 0.0]], width=5.0)
    with pytest.raises(ValueError, match=r"waypoints\[1\] and waypoints\[2\] are 0 m apart: must be >= 1 m"):
        Route.from_waypoints([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0]], width=5.0)
    with pytest.raises(ValueError, match="closed route joins its last waypoint to the first itself"):
        Route.from_waypoints([[0.0, 0.0], [10.0, 0.0], [5.0, 9.0], [0.0, 0.0]], width=5.0, closed=True)
    with pytest.raises(ValueError, match=r"waypoints\[1\] y='a': must be a finite number"):
        Route.from_waypoints([[0.0, 0.0], [10.0, "a"]], width=5.0)
    with pytest.raises(ValueError, match="width=0.0: must be > 0"):
        Route.from_waypoints(WIGGLE, width=0.0)
    with pytest.raises(ValueError, match=r"patches\[0\]=\[0.0, 5000.0, <Surface.ICE: 3>\]: must have 0 <= s_from < s_to"):
        Route.from_waypoints(WIGGLE, width=5.0, patches=[[0.0, 5000.0, "ice"]])
