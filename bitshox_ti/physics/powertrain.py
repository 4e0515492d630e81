"""Sim-model powertrain as pure Taichi functions: engine, automatic clutch, gearbox and
differentials (open, locked, limited-slip), from the engine's torque curve to each wheel's drive
torque. Angular speeds in rad/s (the spec fields' rpm are converted when packed), torques in N·m.

Engine: T_e = x·T_curve(ω_e) − (1 − x)·T_brake·ω_e/ω_red, with T_curve the full-throttle torque
table (linear between points, held flat beyond), x the effective throttle. Below idle an idle
governor opens the throttle (x rises linearly over IDLE_BAND below ω_idle); above the redline the
limiter cuts the fuel (x = 0). J_e·ω̇_e = T_e − T_clutch.

Automatic clutch: its capacity c·T_clutch,max with the engagement c rising from 0 at ω_idle to 1
at ω_launch (a centrifugal clutch: it slips while the engine is slow, so the car pulls away from
rest and never stalls), and c = 0 during a shift. The torque it passes is the one that would
bring the engine and gearbox input to the same speed within the step, limited by the capacity.

Gearbox and final drive: G = gear ratio × final drive (negative in reverse, 0 in neutral); the
driveline's input speed is ω_d = Σ_w k_w·ω_w and the drive torque at wheel w is
k_w·η·G·T_clutch, k_w the wheel's torque share (open differentials: ½ of its axle's share; the
centre differential gives the front axle ``centre_split``). Power balance fixes the same k_w as
the speed weights (Σ T_w·ω_w = T·ω_d).

Limited-slip and locked differentials add a locking torque between the two sides: the torque that
would equalise their speeds within the step, limited to preload + (bias − 1)/(bias + 1)·|T_in|
(a torque bias ratio T_high/T_low = bias when slipping), unlimited for a locked diff, 0 open.
"""

import taichi as ti

from .lanes import lane_max, load

IDLE_BAND = 0.1  # the idle governor's band, as a fraction of idle speed
DIFF_OPEN = 0  # differential type codes, as packed (spec.DiffType order)
DIFF_LOCKED = 1
DIFF_LSD = 2
LOCKED_LIMIT = 1e9  # [N·m] a locked differential's locking torque limit (unlimited in practice)


@ti.func
def curve_torque(p: ti.template(), row, col_n, col_x, col_y, x):
    """Linear interpolation in a table of up to 16 points (x increasing), flat beyond its ends: row
    ``row`` of ``p`` (a lane group's rows: lanes.load)."""
    n = ti.cast(load(p, row, col_n), ti.i32)
    y = load(p, row, col_y)
    for k in range(1, lane_max(n)):
        x0 = load(p, row, col_x + k - 1)
        x1 = load(p, row, col_x + k)
        t = ti.min((x - x0) / (x1 - x0), 1.0)
        y0 = load(p, row, col_y + k - 1)
        y = ti.select((k < n) & (x > x0), y0 + t * (load(p, row, col_y + k) - y0), y)
    return y


@ti.func
def effective_throttle(throttle, omega_e, idle, redline):
    """x: the driver's throttle, raised by the idle governor below idle, 0 above the redline."""
    governor = ti.math.clamp((idle - omega_e) / (IDLE_BAND * idle), 0.0, 1.0)
    return ti.select(omega_e > redline, 0.0, ti.max(throttle, governor))


@ti.func
def engine_torque(x, full, omega_e, brake_torque, redline):
    """T_e = x·T_curve − (1 − x)·T_brake·ω_e/ω_red [N·m]; full = T_curve(ω_e)."""
    return x * full - (1.0 - x) * brake_torque * ti.max(omega_e, 0.0) / redline


@ti.func
def clutch_engagement(omega_e, idle, launch, shifting):
    """c in [0, 1]: 0 up to idle, 1 from the launch speed, 0 while shifting."""
    c = ti.math.clamp((omega_e - idle) / (launch - idle), 0.0, 1.0)
    return ti.select(shifting, 0.0, c)


@ti.func
def sync_torque(speed_difference, inv_inertia_sum, limit, dt):
    """The torque that would remove ``speed_difference`` [rad/s] between two inertias within one
    step, clamped to ±limit: clamp(Δω/(Δt·(1/J_a + 1/J_b)), −limit, limit)."""
    return ti.math.clamp(speed_difference / (dt * inv_inertia_sum), -limit, limit)


@ti.func
def lock_limit(kind, preload, lock_k, torque_in):
    """A differential's locking torque limit [N·m]: 0 open, unlimited locked, preload +
    (bias − 1)/(bias + 1)·|T_in| for an lsd (``lock_k`` = (bias − 1)/(bias + 1))."""
    lsd = preload + lock_k * ti.abs(torque_in)
    return ti.select(kind == DIFF_LOCKED, LOCKED_LIMIT, ti.select(kind == DIFF_LSD, lsd, 0.0))
