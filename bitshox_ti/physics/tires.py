"""Tire forces as pure Taichi functions: throttle (spec §4.1), lateral (spec §4.3) and brakes.

The spec gives no brake law; ours (README, "Brakes"): each braked wheel in contact pushes along its
rolling direction p against the wheel's predicted longitudinal velocity with at most
b·brake_force, and never more than the tire's grip μ·|F_suspension| nor more than the force that
would stop that velocity within the step. So a braked car decelerates at Σ brake/m until it stops,
then holds (on a slope its tires can hold) with neither jitter nor creep, and braking never pushes
a car backwards.

Vectors are one car's vec3 or a lane group's (3, W) (:mod:`bitshox_ti.physics.lanes`), scalars alike.
"""

import taichi as ti

from .lanes import cross, dot, normalized, scale


@ti.func
def contact_forward(forward, n):
    """p: the wheel's (steered) forward direction projected onto the contact plane, normalised."""
    return normalized(forward - scale(n, dot(forward, n)), 1e-12)


@ti.func
def contact_lateral(n, p):
    """z: the wheel's lateral (left) direction in the contact plane, n × p."""
    return cross(n, p)


@ti.func
def throttle_force(p, x, k):
    """F_throttle = p·x·k [N], spec §4.1 (x: throttle in [0, 1]; k: max force)."""
    return scale(p, x * k)


@ti.func
def lateral_force(z, v_lateral, mu, f_suspension):
    """F_lateral = −z·v_lateral·μ·|F_suspension| [N], spec §4.3."""
    return scale(-z, v_lateral * mu * f_suspension)


@ti.func
def stop_limit(force, velocity, mass_share, dt):
    """Cap a force that opposes ``velocity`` at the one that stops it within a step.

    For scalar components along one axis: |force| ≤ mass_share·|velocity|/Δt. Explicit
    integration of a stiff velocity-proportional force would otherwise overshoot and oscillate.
    """
    cap = mass_share * ti.abs(velocity) / dt
    return ti.math.clamp(force, -cap, cap)


@ti.func
def brake_force(p, v_predicted, mass_share, dt, limit):
    """Brake force [N] along −p: −p·clamp(m_share·v_pred/Δt, −limit, limit)."""
    return scale(-p, ti.math.clamp(mass_share * v_predicted / dt, -limit, limit))
