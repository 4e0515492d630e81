"""The player's input, pure: the ``Input`` a session reads, axis shaping (``dead_zone``, ``ramp``)
and the ``Keyboard`` (W/S/A/D, Space and the arrow keys, ramped). No pygame here."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

STICK_DEAD_ZONE = 0.15  # of full deflection: worn sticks rest up to ~0.1 off centre
TRIGGER_DEAD_ZONE = 0.05
OUTER_ZONE = 0.03  # the last 3% of travel is full scale: many sticks and triggers never read exactly 1
STEER_RATE = 2.5  # [1/s] keyboard steering: centre to full lock in 0.4 s
RETURN_RATE = 5.0  # [1/s] back towards the centre (key released or reversed) in 0.2 s
LOOK_RATE = 2.0  # [1/s] arrow keys swing the camera: to full look in 0.5 s, and back
GEAR_ACTIONS = ("up", "down", "auto")  # Input.gear_actions: shift up, shift down, back to automatic


@dataclasses.dataclass(frozen=True)
class Input:
    """What the player asks for: throttle, brake in [0, 1], steer in [-1, 1] (+1 = full left, as
    the fleet's controls); look_x, look_y in [-1, 1]: the camera (+x looks right, +y looks down
    from higher up); handbrake in [0, 1] and gear_actions, the shift inputs pressed since the last
    read, in order (``GEAR_ACTIONS``: "up", "down", "auto"), for sim-model cars."""

    throttle: float = 0.0
    brake: float = 0.0
    steer: float = 0.0
    look_x: float = 0.0
    look_y: float = 0.0
    handbrake: float = 0.0
    gear_actions: tuple[str, ...] = ()


def finite(value: Any, default: float = 0.0) -> float:
    """``value`` as a float; ``default`` for what is not a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


def dead_zone(value: float, zone: float = STICK_DEAD_ZONE, outer: float = OUTER_ZONE) -> float:
    """An axis reading in [-1, 1] with a dead zone: 0 within ``zone`` of the centre, full scale
    within ``outer`` of the end, linear between (so there is no jump at the zone's edge)."""
    v = max(-1.0, min(1.0, finite(value)))
    x = (abs(v) - zone) / (1.0 - outer - zone)
    return math.copysign(max(0.0, min(1.0, x)), v) if x > 0 else 0.0


def ramp(current: float, target: float, dt: float, rate: float, back_rate: float) -> float:
    """``current`` moved towards ``target`` over ``dt``: at ``back_rate`` while it heads back
    towards the centre (0), at ``rate`` away from it (keyboard steering ramps, and returns to the
    centre, rather than snapping)."""
    x = float(current)
    if dt <= 0:
        return x
    if (x > 0 and target < x) or (x < 0 and target > x):  # first back towards the centre
        stop = max(target, 0.0) if x > 0 else min(target, 0.0)
        step = back_rate * dt
        if abs(stop - x) > step:
            return x + math.copysign(step, stop - x)
        dt -= abs(stop - x) / back_rate
        x = stop
    step = rate * dt
    if abs(target - x) <= step:
        return float(target)
    return x + math.copysign(step, target - x)


class Keyboard:
    """W/S/A/D, Space and the arrow keys: pedals and handbrake on/off; steering and the camera ramp
    towards the keys held (``update(dt)``) and return to the centre when they are released."""

    def __init__(self, *, steer_rate: float = STEER_RATE, return_rate: float = RETURN_RATE,
                 look_rate: float = LOOK_RATE):
        self.steer_rate, self.return_rate, self.look_rate = steer_rate, return_rate, look_rate
        self.held: set[str] = set()
        self.steer = self.look_x = self.look_y = 0.0

    def press(self, action: str) -> None:
        self.held.add(action)

    def release(self, action: str) -> None:
        self.held.discard(action)

    def release_all(self) -> None:
        self.held.clear()

    def _axis(self, plus: str, minus: str) -> float:
        return float(plus in self.held) - float(minus in self.held)

    def update(self, dt: float) -> None:
        self.steer = ramp(self.steer, self._axis("left", "right"), dt, self.steer_rate, self.return_rate)
        self.look_x = ramp(self.look_x, self._axis("look_right", "look_left"), dt, self.look_rate, self.look_rate)
        self.look_y = ramp(self.look_y, self._axis("look_up", "look_down"), dt, self.look_rate, self.look_rate)

    def input(self) -> Input:
        return Input(float("throttle" in self.held), float("brake" in self.held), self.steer, self.look_x, self.look_y,
                     float("handbrake" in self.held))
