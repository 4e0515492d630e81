"""Sim-model resistances as pure Taichi functions: aerodynamic drag and downforce on the body,
and the tires' rolling resistance.

Drag F = −½·ρ·C_d·A·|v|·v at the centre of mass; downforce ½·ρ·C_L·A·v_x² along the body's −Z,
split between the axles (``downforce_front``), v_x the body's forward speed; ρ = AIR_DENSITY.
Rolling resistance: a torque c_rr·F_z·r against each wheel's spin (c_rr per surface,
surfaces.ROLLING_RESISTANCE), applied as Coulomb friction like the brakes (pacejka.wheel_step)
so that a car at rest feels none.
"""

import taichi as ti

from .lanes import norm, scale

AIR_DENSITY = 1.225  # [kg/m³] ISA sea level, 15 °C (ISO 2533)


@ti.func
def drag_force(vel, half_rho_cda):
    """−½·ρ·C_d·A·|v|·v [N]; ``half_rho_cda`` = ½·ρ·C_d·A [kg/m]."""
    return scale(vel, -half_rho_cda * norm(vel))


@ti.func
def downforce(v_forward, half_rho_cla):
    """½·ρ·C_L·A·v_x² [N] (magnitude, along the body's −Z)."""
    return half_rho_cla * v_forward * v_forward


@ti.func
def rolling_torque(c_rr, f_z, radius):
    """c_rr·F_z·r [N·m]: the rolling-resistance torque's magnitude."""
    return c_rr * f_z * radius
