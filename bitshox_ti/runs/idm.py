"""Car-following and lane-changing laws for traffic: the Intelligent Driver Model and MOBIL, as
pure NumPy functions over arrays of cars (each parameter a scalar or one value per car).

- IDM: M. Treiber, A. Hennecke, D. Helbing, "Congested traffic states in empirical observations
  and microscopic simulations", Phys. Rev. E 62, 1805 (2000), eqs. (1)–(3).
- MOBIL: A. Kesting, M. Treiber, D. Helbing, "General lane-changing model MOBIL for
  car-following models", Transportation Research Record 1999, 86–94 (2007), eqs. (2)–(6).

These are the laws of the traffic driver (issue #19); the driver supplies each car's speed, its
gap to the car ahead (bumper to bumper) and their speed difference.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True, kw_only=True)
class IDMParams:
    """The IDM's parameters. Defaults: the common textbook set (Treiber & Kesting, Traffic Flow
    Dynamics, 2013; Treiber's traffic-simulation.de); the 2000 paper's motorway set is T = 1.6 s,
    a = 0.73 m/s², b = 1.67 m/s² with the same s0 and δ. The desired speed v0 comes from the road
    (its limit × the car's pace)."""

    time_headway: float = 1.5  # T [s] desired time gap to the car ahead
    min_gap: float = 2.0  # s0 [m] gap kept at a standstill (bumper to bumper)
    max_accel: float = 1.0  # a [m/s²] maximum acceleration
    comfort_decel: float = 1.5  # b [m/s²] comfortable deceleration
    exponent: float = 4.0  # δ [-] how the acceleration falls off towards the desired speed

    def validate(self) -> "IDMParams":
        """Raise ValueError (one line, naming the field) for a parameter outside its range."""
        for name in ("time_headway", "max_accel", "comfort_decel", "exponent"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"IDM {name}={value!r}: must be a positive number")
        if not (np.isfinite(self.min_gap) and self.min_gap >= 0):
            raise ValueError(f"IDM min_gap={self.min_gap!r}: must be a number ≥ 0 [m]")
        return self


@dataclasses.dataclass(frozen=True, kw_only=True)
class MOBILParams:
    """MOBIL's parameters; defaults: the typical values Treiber gives with the model (politeness
    0–0.5, threshold 0.2 m/s², b_safe 4 m/s², right-lane bias 0.2 m/s² under European rules)."""

    politeness: float = 0.5  # p [-] weight of the other drivers' advantage (0 selfish, 1 altruistic)
    threshold: float = 0.2  # Δa_th [m/s²] advantage a change must bring
    safe_decel: float = 4.0  # b_safe [m/s²] the most the new follower may have to brake
    keep_right_bias: float = 0.0  # Δa_bias [m/s²] for changing towards the preferred lane (asymmetric rule)

    def validate(self) -> "MOBILParams":
        if not (np.isfinite(self.politeness) and self.politeness >= 0):
            raise ValueError(f"MOBIL politeness={self.politeness!r}: must be a number ≥ 0")
        for name in ("threshold", "keep_right_bias"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"MOBIL {name}={getattr(self, name)!r}: must be a finite number [m/s²]")
        if not (np.isfinite(self.safe_decel) and self.safe_decel > 0):
            raise ValueError(f"MOBIL safe_decel={self.safe_decel!r}: must be a positive number [m/s²]")
        return self


def desired_gap(v, dv, p: IDMParams):
    """s*(v, Δv) = s0 + max(0, v·T + v·Δv / (2·√(a·b))) [m], eq. (2); Δv = v − v_ahead (closing
    speed). The max keeps s* ≥ s0 when the car ahead pulls away fast (Treiber & Kesting, Traffic
    Flow Dynamics, 2013, §11.3)."""
    v, dv = np.asarray(v, float), np.asarray(dv, float)
    dynamic = v * p.time_headway + v * dv / (2.0 * np.sqrt(p.max_accel * p.comfort_decel))
    return p.min_gap + np.maximum(dynamic, 0.0)


def idm_acceleration(v, v0, gap, dv, p: IDMParams):
    """dv/dt = a·[1 − (v/v0)^δ − (s*(v, Δv)/s)²] [m/s²], eq. (1): v the car's speed, v0 its desired
    speed, s = ``gap`` the bumper-to-bumper gap to the car ahead (np.inf: none), Δv = v − v_ahead.
    A gap ≤ 0 (touching) gives the full emergency term, capped by a gap of 1 mm."""
    v, v0, gap = np.asarray(v, float), np.asarray(v0, float), np.asarray(gap, float)
    free = 1.0 - (np.maximum(v, 0.0) / np.maximum(v0, 1e-3)) ** p.exponent
    interaction = (desired_gap(v, dv, p) / np.maximum(gap, 1e-3)) ** 2
    return p.max_accel * (free - interaction)


def equilibrium_gap(v, v0, p: IDMParams):
    """The gap at which a car at speed v behind one at the same speed keeps its speed: from
    idm_acceleration = 0 with Δv = 0, s_e(v) = (s0 + v·T) / √(1 − (v/v0)^δ) [m], for 0 ≤ v < v0
    (eq. (3) of Treiber et al. 2000)."""
    v, v0 = np.asarray(v, float), np.asarray(v0, float)
    return (p.min_gap + v * p.time_headway) / np.sqrt(1.0 - (v / v0) ** p.exponent)


def equilibrium_speed(gap, v0, p: IDMParams, iterations: int = 60):
    """The inverse of equilibrium_gap: the speed v in [0, v0) at which s_e(v) = ``gap`` [m] (0 for
    a gap ≤ s0), by bisection (s_e grows with v, from s0 at v = 0 to ∞ at v0), to v0·2^−iterations."""
    gap, v0 = np.broadcast_arrays(np.asarray(gap, float), np.asarray(v0, float))
    lo, hi = np.zeros(gap.shape), v0.copy()
    for _ in range(iterations):
        v = 0.5 * (lo + hi)
        with np.errstate(divide="ignore"):  # v reaching v0 (a gap beyond any): s_e = inf, still wide
            wide = equilibrium_gap(v, v0, p) > gap
        lo, hi = np.where(wide, lo, v), np.where(wide, v, hi)
    return np.where(gap > p.min_gap, lo, 0.0)


def mobil_change(a_self, a_self_new, a_new_follower, a_new_follower_new, a_old_follower, a_old_follower_new,
                 p: MOBILParams, bias=0.0):
    """Whether each car changes lane by MOBIL: safe, ã_n ≥ −b_safe (eq. 2), and worth it,
    ã_c − a_c + p·[(ã_n − a_n) + (ã_o − a_o)] > Δa_th − bias (eq. 6; ``bias`` = ±keep_right_bias
    towards or away from the preferred lane). a: accelerations now, ã (``*_new``): after the change;
    c the car, n its new follower, o its old follower."""
    safe = np.asarray(a_new_follower_new, float) >= -p.safe_decel
    advantage = (np.asarray(a_self_new, float) - a_self
                 + p.politeness * ((np.asarray(a_new_follower_new, float) - a_new_follower)
                                   + (np.asarray(a_old_follower_new, float) - a_old_follower)))
    return safe & (advantage > p.threshold - np.asarray(bias, float))
