"""The chassis: a 6-DOF rigid body (quaternion x, y, z, w) and its box's contact with the terrain.

Integration is semi-implicit (symplectic) Euler with a fixed step: v ← v + Δt·F/m, x ← x + Δt·v;
in body axes ω ← ω + Δt·I⁻¹(τ − ω × Iω), then q ← normalise(q + ½Δt·(ω, 0) ⊗ q) with ω in world
axes.

Body-box contact (our addition; the spec has none): each of the box's 8 corners that is below the
terrain is pushed out along the ground normal by a spring-damper (per corner k = m·ω_c²/4,
ζ = 0.7 — so a car resting on 4 corners oscillates at ω_c = 60 rad/s, well inside the stability
bound of any step below 10 ms) that can push but never pull, with Coulomb friction
μ_c·surface multiplier, capped so it never reverses the corner's sliding within a step.

Each function takes one car's values (vec3, a 3×3 rotation) or a lane group's (W-vectors, (3, W)
vectors, a (9, W) rotation; :mod:`bitshox_ti.physics.lanes`): the same arithmetic either way.
"""

import taichi as ti

from .lanes import (
    any_lane,
    cross,
    dot,
    gather,
    gather1,
    is_lane3,
    load,
    local_rows,
    norm,
    normalized,
    rotate,
    rotate_t,
    row,
    scale,
    select_v,
    store,
    vec3,
    zero3,
)
from .raycast import cell_index, plane_normal, terrain_plane
from .tires import stop_limit

CONTACT_OMEGA = 60.0  # [rad/s] body-box contact natural frequency on 4 corners
CONTACT_ZETA = 0.7  # body-box contact damping ratio
BODY_FRICTION = 0.5  # body-on-ground friction coefficient on tarmac (× surface multiplier)
GRAVITY = 9.81  # [m/s²], along −Z


@ti.func
def quat_to_matrix(q):
    """Rotation matrix (body → world) of a unit quaternion (x, y, z, w): 3×3 for one car, (9, W)
    (row 3·i + j: element (i, j)) for a lane group's (4, W) quaternions."""
    x, y, z, w = row(q, 0), row(q, 1), row(q, 2), row(q, 3)
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - z * w)
    r02 = 2 * (x * z + y * w)
    r10 = 2 * (x * y + z * w)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - x * w)
    r20 = 2 * (x * z - y * w)
    r21 = 2 * (y * z + x * w)
    r22 = 1 - 2 * (x * x + y * y)
    if ti.static(is_lane3(q)):
        return ti.Matrix.rows([r00, r01, r02, r10, r11, r12, r20, r21, r22])
    else:
        return ti.Matrix([[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]])


@ti.func
def quat_integrate(q, omega, dt):
    """q + ½Δt·(ω, 0) ⊗ q, normalised (ω in world axes)."""
    wx, wy, wz = row(omega, 0), row(omega, 1), row(omega, 2)
    x, y, z, w = row(q, 0), row(q, 1), row(q, 2), row(q, 3)
    h = 0.5 * dt
    x2 = x + h * (wx * w + wy * z - wz * y)
    y2 = y + h * (wy * w + wz * x - wx * z)
    z2 = z + h * (wz * w + wx * y - wy * x)
    w2 = w + h * -(wx * x + wy * y + wz * z)
    inv = 1 / ti.sqrt(x2 * x2 + y2 * y2 + z2 * z2 + w2 * w2)  # Vector.normalized: q times 1/|q|
    if ti.static(is_lane3(q)):
        return ti.Matrix.rows([inv * x2, inv * y2, inv * z2, inv * w2])
    else:
        return ti.Vector([inv * x2, inv * y2, inv * z2, inv * w2])


@ti.func
def integrate(pos, q, r, vel, omega, force, torque, inv_mass, inertia, inv_inertia, dt):
    """One semi-implicit Euler step of the rigid body; force/torque about the COM, world axes.

    Gravity is added here. r: quat_to_matrix(q). inertia, inv_inertia: principal moments in body
    axes (vec3).
    """
    a = scale(force, inv_mass)
    vel = vel + dt * vec3(row(a, 0) + 0.0, row(a, 1) + 0.0, row(a, 2) + -GRAVITY)
    pos = pos + dt * vel
    w_b = rotate_t(r, omega)
    t_b = rotate_t(r, torque)
    w_b = w_b + dt * inv_inertia * (t_b - cross(w_b, inertia * w_b))
    omega = rotate(r, w_b)
    q = quat_integrate(q, omega, dt)
    return pos, q, vel, omega


@ti.func
def corner_offset(box_center, box_half, corner):
    """The box corner numbered by the bits of ``corner`` (x: bit 0, y: 1, z: 2), body frame:
    box_center + (±1, ±1, ±1)·box_half."""
    sx = ti.cast(corner & 1, ti.f32) * 2.0 - 1.0
    sy = ti.cast((corner >> 1) & 1, ti.f32) * 2.0 - 1.0
    sz = ti.cast((corner >> 2) & 1, ti.f32) * 2.0 - 1.0
    return vec3(row(box_center, 0) + sx * row(box_half, 0), row(box_center, 1) + sy * row(box_half, 1),
                row(box_center, 2) + sz * row(box_half, 2))


@ti.func
def terrain_surface(surfaces: ti.template(), cell, ox, oy, x, y):
    """Surface id of the cell holding (x, y), clamped to the grid."""
    i = cell_index((x - ox) / cell, surfaces.shape[0])
    j = cell_index((y - oy) / cell, surfaces.shape[1])
    return gather(surfaces, i, j)


@ti.func
def inv_mass_at(arm, direction, r, inv_mass, inv_inertia):
    """1/m_eff of the body at a point ``arm`` from the COM (world) along a unit direction:
    1/m + (arm × d)ᵀ·I⁻¹·(arm × d), the inertia in body axes (r: body → world)."""
    u = rotate_t(r, cross(arm, direction))
    e = u * u * inv_inertia
    return inv_mass + (row(e, 0) + row(e, 1) + row(e, 2))


@ti.func
def box_contact(heights: ti.template(), surfaces: ti.template(), surf_mu: ti.template(), cell, ox, oy,
                pos, r, vel, omega, box_center, box_half, inv_mass, inv_inertia, k, c, dt):
    """Force and torque [N, N·m] (world axes, about the COM) of the box corners on the terrain."""
    force = zero3(pos)
    torque = zero3(pos)
    # Corners below the ground share the friction cap: each may stop 1/n of its point's motion.
    n_in = ti.cast(row(pos, 0) * 0.0, ti.i32)
    every = n_in == 0  # every lane
    # Each corner's ground (touching, height, the plane's slopes), kept for the force pass: rows
    # 4·corner + k. The normal waits for the force pass: most corners never touch.
    ground = local_rows(pos, 32)
    for corner in range(8):
        p = pos + rotate(r, corner_offset(box_center, box_half, corner))
        inside, h, a, b = terrain_plane(heights, cell, ox, oy, row(p, 0), row(p, 1))
        touch = (inside != 0) & (row(p, 2) < h)
        n_in += ti.select(touch, 1, 0)
        store(ground, n_in, every, 4 * corner, ti.cast(touch, ti.f32))
        store(ground, n_in, every, 4 * corner + 1, h)
        store(ground, n_in, every, 4 * corner + 2, a)
        store(ground, n_in, every, 4 * corner + 3, b)
    if any_lane(n_in > 0):
        for corner in range(8):
            touch = load(ground, n_in, 4 * corner) != 0.0
            if any_lane(touch):  # the force pass only for corners some lane has below the ground
                arm = rotate(r, corner_offset(box_center, box_half, corner))
                p = pos + arm
                h = load(ground, n_in, 4 * corner + 1)
                n = plane_normal(load(ground, n_in, 4 * corner + 2), load(ground, n_in, 4 * corner + 3), cell)
                depth = (h - row(p, 2)) * row(n, 2)
                v = vel + cross(omega, arm)
                vn = dot(v, n)
                fn = ti.max(k * depth - c * vn, 0.0)
                vt = v - scale(n, vn)
                speed = norm(vt)
                t_dir = normalized(vt, 1e-12)
                share = 1.0 / (n_in * inv_mass_at(arm, t_dir, r, inv_mass, inv_inertia))
                surface = terrain_surface(surfaces, cell, ox, oy, row(p, 0), row(p, 1))
                ft = stop_limit(BODY_FRICTION * gather1(surf_mu, surface) * fn, speed, share, dt)
                f = scale(n, fn) - scale(t_dir, ft)
                # Only the corners below the ground push (the others' values are discarded, not added).
                force = select_v(touch, force + f, force)
                torque = select_v(touch, torque + cross(arm, f), torque)
    return force, torque
