"""Car specifications: every parameter of spec §2.1, validated at construction.

Geometry (car frame: X forward, Y left, Z up). The body is a box of ``body_length`` ×
``body_width`` × ``body_height``; the wheelbase is centred on the box, front axle at
x = +wheelbase/2, rear at −wheelbase/2, wheels at y = ±track/2. The strut bases (spec §2.2.2, the
suspension "base" that rays are cast from) sit ``mount_height`` above the box bottom. The centre of
mass is ``com_offset`` forward of the box centre and ``com_height`` above the box bottom.

Each strut points down, tilted outward by ``strut_angle_deg`` in the car's Y-Z plane (the wheel end
further out than the base for a positive angle). Along it, the spring length L runs from
``rest_length`` (full droop) down to ``rest_length − travel`` (the bump stop), and the tire of
``tire_radius`` hangs at its end.

Two car models (``model``): ``"classic"``, the spec's three force laws exactly (the default), and
``"sim"``, the spec's "future work" (§5): slip-based Magic Formula tires on spinning wheels, an
engine, clutch, gearbox and differentials, anti-roll bars, drag and rolling resistance, and tire
shape contact. The sim fields (from ``wheel_inertia_front`` on) belong to the sim model only: a
classic spec leaves them unset, a sim spec must give the required ones (``SIM_REQUIRED``) and gets
the documented defaults (``SIM_DEFAULTS``) for the rest. ``throttle_force`` is the classic model's
drive; a sim car's engine replaces it.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import math
import numbers
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..base.files import read_toml


class DriveType(str, enum.Enum):
    """Which wheels the throttle force acts on (spec §2.1)."""

    FWD = "fwd"
    RWD = "rwd"
    AWD = "awd"

    @property
    def powered(self) -> tuple[bool, bool, bool, bool]:
        """Powered flags in wheel order FL, FR, RL, RR."""
        front = self in (DriveType.FWD, DriveType.AWD)
        rear = self in (DriveType.RWD, DriveType.AWD)
        return (front, front, rear, rear)


class CarModel(str, enum.Enum):
    """Which force laws a car uses (module docstring)."""

    CLASSIC = "classic"
    SIM = "sim"


class DiffType(str, enum.Enum):
    """A differential: open (equal torque), locked (equal speed) or limited-slip (lsd: locking
    torque up to preload + (bias − 1)/(bias + 1)·|input torque|, bias the torque bias ratio)."""

    OPEN = "open"
    LOCKED = "locked"
    LSD = "lsd"


# Per-axle fields: each exists as <name>_front and <name>_rear.
AXLE_FIELDS = (
    "rest_length",
    "travel",
    "strut_angle_deg",
    "spring",
    "damper",
    "tire_radius",
    "tire_width",
    "friction",
    "wheel_inertia",
    "anti_roll",
)

MAX_CURVE_POINTS = 16  # engine torque curve points
MAX_GEARS = 8  # forward gears

_HEX = re.compile(r"^#[0-9a-fA-F]{6}$")


@dataclasses.dataclass(frozen=True, kw_only=True)
class CarSpec:
    """One car's static parameters. SI units; see the module docstring for the geometry."""

    name: str = "custom"
    description: str = ""
    color: str = "#d03030"  # body colour, "#rrggbb"

    # Body
    body_length: float  # [m] box length (X)
    body_width: float  # [m] box width (Y)
    body_height: float  # [m] box height (Z)
    mass: float  # [kg] total mass (the wheels are part of the body; spec §2.1 "car weight")
    com_offset: float  # [m] centre of mass forward of the box centre (+ = nose-heavy)
    com_height: float  # [m] centre of mass above the box bottom
    inertia: tuple[float, float, float] | None = None  # [kg·m²] principal Ixx, Iyy, Izz about the
    # centre of mass in car axes; None derives them from mass and box (uniform solid box)

    # Layout
    wheelbase: float  # [m] front axle to rear axle
    track_front: float  # [m] left to right wheel centre, front axle
    track_rear: float  # [m] left to right wheel centre, rear axle
    mount_height: float  # [m] strut bases above the box bottom
    drive: DriveType  # "fwd" | "rwd" | "awd"
    max_steer_deg: float  # [deg] front road-wheel angle at steer = ±1

    # Forces
    brake_force: float  # [N] maximum brake force per wheel, at full brake (sim: at the tire radius,
    # a brake torque of brake_force·tire_radius)

    # Per axle (front / rear)
    rest_length_front: float  # [m] spring length at full droop (L_rest, spec §4.2)
    rest_length_rear: float
    travel_front: float  # [m] spring compression at the bump stop (the spec's "depth")
    travel_rear: float
    strut_angle_deg_front: float  # [deg] strut tilt, wheel end outward for > 0
    strut_angle_deg_rear: float
    spring_front: float  # [N/m] s_k, spec §4.2
    spring_rear: float
    damper_front: float  # [N·s/m] s_d, spec §4.2 (0 allowed: test rigs)
    damper_rear: float
    tire_radius_front: float  # [m]
    tire_radius_rear: float
    tire_width_front: float  # [m]
    tire_width_rear: float
    friction_front: float  # tire friction μ (× the surface's multiplier), spec §4.3; sim: a scale
    friction_rear: float  # on the surface's Magic Formula peak D

    model: CarModel = CarModel.CLASSIC  # "classic" | "sim"
    throttle_force: float | None = None  # [N] classic only (required there): k of spec §4.1, per
    # powered wheel, at full throttle

    # -- sim model only ----------------------------------------------------------------------
    # Wheels, tires and brakes
    wheel_inertia_front: float | None = None  # [kg·m²] one wheel (rim, tire, hub, disc) about its axle
    wheel_inertia_rear: float | None = None
    tire_load_sensitivity: float | None = None  # ε: peak μ × (1 − ε·(F_z − F_z0)/F_z0), F_z0 the static load
    abs: bool | None = None  # anti-lock brakes: brake torque limited to keep each wheel's slip at the peak
    handbrake_torque: float | None = None  # [N·m] per rear wheel at handbrake = 1
    brake_bias_front: float | None = None  # front axle's share of the brake torque (4·brake_force·r in all)
    # Engine
    engine_rpm: tuple[float, ...] | None = None  # [rpm] torque curve points, increasing
    engine_torque: tuple[float, ...] | None = None  # [N·m] full-throttle torque at those points
    idle_rpm: float | None = None  # [rpm] the idle governor holds the engine here
    redline_rpm: float | None = None  # [rpm] rev limiter: fuel cut above
    engine_inertia: float | None = None  # [kg·m²] crank, flywheel, clutch disc
    engine_brake_torque: float | None = None  # [N·m] closed-throttle drag at the redline (∝ rpm)
    # Clutch and gearbox (automatic clutch: closes between idle_rpm and launch_rpm)
    clutch_torque: float | None = None  # [N·m] clutch capacity
    launch_rpm: float | None = None  # [rpm] the clutch is fully closed from this engine speed up
    gear_ratios: tuple[float, ...] | None = None  # forward gears, decreasing
    reverse_ratio: float | None = None  # reverse gear (a positive number)
    final_drive: float | None = None  # final drive ratio
    shift_up_rpm: float | None = None  # [rpm] the automatic gearbox shifts up above this
    shift_down_rpm: float | None = None  # [rpm] and down below this
    shift_time: float | None = None  # [s] clutch open, no drive, during a shift
    drivetrain_efficiency: float | None = None  # engine to wheels, in (0, 1]
    # Differentials (front and rear axle; centre for AWD)
    diff_front: DiffType | None = None
    diff_front_preload: float | None = None  # [N·m] lsd locking torque at zero input torque
    diff_front_bias: float | None = None  # lsd torque bias ratio, >= 1
    diff_rear: DiffType | None = None
    diff_rear_preload: float | None = None
    diff_rear_bias: float | None = None
    diff_centre: DiffType | None = None
    diff_centre_preload: float | None = None
    diff_centre_bias: float | None = None
    centre_split: float | None = None  # AWD: front axle's share of the drive torque, [0, 1]
    # Anti-roll bars
    anti_roll_front: float | None = None  # [N/m] bar force k·(C_left − C_right), per unit of compression difference
    anti_roll_rear: float | None = None
    # Aerodynamics (air density AIR_DENSITY)
    drag_area: float | None = None  # [m²] C_d·A: drag ½·ρ·C_d·A·v²
    downforce_area: float | None = None  # [m²] C_L·A: downforce ½·ρ·C_L·A·v²
    downforce_front: float | None = None  # front axle's share of the downforce, [0, 1]
    # Tire shape contact (raycast.tire_contact): 0 the spec's single ray; n >= 1 the tire's circle
    # tested exactly against the terrain on n sections across its width (1: the centre plane; 2:
    # its two edges; 3: edges and centre ...), each one ray and one walk under the footprint
    contact_samples: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "drive", _enum(DriveType, "drive", self.drive))
        object.__setattr__(self, "model", _enum(CarModel, "model", self.model))
        if self.inertia is not None:
            object.__setattr__(self, "inertia", _inertia_tuple(self.inertia))
        if self.model is CarModel.SIM:
            for name, default in SIM_DEFAULTS.items():
                if getattr(self, name) is None:
                    object.__setattr__(self, name, default)
        for name in ("diff_front", "diff_rear", "diff_centre"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _enum(DiffType, name, getattr(self, name)))
        for name in ("engine_rpm", "engine_torque", "gear_ratios"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _number_tuple(name, getattr(self, name)))
        v = self.contact_samples
        if v is not None and (isinstance(v, bool) or not isinstance(v, numbers.Integral)):
            _fail("contact_samples", v, "a whole number")
        if v is not None:
            object.__setattr__(self, "contact_samples", int(v))
        if self.abs is not None and not isinstance(self.abs, bool):
            _fail("abs", self.abs, "true or false")
        for name in numeric_fields():
            v = getattr(self, name)
            if v is None and name in _MAYBE_UNSET:
                continue
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                _fail(name, v, "a number")
            try:
                f = float(v)
            except (OverflowError, ValueError, TypeError):  # e.g. an integer beyond float range
                _fail(name, v, "a finite number")
            object.__setattr__(self, name, f)
        self.validate()

    # -- validation -------------------------------------------------------------------------

    def validate(self) -> None:
        """Raise ValueError naming the first bad field, its value and what is allowed."""
        for name in ("name", "description", "color"):
            if not isinstance(getattr(self, name), str):
                _fail(name, getattr(self, name), "a string")
            try:
                getattr(self, name).encode("utf-8")
            except UnicodeEncodeError:
                _fail(name, getattr(self, name), "a string of Unicode characters (no lone surrogates)")
        if not _HEX.fullmatch(self.color):
            _fail("color", self.color, "a hex colour '#rrggbb'")
        for name in numeric_fields():
            v = getattr(self, name)
            if v is None and name in _MAYBE_UNSET:
                continue
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                _fail(name, v, "a finite number")
        positive = ("body_length", "body_width", "body_height", "mass", "wheelbase", "track_front", "track_rear")
        for name in positive:
            _check(self, name, getattr(self, name) > 0, "> 0")
        _check(self, "com_height", 0 <= self.com_height <= self.body_height, f"in [0, body_height={self.body_height}]")
        _check(self, "mount_height", 0 <= self.mount_height <= self.body_height, f"in [0, body_height={self.body_height}]")
        half_wb = self.wheelbase / 2
        _check(self, "com_offset", abs(self.com_offset) < half_wb,
               f"between the axles, |com_offset| < wheelbase/2 (wheelbase={self.wheelbase!r})")
        _check(self, "max_steer_deg", 0 <= self.max_steer_deg <= 60, "in [0, 60] degrees")
        _check(self, "brake_force", self.brake_force >= 0, ">= 0")
        for axle in ("front", "rear"):
            get = lambda f: getattr(self, f"{f}_{axle}")  # noqa: E731
            _check(self, f"rest_length_{axle}", get("rest_length") > 0, "> 0")
            _check(self, f"travel_{axle}", 0 < get("travel") <= get("rest_length"),
                   f"in (0, rest_length_{axle}={get('rest_length')}]")
            _check(self, f"strut_angle_deg_{axle}", abs(get("strut_angle_deg")) <= 45, "in [-45, 45] degrees")
            _check(self, f"spring_{axle}", get("spring") > 0, "> 0")
            _check(self, f"damper_{axle}", get("damper") >= 0, ">= 0")
            _check(self, f"tire_radius_{axle}", get("tire_radius") > 0, "> 0")
            _check(self, f"tire_width_{axle}", get("tire_width") > 0, "> 0")
            _check(self, f"friction_{axle}", get("friction") > 0, "> 0")
        if self.inertia is not None:
            ix, iy, iz = self.inertia
            ok = all(math.isfinite(i) and i > 0 for i in self.inertia) and ix + iy >= iz and iy + iz >= ix and ix + iz >= iy
            _check(self, "inertia", ok, "three finite positive principal moments obeying the triangle inequality")
        if self.model is CarModel.CLASSIC:
            if self.throttle_force is None:
                _fail("throttle_force", None, "given for model='classic' (the spec's drive force k, §4.1)")
            _check(self, "throttle_force", self.throttle_force >= 0, ">= 0")
            for name in SIM_FIELDS:
                if getattr(self, name) is not None:
                    _fail(name, getattr(self, name), "left unset for model='classic' (a sim-model field; "
                          "set model = 'sim' to use it)")
        else:
            self._validate_sim()

    def _validate_sim(self) -> None:
        if self.throttle_force is not None:
            _fail("throttle_force", self.throttle_force, "left unset for model='sim' (the engine drives the "
                  "wheels; see engine_torque and gear_ratios)")
        missing = [n for n in SIM_REQUIRED if getattr(self, n) is None]
        if missing:
            raise ValueError(f"model='sim' needs {', '.join(missing)}")
        rpm, torque = self.engine_rpm, self.engine_torque
        _check(self, "engine_rpm", 2 <= len(rpm) <= MAX_CURVE_POINTS and rpm[0] > 0
               and all(b > a for a, b in zip(rpm, rpm[1:])),
               f"2 to {MAX_CURVE_POINTS} increasing positive engine speeds [rpm]")
        _check(self, "engine_torque", len(torque) == len(rpm) and min(torque) >= 0,
               f"one torque >= 0 [N·m] per engine_rpm point ({len(rpm)})")
        _check(self, "idle_rpm", rpm[0] <= self.idle_rpm < self.redline_rpm,
               f"in [engine_rpm[0]={rpm[0]:g}, redline_rpm={self.redline_rpm:g})")
        _check(self, "redline_rpm", self.redline_rpm <= rpm[-1], f"<= engine_rpm[-1]={rpm[-1]:g} (inside the curve)")
        _check(self, "launch_rpm", self.idle_rpm < self.launch_rpm < self.redline_rpm,
               f"in (idle_rpm={self.idle_rpm:g}, redline_rpm={self.redline_rpm:g})")
        _check(self, "shift_up_rpm", self.launch_rpm < self.shift_up_rpm <= self.redline_rpm,
               f"in (launch_rpm={self.launch_rpm:g}, redline_rpm={self.redline_rpm:g}]")
        gears = self.gear_ratios
        _check(self, "gear_ratios", 1 <= len(gears) <= MAX_GEARS and gears[-1] > 0
               and all(b < a for a, b in zip(gears, gears[1:])),
               f"1 to {MAX_GEARS} decreasing positive ratios")
        # After an upshift at shift_up_rpm the engine drops by the ratio step; below shift_down_rpm
        # the gearbox would shift straight back down.
        after = min([self.shift_up_rpm * b / a for a, b in zip(gears, gears[1:])], default=self.shift_up_rpm)
        _check(self, "shift_down_rpm", self.idle_rpm < self.shift_down_rpm < after,
               f"in (idle_rpm={self.idle_rpm:g}, {after:.0f}): above idle and below the engine speed after an "
               f"upshift at shift_up_rpm (else the gearbox hunts)")
        positive = ("wheel_inertia_front", "wheel_inertia_rear", "engine_inertia", "clutch_torque", "reverse_ratio",
                    "final_drive")
        for name in positive:
            _check(self, name, getattr(self, name) > 0, "> 0")
        at_least_0 = ("handbrake_torque", "engine_brake_torque", "diff_front_preload", "diff_rear_preload",
                      "diff_centre_preload", "anti_roll_front", "anti_roll_rear", "drag_area", "downforce_area")
        for name in at_least_0:
            _check(self, name, getattr(self, name) >= 0, ">= 0")
        for name in ("diff_front_bias", "diff_rear_bias", "diff_centre_bias"):
            _check(self, name, getattr(self, name) >= 1, ">= 1 (torque bias ratio)")
        for name in ("centre_split", "downforce_front", "brake_bias_front"):
            _check(self, name, 0 <= getattr(self, name) <= 1, "in [0, 1]")
        _check(self, "tire_load_sensitivity", 0 <= self.tire_load_sensitivity <= 0.5, "in [0, 0.5]")
        _check(self, "shift_time", 0 <= self.shift_time <= 2, "in [0, 2] seconds")
        _check(self, "drivetrain_efficiency", 0 < self.drivetrain_efficiency <= 1, "in (0, 1]")
        _check(self, "contact_samples", 0 <= self.contact_samples <= 5,
               "in [0, 5] (0: the single ray; n: the tire's circle on n sections across its width)")

    # -- derived quantities -------------------------------------------------------------------

    @property
    def principal_inertia(self) -> tuple[float, float, float]:
        """[kg·m²] Ixx, Iyy, Izz: as given, or of a uniform solid box of the body's size and mass."""
        if self.inertia is not None:
            return self.inertia
        m, x, y, z = self.mass, self.body_length, self.body_width, self.body_height
        return (m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12)

    def axle(self, field: str, axle: str) -> float:
        """A per-axle field, e.g. ``spec.axle('spring', 'front')``."""
        return getattr(self, f"{field}_{axle}")

    # -- construction, files and presets ------------------------------------------------------

    def replace(self, **changes: Any) -> "CarSpec":
        """A copy with some fields changed (validated); an unknown field name is an error."""
        _check_keys(changes.keys(), source="replace()", require_all=False)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The TOML schema as a plain dict: enums as their strings, tuples as lists, unset fields
        (a derived inertia, a classic car's sim fields) omitted."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if f.name == "model" and v is CarModel.CLASSIC:
                continue  # the default: classic files stay as they were
            out[f.name] = v.value if isinstance(v, enum.Enum) else list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "car spec") -> "CarSpec":
        """Build from a TOML-style dict. Unknown or missing keys raise ValueError naming them."""
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a table of car fields, got {type(data).__name__}")
        _check_keys(data.keys(), source=source, require_all=True)
        try:
            return cls(**data)
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None

    @classmethod
    def from_toml(cls, path: str | Path) -> "CarSpec":
        """Load a car TOML file (flat keys, the field names of this class)."""
        path = Path(path)
        return cls.from_dict(read_toml(path, "car file"), source=str(path))

    def to_toml(self, path: str | Path) -> None:
        """Write this spec as a car TOML file that ``from_toml`` reads back equal."""
        lines = [f"# Bit Shox car spec: {_toml_value(self.name)[1:-1]}"]  # escaped: no control characters
        for key, v in self.to_dict().items():
            lines.append(f"{key} = {_toml_value(v)}")
        Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")

    @classmethod
    def preset(cls, name: str) -> "CarSpec":
        """A bundled preset (the spec's prefabs, §3): see ``bitshox_ti.presets()``."""
        names = presets()
        if name not in names:
            raise ValueError(f"preset={name!r}: unknown; available presets: {', '.join(names)}")
        with resources.files(__package__).joinpath(f"presets/{name}.toml").open("rb") as fh:
            data = tomllib.load(fh)
        return cls.from_dict(data, source=f"preset {name!r}")


def presets() -> list[str]:
    """Names of the bundled car presets."""
    folder = resources.files(__package__).joinpath("presets")
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


# The sim model's fields; those not in SIM_REQUIRED default to SIM_DEFAULTS for model = "sim".
SIM_DEFAULTS: dict[str, Any] = {
    "tire_load_sensitivity": 0.0, "abs": False, "handbrake_torque": 0.0, "brake_bias_front": 0.5,
    "engine_inertia": 0.15,
    "engine_brake_torque": 0.0, "shift_time": 0.2, "drivetrain_efficiency": 0.9,
    "diff_front": DiffType.OPEN, "diff_front_preload": 0.0, "diff_front_bias": 1.0,
    "diff_rear": DiffType.OPEN, "diff_rear_preload": 0.0, "diff_rear_bias": 1.0,
    "diff_centre": DiffType.OPEN, "diff_centre_preload": 0.0, "diff_centre_bias": 1.0, "centre_split": 0.5,
    "anti_roll_front": 0.0, "anti_roll_rear": 0.0, "drag_area": 0.0, "downforce_area": 0.0,
    "downforce_front": 0.5, "contact_samples": 0,
}
SIM_REQUIRED = ("wheel_inertia_front", "wheel_inertia_rear", "engine_rpm", "engine_torque", "idle_rpm", "redline_rpm",
                "clutch_torque", "launch_rpm", "gear_ratios", "reverse_ratio", "final_drive", "shift_up_rpm",
                "shift_down_rpm")
SIM_FIELDS = SIM_REQUIRED + tuple(SIM_DEFAULTS)

_OPTIONAL = {"name", "description", "color", "inertia", "model", "throttle_force"} | set(SIM_FIELDS)
_NON_NUMERIC = {"name", "description", "color", "drive", "inertia", "model", "abs", "engine_rpm", "engine_torque",
                "gear_ratios", "diff_front", "diff_rear", "diff_centre", "contact_samples"}
_MAYBE_UNSET = {"throttle_force"} | set(SIM_FIELDS)


def numeric_fields() -> list[str]:
    return [f.name for f in dataclasses.fields(CarSpec) if f.name not in _NON_NUMERIC]


def _field_names() -> list[str]:
    return [f.name for f in dataclasses.fields(CarSpec)]


def _check_keys(keys, *, source: str, require_all: bool) -> None:
    names = _field_names()
    for key in keys:
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"{source}: unknown key {key!r}{hint}; allowed keys: {', '.join(names)}")
    if require_all:
        missing = [n for n in names if n not in keys and n not in _OPTIONAL]
        if missing:
            raise ValueError(f"{source}: missing key(s) {', '.join(missing)}")


def _enum(cls, field: str, value):
    """An enum member from itself or its (case-insensitive) string; ValueError lists the choices."""
    if isinstance(value, cls):
        return value
    allowed = "one of " + ", ".join(repr(m.value) for m in cls)
    if isinstance(value, str):
        try:
            return cls(value.strip().lower())
        except ValueError:
            pass
    _fail(field, value, allowed)


def _number_tuple(field: str, value) -> tuple[float, ...]:
    allowed = "a list of finite numbers"
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or any(isinstance(x, bool) or not isinstance(x, numbers.Real)
                                                   for x in value):
        _fail(field, value, allowed)
    try:
        out = tuple(float(x) for x in value)
    except (OverflowError, ValueError, TypeError):
        _fail(field, value, allowed)
    if not all(math.isfinite(x) for x in out):
        _fail(field, value, allowed)
    return out


def _inertia_tuple(value) -> tuple[float, float, float]:
    allowed = "three numbers [Ixx, Iyy, Izz] in kg·m²"
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        _fail("inertia", value, allowed)
    if any(isinstance(x, bool) or not isinstance(x, numbers.Real) for x in value):
        _fail("inertia", value, allowed)
    try:
        return tuple(float(x) for x in value)
    except (OverflowError, ValueError, TypeError):
        _fail("inertia", value, allowed)


def _fail(field: str, value: Any, allowed: str):
    raise ValueError(f"{field}={_show(value)}: must be {allowed}")


def _show(value: Any) -> str:
    """repr() of a value for an error message; an integer too long to print is summarised."""
    try:
        return repr(value)
    except ValueError:  # int beyond sys.get_int_max_str_digits()
        return f"<an integer of {value.bit_length()} bits>"


def _check(spec: CarSpec, field: str, ok: bool, allowed: str) -> None:
    if not ok:
        _fail(field, getattr(spec, field), allowed)


_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\t": "\\t", "\r": "\\r"}


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        # A TOML basic string: backslash, quote and the control characters (U+0000-U+001F, U+007F)
        # escaped, so that from_toml reads back exactly this string.
        return '"' + "".join(_TOML_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if c < " " or c == "\x7f" else c)
                             for c in v) + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)  # shortest repr round-trips exactly
    return str(v)
