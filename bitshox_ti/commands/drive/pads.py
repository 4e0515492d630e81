"""Gamepads: a trigger's range learnt (``TriggerAxis``), SDL's mapping entries (``Binding``), which
axis or button is which control (``PadLayout``), one pad's controls from its raw readings
(``Gamepad``), and opening a pad through pygame (``open_pygame_pad``)."""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable
from typing import Any

from .input import OUTER_ZONE, STICK_DEAD_ZONE, TRIGGER_DEAD_ZONE, Input, dead_zone, finite


class TriggerAxis:
    """A trigger's raw axis reading to 0-1, whatever its range. SDL reports triggers either over
    -1..1 (at rest -1: XInput and Linux evdev pads) or over 0..1 (at rest 0: some drivers, and
    half-axis mappings). The range is learnt: 0..1 until the axis reads below -0.5, -1..1 from then
    on, so that a -1..1 trigger that reads 0 before its first event (an SDL quirk) gives 0, not
    half throttle. Dead zone at rest, full scale over the last ``OUTER_ZONE`` of travel."""

    def __init__(self, dead_zone: float = TRIGGER_DEAD_ZONE, outer: float = OUTER_ZONE):
        self.zone = dead_zone
        self.outer = outer
        self.signed = False  # learnt: the raw range is -1..1
        self.value = 0.0

    def update(self, raw: float) -> float:
        raw = finite(raw, math.nan)
        if math.isnan(raw):
            return self.value
        if raw < -0.5:
            self.signed = True
        x = (raw + 1.0) / 2.0 if self.signed else raw
        x = (max(0.0, min(1.0, x)) - self.zone) / (1.0 - self.outer - self.zone)
        self.value = max(0.0, min(1.0, x))
        return self.value


_AXIS = re.compile(r"^([+-]?)a(\d+)(~?)$")
_BUTTON = re.compile(r"^b(\d+)$")


@dataclasses.dataclass(frozen=True)
class Binding:
    """Where a control sits on a joystick: an axis (``half`` +1/-1: only that half of it, read as
    0..1, SDL's ``+a2``/``-a2``; ``invert``: SDL's ``a2~``) or a button (1 pressed, 0 not)."""

    kind: str  # "axis" | "button"
    index: int
    half: int = 0
    invert: bool = False

    @classmethod
    def parse(cls, text: Any) -> "Binding | None":
        """An SDL game-controller mapping entry (``a0``, ``+a2``, ``a5~``, ``b7``); None for what
        cannot drive an axis (hats, empty, anything else)."""
        text = str(text or "").strip()
        m = _AXIS.match(text)
        if m:
            return cls("axis", int(m.group(2)), {"+": 1, "-": -1, "": 0}[m.group(1)], m.group(3) == "~")
        m = _BUTTON.match(text)
        return cls("button", int(m.group(1))) if m else None

    def value(self, raw: float) -> float:
        v = finite(raw)
        if self.kind == "button":
            return 1.0 if v > 0.5 else 0.0
        v = -v if self.invert else v
        return max(0.0, v * self.half) if self.half else v

    def __str__(self) -> str:
        if self.kind == "button":
            return f"button {self.index}"
        half = {1: "+", -1: "-", 0: ""}[self.half]
        return f"axis {half}{self.index}{' inverted' if self.invert else ''}"


CONTROLS = ("steer", "throttle", "brake", "look_x", "look_y", "handbrake")  # levels: Input fields
GEAR_BUTTONS = {"shift_up": "up", "shift_down": "down", "gear_auto": "auto"}  # presses: Input.gear_actions
_SDL_NAMES = {"steer": "leftx", "throttle": "righttrigger", "brake": "lefttrigger", "look_x": "rightx",
              "look_y": "righty", "handbrake": "a", "shift_up": "rightshoulder", "shift_down": "leftshoulder",
              "gear_auto": "y"}


@dataclasses.dataclass(frozen=True)
class PadLayout:
    """Which joystick axis (or button) is which control. ``from_sdl_mapping`` reads SDL's
    game-controller database entry for the pad (SDL knows most pads); ``DEFAULT`` is the Linux
    layout of Xbox-style pads (evdev: LX 0, LY 1, LT 2, RX 3, RY 4, RT 5; buttons A 0, B 1, X 2,
    Y 3, LB 4, RB 5). The handbrake (A) and the shift buttons (bumpers, Y) are for sim cars."""

    steer: Binding | None
    throttle: Binding | None
    brake: Binding | None
    look_x: Binding | None
    look_y: Binding | None
    handbrake: Binding | None = None
    shift_up: Binding | None = None
    shift_down: Binding | None = None
    gear_auto: Binding | None = None

    @classmethod
    def from_sdl_mapping(cls, mapping: dict) -> "PadLayout":
        return cls(**{name: Binding.parse(mapping.get(sdl)) for name, sdl in _SDL_NAMES.items()})

    def bindings(self) -> Iterable[tuple[str, Binding]]:
        return ((name, b) for name in CONTROLS + tuple(GEAR_BUTTONS) if (b := getattr(self, name)) is not None)

    def describe(self) -> str:
        return ", ".join(f"{name.replace('_', ' ')} {b}" for name, b in self.bindings()) or "no usable axes"


PadLayout.DEFAULT = PadLayout(Binding("axis", 0), Binding("axis", 5), Binding("axis", 2), Binding("axis", 3),
                              Binding("axis", 4), handbrake=Binding("button", 0), shift_up=Binding("button", 5),
                              shift_down=Binding("button", 4), gear_auto=Binding("button", 3))


class Gamepad:
    """One gamepad's controls from its raw axis and button readings (``axis``/``button``, as
    pygame's JOYAXISMOTION and JOYBUTTON events give them). The shift buttons act when pressed:
    each press adds its action ("up", "down", "auto") to ``pending`` (the handler takes them)."""

    def __init__(self, name: str, layout: PadLayout = PadLayout.DEFAULT, *, stick_dead_zone: float = STICK_DEAD_ZONE,
                 trigger_dead_zone: float = TRIGGER_DEAD_ZONE):
        self.name = name
        self.layout = layout
        self.stick_dead_zone = stick_dead_zone
        self._triggers = {"throttle": TriggerAxis(trigger_dead_zone), "brake": TriggerAxis(trigger_dead_zone)}
        self.values = dict.fromkeys(CONTROLS, 0.0)
        self.pending: list[str] = []
        self._pressed = dict.fromkeys(GEAR_BUTTONS, False)

    def axis(self, index: int, raw: float) -> None:
        self._feed("axis", index, raw)

    def button(self, index: int, pressed: bool) -> None:
        self._feed("button", index, 1.0 if pressed else 0.0)

    def _feed(self, kind: str, index: int, raw: float) -> None:
        for name, b in self.layout.bindings():
            if b.kind != kind or b.index != index:
                continue
            v = b.value(raw)
            if name in GEAR_BUTTONS:  # on the press only (an axis bound to one: past half way)
                pressed = v > 0.5
                if pressed and not self._pressed[name]:
                    self.pending.append(GEAR_BUTTONS[name])
                self._pressed[name] = pressed
            elif name == "handbrake":
                self.values[name] = max(0.0, min(1.0, v))
            elif name in self._triggers:
                self.values[name] = self._triggers[name].update(v) if kind == "axis" else v
            elif kind == "button":
                self.values[name] = v
            elif name == "steer":  # stick right (+x) steers right, i.e. negative steer (+1 = left)
                self.values[name] = -dead_zone(v, self.stick_dead_zone)
            elif name == "look_x":
                self.values[name] = dead_zone(v, self.stick_dead_zone)
            else:  # look_y: SDL's y grows downwards; stick up looks from higher up
                self.values[name] = -dead_zone(v, self.stick_dead_zone)

    def input(self) -> Input:
        return Input(**self.values)


def open_pygame_pad(pg: Any, device_index: int) -> tuple[Any, PadLayout, str]:
    """Open a joystick; its layout from SDL's game-controller mapping where SDL knows the pad."""
    joy = pg.joystick.Joystick(device_index)
    if hasattr(joy, "init"):
        joy.init()
    try:
        from pygame._sdl2 import controller

        if not controller.get_init():
            controller.init()
        if controller.is_controller(device_index):
            mapping = controller.Controller(device_index).get_mapping()
            layout = PadLayout.from_sdl_mapping(mapping)
            if layout.throttle or layout.steer:
                return joy, layout, "SDL's mapping for it"
    except Exception:  # pygame's _sdl2 module is optional; the default layout still drives
        pass
    return joy, PadLayout.DEFAULT, "not in SDL's database: the default layout"
