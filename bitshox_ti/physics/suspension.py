"""Suspension forces, spec §4.2, as pure Taichi functions.

C = clamp(L_rest − L_t, 0, L_rest); v_s = (L_{t−1} − L_t)/Δt;
F_spring = n·s_k·C; F_damping = n·s_d·v_s; F_suspension = F_spring + F_damping.

Two additions the spec leaves open, both documented in the README:
- a bump stop: past ``travel`` the spring bottoms out and a stiff stop adds k_bump·(C − travel);
- a tire pushes but cannot pull: a damper rebounding faster than the spring pushes would pull the
  car into the ground, so the net normal force is clamped at zero (the wheel simply unloads).

n is one car's vec3 or a lane group's (3, W) (:mod:`bitshox_ti.physics.lanes`), the other values alike.
"""

import taichi as ti

from .lanes import dot, scale


@ti.func
def spring_length(hit, t, radius, rest):
    """L_t [m]: hit distance minus tire radius; full droop (L_rest) when the ray misses."""
    return ti.select(hit != 0, t - radius, rest)


@ti.func
def compression(rest, length):
    """C = clamp(L_rest − L_t, 0, L_rest) [m]."""
    return ti.math.clamp(rest - length, 0.0, rest)


@ti.func
def spring_speed(prev_length, length, dt):
    """v_s = (L_{t−1} − L_t)/Δt [m/s], positive while compressing."""
    return (prev_length - length) / dt


@ti.func
def spring_force(n, s_k, c):
    """F_spring = n·s_k·C [N]."""
    return scale(n, s_k * c)


@ti.func
def damping_force(n, s_d, v_s):
    """F_damping = n·s_d·v_s [N]."""
    return scale(n, s_d * v_s)


@ti.func
def bump_stop_force(n, k_bump, c, travel):
    """Bump stop [N]: n·k_bump·max(C − travel, 0)."""
    return scale(n, k_bump * ti.max(c - travel, 0.0))


@ti.func
def suspension_force(n, s_k, s_d, c, v_s, k_bump, travel):
    """F_suspension = F_spring + F_damping (+ bump stop), push-only: n·max(n·ΣF, 0) [N]."""
    f = spring_force(n, s_k, c) + damping_force(n, s_d, v_s) + bump_stop_force(n, k_bump, c, travel)
    return scale(n, ti.max(dot(f, n), 0.0))


@ti.func
def anti_roll_force(k_arb, c_left, c_right):
    """Anti-roll bar (sim model): F = k_arb·(C_left − C_right) [N], added to the left wheel's
    normal force and taken from the right's. The bar twists by the difference of the two
    compressions; it adds k_arb·t² of roll stiffness to the axle's k_s·t²/2 (t: track) and none
    in heave."""
    return k_arb * (c_left - c_right)
