"""bitshox_ti.physics.raycast against float64 brute force over every triangle of small random terrains."""

import numpy as np
import pytest
import taichi as ti

from bitshox_ti.kernels import runtime

runtime.init()

from brute import first_hits, triangles  # noqa: E402

from bitshox_ti.model.terrain import Terrain  # noqa: E402
from bitshox_ti.physics.raycast import raycast, terrain_height  # noqa: E402  (after Taichi is initialised)

F32_2 = ti.types.ndarray(dtype=ti.f32, ndim=2)
F32_1 = ti.types.ndarray(dtype=ti.f32, ndim=1)
I32_2 = ti.types.ndarray(dtype=ti.i32, ndim=2)
I32_1 = ti.types.ndarray(dtype=ti.i32, ndim=1)

CELL = 0.7
ORIGIN = (1.3, -2.1)
T_TOL = 1e-4  # [m]: f32 rounding over a few metres of ray


@ti.kernel
def _cast_kernel(
    heights: F32_2, surfaces: I32_2, cell: ti.f32, ox: ti.f32, oy: ti.f32,
    origins: F32_2, dirs: F32_2, t_max: F32_1,
    hit: I32_1, t: F32_1, point: F32_2, normal: F32_2, surface: I32_1,
):  # fmt: skip
    for k in range(origins.shape[0]):
        o = ti.math.vec3(origins[k, 0], origins[k, 1], origins[k, 2])
        d = ti.math.vec3(dirs[k, 0], dirs[k, 1], dirs[k, 2])
        h, tk, p, n, s = raycast(heights, surfaces, cell, ox, oy, o, d, t_max[k])
        hit[k] = h
        t[k] = tk
        surface[k] = s
        for c in ti.static(range(3)):
            point[k, c] = p[c]
            normal[k, c] = n[c]


@ti.kernel
def _height_kernel(
    heights: F32_2, cell: ti.f32, ox: ti.f32, oy: ti.f32, xy: F32_2, inside: I32_1, h: F32_1, normal: F32_2
):
    for k in range(xy.shape[0]):
        ins, hk, n = terrain_height(heights, cell, ox, oy, xy[k, 0], xy[k, 1])
        inside[k] = ins
        h[k] = hk
        for c in ti.static(range(3)):
            normal[k, c] = n[c]


def cast(terrain, origins, dirs, t_max):
    origins = np.ascontiguousarray(origins, dtype=np.float32)
    dirs = np.ascontiguousarray(dirs, dtype=np.float32)
    n = len(origins)
    t_max = np.ascontiguousarray(np.broadcast_to(t_max, (n,)), dtype=np.float32)
    out = dict(
        hit=np.zeros(n, np.int32), t=np.zeros(n, np.float32), point=np.zeros((n, 3), np.float32),
        normal=np.zeros((n, 3), np.float32), surface=np.zeros(n, np.int32),
    )  # fmt: skip
    _cast_kernel(
        terrain.heights, terrain.surfaces, terrain.cell, *terrain.origin, origins, dirs, t_max,
        out["hit"], out["t"], out["point"], out["normal"], out["surface"],
    )  # fmt: skip
    return out


def device_height(terrain, x, y):
    xy = np.ascontiguousarray(np.stack([x, y], axis=-1), dtype=np.float32)
    inside = np.zeros(len(xy), np.int32)
    h = np.zeros(len(xy), np.float32)
    normal = np.zeros((len(xy), 3), np.float32)
    _height_kernel(terrain.heights, terrain.cell, *terrain.origin, xy, inside, h, normal)
    return inside, h, normal


# --- float64 brute force ---


def brute_force_cast(terrain, origins, dirs, t_max):
    """Every triangle, no walk (brute.first_hits): (hit bool, t) of the first hit in [0, t_max]."""
    # Slightly enlarged triangles: rays exactly along the grid's outer edges (in f32) still count.
    t = first_hits(triangles(terrain)[0], origins, dirs, t_max, eps=1e-6)
    return np.isfinite(t), t


def containing(terrain, x, y, tol=1e-4):
    """(N, T) mask of triangles whose xy projection contains (x, y) within tol [cells]."""
    tris, cells, normals = triangles(terrain)
    a, b, c = (tris[None, :, k, :2] for k in range(3))
    p = np.stack([x, y], -1)[:, None, :]

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    area = cross(b - a, c - a)
    l0, l1, l2 = cross(b - p, c - p) / area, cross(c - p, a - p) / area, cross(a - p, b - p) / area
    mask = (l0 >= -tol) & (l1 >= -tol) & (l2 >= -tol)
    return mask, (l0, l1, l2), tris, cells, normals


def brute_force_height(terrain, x, y):
    """Barycentric interpolation in the first triangle containing (x, y); NaN if none does."""
    mask, (l0, l1, l2), tris, _, _ = containing(terrain, x, y, tol=1e-12)
    h = l0 * tris[None, :, 0, 2] + l1 * tris[None, :, 1, 2] + l2 * tris[None, :, 2, 2]
    first = np.argmax(mask, axis=1)
    rows = np.arange(len(x))
    return np.where(mask.any(axis=1), h[rows, first], np.nan)


# --- fixtures and checks ---


def random_terrain(seed, shape=(7, 9), relief=1.5):
    rng = np.random.default_rng(seed)
    heights = rng.uniform(-0.5, relief, size=shape)
    surfaces = rng.integers(0, 6, size=shape)
    return Terrain.from_heights(heights, CELL, ORIGIN, surfaces)


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def check_hits(terrain, out, origins, dirs, t_max, bf_hit, bf_t, t_tol=T_TOL):
    """The device result agrees with brute force; hit normals/surfaces belong to a triangle at the hit."""
    hit = out["hit"].astype(bool)
    np.testing.assert_array_equal(hit, bf_hit)
    np.testing.assert_allclose(out["t"][hit], bf_t[hit], atol=t_tol, rtol=0)
    t_max = np.broadcast_to(np.asarray(t_max, np.float32), hit.shape)
    np.testing.assert_array_equal(out["t"][~hit], t_max[~hit])
    assert not out["point"][~hit].any() and not out["normal"][~hit].any() and not out["surface"][~hit].any()
    expected_point = np.asarray(origins, np.float64)[hit] + bf_t[hit, None] * np.asarray(dirs, np.float64)[hit]
    np.testing.assert_allclose(out["point"][hit], expected_point, atol=2 * t_tol, rtol=0)
    p = out["point"][hit].astype(np.float64)
    mask, _, _, cells, normals = containing(terrain, p[:, 0], p[:, 1], tol=1e-3)
    assert mask.any(axis=1).all()
    normal_err = np.linalg.norm(out["normal"][hit][:, None, :] - normals[None], axis=-1)
    assert np.where(mask, normal_err, np.inf).min(axis=1).max() < 1e-4
    cell_surface = terrain.surfaces[cells[:, 0], cells[:, 1]]
    assert (mask & (cell_surface[None, :] == out["surface"][hit][:, None])).any(axis=1).all()


def random_rays(terrain, rng, n):
    """Mostly downward, some oblique, some grazing rays from above the surface; some short t_max."""
    (x0, x1), (y0, y1) = terrain.extent
    x = rng.uniform(x0, x1, n)
    y = rng.uniform(y0, y1, n)
    kind = rng.choice(3, size=n, p=[0.5, 0.3, 0.2])
    azimuth = rng.uniform(0, 2 * np.pi, n)
    # Elevation below the horizon: steep (down), 10-60° (oblique), 1-5° (grazing).
    elevation = np.radians(np.choose(kind, [rng.uniform(60, 90, n), rng.uniform(10, 60, n), rng.uniform(1, 5, n)]))
    dirs = np.stack(
        [np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), -np.sin(elevation)], -1
    )
    clearance = np.choose(kind, [rng.uniform(0.05, 3.0, n), rng.uniform(0.05, 2.0, n), rng.uniform(0.02, 0.3, n)])
    origins = np.stack([x, y, terrain.height(x, y) + clearance], -1)
    t_max = np.where(rng.random(n) < 0.2, rng.uniform(0.0, 2.0, n), 20.0)
    return origins.astype(np.float32), unit(dirs).astype(np.float32), t_max.astype(np.float32)


@pytest.mark.parametrize("seed", range(6))
def test_random_rays_match_brute_force(seed):
    terrain = random_terrain(seed)
    rng = np.random.default_rng(1000 + seed)
    origins, dirs, t_max = random_rays(terrain, rng, 1500)
    out = cast(terrain, origins, dirs, t_max)
    bf_hit, bf_t = brute_force_cast(terrain, origins, dirs, t_max)
    assert 0.3 < bf_hit.mean() < 0.97  # both outcomes are exercised
    check_hits(terrain, out, origins, dirs, t_max, bf_hit, bf_t)


def grid_points(terrain):
    nx, ny = terrain.shape
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    return terrain.origin[0] + i.ravel() * terrain.cell, terrain.origin[1] + j.ravel() * terrain.cell


def vertical_down(terrain, x, y):
    origins = np.stack([x, y, np.full_like(x, terrain.heights.max() + 1.0)], -1)
    return origins, np.tile([0.0, 0.0, -1.0], (len(x), 1))


def test_vertical_rays_at_vertices_edges_and_diagonals():
    terrain = random_terrain(11)
    xv, yv = grid_points(terrain)
    s = np.random.default_rng(5).uniform(0, 1, xv.size)
    c = terrain.cell
    # Vertices (boundary ones included), points along x- and y-edges, points on the cell diagonals.
    x = np.concatenate([xv, xv + s * c, xv, xv + s * c, xv + 0.5 * c])
    y = np.concatenate([yv, yv, yv + s * c, yv + s * c, yv])
    keep = terrain.contains(x, y)
    x, y = x[keep], y[keep]
    origins, dirs = vertical_down(terrain, x, y)
    out = cast(terrain, origins, dirs, 10.0)
    bf_hit, bf_t = brute_force_cast(terrain, origins, dirs, 10.0)
    assert bf_hit.all()
    check_hits(terrain, out, origins, dirs, 10.0, bf_hit, bf_t)
    np.testing.assert_allclose(out["point"][:, 2], terrain.height(x, y), atol=T_TOL)


def test_oblique_rays_through_vertices_and_along_edges():
    terrain = random_terrain(12)
    c = terrain.cell
    (x0, _), (y0, _) = terrain.extent
    nx, ny = terrain.shape
    origins, dirs = [], []
    # xy directions (cells): along x, along y, along the diagonal, the anti-diagonal, and (2, 1),
    # from every vertex, so the projections run exactly along edges and through vertices.
    for step in [(1, 0), (0, 1), (-1, 0), (1, 1), (-1, -1), (1, -1), (-1, 1), (2, 1), (-1, 2)]:
        for i in range(nx):
            for j in range(ny):
                for slope in (0.1, 0.5, 1.5):
                    horizontal = np.array(step, np.float64) * c
                    origins.append([x0 + i * c, y0 + j * c, terrain.heights.max() + 0.2])
                    dirs.append(unit([*horizontal, -slope * np.linalg.norm(horizontal)]))
    origins = np.asarray(origins, np.float32)
    dirs = np.asarray(dirs, np.float32)
    out = cast(terrain, origins, dirs, 30.0)
    bf_hit, bf_t = brute_force_cast(terrain, origins, dirs, 30.0)
    assert 0.3 < bf_hit.mean() < 1.0
    check_hits(terrain, out, origins, dirs, 30.0, bf_hit, bf_t)


def test_long_diagonal_rays_visit_every_cell():
    # Low flat ground with a wall along the far x and y edges: rays from the near corner, close
    # to the diagonal, cross about twice as many cells as their length in cells before hitting it.
    nx, ny = 16, 16
    heights = np.zeros((nx, ny))
    heights[-1, :] = heights[:, -1] = 5.0
    terrain = Terrain.from_heights(heights, CELL, ORIGIN)
    azimuth = np.radians(np.linspace(30.0, 60.0, 31))
    dirs = unit(np.stack([np.cos(azimuth), np.sin(azimuth), np.full_like(azimuth, -0.01)], -1))
    (x0, _), (y0, _) = terrain.extent
    origins = np.tile([x0 + 0.013, y0 + 0.029, 1.0], (len(azimuth), 1))
    out = cast(terrain, origins, dirs, 100.0)
    bf_hit, bf_t = brute_force_cast(terrain, origins, dirs, 100.0)
    assert bf_hit.all()
    assert (bf_t * np.hypot(dirs[:, 0], dirs[:, 1]) > (nx - 2) * CELL).all()  # they reach the wall
    check_hits(terrain, out, origins, dirs, 100.0, bf_hit, bf_t)


def test_origin_outside_grid_misses():
    terrain = random_terrain(13)
    (x0, x1), (y0, y1) = terrain.extent
    # Just outside each side, aimed steeply inward and down: the ray would hit the grid if it counted.
    origins = np.array(
        [[x0 - 0.01, 0.5 * (y0 + y1), 5.0], [x1 + 0.01, 0.5 * (y0 + y1), 5.0],
         [0.5 * (x0 + x1), y0 - 0.01, 5.0], [0.5 * (x0 + x1), y1 + 0.01, 5.0], [x0 - 1.0, y0 - 1.0, 5.0]],
        np.float32,
    )  # fmt: skip
    dirs = unit([[1, 0, -4], [-1, 0, -4], [0, 1, -4], [0, -1, -4], [1, 1, -2]]).astype(np.float32)
    bf_hit, _ = brute_force_cast(terrain, origins, dirs, 50.0)
    assert bf_hit.all()
    out = cast(terrain, origins, dirs, 50.0)
    assert not out["hit"].any()
    np.testing.assert_array_equal(out["t"], 50.0)


def test_rays_leaving_the_grid_miss():
    terrain = random_terrain(14)
    rng = np.random.default_rng(3)
    (x0, x1), (y0, y1) = terrain.extent
    n = 200
    azimuth = rng.uniform(0, 2 * np.pi, n)
    # From above the highest point, descending by at most 0.2 m over the grid's diagonal (< 8 m).
    dirs = unit(np.stack([np.cos(azimuth), np.sin(azimuth), np.full(n, -0.02)], -1))
    origins = np.stack(
        [rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), np.full(n, terrain.heights.max() + 0.2)], -1
    )
    bf_hit, _ = brute_force_cast(terrain, origins, dirs, 1000.0)
    assert not bf_hit.any()
    out = cast(terrain, origins, dirs, 1000.0)
    assert not out["hit"].any()
    np.testing.assert_array_equal(out["t"], 1000.0)


def test_origin_below_surface_hits_at_zero():
    terrain = random_terrain(15)
    rng = np.random.default_rng(4)
    (x0, x1), (y0, y1) = terrain.extent
    n = 100
    x, y = rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)
    origins = np.stack([x, y, terrain.height(x, y) - rng.uniform(0.01, 1.0, n)], -1).astype(np.float32)
    dirs = unit(rng.normal(size=(n, 3))).astype(np.float32)  # any direction, upward included
    out = cast(terrain, origins, dirs, 5.0)
    assert out["hit"].all()
    np.testing.assert_array_equal(out["t"], 0.0)
    np.testing.assert_array_equal(out["point"], origins)
    np.testing.assert_array_equal(out["surface"], terrain.surface_at(x, y))
    np.testing.assert_allclose(out["normal"], terrain.normal(x, y), atol=1e-5)


def test_terrain_height_matches_numpy():
    terrain = random_terrain(16)
    rng = np.random.default_rng(6)
    (x0, x1), (y0, y1) = terrain.extent
    n = 2000
    x = rng.uniform(x0 - 0.5, x1 + 0.5, n).astype(np.float32).astype(np.float64)
    y = rng.uniform(y0 - 0.5, y1 + 0.5, n).astype(np.float32).astype(np.float64)
    inside, h, normal = device_height(terrain, x, y)
    expected_inside = terrain.contains(x, y)
    assert 0.5 < expected_inside.mean() < 0.95
    np.testing.assert_array_equal(inside.astype(bool), expected_inside)
    np.testing.assert_allclose(h[expected_inside], terrain.height(x, y)[expected_inside], atol=1e-5)
    np.testing.assert_allclose(normal[expected_inside], terrain.normal(x, y)[expected_inside], atol=1e-5)
    assert not h[~expected_inside].any() and not normal[~expected_inside].any()


def test_terrain_height_at_vertices_including_boundary():
    terrain = random_terrain(17)
    x, y = grid_points(terrain)
    inside, h, _ = device_height(terrain, x, y)
    assert inside.all()
    np.testing.assert_allclose(h, terrain.heights.ravel(), atol=1e-5)


def test_numpy_height_matches_barycentric_brute_force():
    terrain = random_terrain(18)
    rng = np.random.default_rng(7)
    (x0, x1), (y0, y1) = terrain.extent
    x, y = rng.uniform(x0, x1, 3000), rng.uniform(y0, y1, 3000)
    np.testing.assert_allclose(terrain.height(x, y), brute_force_height(terrain, x, y), atol=1e-12)
    # Normals: those of the containing triangle from the brute-force geometry.
    mask, _, _, _, normals = containing(terrain, x, y, tol=-1e-9)  # strictly inside one triangle
    one = mask.sum(axis=1) == 1
    assert one.mean() > 0.99
    np.testing.assert_allclose(terrain.normal(x, y)[one], normals[np.argmax(mask[one], axis=1)], atol=1e-12)
