"""pygame-style events to the player's ``Input``: the keyboard and every connected gamepad
together (``InputHandler``; pygame only for its constants, so tests feed it scripted events)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

from .input import STICK_DEAD_ZONE, TRIGGER_DEAD_ZONE, Input, Keyboard
from .pads import Gamepad, PadLayout, open_pygame_pad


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
