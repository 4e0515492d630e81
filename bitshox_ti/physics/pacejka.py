"""Sim-model tires: the Magic Formula (Pacejka), combined slip and the wheel's spin, as pure
Taichi functions.

Slips (SAE signs, the contact frame of the classic model: p forward, z left, in the ground plane):
  κ = (ω·r − v_x)/V,  α = atan(v_y/V),  V = max(|v_x|, V_LOW)
with v_x, v_y the wheel centre's velocity along p and z. The floor V_LOW is the low-speed
treatment: near standstill a small slip velocity already gives a large slip, so the tire acts as
Coulomb friction (its force saturates at the grip) and the step's "stop limit" (the force that
stops the slip within one step, as for the classic brakes) takes over: a car at rest neither
jitters nor creeps, and holds where its grip can hold it. V_LOW is small enough that this limit
binds on every surface at dt <= 5 ms (V_LOW < B·C·D·g·dt for ice's coefficients: 0.039 m/s).

Pure slip (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed. 2012, §4.3.2, eq. 4.49):
  y(x) = D·sin(C·atan(B·x − E·(B·x − atan(B·x))))
with one coefficient set per surface (surfaces.MAGIC_FORMULA) for both directions; D is the peak
friction coefficient, scaled by the tire's ``friction`` and by load sensitivity
  μ(F_z) = D·friction·max(1 − ε·(F_z − F_z0)/F_z0, 0.1), F_z0 the wheel's static load.

Combined slip: the similarity method (Pacejka 2012 §4.3.2, "combined slip"): with one curve for
both directions, the force follows the combined slip s = √(κ² + tan²α)
  F = μ·F_z·y(min(s, 1))/D, along (κ, tan α)/s (opposing the sliding),
held at its full-slip value beyond s = 1 (``sliding_curve``).
Why: it reduces exactly to the pure-slip curves when either slip is zero (which the verification
tests check), never exceeds the friction circle μ·F_z, lets a braking tire lose side force as
its slip grows (a locked wheel slides where it points, not where it is steered), and costs one
square root beyond the pure curve; the combined Magic Formula needs coefficients that are not
published per surface.

The wheel spin ω and the tire's longitudinal force are integrated implicitly together with the
body's share of the car (the tire's slip stiffness makes them stiff at low speed; see
``wheel_step``).
"""

import taichi as ti

from . import approx

V_LOW = 0.03  # [m/s] slip denominator floor (module docstring)
V_STICK = 0.1  # [m/s] below this ground speed a tire that can hold without sliding sticks (wheel_step)
K_STICK = 1e9  # [N·s/m] the stuck tire's secant: wheel_step's limit of an infinitely stiff tire
LOAD_FLOOR = 0.1  # the load-sensitivity factor never drops below this
FULL_SLIP = 1.0  # combined slip at which a tire fully slides (sliding_curve)


@ti.func
def magic_formula(x, b, c, d, e):
    """y = D·sin(C·atan(B·x − E·(B·x − atan(B·x)))), Pacejka 2012 eq. 4.49 (bitshox_ti.physics.approx's
    inline arctangent and sine)."""
    bx = b * x
    return d * approx.sin(c * approx.atan(bx - e * (bx - approx.atan(bx))))


@ti.func
def slip_speed(v_x):
    """V = max(|v_x|, V_LOW) [m/s], the slips' denominator."""
    return ti.max(ti.abs(v_x), V_LOW)


@ti.func
def slip_ratio(omega, radius, v_x):
    """κ = (ω·r − v_x)/V: > 0 driving (the tread runs faster than the ground), −1 locked."""
    return (omega * radius - v_x) / slip_speed(v_x)


@ti.func
def slip_angle_tan(v_y, v_x):
    """tan α = v_y/V: α > 0 while the contact slides to the left (z)."""
    return v_y / slip_speed(v_x)


@ti.func
def load_mu(mu, f_z, f_z0, eps):
    """μ(F_z) = μ·max(1 − ε·(F_z − F_z0)/F_z0, LOAD_FLOOR): load sensitivity."""
    return mu * ti.max(1.0 - eps * (f_z - f_z0) / f_z0, LOAD_FLOOR)


@ti.func
def sliding_curve(s, b, c, e):
    """y(min(s, FULL_SLIP))/D: the unit curve, held at its full-slip value beyond it. A wheel
    locked (κ = −1) or at a 45° slip angle already slides; the formula's own tail beyond (toward
    D·sin(C·π/2), 0.16·D on dry tarmac, 0 for C = 2) is outside the range it is fitted to, and
    would leave a tire spinning at a standing start (κ of 10-1000 at the low-speed floor V_LOW)
    with no grip at all."""
    return magic_formula(ti.min(s, FULL_SLIP), b, c, 1.0, e)


@ti.func
def combined_force(kappa, tan_a, b, c, e, mu_fz):
    """(F_x, F_y) [N] along p and z: similarity-method combined slip, μ·F_z = ``mu_fz``,
    tan_a = tan α = v_y/V.

    F_x drives forward for κ > 0; F_y pushes right (−z) for α > 0 (it opposes the sliding)."""
    s = ti.sqrt(kappa * kappa + tan_a * tan_a)
    f = mu_fz * sliding_curve(s, b, c, e) / ti.max(s, 1e-9)  # the curve's secant, per unit slip
    return f * kappa, -f * tan_a


@ti.func
def slip_secant(s, b, c, e, mu_fz):
    """F(s)/s [N per unit slip]: the secant of the combined curve at slip s (B·C·D·F_z at s = 0)."""
    return ti.select(s > 1e-6, mu_fz * sliding_curve(s, b, c, e) / ti.max(s, 1e-9), mu_fz * b * c)


@ti.func
def _turning(omega, inertia, radius, v_x, drive, t, k, mass_share, dt):
    """wheel_step's turning wheel under a resisting torque t: (ω', F) with
    F = k·(ω·r − v_x + Δt·r·(T_drive − t)/I)/(1 + k·Δt·(r²/I + 1/m_s)), ω' = ω + Δt·(T_drive − t − r·F)/I."""
    f = k * (omega * radius - v_x + dt * radius * (drive - t) / inertia) / (
        1.0 + k * dt * (radius * radius / inertia + 1.0 / mass_share))
    return omega + dt * (drive - t - radius * f) / inertia, f


@ti.func
def wheel_step(omega, inertia, radius, v_x, drive, resist, k, mass_share, dt):
    """One step of a wheel's spin ω and its tire's longitudinal force F_x, implicit in both.

    The wheel, the body's share m_s of the car at the contact, and the tire along its secant
    k = S/V [N·s/m] (the curve's force per unit slip velocity at the current slip):
      I·(ω' − ω) = Δt·(T_drive − r·F − T),  v_x' = v_x + Δt·F/m_s,  F = k·(ω'·r − v_x'),
    with v_x the contact's velocity at the step's end without tire forces and T the resisting
    torque (brakes, handbrake, rolling resistance): Coulomb friction, |T| <= ``resist``. The wheel
    stays locked (ω' = 0) while the torque that holds it,
      T_hold = T_drive − r·F_lock + I·ω/Δt,  F_lock = −k·v_x/(1 + k·Δt/m_s),
    is within ±resist; otherwise T = ±resist and
      F = k·(ω·r − v_x + Δt·r·(T_drive − T)/I)/(1 + k·Δt·(r²/I + 1/m_s)).
    Backward Euler in both bodies: stable at any tire stiffness, and the wheel feels exactly the
    force the body gets. As k grows F tends to the force that stops the slip within the step:
    the static friction of a tire at rest (``tire_step``).
    Returns (ω' [rad/s], F [N] along p, T [N·m] applied, signed against the spin)."""
    f_lock = -k * v_x / (1.0 + k * dt / mass_share)
    t_hold = drive - radius * f_lock + inertia * omega / dt
    locked = ti.abs(t_hold) <= resist
    t = ti.math.clamp(t_hold, -resist, resist)
    w_roll, f_roll = _turning(omega, inertia, radius, v_x, drive, t, k, mass_share, dt)
    return ti.select(locked, 0.0, w_roll), ti.select(locked, f_lock, f_roll), t


@ti.func
def tire_step(omega, inertia, radius, v_x, drive, resist, k, mass_share, grip, dt):
    """wheel_step with static friction: below V_STICK a tire whose stuck force (k = K_STICK: no
    slip within the step) stays within its grip ``grip`` = μ·F_z sticks, so a held car neither
    creeps nor jitters (a finite secant would let it creep at the slip its force needs, g·sinθ·Δt/
    (k·Δt/m_s) on a slope); otherwise the tire slips along its Magic Formula secant k."""
    w_s, f_s, t_s = wheel_step(omega, inertia, radius, v_x, drive, resist, K_STICK, mass_share, dt)
    w_k, f_k, t_k = wheel_step(omega, inertia, radius, v_x, drive, resist, k, mass_share, dt)
    stick = (ti.abs(v_x) < V_STICK) & (ti.abs(f_s) <= grip)
    return ti.select(stick, w_s, w_k), ti.select(stick, f_s, f_k), ti.select(stick, t_s, t_k)


@ti.func
def added_inertia(radius, k, mass_share, dt):
    """Δt·r²·k/(1 + k·Δt/m_s) [kg·m²]: what the tire's grip on the body adds to a wheel's inertia
    within a step (wheel_step's implicit term; r²·m_s for a stuck tire). The driveline's clutch and
    differentials size their locking torques with it."""
    return dt * radius * radius * k / (1.0 + k * dt / mass_share)


@ti.func
def abs_limit(omega, inertia, radius, v_x, drive, resist, k, mass_share, kappa_peak, dt):
    """An ideal ABS: the resisting torque (<= ``resist``) with which wheel_step leaves the wheel at
    the peak slip ω'·r = v_x'·(1 − κ_peak) (v_x' ≈ v_x: the body's share hardly moves in a step),
    or the full ``resist`` if that is not enough."""
    free, _f = _turning(omega, inertia, radius, v_x, drive, 0.0, k, mass_share, dt)
    d = 1.0 + k * dt * (radius * radius / inertia + 1.0 / mass_share)
    slope = (dt / inertia) * (1.0 - k * dt * radius * radius / (inertia * d))  # −dω'/dT
    target = v_x * (1.0 - kappa_peak) / radius
    needed = (free - target) / slope * ti.select(v_x >= 0.0, 1.0, -1.0)
    return ti.math.clamp(needed, 0.0, resist)
