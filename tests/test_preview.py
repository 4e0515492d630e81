"""kernels/preview.py: the autopilot's allowed speed from the road ahead, one Taichi thread per car,
against the NumPy arithmetic it replaces (Paths.sample at each preview point, the corner speeds, the
braking envelope), to the bit, on random cars on many routes (closed and open, past their ends)."""

import numpy as np

from bitshox_ti.kernels import runtime
from bitshox_ti.kernels.preview import MIN_CURVATURE, allowed_speed, route_points
from bitshox_ti.world.paths import Paths
from bitshox_ti.world.route import Route

RNG = np.random.default_rng(21)


def numpy_allowed(paths, route, s, preview, a_lat, a_brake, fractions):
    d = preview[:, None] * fractions[None, :]
    points = (np.repeat(route, d.shape[1]), (s[:, None] + d).ravel())
    kappa, limit = (paths.sample(field, *points).reshape(d.shape) for field in (paths.curvature, paths.speed_limit))
    v_corner = np.minimum(np.sqrt(a_lat[:, None] / np.maximum(np.abs(kappa), MIN_CURVATURE)), limit)
    return np.sqrt(v_corner**2 + 2 * a_brake[:, None] * d).min(axis=1)


def test_allowed_speed_is_the_numpy_preview_to_the_bit():
    runtime.ensure_init()
    routes = [Route.from_waypoints(RNG.uniform(0, 600, (6, 2)), width=7.0, closed=bool(k % 2),
                                   speed_limits=[[0.0, RNG.uniform(50, 300), RNG.uniform(8, 30)]] if k % 3 == 0 else ())
              for k in range(7)]
    paths = Paths(routes)
    n = 3000
    route = RNG.integers(0, len(routes), n)
    s = RNG.uniform(-2.5, 3.5, n) * paths.length[route]  # laps either way on closed routes
    preview = RNG.uniform(4.0, 150.0, n)
    a_lat, a_brake = RNG.uniform(1.0, 8.0, n), RNG.uniform(1.0, 8.0, n)
    fractions = np.linspace(0.0, 1.0, 12)
    got = allowed_speed(paths.kernel_tables, route, s, preview, a_lat, a_brake, fractions)
    np.testing.assert_array_equal(got, numpy_allowed(paths, route, s, preview, a_lat, a_brake, fractions))


def test_route_points_are_paths_at_to_the_bit():
    runtime.ensure_init()
    routes = [Route.from_waypoints(RNG.uniform(0, 600, (6, 2)), width=7.0, closed=bool(k % 2)) for k in range(5)]
    paths = Paths(routes)
    n = 3000
    route = RNG.integers(0, len(routes), n)
    s = RNG.uniform(-2.5, 3.5, n) * paths.length[route]
    points, heading = route_points(paths.kernel_tables, paths.point_tables, route, s)
    want_points, want_heading, _ = paths.at(route, s)
    np.testing.assert_array_equal(points, want_points)
    np.testing.assert_array_equal(heading, want_heading)
