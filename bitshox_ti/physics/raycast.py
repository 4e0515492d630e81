"""Device-side terrain queries (Taichi ``ti.func``, f32): height lookup and exact ray casting.

The arrays are those of :class:`bitshox_ti.model.terrain.Terrain` (``heights`` f32 (nx, ny) [m],
``surfaces`` i32 (nx, ny)), passed through from a kernel's ndarray arguments; ``cell`` [m] and
the grid origin ``ox``, ``oy`` [m] are scalars. ``terrain_height`` and ``raycast`` take one car's
values or a lane group's (:mod:`bitshox_ti.physics.lanes`: W-vectors, (3, W) vectors), the same code.
Grid, triangulation, cell-surface and edge conventions (``EDGE_SLACK`` included) are the ones
documented in :mod:`bitshox_ti.model.terrain`.
"""

# No `from __future__ import annotations`: Taichi reads the ti.template() annotations as objects.
import taichi as ti

from ..model.terrain import EDGE_SLACK
from .lanes import (
    any_lane,
    div3,
    gather,
    lane_max,
    normalized,
    row,
    scale,
    select_v,
    vec3,
    zero3,
)

# Below this speed [cells per metre of ray] a ray is treated as not moving along that axis, which
# keeps the crossing times finite (no divisions by zero or denormals under fast math).
_STILL = 1e-12


@ti.func
def cell_index(g, n):
    """Cell index along one axis for grid coordinate g on an axis of n points, clamped to [0, n−2]."""
    return ti.min(ti.cast(ti.floor(ti.max(g, 0.0)), ti.i32), n - 2)


@ti.func
def _plane(heights: ti.template(), i, j, lower):
    """Plane of cell (i, j)'s lower or upper triangle: h = h00 + a·u + b·v in local cell coordinates."""
    h00 = gather(heights, i, j)
    h10 = gather(heights, i + 1, j)
    h01 = gather(heights, i, j + 1)
    h11 = gather(heights, i + 1, j + 1)
    a = ti.select(lower, h10 - h00, h11 - h01)
    b = ti.select(lower, h11 - h10, h01 - h00)
    return h00, a, b


@ti.func
def plane_normal(a, b, cell):
    """Upward unit normal of the plane h = h00 + a·u + b·v (u, v in cells of size `cell` [m]):
    (−a, −b, cell)/|(−a, −b, cell)|."""
    x = -a
    y = -b
    z = cell + 0.0 * a
    length = ti.sqrt(x * x + y * y + z * z)
    return vec3(x / length, y / length, z / length)


@ti.func
def terrain_plane(heights: ti.template(), cell, ox, oy, x, y):
    """Height at (x, y) [m] on the triangulated grid and its triangle's slopes.

    Returns (inside: i32, h: f32 [m], a, b [m per cell]: the plane h00 + a·u + b·v of
    ``_plane``, whose normal is ``plane_normal(a, b, cell)``); h = 0 outside.
    """
    nx = heights.shape[0]
    ny = heights.shape[1]
    gx = (x - ox) / cell
    gy = (y - oy) / cell
    inside = (gx >= -EDGE_SLACK) & (gx <= nx - 1 + EDGE_SLACK) & (gy >= -EDGE_SLACK) & (gy <= ny - 1 + EDGE_SLACK)
    # Outside (or NaN) points are evaluated at the origin so the reads stay in bounds, then masked.
    gx = ti.select(inside, gx, 0.0)
    gy = ti.select(inside, gy, 0.0)
    i = cell_index(gx, nx)
    j = cell_index(gy, ny)
    u = gx - i
    v = gy - j
    h00, a, b = _plane(heights, i, j, u >= v)
    return inside, ti.select(inside, h00 + a * u + b * v, 0.0), a, b


@ti.func
def terrain_height(heights: ti.template(), cell, ox, oy, x, y):
    """Height at (x, y) [m] on the triangulated grid.

    Returns (inside: i32, h: f32 [m], n: vec3 upward unit normal); h = 0 and n = 0 outside.
    """
    inside, h, a, b = terrain_plane(heights, cell, ox, oy, x, y)
    n = plane_normal(a, b, cell)
    f = ti.cast(inside, ti.f32)
    return inside, h, vec3(row(n, 0) * f, row(n, 1) * f, row(n, 2) * f)


@ti.func
def _piece(heights: ti.template(), i, j, u0, v0, dgx, dgy, oz, dz, p0, p1):
    """Ray against one triangle plane of cell (i, j) over t in [p0, p1] [m].

    The ray is u(t) = u0 + t·dgx, v(t) = v0 + t·dgy (cell coordinates), z(t) = oz + t·dz, and
    g(t) = z(t) − h(t) is linear on the piece. The triangle is the one containing the piece's
    midpoint. Returns (found, t, a, b): found when g <= 0 somewhere on the piece, t its first such
    time, assuming g > 0 before p0 (at p0 itself if g(p0) <= 0 already), and the plane's slopes.
    """
    pm = 0.5 * (p0 + p1)
    h00, a, b = _plane(heights, i, j, u0 + pm * dgx >= v0 + pm * dgy)
    g0 = oz + p0 * dz - (h00 + a * (u0 + p0 * dgx) + b * (v0 + p0 * dgy))
    g1 = oz + p1 * dz - (h00 + a * (u0 + p1 * dgx) + b * (v0 + p1 * dgy))
    # g0 > 0 >= g1 here unless g0 <= 0, so the fraction lies in [0, 1]; the floor only guards the
    # pieces whose t is discarded.
    t = ti.select(g0 <= 0.0, p0, p0 + (p1 - p0) * (g0 / ti.max(g0 - g1, 1e-30)))
    return (g0 <= 0.0) | (g1 <= 0.0), t, a, b


@ti.func
def _walk_segment(gx0, gy0, dgx, dgy, move_x, move_y, inv_x, inv_y, line_x, line_y, t_a, far, t_end, nx, ny):
    """One step of the 2-D cell walk (Amanatides & Woo): the segment [t_a, t_b] of the line
    g0 + t·dg up to the next grid line ahead (line_x, line_y; ``far`` for an axis it does not
    cross), at most t_end; the cell (i, j) holding its midpoint (robust on edges and at vertices),
    the start's coordinates (u0, v0) in that cell, and t_c where it crosses the cell's diagonal
    u = v, clamped into the segment (t_b if parallel to it). Returns (t_x, t_y, t_b, i, j, u0, v0,
    t_c); crossing times come from the integer lines, so they carry no drift."""
    t_x = ti.select(move_x, (line_x - gx0) * inv_x, far)
    t_y = ti.select(move_y, (line_y - gy0) * inv_y, far)
    t_b = ti.min(ti.min(t_x, t_y), t_end)
    t_m = 0.5 * (t_a + t_b)
    i = cell_index(gx0 + t_m * dgx, nx)
    j = cell_index(gy0 + t_m * dgy, ny)
    u0 = gx0 - i
    v0 = gy0 - j
    dw = dgx - dgy
    t_c = ti.select(dw != 0.0, ti.min(ti.max((v0 - u0) / ti.select(dw != 0.0, dw, 1.0), t_a), t_b), t_b)
    return t_x, t_y, t_b, i, j, u0, v0, t_c


@ti.func
def raycast(heights: ti.template(), surfaces: ti.template(), cell, ox, oy, o, d, t_max):
    """First intersection of the ray o + t·d, t in [0, t_max] [m], with the triangulated terrain.

    o: vec3 origin [m]; d: vec3 unit direction; t_max: finite, >= 0 [m]. Exact against the
    triangulation up to f32 rounding: the cells under the ray are walked in order (2-D DDA,
    Amanatides & Woo 1987) and in each the height along the ray is linear on at most two pieces,
    split where the ray crosses the cell's diagonal. An origin at or below the surface hits at
    t = 0; an origin outside the grid, or a ray leaving it first, misses.

    Returns (hit: i32, t: f32 [m], point: vec3 [m], normal: vec3, surface: i32): the hit triangle's
    upward unit normal and its cell's Surface id; on a miss (0, t_max, 0, 0, 0).

    For a lane group, the walk runs until every lane's ray is done; a finished lane's results are
    kept (masked), so each lane gets exactly its own ray's answer.
    """
    nx = heights.shape[0]
    ny = heights.shape[1]
    o_x, o_y, o_z = row(o, 0), row(o, 1), row(o, 2)
    d_x, d_y, d_z = row(d, 0), row(d, 1), row(d, 2)
    gx0 = (o_x - ox) / cell
    gy0 = (o_y - oy) / cell
    inside = (gx0 >= -EDGE_SLACK) & (gx0 <= nx - 1 + EDGE_SLACK) & (gy0 >= -EDGE_SLACK) & (gy0 <= ny - 1 + EDGE_SLACK)
    inside &= t_max >= 0.0
    # Rays that miss anyway start at the grid origin, keeping all arithmetic below finite.
    gx0 = ti.select(inside, gx0, 0.0)
    gy0 = ti.select(inside, gy0, 0.0)
    # Direction in cells per metre of ray.
    move_x = ti.abs(d_x) > _STILL * cell
    move_y = ti.abs(d_y) > _STILL * cell
    dgx = ti.select(move_x, d_x / cell, 0.0)
    dgy = ti.select(move_y, d_y / cell, 0.0)
    inv_x = 1.0 / ti.select(move_x, dgx, 1.0)
    inv_y = 1.0 / ti.select(move_y, dgy, 1.0)
    step_x = ti.select(dgx > 0.0, 1, -1)
    step_y = ti.select(dgy > 0.0, 1, -1)
    # Next grid line ahead on each axis; crossing times are recomputed from these integers rather
    # than accumulated, so they carry no drift.
    line_x = ti.select(dgx > 0.0, ti.cast(ti.floor(gx0), ti.i32) + 1, ti.cast(ti.ceil(gx0), ti.i32) - 1)
    line_y = ti.select(dgy > 0.0, ti.cast(ti.floor(gy0), ti.i32) + 1, ti.cast(ti.ceil(gy0), ti.i32) - 1)
    # The ray's xy projection leaves the (convex) grid at t_exit; nothing after it can hit.
    exit_x = ti.select(move_x, (ti.select(dgx > 0.0, nx - 1.0, 0.0) - gx0) * inv_x, t_max)
    exit_y = ti.select(move_y, (ti.select(dgy > 0.0, ny - 1.0, 0.0) - gy0) * inv_y, t_max)
    t_end = ti.max(ti.min(t_max, ti.min(exit_x, exit_y)), 0.0)
    # Segments between line crossings: at most one per crossing of either axis plus one; the L1
    # length counts both axes' crossings, the constant covers the last segment and rounding.
    crossings = ti.min(t_end * (ti.abs(dgx) + ti.abs(dgy)), ti.cast(nx + ny, ti.f32))
    n_segments = ti.select(inside, ti.cast(crossings, ti.i32) + 4, 0)

    hit = n_segments * 0
    t_hit = t_max
    a_hit = t_max * 0.0
    b_hit = t_max * 0.0
    surface = hit
    t_a = t_max * 0.0
    active = n_segments > 0
    for s in range(lane_max(n_segments)):
        active &= s < n_segments
        t_x, t_y, t_b, i, j, u0, v0, t_c = _walk_segment(gx0, gy0, dgx, dgy, move_x, move_y, inv_x, inv_y, line_x,
                                                          line_y, t_a, t_max, t_end, nx, ny)
        found_1, t_1, a_1, b_1 = _piece(heights, i, j, u0, v0, dgx, dgy, o_z, d_z, t_a, t_c)
        found_2, t_2, a_2, b_2 = _piece(heights, i, j, u0, v0, dgx, dgy, o_z, d_z, t_c, t_b)
        now = active & (found_1 | found_2)
        hit = ti.select(now, 1, hit)
        t_hit = ti.select(now, ti.select(found_1, t_1, t_2), t_hit)
        a_hit = ti.select(now, ti.select(found_1, a_1, a_2), a_hit)
        b_hit = ti.select(now, ti.select(found_1, b_1, b_2), b_hit)
        surface = ti.select(now, gather(surfaces, i, j), surface)
        active &= (now == 0) & (t_b < t_end)
        if not any_lane(active):
            break
        line_x += ti.select(t_x <= t_b, step_x, 0)
        line_y += ti.select(t_y <= t_b, step_y, 0)
        t_a = t_b
    f = ti.cast(hit, ti.f32)
    n = plane_normal(a_hit, b_hit, cell)
    normal = vec3(ti.select(hit != 0, row(n, 0), 0.0), ti.select(hit != 0, row(n, 1), 0.0),
                  ti.select(hit != 0, row(n, 2), 0.0))
    point = vec3((o_x + t_hit * d_x) * f, (o_y + t_hit * d_y) * f, (o_z + t_hit * d_z) * f)
    return hit, t_hit, point, normal, surface


# [m] the tire circle must lift the centre above where the single ray put it by more than this to
# count: on ground the ray already rests on, the two differ by f32 rounding only.
LIFT_TOLERANCE = 1e-4


@ti.func
def _profile_piece(heights: ti.template(), i, j, u0, v0, ux, uy, radius, p0, p1):
    """max over t in [p0, p1] of h(t) + √(r² − (t − r)²) on one triangle plane of cell (i, j)
    (the one holding the piece's midpoint), h linear in t: returns (value, t). The function is
    concave, so its maximum is where its slope vanishes, x = m·r/√(1 + m²) (x = t − r, m = dh/dt),
    clamped into the piece."""
    pm = 0.5 * (p0 + p1)
    h00, a, b = _plane(heights, i, j, u0 + pm * ux >= v0 + pm * uy)
    m = a * ux + b * uy
    t = ti.math.clamp(radius + m * radius / ti.sqrt(1.0 + m * m), p0, p1)
    x = t - radius
    return h00 + a * (u0 + t * ux) + b * (v0 + t * uy) + ti.sqrt(ti.max(radius * radius - x * x, 0.0)), t


@ti.func
def tire_profile(heights: ti.template(), surfaces: ti.template(), cell, ox, oy, cx, cy, dx, dy, radius):
    """The lowest height of a tire's centre [m] at which its circle (radius r, in the vertical
    plane through (cx, cy) along the horizontal unit direction (dx, dy)) clears the terrain:
    z* = max over x in [−r, r] of h(cx + x·dx, cy + x·dy) + √(r² − x²), exact on the
    triangulation. The terrain under the tire's footprint is walked cell by cell (2-D DDA, as
    ``raycast``), each cell in the pieces its diagonal splits it into; on each piece h is linear,
    so the maximum is ``_profile_piece``'s. Points off the grid are left out.

    Returns (found: i32, z* [m], x* [m] where it is reached, surface: i32 there); (0, 0, 0, 0) if
    the footprint misses the grid.
    """
    nx = heights.shape[0]
    ny = heights.shape[1]
    gx0 = (cx - radius * dx - ox) / cell
    gy0 = (cy - radius * dy - oy) / cell
    move_x = ti.abs(dx) > _STILL
    move_y = ti.abs(dy) > _STILL
    ux = ti.select(move_x, dx / cell, 0.0)
    uy = ti.select(move_y, dy / cell, 0.0)
    inv_x = 1.0 / ti.select(move_x, ux, 1.0)
    inv_y = 1.0 / ti.select(move_y, uy, 1.0)
    # The footprint t in [0, 2r] clipped to the grid, axis by axis.
    t_lo = ti.max(ti.select(move_x, ti.min(-gx0 * inv_x, (nx - 1.0 - gx0) * inv_x), 0.0),
                  ti.select(move_y, ti.min(-gy0 * inv_y, (ny - 1.0 - gy0) * inv_y), 0.0))
    t_hi = ti.min(ti.select(move_x, ti.max(-gx0 * inv_x, (nx - 1.0 - gx0) * inv_x), 2.0 * radius),
                  ti.select(move_y, ti.max(-gy0 * inv_y, (ny - 1.0 - gy0) * inv_y), 2.0 * radius))
    t_lo = ti.max(t_lo, 0.0)
    t_hi = ti.min(t_hi, 2.0 * radius)
    inside = ((t_lo < t_hi) & (move_x | ((gx0 >= 0.0) & (gx0 <= nx - 1.0)))
              & (move_y | ((gy0 >= 0.0) & (gy0 <= ny - 1.0))))
    step_x = ti.select(ux > 0.0, 1, -1)
    step_y = ti.select(uy > 0.0, 1, -1)
    gxa = gx0 + t_lo * ux
    gya = gy0 + t_lo * uy
    line_x = ti.select(ux > 0.0, ti.cast(ti.floor(gxa), ti.i32) + 1, ti.cast(ti.ceil(gxa), ti.i32) - 1)
    line_y = ti.select(uy > 0.0, ti.cast(ti.floor(gya), ti.i32) + 1, ti.cast(ti.ceil(gya), ti.i32) - 1)
    n_segments = ti.select(inside, ti.cast((t_hi - t_lo) * (ti.abs(ux) + ti.abs(uy)), ti.i32) + 4, 0)
    found = n_segments * 0
    best = radius * 0.0
    t_best = radius * 0.0
    surface = found
    t_a = t_lo
    active = n_segments > 0
    for s in range(lane_max(n_segments)):
        active &= s < n_segments
        t_x, t_y, t_b, i, j, u0, v0, t_c = _walk_segment(gx0, gy0, ux, uy, move_x, move_y, inv_x, inv_y, line_x,
                                                          line_y, t_a, t_hi, t_hi, nx, ny)
        g1, s1 = _profile_piece(heights, i, j, u0, v0, ux, uy, radius, t_a, t_c)
        g2, s2 = _profile_piece(heights, i, j, u0, v0, ux, uy, radius, t_c, t_b)
        g, t_g = ti.select(g2 > g1, g2, g1), ti.select(g2 > g1, s2, s1)
        better = active & ((found == 0) | (g > best))
        found = ti.select(better, 1, found)
        best = ti.select(better, g, best)
        t_best = ti.select(better, t_g, t_best)
        surface = ti.select(better, gather(surfaces, i, j), surface)
        active &= t_b < t_hi
        if not any_lane(active):
            break
        line_x += ti.select(t_x <= t_b, step_x, 0)
        line_y += ti.select(t_y <= t_b, step_y, 0)
        t_a = t_b
    return found, best, ti.select(found != 0, t_best - radius, 0.0), surface  # (0, 0, 0, 0) on a miss, as documented


@ti.func
def tire_contact(heights: ti.template(), surfaces: ti.template(), cell, ox, oy, mount, axis, forward, side,
                 rest, radius, width, sections):
    """Tire shape contact (sim model): the spring length L that keeps the tire — a cylinder of
    ``radius`` and ``width`` whose centre slides along the strut — out of the terrain.

    Across the width, max(sections, 1) sections at y in [−width/2, width/2] (y = 0 for one). In
    each: the classic model's ray from mount + y·side along the strut axis (length rest + r) gives
    L0 = t − r (rest on a miss); for sections >= 1, then, the section's circle in the vertical plane
    along the wheel's heading is tested exactly against the terrain under it (``tire_profile``):
    its centre must be at least at z*, L = (z* − z_mount)/a_z along the strut (a_z its vertical
    component; the centre's small horizontal shift as it moves along a tilted strut is left out).
    The spring takes the smallest L of all (sections within LIFT_TOLERANCE of it tie: their
    contact points and normals are averaged, so on even ground the tire pushes at its middle);
    the contact normal is the tread's radius through the contact point (a cylinder touching an
    edge is pushed along it), the bottom ray's ground normal where the circle adds nothing. So a
    tire meets a bump's edge where its circle does and rides up it, instead of clipping through
    until its single ray reaches the edge; on smooth ground it rests as the single ray puts it.
    sections = 0 is the classic single ray exactly; otherwise one ray and one walk per section.

    forward, side: unit vectors perpendicular to the axis (the wheel's rolling and axle
    directions). Returns (hit, L [m], point, normal, surface) of the section that sets L; on a
    miss (0, rest, 0, 0, 0).
    """
    hit = ti.cast(rest * 0.0, ti.i32)
    best = rest
    point = zero3(mount)
    normal = zero3(mount)
    surface = hit
    fx, fy = row(forward, 0), row(forward, 1)
    inv = 1.0 / (ti.sqrt(fx * fx + fy * fy) + 1e-12)  # the heading, as Vector.normalized(1e-12)
    hx, hy = inv * fx, inv * fy
    n = ti.max(sections, 1)
    tied = hit  # sections within LIFT_TOLERANCE of the best: their contacts are averaged (on flat
    point_sum = zero3(mount)  # ground every section ties, and the force must act at the tire's
    normal_sum = zero3(mount)  # middle, not at its first edge)
    circle = (sections > 0) & (row(axis, 2) < -0.5)  # the strut points down: the centre rises as L shrinks
    for j in range(lane_max(n)):
        section = j < n
        o = mount + scale(side, ti.select(n > 1, width * (j / ti.max(n - 1, 1) - 0.5), 0.0))
        h_j, t0, p_j, n_j, s_j = raycast(heights, surfaces, cell, ox, oy, o, axis, rest + radius)
        base = ti.select(h_j != 0, t0 - radius, rest)
        l_j = base
        if any_lane(section & circle):
            centre = o + scale(axis, base)
            cx, cy, cz = row(centre, 0), row(centre, 1), row(centre, 2)
            found, z_need, x_c, sf = tire_profile(heights, surfaces, cell, ox, oy, cx, cy, hx, hy, radius)
            lift = circle & (found != 0) & (z_need > cz + LIFT_TOLERANCE)
            contact = vec3(cx + x_c * hx, cy + x_c * hy, z_need - ti.sqrt(ti.max(radius * radius - x_c * x_c, 0.0)))
            h_j = ti.select(lift, 1, h_j)
            l_j = ti.select(lift, (z_need - row(o, 2)) / row(axis, 2), l_j)
            p_j = select_v(lift, contact, p_j)
            s_j = ti.select(lift, sf, s_j)
            n_j = select_v(lift, normalized(vec3(cx, cy, z_need) - contact, 1e-12), n_j)
        counts = section & (h_j != 0)
        first = counts & ((hit == 0) | (l_j < best - LIFT_TOLERANCE))
        tie = counts & (first == 0) & (l_j <= best + LIFT_TOLERANCE)
        hit = ti.select(first, 1, hit)
        best = ti.select(first, l_j, ti.select(tie, ti.min(best, l_j), best))
        point = select_v(first, p_j, point)
        normal = select_v(first, n_j, normal)
        surface = ti.select(first, s_j, surface)
        tied = ti.select(first, 1, ti.select(tie, tied + 1, tied))
        point_sum = select_v(first, p_j, select_v(tie, point_sum + p_j, point_sum))
        normal_sum = select_v(first, n_j, select_v(tie, normal_sum + n_j, normal_sum))
    several = tied > 1
    point = select_v(several, div3(point_sum, ti.cast(ti.max(tied, 1), ti.f32)), point)
    normal = select_v(several, normalized(normal_sum, 1e-12), normal)
    return hit, best, point, normal, surface
