"""Brute-force terrain geometry in float64 for the raycast and tire-contact tests: every triangle of
the grid, and rays against all of them at once (no cell walk, nothing shared with the kernels)."""

import numpy as np


def triangles(terrain):
    """(T, 3, 3) float64 vertices of all triangles (the terrain module's split: the lower triangle
    (0,0)-(1,0)-(1,1) of each cell, then the upper (0,0)-(1,1)-(0,1)), (T, 2) their cells (i, j),
    (T, 3) upward unit normals."""
    nx, ny = terrain.shape
    ox, oy = terrain.origin
    h = terrain.heights.astype(np.float64)
    i, j = (a.ravel() for a in np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij"))

    def vertex(di, dj):
        return np.stack([ox + (i + di) * terrain.cell, oy + (j + dj) * terrain.cell, h[i + di, j + dj]], axis=-1)

    lower = np.stack([vertex(0, 0), vertex(1, 0), vertex(1, 1)], axis=1)
    upper = np.stack([vertex(0, 0), vertex(1, 1), vertex(0, 1)], axis=1)
    tris = np.concatenate([lower, upper])
    cells = np.concatenate([np.stack([i, j], -1)] * 2)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    return tris, cells, n / np.linalg.norm(n, axis=-1, keepdims=True)


def first_hits(tris, origins, dirs, t_max, eps):
    """Möller–Trumbore of N rays against every triangle: (N,) the first t in [0, t_max] (inf on a
    miss). The triangles are enlarged by eps (barycentric), so rays along an edge still count."""
    o = np.asarray(origins, np.float64)[:, None, :]
    d = np.asarray(dirs, np.float64)[:, None, :]
    v0, e1, e2 = tris[None, :, 0], tris[None, :, 1] - tris[None, :, 0], tris[None, :, 2] - tris[None, :, 0]
    p = np.cross(d, e2)
    det = np.sum(e1 * p, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o - v0
        bu = np.sum(s * p, -1) * inv
        q = np.cross(s, e1)
        bv = np.sum(d * q, -1) * inv
        t = np.sum(e2 * q, -1) * inv
    ok = (np.abs(det) > 1e-12) & (bu >= -eps) & (bv >= -eps) & (bu + bv <= 1 + eps) & (t >= 0)
    ok &= t <= np.broadcast_to(t_max, (len(o),))[:, None]
    return np.where(ok, t, np.inf).min(axis=1)
