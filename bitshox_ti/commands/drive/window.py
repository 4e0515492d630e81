"""The player's side through pygame: ``import_pygame`` (pygame is the optional ``drive`` extra:
imported only when a session starts), whether there is a display (``has_display``) and
``PygameInput``, the status window and SDL's event queue."""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable
from typing import Any

from .handler import InputHandler
from .input import Input
from .pads import PadLayout

STATUS_HZ = 15.0  # status window redraws per second
WINDOW = (520, 194)  # the status window's size [px]
INSTALL_HINT = 'pip install "bitshox_ti[drive]"'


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


def has_display() -> bool:
    """Whether a window can be shown (on Linux and the BSDs: DISPLAY or WAYLAND_DISPLAY is set)."""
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
        if not window or (not has_display() and "SDL_VIDEODRIVER" not in os.environ):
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
