"""kernels/projection.py (through Paths.project_within): each car's nearest point on its route, the
kernel's search against the vectorised NumPy search it replaced (tests/projection_reference.py),
to the bit: cars near and far from their routes, closed and open, hints off by many segments."""

import numpy as np
import pytest
from projection_reference import project_within as numpy_project_within

from bitshox_ti.kernels import runtime
from bitshox_ti.world.paths import Paths
from bitshox_ti.world.route import Route

RNG = np.random.default_rng(13)


@pytest.mark.parametrize("window", [6, 60])
def test_the_kernel_search_is_the_numpy_search_to_the_bit(window):
    runtime.ensure_init()
    routes = [Route.from_waypoints(RNG.uniform(0, 500, (7, 2)), width=7.0, closed=bool(k % 2)) for k in range(6)]
    paths = Paths(routes)
    n = 4000
    route = RNG.integers(0, len(routes), n)
    s = RNG.uniform(0.0, 1.0, n) * paths.length[route]
    points, _, index = paths.at(route, s)
    x, y = (points + RNG.normal(0.0, 4.0, (n, 2))).T
    x[:50] = points[:50, 0]  # on the centreline exactly
    hint = np.clip(index + RNG.integers(-15, 15, n), paths.first[route], paths.first[route] + paths.segments[route] - 1)
    got = paths.project_within(route, x, y, hint, window)
    want = numpy_project_within(paths, route, x, y, hint, window)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
