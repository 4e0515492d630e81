"""Drive it yourself (``bitshox drive``): a gamepad or the keyboard, read through pygame/SDL2, drives
every car of a fleet at once (spec §2: one input, the ``BroadcastDriver``), the physics paced to real
time, streamed live to a Rerun viewer and, if asked, saved to a recording at the same time.

Controls (spec Table 1, and §3 for the camera):

=========  ===============  ===============  ===============  ======================
           throttle         brake            steering         camera
=========  ===============  ===============  ===============  ======================
gamepad    right trigger    left trigger     left stick       right stick
keyboard   W                S                A, D             arrow keys
=========  ===============  ===============  ===============  ======================

Sim-model cars (``model = "sim"``) also take these (classic cars have no handbrake or gearbox:
they ignore them):

=========  ===============  ===============  ===============  ======================
           handbrake        shift up         shift down       back to automatic
=========  ===============  ===============  ===============  ======================
gamepad    A                right bumper     left bumper      Y
keyboard   Space            E                Q                G
=========  ===============  ===============  ===============  ======================

The gearbox starts automatic. A shift input switches it to manual, holding the car's current gear
± 1 (``GearSelector``); further shifts step from the held gear; down from first engages reverse
only below ``REVERSE_SPEED`` (a reverse lockout), up from reverse engages first. G (or Y) returns
to automatic. Every car shifts from its own gear.

Esc, or closing the status window or the viewer, ends the session.

Layers, so that each is tested without a device:

- the input mapping, pure: ``dead_zone``, ``ramp``, ``TriggerAxis``, ``Binding``/``PadLayout``,
  ``Gamepad``, ``Keyboard`` and ``InputHandler`` (pygame-style events in, an ``Input`` out; pygame
  only for its constants); ``GearSelector``: the shift inputs to each car's gear request;
- ``ChaseCamera``: the camera's pose behind car 0, swung around it by the look input;
- ``PygameInput``: pygame's window and event queue, gamepads opened as they are plugged in;
- ``Pacer``: simulated time kept on a clock (real, or a fake one in tests);
- ``Viewer``: the Rerun viewer process;
- ``drive(...)``: the loop, taking an input source, a clock and (optionally) a viewer.

pygame is imported only when a session starts (``import_pygame``): ``import bitshox_ti`` never
needs it, and ``bitshox drive`` without it is a one-line error saying how to install it.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..base import quat
from ..kernels import runtime
from ..physics import layout as L

STICK_DEAD_ZONE = 0.15  # of full deflection: worn sticks rest up to ~0.1 off centre
TRIGGER_DEAD_ZONE = 0.05
OUTER_ZONE = 0.03  # the last 3% of travel is full scale: many sticks and triggers never read exactly 1
STEER_RATE = 2.5  # [1/s] keyboard steering: centre to full lock in 0.4 s
RETURN_RATE = 5.0  # [1/s] back towards the centre (key released or reversed) in 0.2 s
LOOK_RATE = 2.0  # [1/s] arrow keys swing the camera: to full look in 0.5 s, and back
CONTROL_HZ = 50.0  # input read and controls set this often (the physics runs at its own rate)
LAG_TOLERANCE = 0.1  # [s] behind the wall clock before the session says it cannot keep up
BEHIND_REPORT_EVERY = 5.0  # [s] of wall time between "falling behind" messages
STATUS_HZ = 15.0  # status window redraws per second
WINDOW = (520, 194)  # the status window's size [px]
VIEWER_PORT = 9876
CAMERA = "world/chase_camera"  # the chase camera's entity; the chase view tracks it
APPLICATION_ID = "bitshox_drive"  # its own blueprint, apart from `bitshox view`'s
PLOT_SECONDS = 20.0  # the live plots show this much recent simulated time
INSTALL_HINT = 'pip install "bitshox_ti[drive]"'
REVERSE_SPEED = 1.0  # [m/s] shifting down from first engages reverse only slower than this
GEAR_ACTIONS = ("up", "down", "auto")  # Input.gear_actions: shift up, shift down, back to automatic


class PygameMissing(ImportError):
    """pygame is not installed (it is the optional ``drive`` extra)."""


def import_pygame():
    """pygame, quietly (no greeting on stdout); PygameMissing says how to install it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError:
        raise PygameMissing(f"bitshox drive needs pygame, which is not installed: {INSTALL_HINT}") from None
    return pygame


# -- the input mapping (pure) ------------------------------------------------------------------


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


def _finite(value: Any, default: float = 0.0) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


def dead_zone(value: float, zone: float = STICK_DEAD_ZONE, outer: float = OUTER_ZONE) -> float:
    """An axis reading in [-1, 1] with a dead zone: 0 within ``zone`` of the centre, full scale
    within ``outer`` of the end, linear between (so there is no jump at the zone's edge)."""
    v = max(-1.0, min(1.0, _finite(value)))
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
        raw = _finite(raw, math.nan)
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
        v = _finite(raw)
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


KEY_ACTIONS = ("throttle", "brake", "left", "right", "look_left", "look_right", "look_up", "look_down", "handbrake")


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


def _strongest(values: Sequence[float]) -> float:
    return max(values, key=abs)


class InputHandler:
    """pygame events in (``handle``), the player's ``Input`` out (``update(dt)``): the keyboard and
    every connected gamepad together (pedals and handbrake: the most pressed; steering and camera:
    the largest deflection; shift presses (E, Q, G; a pad's bumpers and Y): all of them, in order,
    handed out once by ``update``). Gamepads are opened as SDL reports them (JOYDEVICEADDED, also for those present
    at start) and dropped when unplugged (JOYDEVICEREMOVED). Esc, QUIT and WINDOWCLOSE set
    ``quit``. ``open_pad(device_index) -> (joystick, PadLayout, where the layout came from)``
    opens a pad (tests pass fakes); ``on_message`` gets one-line notices (pads plugged in or out)."""

    def __init__(self, pg: Any, *, open_pad: Callable[[int], tuple[Any, PadLayout, str]] | None = None,
                 on_message: Callable[[str], None] = print, stick_dead_zone: float = STICK_DEAD_ZONE,
                 trigger_dead_zone: float = TRIGGER_DEAD_ZONE):
        self.pg = pg
        self.open_pad = open_pad or (lambda index: open_pygame_pad(pg, index))
        self.on_message = on_message
        self.dead_zones = {"stick_dead_zone": stick_dead_zone, "trigger_dead_zone": trigger_dead_zone}
        self.keyboard = Keyboard()
        self.pads: dict[int, Gamepad] = {}  # by SDL instance id
        self._joysticks: dict[int, Any] = {}  # kept open while plugged in
        self.quit = False
        self.quit_reason = ""
        self.keys = {pg.K_w: "throttle", pg.K_s: "brake", pg.K_a: "left", pg.K_d: "right",
                     pg.K_LEFT: "look_left", pg.K_RIGHT: "look_right", pg.K_UP: "look_up", pg.K_DOWN: "look_down",
                     pg.K_SPACE: "handbrake"}
        self.gear_keys = {pg.K_e: "up", pg.K_q: "down", pg.K_g: "auto"}  # act on the key press
        self.gear_actions: list[str] = []  # shift presses since the last update

    def handle(self, events: Iterable[Any]) -> None:
        pg = self.pg
        for e in events:
            t = e.type
            if t == pg.QUIT or t == getattr(pg, "WINDOWCLOSE", -1):
                self._quit("window closed")
            elif t == pg.KEYDOWN:
                if e.key == pg.K_ESCAPE:
                    self._quit("Esc")
                elif e.key in self.keys:
                    self.keyboard.press(self.keys[e.key])
                elif e.key in self.gear_keys:
                    self.gear_actions.append(self.gear_keys[e.key])
            elif t == pg.KEYUP:
                if e.key in self.keys:
                    self.keyboard.release(self.keys[e.key])
            elif t == getattr(pg, "WINDOWFOCUSLOST", -1):
                self.keyboard.release_all()  # keys held while the window lost focus never see their key-up
            elif t == pg.JOYDEVICEADDED:
                self._add(e.device_index)
            elif t == pg.JOYDEVICEREMOVED:
                self._remove(e.instance_id)
            elif t == pg.JOYAXISMOTION:
                if e.instance_id in self.pads:
                    self.pads[e.instance_id].axis(e.axis, e.value)
            elif t in (pg.JOYBUTTONDOWN, pg.JOYBUTTONUP):
                if e.instance_id in self.pads:
                    self.pads[e.instance_id].button(e.button, t == pg.JOYBUTTONDOWN)
            if t in (pg.JOYAXISMOTION, pg.JOYBUTTONDOWN, pg.JOYBUTTONUP) and e.instance_id in self.pads:
                pad = self.pads[e.instance_id]
                self.gear_actions += pad.pending
                pad.pending.clear()

    def _quit(self, reason: str) -> None:
        if not self.quit:
            self.quit, self.quit_reason = True, reason

    def _add(self, device_index: int) -> None:
        try:
            joy, layout, where = self.open_pad(device_index)
            instance = joy.get_instance_id()
            name = str(joy.get_name())
        except Exception as e:  # a pad that cannot be opened must not end the session
            self.on_message(f"gamepad {device_index} could not be opened ({e}); the keyboard still works")
            return
        if instance in self.pads:  # SDL can announce a pad twice
            return
        pad = Gamepad(name, layout, **self.dead_zones)
        for i in range(joy.get_numaxes()):  # the pad's state now (a stick held, a trigger's rest)
            pad.axis(i, joy.get_axis(i))
        for i in range(joy.get_numbuttons()):
            pad.button(i, joy.get_button(i))
        pad.pending.clear()  # a shift button held as the pad is plugged in is not a shift
        self.pads[instance] = pad
        self._joysticks[instance] = joy
        self.on_message(f"gamepad connected: {name} ({layout.describe()}; {where})")

    def _remove(self, instance_id: int) -> None:
        pad = self.pads.pop(instance_id, None)
        self._joysticks.pop(instance_id, None)
        if pad is not None:
            rest = "" if self.pads else "; the keyboard drives (W/S/A/D)"
            self.on_message(f"gamepad disconnected: {pad.name}{rest}")

    def update(self, dt: float) -> Input:
        """Advance the keyboard's ramps by ``dt`` [s]; the combined input, with the shift presses
        since the last update (each handed out once)."""
        self.keyboard.update(dt)
        inp = self.current()
        self.gear_actions = []
        return inp

    def current(self) -> Input:
        inputs = [self.keyboard.input()] + [p.input() for p in self.pads.values()]
        return Input(throttle=max(i.throttle for i in inputs), brake=max(i.brake for i in inputs),
                     steer=_strongest([i.steer for i in inputs]), look_x=_strongest([i.look_x for i in inputs]),
                     look_y=_strongest([i.look_y for i in inputs]), handbrake=max(i.handbrake for i in inputs),
                     gear_actions=tuple(self.gear_actions))

    @property
    def source(self) -> str:
        if self.pads:
            return "gamepad " + ", ".join(p.name for p in self.pads.values()) + " (and keyboard)"
        return "keyboard (W/S/A/D)"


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


def _gear_state(fleet: Any) -> tuple[np.ndarray, np.ndarray]:
    """(N,) the gear each car is in (during a shift: the gear it engages; 0 for classic cars) and
    (N,) its number of forward gears (0 for classic cars), from the fleet's sim buffers."""
    n = fleet.n_cars
    current, top = np.zeros(n, np.int64), np.zeros(n, np.int64)
    idx = fleet.sim_idx
    if len(idx):
        now = fleet.sim_s[:, L.GEAR_NOW]
        shifting = fleet.sim_s[:, L.SHIFT_LEFT] > 0
        current[idx] = np.where(shifting, fleet.sim_s[:, L.GEAR_NEXT], now).astype(np.int64)
        top[idx] = fleet.sim_p[:, L.N_GEARS].astype(np.int64)
    return current, top


def _forward_speed(state: Any) -> np.ndarray:
    fwd = quat.rotate(state.orientation, np.array([1.0, 0.0, 0.0]))
    return np.einsum("ij,ij->i", state.velocity, fwd)


def _gear_label(gear: int, manual: bool) -> str:
    name = {-1: "R", 0: "N"}.get(int(gear), str(int(gear)))
    return f"gear {name} ({'manual' if manual else 'auto'})"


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


# -- the camera ----------------------------------------------------------------------------------


class ChaseCamera:
    """The chase camera behind car 0: ``distance`` from a point ``target_height`` above its centre
    of mass, ``elevation_deg`` above the horizontal, looking along the car's heading (smoothed over
    ``lag_s``, so it swings round smoothly). look_x swings it round the car (±1: looking back over
    either shoulder), look_y raises it (up to 70°) or lowers it (down to 2°); it stays above the
    terrain. ``update`` → (eye position (3,), quaternion (x, y, z, w) of a camera whose X axis
    looks along the view, Y left, Z up: the ``FLU`` camera frame)."""

    def __init__(self, terrain: Any = None, *, distance: float = 8.0, elevation_deg: float = 14.0,
                 target_height: float = 1.0, lag_s: float = 0.25):
        self.terrain = terrain
        self.distance, self.elevation = distance, math.radians(elevation_deg)
        self.target_height, self.lag = target_height, lag_s
        self.heading: float | None = None

    def update(self, position: Sequence[float], orientation: Sequence[float], look_x: float = 0.0,
               look_y: float = 0.0, dt: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        position = np.asarray(position, np.float64)
        fwd = quat.rotate(np.asarray(orientation, np.float64), np.array([1.0, 0.0, 0.0]))
        heading = math.atan2(fwd[1], fwd[0]) if math.hypot(fwd[0], fwd[1]) > 1e-6 else (self.heading or 0.0)
        if self.heading is None:
            self.heading = heading
        else:
            turn = (heading - self.heading + math.pi) % (2 * math.pi) - math.pi
            self.heading += turn * (1.0 - math.exp(-max(dt, 0.0) / self.lag))
        yaw = self.heading - max(-1.0, min(1.0, look_x)) * math.pi
        up = max(-1.0, min(1.0, look_y))
        el = self.elevation + up * ((math.radians(70.0) - self.elevation) if up > 0 else (self.elevation - math.radians(2.0)))
        target = position + np.array([0.0, 0.0, self.target_height])
        view = np.array([math.cos(el) * math.cos(yaw), math.cos(el) * math.sin(yaw), -math.sin(el)])
        eye = target - self.distance * view
        if self.terrain is not None:
            (x0, x1), (y0, y1) = self.terrain.extent
            ground = float(self.terrain.height(np.clip(eye[0], x0, x1), np.clip(eye[1], y0, y1)))
            if eye[2] < ground + 0.5:
                eye[2] = ground + 0.5
                view = (target - eye) / max(np.linalg.norm(target - eye), 1e-9)
        yaw_v = math.atan2(view[1], view[0])
        pitch = math.asin(max(-1.0, min(1.0, -view[2])))  # about Y, positive tilts X down
        return eye, quat.multiply(quat.about_axis(2, yaw_v), quat.about_axis(1, pitch))


# -- pygame: window and events -------------------------------------------------------------------


def _has_display() -> bool:
    if sys.platform.startswith(("linux", "freebsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


class PygameInput:
    """The player's side through pygame: a small status window (it takes the keyboard: focus it to
    drive with W/S/A/D; Esc or closing it quits) and SDL's event queue, gamepads included (read
    even while the viewer has the focus). Without a display (or with ``window=False``) SDL's dummy
    video driver stands in: gamepads work, the keyboard cannot be read, and it says so.

    ``read(t, dt)`` → the ``Input`` after the events so far; ``show(status)`` redraws the window;
    ``quit``/``quit_reason`` once the player asked to stop; ``close()``. Tests subclass it and
    override ``events(t)`` to post scripted events first."""

    def __init__(self, *, title: str = "Bit Shox drive", window: bool = True,
                 on_message: Callable[[str], None] = print,
                 open_pad: Callable[[int], tuple[Any, PadLayout, str]] | None = None):
        pg = import_pygame()
        self.pg = pg
        self._on_message = on_message
        os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")  # pads work while the viewer has focus
        if not window or (not _has_display() and "SDL_VIDEODRIVER" not in os.environ):
            os.environ["SDL_VIDEODRIVER"] = "dummy"  # SDL's event queue needs a video driver, even windowless
        try:
            pg.display.init()
            self.screen = pg.display.set_mode(WINDOW)
        except pg.error as e:  # a display that cannot be opened: carry on windowless
            pg.display.quit()
            os.environ["SDL_VIDEODRIVER"] = "dummy"
            pg.display.init()
            self.screen = pg.display.set_mode(WINDOW)
            on_message(f"no window ({e})")
        self.keyboard_ok = pg.display.get_driver() != "dummy"  # a real window can take the keyboard
        pg.display.set_caption(title)
        pg.joystick.init()
        self.font = None
        try:
            pg.font.init()
            self.font = pg.font.Font(None, 22)
        except Exception:  # the window still works without text
            pass
        self.handler = InputHandler(pg, open_pad=open_pad, on_message=on_message)
        self._last_draw = -math.inf

    def start(self) -> None:
        """Take in what SDL announces at start (the pads already plugged in) and say what drives."""
        self.handler.handle(self.pg.event.get())
        if not self.handler.pads:
            if self.keyboard_ok:
                self.on_message("no gamepad found: using the keyboard (W throttle, S brake, A/D steer, arrow keys "
                                "camera; sim cars: Space handbrake, Q/E shift down/up, G automatic; focus the "
                                "'Bit Shox drive' window); plug a gamepad in at any time")
            else:
                self.on_message("no gamepad found, and no window to read the keyboard from (no display): "
                                "plug a gamepad in at any time")

    @property
    def on_message(self) -> Callable[[str], None]:
        """Where notices go (no gamepad, pads plugged in or out); ``drive`` adds its recording."""
        return self._on_message

    @on_message.setter
    def on_message(self, value: Callable[[str], None]) -> None:
        self._on_message = self.handler.on_message = value

    @property
    def quit(self) -> bool:
        return self.handler.quit

    @property
    def quit_reason(self) -> str:
        return self.handler.quit_reason

    def events(self, t: float) -> list[Any]:
        return self.pg.event.get()

    def read(self, t: float, dt: float) -> Input:
        self.handler.handle(self.events(t))
        return self.handler.update(dt)

    def show(self, status: dict) -> None:
        """Redraw the status window (at most ``STATUS_HZ`` times a second of ``status['t']``)."""
        t = status.get("t", 0.0)
        if t - self._last_draw < 1.0 / STATUS_HZ:
            return
        self._last_draw = t
        pg, screen = self.pg, self.screen
        screen.fill((24, 26, 30))
        inp: Input = status.get("input", Input())
        bars = (("throttle", inp.throttle, (60, 200, 80)), ("brake", inp.brake, (230, 60, 50)))
        for row, (label, v, color) in enumerate(bars):
            y = 12 + 24 * row
            pg.draw.rect(screen, (60, 60, 66), (90, y, 300, 16))
            pg.draw.rect(screen, color, (90, y, int(300 * v), 16))
            self._text(label, 10, y)
        y = 60
        pg.draw.rect(screen, (60, 60, 66), (90, y, 300, 16))
        mid = 240
        w = int(150 * inp.steer)  # +1 = left: the bar grows to the left
        pg.draw.rect(screen, (60, 120, 240), (mid - max(w, 0), y, abs(w), 16))
        self._text("steer", 10, y)
        gear = f"   {status['gear']}" if "gear" in status else ""
        self._text(f"t {t:6.1f} s   {status.get('speed', 0.0) * 3.6:5.0f} km/h   "
                   f"x{status.get('real_time_factor', 1.0):.2f} real time{gear}", 10, 88)
        self._text(status.get("source", self.handler.source), 10, 112)
        self._text("Esc quits   arrows / right stick: camera", 10, 136)
        self._text("sim cars: Space / A handbrake, Q E / bumpers shift, G / Y automatic", 10, 160)
        pg.display.flip()

    def _text(self, text: str, x: int, y: int) -> None:
        if self.font is not None:
            self.screen.blit(self.font.render(text, True, (230, 230, 230)), (x, y))

    def close(self) -> None:
        self.pg.quit()


# -- pacing --------------------------------------------------------------------------------------


class WallClock:
    """The real clock (``now`` [s], ``sleep``); tests use a fake one with the same two methods."""

    now = staticmethod(time.perf_counter)
    sleep = staticmethod(time.sleep)


class Pacer:
    """Simulated time kept on a clock. ``wait(t_sim)`` sleeps until the clock reaches ``t_sim``
    (from where pacing began): each control step starts on time and the physics is never more than
    one control step ahead of the clock. When the machine cannot keep up (more than ``tolerance``
    behind) the pacing starts again from now: the session carries on in slow motion rather than
    racing to catch up, and ``on_behind(message)`` is told (at most every ``report_every`` s)."""

    def __init__(self, clock: Any, t_sim: float, *, tolerance: float = LAG_TOLERANCE,
                 report_every: float = BEHIND_REPORT_EVERY, on_behind: Callable[[str], None] | None = None):
        self.clock = clock
        self.tolerance, self.report_every = tolerance, report_every
        self.on_behind = on_behind
        self.anchor_wall, self.anchor_sim = clock.now(), t_sim
        self.start_wall, self.start_sim = self.anchor_wall, t_sim
        self.times_behind = 0
        self.seconds_lost = 0.0
        self.max_lag = 0.0
        self._last_report = -math.inf
        self._window: deque[tuple[float, float]] = deque()

    def restart(self, t_sim: float) -> None:
        """Pace from now on (e.g. after the first step, which compiles the kernel)."""
        self.anchor_wall, self.anchor_sim = self.clock.now(), t_sim
        self.start_wall, self.start_sim = self.anchor_wall, t_sim
        self._window.clear()

    def wait(self, t_sim: float) -> None:
        target = self.anchor_wall + (t_sim - self.anchor_sim)
        now = self.clock.now()
        behind = False
        if now < target:
            self.clock.sleep(target - now)
            now = target
        else:
            lag = now - target
            self.max_lag = max(self.max_lag, lag)
            if lag > self.tolerance:
                self.times_behind += 1
                self.seconds_lost += lag
                self.anchor_wall, self.anchor_sim = now, t_sim
                behind = True
        self._window.append((now, t_sim))
        while len(self._window) > 2 and now - self._window[0][0] > 2.0:
            self._window.popleft()
        if behind and self.on_behind is not None and now - self._last_report >= self.report_every:
            self._last_report = now
            self.on_behind(f"falling behind real time at t = {t_sim:.1f} s: the simulation runs at x{self.real_time_factor():.2f} "
                           f"({self.seconds_lost:.1f} s lost so far); fewer --cars or a lower --hz would keep up")

    def real_time_factor(self) -> float:
        """Simulated over clock time, over the last ~2 s of it (1 until there are two samples)."""
        if len(self._window) < 2:
            return 1.0
        (w0, s0), (w1, s1) = self._window[0], self._window[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else 1.0


# -- the viewer ----------------------------------------------------------------------------------


class ViewerError(RuntimeError):
    """The Rerun viewer cannot be started or reached."""


def _listening(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def rerun_executable() -> str:
    """The ``rerun`` viewer installed with rerun-sdk (on PATH, or next to this Python)."""
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if shutil.which(exe) is None and not Path(exe).exists():
        raise ViewerError("the Rerun viewer ('rerun', installed with rerun-sdk) was not found on PATH")
    return exe


class Viewer:
    """A native Rerun viewer on this machine, listening on ``port``: one already running there is
    used, else one is started (it stays open after the session, to look at it). ``alive()`` is
    False once it has been closed (checked at most once a second)."""

    def __init__(self, port: int = VIEWER_PORT, *, start_timeout: float = 20.0):
        self.port = port
        self.url = f"rerun+http://127.0.0.1:{port}/proxy"
        self.process: subprocess.Popen | None = None
        self._checked, self._alive = 0.0, True
        if _listening(port):
            return
        if not _has_display():
            raise ViewerError("no display for the Rerun viewer (DISPLAY and WAYLAND_DISPLAY are unset): "
                              "use --no-viewer, with --record FILE.rrd to keep the session")
        cmd = [rerun_executable(), "--port", str(port), "--hide-welcome-screen"]
        # Its own session: Ctrl-C in this terminal ends the drive, not the viewer.
        self.process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, start_new_session=True,
                                        env=dict(os.environ, RERUN_APP_ONLY="true"))
        deadline = time.monotonic() + start_timeout
        while not _listening(port):
            if self.process.poll() is not None:
                raise ViewerError(f"the Rerun viewer exited at start (code {self.process.returncode}; "
                                  f"see its messages above): use --no-viewer")
            if time.monotonic() > deadline:
                raise ViewerError(f"the Rerun viewer did not listen on port {port} within {start_timeout:g} s")
            time.sleep(0.1)

    def alive(self) -> bool:
        now = time.monotonic()
        if self._alive and now - self._checked >= 1.0:
            self._checked = now
            self._alive = (self.process.poll() is None) if self.process is not None else _listening(self.port)
        return self._alive

    def sink(self) -> Any:
        import rerun as rr

        return rr.GrpcSink(self.url)


# -- the session ---------------------------------------------------------------------------------


def drive_blueprint(stage_name: str, car_label: str, terrain: Any = None, sim: bool = False) -> Any:
    """The live layout: the chase view behind car 0 over the whole stage on the left; car 0's speed,
    inputs and wheel compression (a sim car: also engine rpm, gear and slip ratios) over the last
    ``PLOT_SECONDS`` and the event log on the right. With the ``terrain``, the overview's eye starts
    south of the stage looking down at its middle."""
    import rerun.blueprint as rrb

    recent = rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.cursor_relative(seconds=-PLOT_SECONDS),
                                  end=rrb.TimeRangeBoundary.cursor_relative())
    # The chase view looks through the camera it tracks, framing its 16:9 picture (hiding the camera
    # in this view would stop the tracking).
    chase = rrb.Spatial3DView(origin="world", name=f"chase: {car_label}",
                              eye_controls=rrb.EyeControls3D(tracking_entity=CAMERA))
    eye = None
    if terrain is not None:
        (x0, x1), (y0, y1) = terrain.extent
        size = max(x1 - x0, y1 - y0)
        middle = [(x0 + x1) / 2, (y0 + y1) / 2, float(np.median(terrain.heights))]
        eye = rrb.EyeControls3D(look_target=middle, position=[middle[0], middle[1] - 0.6 * size, middle[2] + 0.55 * size],
                                eye_up=[0.0, 0.0, 1.0])
    overview = rrb.Spatial3DView(origin="world", name=f"stage {stage_name}", eye_controls=eye)
    base = "telemetry/car_0"
    views = [rrb.TimeSeriesView(origin=f"{base}/speed", name="speed [m/s]", time_ranges=recent),
             rrb.TimeSeriesView(origin=f"{base}/inputs", name="throttle, brake, steer", time_ranges=recent),
             rrb.TimeSeriesView(origin=f"{base}/compression", name="compression [m] fl fr rl rr", time_ranges=recent)]
    if sim:
        views += [rrb.TimeSeriesView(origin=f"{base}/engine_rpm", name="engine [rpm]", time_ranges=recent),
                  rrb.TimeSeriesView(origin=f"{base}/gear", name="gear engaged, requested (0 auto)", time_ranges=recent),
                  rrb.TimeSeriesView(origin=f"{base}/slip_ratio", name="slip ratio fl fr rl rr", time_ranges=recent)]
    plots = rrb.Vertical(*views, rrb.TextLogView(origin="events", name="events"), row_shares=[1] * (len(views) + 1))
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(chase, overview, row_shares=[3, 2]), plots, column_shares=[3, 2]),
                         rrb.TimePanel(timeline="sim_time", state="collapsed"), collapse_panels=True)


def drive(stage: Any, specs: Sequence[Any], *, source: Any, names: Sequence[str] | None = None,
          clock: Any = None, viewer: Viewer | None = None, record: str | Path | None = None,
          seconds: float | None = None, dt: float | None = None, seed: int = 0, record_hz: float = 30.0,
          control_hz: float = CONTROL_HZ, on_message: Callable[[str], None] = print) -> dict:
    """Drive ``specs`` (one per car) on ``stage`` with the player's input from ``source`` (a
    ``PygameInput``, or a stand-in with ``read(t, dt) -> Input``, ``show(status)``, ``quit``,
    ``quit_reason``), every car getting the same input (``BroadcastDriver``), paced to ``clock``
    (default the wall clock). Frames (``record_hz`` per simulated second) stream to ``viewer``
    (live, with the chase view) and to ``record`` (.rrd, written under a temporary name and
    renamed when the session ends, also on Ctrl-C). Ends when the player quits, the viewer is
    closed, after ``seconds`` (if given) or on KeyboardInterrupt. Returns a summary dict."""
    import rerun as rr

    from ..base.files import part_path
    from ..fleet import Fleet
    from ..runs.drivers import BroadcastDriver
    from ..runs.outcomes import Outcomes
    from ..runs.start import StartField

    if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds={seconds!r}: must be a positive number of simulated seconds")
    if not (isinstance(record_hz, (int, float)) and math.isfinite(record_hz) and 0 < record_hz <= 1000):
        raise ValueError(f"record_hz={record_hz!r}: must be in (0, 1000] Hz")
    runtime.ensure_init()
    clock = clock or WallClock()
    names = list(names) if names is not None else [s.name for s in specs]
    fleet = Fleet(stage.terrain, list(specs), dt=dt)
    n = fleet.n_cars
    start = StartField.place(fleet, stage, seed)  # a large field starts in waves, as in run
    outcomes = Outcomes(stage, n)
    outcomes.start_time[start.waiting] = np.nan
    driver = BroadcastDriver(control_hz=control_hz)
    driver.reset(fleet, stage)
    per_control = max(1, round(1.0 / (control_hz * fleet.dt)))
    per_frame = max(1, round(1.0 / (record_hz * fleet.dt)))
    total = None if seconds is None else int(math.ceil(seconds / fleet.dt - 1e-9))
    camera = ChaseCamera(stage.terrain)

    recording = None
    record = Path(record) if record else None
    if record is not None or viewer is not None:
        from ..outputs.telemetry import Recording

        recording = Recording(part_path(record) if record is not None else None, fleet, stage=stage, track=[0],
                              class_names=names, application_id=APPLICATION_ID,
                              live=[viewer.sink()] if viewer is not None else None,
                              flush_every=1 if viewer is not None else None,
                              blueprint=drive_blueprint(stage.name, f"car 0 ({names[0]})", stage.terrain,
                                                        sim=bool(fleet.flags[0] & L.SIM)))

    def message(text: str, level: str = "INFO") -> None:
        on_message(text)
        if recording is not None:
            recording.event(text, level=level)

    source_notices = getattr(source, "on_message", None)
    if recording is not None and source_notices is not None:  # the source's notices go in the recording too
        source.on_message = lambda text: (source_notices(text), recording.event(text))

    pacer = Pacer(clock, fleet.time, on_behind=lambda text: message(text, "WARN"))
    gears = GearSelector(_gear_state(fleet)[1])
    car0_sim = bool(fleet.flags[0] & L.SIM)
    state = fleet.state()
    inp = Input()
    reason = ""
    interrupted = False
    frames = 0
    last_frame_time = fleet.time

    def log_frame() -> None:
        nonlocal frames, last_frame_time
        pose = fleet.body[0, L.POS:L.POS + 7].astype(np.float64)
        eye, q = camera.update(pose[:3], pose[3:], inp.look_x, inp.look_y, fleet.time - last_frame_time)
        last_frame_time = fleet.time
        recording.log(fleet, fleet_series={"real_time_factor": pacer.real_time_factor()})
        if frames == 0:  # a camera for the chase view to track (FLU: it looks along its X axis)
            recording.log_entity(CAMERA, rr.Pinhole(fov_y=math.radians(60.0), aspect_ratio=16 / 9,
                                                    camera_xyz=rr.ViewCoordinates.FLU, image_plane_distance=0.5),
                                 static=True)
        recording.log_entity(CAMERA, rr.Transform3D(translation=eye.astype(np.float32), quaternion=q.astype(np.float32)))
        frames += 1

    wall0 = clock.now()
    first = True
    try:
        outcomes.update(fleet.time, state)
        if hasattr(source, "start"):
            source.start()
        while True:
            if source.quit:
                reason = source.quit_reason or "quit"
                break
            if viewer is not None and not viewer.alive():
                reason = "viewer closed"
                break
            if total is not None and fleet.steps >= total:
                reason = f"{seconds:g} s reached"
                break
            pacer.wait(fleet.time)
            inp = source.read(fleet.time, per_control * fleet.dt)
            driver.set(inp.throttle, inp.brake, inp.steer)
            if inp.gear_actions and gears.top.any():
                was_manual = bool(gears.manual.any())
                gears.apply(inp.gear_actions, _gear_state(fleet)[0], _forward_speed(state))
                if gears.manual.any() != was_manual:
                    message("manual gearbox: Q/E (bumpers) shift, G (Y) back to automatic" if not was_manual
                            else "automatic gearbox")
            # Classic cars ignore the handbrake and gear controls (their kernel has neither).
            fleet.set_controls(*driver.controls(fleet.time, state), handbrake=inp.handbrake, gear=gears.request)
            end = fleet.steps + per_control if total is None else min(fleet.steps + per_control, total)
            while fleet.steps < end:
                if recording is not None and fleet.steps % per_frame == 0:
                    log_frame()
                fleet.step(min(end - fleet.steps, per_frame - fleet.steps % per_frame))
            state = start.after_control_step(fleet, stage, outcomes, recording)
            if first:  # the first launch compiled the kernel and the recording opened: pace from here
                pacer.restart(fleet.time)
                first = False
            status = {"t": fleet.time, "input": inp, "speed": float(np.linalg.norm(state.velocity[0])),
                      "real_time_factor": pacer.real_time_factor()}
            if car0_sim:
                status["gear"] = _gear_label(state.gear[0], bool(gears.manual[0]))
            source.show(status)
        if recording is not None:
            log_frame()
    except KeyboardInterrupt:
        interrupted, reason = True, "interrupted"
    finally:
        if recording is not None and source_notices is not None:
            source.on_message = source_notices
    now = clock.now()
    wall = now - wall0
    paced = now - pacer.start_wall  # the real-time factor leaves out the start (compiling, opening the files)
    if recording is not None:
        recording.event(f"session ended at t = {fleet.time:.2f} s ({reason})")
        recording.close()
        if record is not None:
            os.replace(part_path(record), record)
    finished = bool(outcomes.finished[0])
    return {
        "stage": stage.name,
        "cars": n,
        "sim_seconds": round(fleet.time, 6),
        "wall_seconds": round(wall, 3),
        "real_time_factor": round((fleet.time - pacer.start_sim) / paced, 3) if paced > 0 else None,
        "times_behind": pacer.times_behind,
        "seconds_lost": round(pacer.seconds_lost, 3),
        "ended": reason,
        "interrupted": interrupted,
        "recording": str(record) if record is not None else None,
        "frames": frames,
        "car0": {
            "preset": names[0],
            "distance_m": round(float(outcomes.distance[0]), 3),
            "max_speed_mps": round(float(outcomes.max_speed[0]), 3),
            "finished": finished,
            "stage_time_s": round(float(outcomes.finish_time[0] - outcomes.start_time[0]), 3) if finished else None,
            "rolled": bool(outcomes.rolled[0]),
        },
    }
