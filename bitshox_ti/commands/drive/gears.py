"""The gearbox from the player's side: each car's gear request from the shift inputs
(``GearSelector``), what the fleet's gearboxes are doing (``gear_state``), and the status line's
gear (``gear_label``)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from ...base import quat
from .input import GEAR_ACTIONS

REVERSE_SPEED = 1.0  # [m/s] shifting down from first engages reverse only slower than this


class GearSelector:
    """Each car's gear request (``Fleet.set_controls``' ``gear``: 0 automatic, −1 reverse, 1..n a
    held gear) from the player's shift inputs. ``top``: (N,) each car's number of forward gears,
    0 for a classic car (it has no gearbox: its request stays 0).

    ``apply(actions, current, speed)``: the actions in order ("up", "down", "auto"); ``current``
    (N,) the gear each car is in (the one a shift in progress engages), ``speed`` (N,) [m/s] its
    forward speed. A shift from automatic holds the current gear ± 1; in manual, a shift steps
    from the held gear; "up" from reverse is first, "down" from first is reverse only below
    ``REVERSE_SPEED`` (else first is kept); gears stay within 1..top; "auto" hands every car back
    to the automatic gearbox. Returns the requests, (N,) int."""

    def __init__(self, top: Sequence[int]):
        self.top = np.asarray(top, np.int64)
        self.request = np.zeros(len(self.top), np.int64)

    @property
    def manual(self) -> np.ndarray:
        return self.request != 0

    def apply(self, actions: Iterable[str], current: Sequence[int], speed: Sequence[float]) -> np.ndarray:
        current = np.asarray(current, np.int64)
        slow = np.abs(np.asarray(speed, np.float64)) < REVERSE_SPEED
        box = self.top > 0
        for action in actions:
            if action == "auto":
                self.request[:] = 0
                continue
            if action not in ("up", "down"):
                raise ValueError(f"gear action {action!r}: must be one of {', '.join(GEAR_ACTIONS)}")
            base = np.where(self.manual, self.request, np.where(current != 0, current, 1))
            if action == "up":
                new = np.where(base < 0, 1, np.minimum(base + 1, self.top))
            else:
                new = np.where(base > 1, base - 1, np.where((base == 1) & ~slow, 1, -1))
            self.request = np.where(box, new, 0)
        return self.request.copy()


def gear_state(fleet: Any) -> tuple[np.ndarray, np.ndarray]:
    """(N,) the gear each car is in (during a shift: the gear it engages; 0 for classic cars) and
    (N,) its number of forward gears (0 for classic cars), from the fleet's live view."""
    n = fleet.n_cars
    current, top = np.zeros(n, np.int64), np.zeros(n, np.int64)
    view = fleet.view
    idx = view.sim_cars
    if len(idx):
        now = view.gear_now
        shifting = view.shift_left > 0
        current[idx] = np.where(shifting, view.gear_next, now).astype(np.int64)
        top[idx] = view.gears.astype(np.int64)
    return current, top


def forward_speed(state: Any) -> np.ndarray:
    """(N,) [m/s] each car's speed along its heading (a ``FleetState``)."""
    fwd = quat.rotate(state.orientation, np.array([1.0, 0.0, 0.0]))
    return np.einsum("ij,ij->i", state.velocity, fwd)


def gear_label(gear: int, manual: bool) -> str:
    """The status window's gear: ``gear 3 (manual)``, ``gear R (auto)``, ``gear N ...``."""
    name = {-1: "R", 0: "N"}.get(int(gear), str(int(gear)))
    return f"gear {name} ({'manual' if manual else 'auto'})"
