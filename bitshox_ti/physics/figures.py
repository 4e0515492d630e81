"""A car's figures from its spec alone, by statics and simple estimates (no simulation): static axle
loads and spring compression, the integrator's stability number at a step, and what ``bitshox cars``
lists (braking, ride frequencies, 0-100 km/h, a sim car's power and torque peaks)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np

from ..model.spec import CarSpec
from ..model.surfaces import MAGIC_FORMULA, ROLLING_RESISTANCE, Surface
from .aero import AIR_DENSITY
from .body import GRAVITY

BUMP_OMEGA = 40.0  # [rad/s] bump-stop rate: k_bump = (mass/4)·BUMP_OMEGA²
STABILITY_BOUND = 4.0
STABILITY_WARN = 1.0


def stability_number(spec: CarSpec, dt: float) -> tuple[float, str]:
    """The largest (ω·Δt)² + 2·γ·Δt over the car's suspension corners, and which axle.

    Semi-implicit Euler on a corner's m·ẍ = −k·x − c·ẋ (ω² = k/m, γ = c/m, m the corner's static
    load / g) is stable iff (ω·Δt)² + 2·γ·Δt < 4 (trace/determinant of its step matrix). The
    stiffest state is bottomed out, spring and bump stop together (and, in roll, a sim car's
    anti-roll bar: 2·k_arb more at each wheel)."""
    worst, where = 0.0, ""
    for axle, load in zip(("front", "rear"), axle_loads(spec)):
        m = load / GRAVITY
        k = spec.axle("spring", axle) + spec.mass / 4 * BUMP_OMEGA**2 + 2 * (spec.axle("anti_roll", axle) or 0.0)
        number = k / m * dt * dt + 2 * spec.axle("damper", axle) / m * dt
        if number > worst:
            worst, where = number, axle
    return worst, where


def check_stability(specs: Sequence[CarSpec], dt: float) -> None:
    """Refuse specs whose suspension the integrator cannot keep stable at dt (ValueError with the
    number and the bound); warn when one is within a factor 4 of the bound."""
    seen = set()
    for i, spec in enumerate(specs):
        if id(spec) in seen:
            continue
        seen.add(id(spec))
        number, axle = stability_number(spec, dt)
        what = (f"car {i} ({spec.name}): the {axle} suspension (spring_{axle}={spec.axle('spring', axle):g} N/m, "
                f"damper_{axle}={spec.axle('damper', axle):g} N·s/m) at dt={dt:g} s has stability number "
                f"(ω·dt)² + 2·γ·dt = {number:.3g}")
        if number >= STABILITY_BOUND:
            raise ValueError(f"{what}; the integrator is stable only below {STABILITY_BOUND:g}: "
                             f"soften the spring or damper, or use a smaller dt")
        if number > STABILITY_WARN:
            warnings.warn(f"{what}, within a factor {STABILITY_BOUND / number:.2g} of the stability bound "
                          f"{STABILITY_BOUND:g}", RuntimeWarning, stacklevel=3)


def axle_loads(spec: CarSpec) -> tuple[float, float]:
    """[N] static load on one front and one rear wheel on level ground: m·g·(b/L)/2, m·g·(a/L)/2,
    a, b the distances from the centre of mass to the front and rear axles."""
    a = spec.wheelbase / 2 - spec.com_offset
    b = spec.wheelbase / 2 + spec.com_offset
    w = spec.mass * GRAVITY / 2
    return w * b / spec.wheelbase, w * a / spec.wheelbase


def static_compression(specs: Sequence[CarSpec]) -> np.ndarray:
    """(N, 4) [m] spring compression at rest on level ground: C = load/s_k (spec §4.2 at v_s = 0)."""
    specs, index = distinct(specs)
    out = np.zeros((len(specs), 4))
    for i, s in enumerate(specs):
        front, rear = axle_loads(s)
        out[i, :2] = front / s.spring_front
        out[i, 2:] = rear / s.spring_rear
    return out[index]



def distinct(specs: Sequence[CarSpec]) -> tuple[list[CarSpec], np.ndarray]:
    """The distinct spec objects of a fleet and each car's index into them (fleets share a few)."""
    first: dict[int, int] = {}
    index = np.fromiter((first.setdefault(id(s), len(first)) for s in specs), np.int64, len(specs))
    unique = [None] * len(first)
    for s in specs:
        unique[first[id(s)]] = s
    return unique, index


RPM = 2 * math.pi / 60  # [rad/s] per rpm


def car_figures(s) -> dict:
    """The key figures ``bitshox cars`` lists for a CarSpec: ``brake_g`` (4·brake_force/(m·g); a
    sim car's at most its dry-tarmac grip, Magic Formula D × friction on the static loads),
    ``ride_hz`` (front, rear: √(s_k·g/static wheel load)/2π), ``t100`` [s] 0-100 km/h, and for a
    sim car ``power_kw``, ``power_rpm``, ``torque_nm``, ``torque_rpm`` (the torque curve's peaks,
    linear between its points and flat up to the redline, as the engine model reads it; None for
    a classic car).

    0-100 km/h: classic, 100 km/h / (Σ powered throttle_force / m) (the spec's constant drive force,
    nothing else); sim, ``sim_sprint`` (an estimate: see there)."""
    ride = tuple(math.sqrt(s.axle("spring", ax) * GRAVITY / load) / (2 * math.pi)
                 for ax, load in zip(("front", "rear"), axle_loads(s)))
    out = {"brake_g": 4 * s.brake_force / (s.mass * GRAVITY), "ride_hz": ride,
           "power_kw": None, "power_rpm": None, "torque_nm": None, "torque_rpm": None}
    if s.model != "sim":
        out["t100"] = 100 / 3.6 / (sum(s.drive.powered) * s.throttle_force / s.mass)
        return out
    # A sim car's brakes lock beyond the grip: at most the dry-tarmac peak (D × friction, static loads).
    front, rear = axle_loads(s)
    grip = float(MAGIC_FORMULA[Surface.TARMAC][2]) * (s.friction_front * front + s.friction_rear * rear) * 2
    out["brake_g"] = min(out["brake_g"], grip / (s.mass * GRAVITY))
    rpm = np.unique(np.concatenate([np.linspace(s.engine_rpm[0], s.redline_rpm, 2001),
                                    [r for r in s.engine_rpm if r <= s.redline_rpm]]))
    torque = np.interp(rpm, s.engine_rpm, s.engine_torque)
    power = torque * rpm * RPM
    k, j = int(np.argmax(power)), int(np.argmax(torque))
    out.update(power_kw=float(power[k]) / 1000, power_rpm=float(rpm[k]), torque_nm=float(torque[j]),
               torque_rpm=float(rpm[j]), t100=sim_sprint(s))
    return out


def sim_sprint(s, speed: float = 100 / 3.6, dt: float = 0.002, limit: float = 60.0) -> float | None:
    """[s] from rest to ``speed`` [m/s] at full throttle on level dry tarmac, for a sim CarSpec, by a
    point-mass estimate of its powertrain (None if not reached within ``limit`` s): the engine's
    curve through the gearbox (the automatic's shift_up_rpm, no drive for shift_time per shift),
    η·G·T/r at the driven wheels, limited by traction at the tarmac Magic Formula peak (D ×
    friction_*) on the static wheel loads plus downforce (an open centre differential splits by
    centre_split); the clutch slipping at the engine speed where its capacity meets the engine's
    torque until the wheels catch up; drag, rolling resistance, and the wheels' and (clutch closed)
    the engine's inertia. No load transfer (which helps a rear-driven car and hurts a front-driven
    one), no load sensitivity, no wheel spin. Against the simulation's full-throttle sprint on flat
    tarmac (measured for the sim presets and the tests' AWD car): within 10% (sports_sim 8% slower
    than simulated, family_sim 4% faster)."""
    xs, ys = np.asarray(s.engine_rpm, float) * RPM, np.asarray(s.engine_torque, float)

    def curve(w):
        return float(np.interp(w, xs, ys))

    idle, launch, redline = s.idle_rpm * RPM, s.launch_rpm * RPM, s.redline_rpm * RPM
    w_slip = None  # the clutch slips while the engine turns slower than where c(ω)·T_clutch = T(ω)
    if s.clutch_torque >= curve(launch):
        lo, hi = idle, launch
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if (mid - idle) / (launch - idle) * s.clutch_torque < curve(mid) else (lo, mid)
        w_slip = hi
    powered = s.drive.powered
    radii = (s.tire_radius_front,) * 2 + (s.tire_radius_rear,) * 2
    r = float(np.mean([x for x, p in zip(radii, powered) if p]))
    peak = float(MAGIC_FORMULA[Surface.TARMAC][2])
    c_rr = float(ROLLING_RESISTANCE[Surface.TARMAC])
    front, rear = axle_loads(s)
    m = s.mass
    m_wheels = 2 * s.wheel_inertia_front / s.tire_radius_front ** 2 + 2 * s.wheel_inertia_rear / s.tire_radius_rear ** 2
    v = t = shift_left = 0.0
    gear = 1
    while v < speed:
        if t > limit:
            return None
        down = 0.5 * AIR_DENSITY * s.downforce_area * v * v
        grip_f = 2 * s.friction_front * peak * (front + s.downforce_front * down / 2)
        grip_r = 2 * s.friction_rear * peak * (rear + (1 - s.downforce_front) * down / 2)
        if s.drive.value == "awd":
            split = min(max(s.centre_split, 1e-6), 1 - 1e-6)
            grip = min(grip_f / split, grip_r / (1 - split)) if s.diff_centre.value == "open" else grip_f + grip_r
        else:
            grip = grip_f if s.drive.value == "fwd" else grip_r
        ratio = s.gear_ratios[gear - 1] * s.final_drive
        w_engine = v / r * ratio
        mass = m + m_wheels
        drive = 0.0
        if shift_left > 0:
            shift_left -= dt
        elif w_engine > s.shift_up_rpm * RPM and gear < len(s.gear_ratios):
            gear, shift_left = gear + 1, s.shift_time
            continue
        else:
            if w_slip is not None and w_engine < w_slip:
                torque = curve(w_slip)
            else:
                torque = min(curve(w_engine), s.clutch_torque) if w_engine <= redline else 0.0
                mass += s.engine_inertia * (ratio / r) ** 2
            drive = min(s.drivetrain_efficiency * ratio * torque / r, grip)
        v += (drive - 0.5 * AIR_DENSITY * s.drag_area * v * v - c_rr * m * GRAVITY) / mass * dt
        t += dt
    return t
