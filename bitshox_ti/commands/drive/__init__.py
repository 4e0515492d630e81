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

Layers, so that each is tested without a device (the module that holds each in brackets):

- the input mapping, pure: ``dead_zone``, ``ramp``, ``Input`` and ``Keyboard`` (``input``),
  ``TriggerAxis``, ``Binding``/``PadLayout`` and ``Gamepad`` (``pads``), and ``InputHandler``
  (``handler``: pygame-style events in, an ``Input`` out; pygame only for its constants);
  ``GearSelector`` (``gears``): the shift inputs to each car's gear request;
- ``ChaseCamera`` (``view``): the camera's pose behind car 0, swung around it by the look input;
- ``PygameInput`` (``window``): pygame's window and event queue, gamepads opened as they are plugged in;
- ``Pacer`` (``pacing``): simulated time kept on a clock (real, or a fake one in tests);
- ``Viewer`` (``view``): the Rerun viewer process, and ``drive_blueprint``, its layout;
- ``drive(...)`` (``session``): the loop, taking an input source, a clock and (optionally) a viewer.

pygame is imported only when a session starts (``import_pygame``): ``import bitshox_ti`` never
needs it, and ``bitshox drive`` without it is a one-line error saying how to install it.
"""

from .gears import REVERSE_SPEED, GearSelector
from .handler import InputHandler
from .input import GEAR_ACTIONS, Input, Keyboard, dead_zone, ramp
from .pacing import Pacer, WallClock
from .pads import Binding, Gamepad, PadLayout, TriggerAxis, open_pygame_pad
from .session import CONTROL_HZ, DriveOptions, DriveSession, drive
from .view import CAMERA, VIEWER_PORT, ChaseCamera, Viewer, ViewerError, drive_blueprint, rerun_executable
from .window import INSTALL_HINT, PygameInput, PygameMissing, import_pygame

__all__ = ["CAMERA", "CONTROL_HZ", "GEAR_ACTIONS", "INSTALL_HINT", "REVERSE_SPEED", "VIEWER_PORT", "Binding",
           "ChaseCamera", "DriveOptions", "DriveSession", "Gamepad", "GearSelector", "Input", "InputHandler",
           "Keyboard", "Pacer", "PadLayout", "PygameInput", "PygameMissing", "TriggerAxis", "Viewer", "ViewerError",
           "WallClock", "dead_zone", "drive", "drive_blueprint", "import_pygame", "open_pygame_pad", "ramp",
           "rerun_executable"]
