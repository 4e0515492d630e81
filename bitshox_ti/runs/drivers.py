"""Drivers: who presses the pedals. Each computes the whole fleet's controls at once (NumPy over
the fleet, no per-car Python loop) at its own control rate, apart from the physics rate.

A driver has ``control_hz`` and ``controls(t, state) -> (throttle, brake, steer)``, three (N,)
arrays; ``reset(fleet, stage)`` is called once before the run.
- ``ConstantDriver``: fixed throttle, brake, steer (scalars or per car).
- ``ScriptDriver``: a timeline of keyframes (CSV ``t,throttle,brake,steer``), interpolated linearly.
- ``AutopilotDriver``: follows the stage's route (pure pursuit, speed control, car-following).
- ``BroadcastDriver``: the spec's "every car gets the same input" (set from outside, e.g. a gamepad).
- ``ReplayDriver``: a recorded control log (``ControlLog``), replayed exactly.
"""

from __future__ import annotations

import copy
import csv
import math
from pathlib import Path

import numpy as np

from ..base import quat, rng
from ..base.files import open_data_file, read_npz, write_atomic
from ..fleet import Fleet, FleetState
from ..kernels import queues as queue_kernel
from ..kernels.preview import allowed_speed, route_points
from ..model.surfaces import FRICTION, MAGIC_FORMULA, magic_formula_peak
from ..world.paths import PathTracker, finish_s, stage_paths

DEFAULT_CONTROL_HZ = 50.0
TC_SLIP_LOW, TC_SLIP_HIGH = 0.8, 1.2  # traction control: full throttle up to 0.8 × the peak slip, none from 1.2 ×
TC_SPEED = 3.0  # [m/s] below this the traction control allows the slip speed of the peak slip at this speed
SLIDE_ANGLE = 0.05  # [rad] stability control (sim cars): body slip angle from which it acts (fully at twice it)
SLIDE_SPEED = 5.0  # [m/s] and the speed above which
QUEUE_ORDERS = 4  # sorted queues kept by AutopilotDriver.queue_order
PEAK_SLIP = np.array([magic_formula_peak(b, c, e) for b, c, _d, e in MAGIC_FORMULA])  # per surface id


class Driver:
    """Base class: holds the control rate and the fleet size."""

    control_hz: float = DEFAULT_CONTROL_HZ
    n: int = 0

    def reset(self, fleet: Fleet, stage=None) -> None:
        self.n = fleet.n_cars

    def controls(self, t: float, state: FleetState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def state_dict(self) -> dict:
        """Internal state a resumed run restores (most drivers are a pure function of t and state)."""
        return {}

    def load_state_dict(self, d: dict) -> None:
        pass

    def for_cars(self, cars: range, field: int) -> "Driver":
        """This driver for the block ``cars`` (global indices) of a field of ``field`` cars (a
        shard, ``bitshox_ti.runs.shard``): a copy that drives those cars as it would in the whole run.
        Drivers that treat every car alike return a plain copy; per-car data is sliced."""
        return copy.copy(self)


def _per_car(value, cars: range, field: int, what: str):
    """A scalar as is; a per-car array of the field sliced to ``cars``."""
    a = np.asarray(value)
    if a.ndim == 0:
        return value
    if a.shape != (field,):
        raise ValueError(f"{what}: {a.shape[0] if a.ndim == 1 else a.shape} values; the field has {field} cars")
    return a[cars.start:cars.stop].copy()


def _check_hz(control_hz: float) -> float:
    if not (isinstance(control_hz, (int, float)) and math.isfinite(control_hz) and 1.0 <= control_hz <= 1000.0):
        raise ValueError(f"control_hz={control_hz!r}: must be in [1, 1000] Hz")
    return float(control_hz)


class ConstantDriver(Driver):
    def __init__(self, throttle=0.0, brake=0.0, steer=0.0, *, control_hz: float = DEFAULT_CONTROL_HZ):
        self.values = (throttle, brake, steer)
        self.control_hz = _check_hz(control_hz)

    def controls(self, t, state):
        return tuple(np.broadcast_to(np.asarray(v, np.float64), (self.n,)).copy() for v in self.values)

    def for_cars(self, cars, field):
        d = copy.copy(self)
        d.values = tuple(_per_car(v, cars, field, f"ConstantDriver {name}")
                         for name, v in zip(("throttle", "brake", "steer"), self.values))
        return d


class BroadcastDriver(Driver):
    """Every car gets the same input, changed with ``set`` (spec §2: one input drives all cars)."""

    def __init__(self, *, control_hz: float = DEFAULT_CONTROL_HZ):
        self.control_hz = _check_hz(control_hz)
        self.input = (0.0, 0.0, 0.0)

    def set(self, throttle: float = 0.0, brake: float = 0.0, steer: float = 0.0) -> None:
        self.input = (float(throttle), float(brake), float(steer))

    def state_dict(self) -> dict:
        return {"input": list(self.input)}

    def load_state_dict(self, d: dict) -> None:
        self.input = tuple(d["input"])

    def controls(self, t, state):
        return tuple(np.full(self.n, v) for v in self.input)


class ScriptDriver(Driver):
    """Keyframes (t [s], throttle, brake, steer), linearly interpolated; held before the first and
    after the last keyframe. Every car follows the same timeline."""

    COLUMNS = ("t", "throttle", "brake", "steer")

    def __init__(self, t, throttle, brake, steer, *, control_hz: float = DEFAULT_CONTROL_HZ, source: str = "script"):
        try:
            self.keys = np.array([t, throttle, brake, steer], np.float64)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"{source}: t, throttle, brake and steer must be sequences of numbers of one length") from None
        if self.keys.ndim != 2 or self.keys.shape[1] == 0:
            raise ValueError(f"{source}: needs at least one keyframe")
        if not np.isfinite(self.keys).all():
            raise ValueError(f"{source}: keyframe values must be finite numbers")
        if (np.diff(self.keys[0]) <= 0).any():
            k = int(np.flatnonzero(np.diff(self.keys[0]) <= 0)[0]) + 1
            raise ValueError(f"{source}: keyframe {k + 1} t={self.keys[0, k]}: times must increase strictly")
        self.control_hz = _check_hz(control_hz)

    @classmethod
    def load(cls, path: str | Path, *, control_hz: float = DEFAULT_CONTROL_HZ) -> "ScriptDriver":
        """A CSV timeline: header ``t,throttle,brake,steer`` (any order; missing controls are 0),
        one keyframe per row; lines starting with # are comments."""
        path = Path(path)
        with open_data_file(path, "script file") as fh:
            try:
                text = fh.read().decode("utf-8-sig")  # a byte-order mark (spreadsheet exports) is skipped
            except (OSError, UnicodeDecodeError) as e:
                raise ValueError(f"{path}: cannot read script: {e}") from None
        lines = [(i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip() and not line.lstrip().startswith("#")]
        if not lines:
            raise ValueError(f"{path}: empty script; expected a header 't,throttle,brake,steer' and keyframes")
        try:
            header = [h.strip() for h in next(csv.reader([lines[0][1]]))]
        except csv.Error as e:
            raise ValueError(f"{path}: line {lines[0][0]}: not CSV: {e}") from None
        unknown = [h for h in header if h not in cls.COLUMNS]
        if unknown or "t" not in header:
            raise ValueError(f"{path}: line {lines[0][0]}: header {header}: "
                             f"columns must be among {list(cls.COLUMNS)} and include 't'")
        repeated = sorted({h for h in header if header.count(h) > 1})
        if repeated:
            raise ValueError(f"{path}: line {lines[0][0]}: header {header}: column(s) {', '.join(repeated)} given twice")
        cols = {name: [] for name in cls.COLUMNS}
        for lineno, line in lines[1:]:
            try:
                row = next(csv.reader([line]), [])
            except csv.Error as e:
                raise ValueError(f"{path}: line {lineno}: not CSV: {e}") from None
            if len(row) != len(header):
                raise ValueError(f"{path}: line {lineno}: {len(row)} values for {len(header)} columns")
            for name, value in zip(header, row):
                try:
                    cols[name].append(float(value))
                except ValueError:
                    raise ValueError(f"{path}: line {lineno}: {name}={value.strip()!r}: must be a number") from None
            for name in cls.COLUMNS:
                if name not in header:
                    cols[name].append(0.0)
        return cls(*(cols[name] for name in cls.COLUMNS), control_hz=control_hz, source=str(path))

    def controls(self, t, state):
        t_keys = self.keys[0]
        return tuple(np.full(self.n, np.interp(t, t_keys, self.keys[k])) for k in (1, 2, 3))


class ControlLog:
    """Records the controls a run applied, for ``ReplayDriver``: a .npz with ``t`` (K,) [s] and
    ``controls`` (K, N, 3) float32 throttle, brake, steer (each held from t[k] to t[k+1])."""

    def __init__(self):
        self.t: list[float] = []
        self.rows: list[np.ndarray] = []

    def append(self, t: float, throttle, brake, steer) -> None:
        self.t.append(float(t))
        self.rows.append(np.stack([throttle, brake, steer], axis=1).astype(np.float32))

    def save(self, path: str | Path) -> None:
        def write(tmp: Path) -> None:
            with tmp.open("wb") as fh:
                np.savez_compressed(fh, t=np.array(self.t), controls=np.array(self.rows))

        write_atomic(path, write)


class ReplayDriver(Driver):
    """Replays a ControlLog: at time t, the last logged controls at or before t (zero-order hold)."""

    def __init__(self, t, controls, *, control_hz: float = DEFAULT_CONTROL_HZ, source: str = "replay"):
        t, controls = np.asarray(t), np.asarray(controls)
        for name, a in (("t", t), ("controls", controls)):
            if a.dtype.kind not in "iuf":
                raise ValueError(f"{source}: {name} has dtype {a.dtype}; it must hold real numbers")
        with np.errstate(over="ignore"):  # beyond float32: inf, refused below
            self.t = t.astype(np.float64)
            self.log = controls.astype(np.float32)
        self.source = source
        if (self.t.ndim != 1 or self.log.ndim != 3 or self.log.shape[2] != 3 or self.log.shape[0] != len(self.t)
                or len(self.t) == 0):
            raise ValueError(f"{source}: expected t (K,) and controls (K, N, 3), got {self.t.shape} and {self.log.shape}")
        if not np.isfinite(self.t).all() or (np.diff(self.t) <= 0).any():
            raise ValueError(f"{source}: t must be finite times that increase strictly")
        if not np.isfinite(self.log).all():
            k = tuple(int(i) for i in np.argwhere(~np.isfinite(self.log))[0])
            raise ValueError(f"{source}: controls[{k[0]}, {k[1]}, {k[2]}]={controls[k].item()!r}: must be finite (as float32)")
        self.control_hz = _check_hz(control_hz)

    @classmethod
    def load(cls, path: str | Path, *, control_hz: float = DEFAULT_CONTROL_HZ) -> "ReplayDriver":
        path = Path(path)
        data = read_npz(path, "control log")
        missing = [key for key in ("t", "controls") if key not in data]
        if missing:
            raise ValueError(f"{path}: not a Bit Shox control log (.npz with t and controls): no {', '.join(missing)}")
        return cls(data["t"], data["controls"], control_hz=control_hz, source=str(path))

    def for_cars(self, cars, field):
        """A log of the whole field is sliced to the block; a log of as many cars as the block (the
        shard's own, written with --log-controls in a shard) is used as it is."""
        d = copy.copy(self)
        if self.log.shape[1] == field:
            d.log = self.log[:, cars.start:cars.stop]
        elif self.log.shape[1] != len(cars):
            raise ValueError(f"{self.source}: the log is for {self.log.shape[1]} cars; the field has {field}, "
                             f"the shard {len(cars)}")
        return d

    def reset(self, fleet, stage=None):
        super().reset(fleet, stage)
        if self.log.shape[1] != self.n:
            raise ValueError(f"{self.source}: the log is for {self.log.shape[1]} cars, the fleet has {self.n}")

    def controls(self, t, state):
        k = max(int(np.searchsorted(self.t, t + 1e-9, side="right")) - 1, 0)
        row = self.log[k].astype(np.float64)
        return row[:, 0].copy(), row[:, 1].copy(), row[:, 2].copy()


class AutopilotDriver(Driver):
    """Drives every car along the stage route.

    - Steering: pure pursuit toward the point of its lane a look-ahead L_d = 4 m + 0.5 s·v ahead
      (capped at 40 m): δ = atan(2·L·sin α / L_d), α the angle to that point, L the wheelbase.
      A car keeps the lane it starts in (its lateral offset from the centreline at the start).
    - Speed: a target that is the smallest of the car's pace × its top speed, the segment's speed
      limit, and, over a preview of the road ahead, the corner speed √(a_lat/|κ|) reachable with
      braking deceleration a_brake; a_lat and a_brake scale with the surface's friction multiplier
      (snow and ice are driven slower). Throttle and brake are proportional to the speed error.
    - Car-following: each car keeps a gap of 5 m + 1.2 s·v to the car ahead in its lane (the
      nearest car further along the route that overlaps it sideways), slowing to the speed that
      closes the gap error in 1.2 s, and no faster than it can stop behind it at its planning
      deceleration; so a queue on one road behaves like traffic. With car-to-car
      contact every car on the road counts (a rolled or finished one too); without, only those
      still in the race. A car it fails to stop for is hit.
    - Pace: each car's top speed and accelerations are scaled by a factor in [0.85, 1] from a
      counter-based hash of (seed, car), so a fleet is not in lockstep.
    - On an open route a car can always stop before the road's end, and brakes to a stop once past
      the finish.
    - Traction control (sim-model cars only; classic cars' controls are untouched): for each
      powered wheel on the ground, its slip speed √((ω·r − v)² + v_y²) (v the car's forward speed;
      the side slip v_y = v·tan α counted above TC_SPEED only, as α is ill-defined near rest) over
      the slip speed at the peak of the surface's Magic Formula curve, κ_peak·max(|v|, TC_SPEED);
      the throttle is capped at 1 up to TC_SLIP_LOW (0.8) of that for the largest wheel, falling
      linearly to 0 at TC_SLIP_HIGH (1.2). Without it the engine's torque in the low gears spins
      the wheels far past the peak (κ ≫ 1), where a tire has little side force left, and the
      automatic gearbox shifts up on the racing engine: the car slides and spins out instead of
      pulling away (the rock garden's mud start: every rally_sim car left the terrain).
    - Stability control (sim-model cars only): above SLIDE_SPEED, a car whose body slip angle β
      (its velocity's angle to its heading) exceeds SLIDE_ANGLE gets its throttle cut and its front
      wheels turned along its velocity (countersteer, road-wheel angle β), blended in linearly up to
      2·SLIDE_ANGLE. A sim car's tires have a grip limit the classic law lacks, and pure pursuit
      alone steers a sliding car further into the slide: 10 sports_sim cars on gravel_forest for
      90 s spent 111 s off the road in all without it, 8 s with it (snow_pass: 321 s and 0 s).
    """

    LOOKAHEAD_MIN = 4.0  # [m]
    LOOKAHEAD_TIME = 0.5  # [s]
    LOOKAHEAD_MAX = 40.0  # [m]
    A_LAT = 4.0  # [m/s²] cornering target on dry tarmac
    A_BRAKE = 4.0  # [m/s²] planning deceleration on dry tarmac
    GAP_MIN = 5.0  # [m] standstill gap to the car ahead (bumper to bumper)
    HEADWAY = 1.2  # [s]
    PREVIEW = 12  # road samples over the preview distance
    FOLLOW_CANDIDATES = 6  # cars ahead along the route checked for one in the same lane

    def __init__(self, *, seed: int = 0, top_speed: float = 30.0, control_hz: float = DEFAULT_CONTROL_HZ):
        if not (math.isfinite(top_speed) and top_speed > 0):
            raise ValueError(f"top_speed={top_speed!r}: must be > 0 m/s")
        self.seed = int(seed)
        self.top_speed = float(top_speed)
        self.control_hz = _check_hz(control_hz)
        self.car_index: np.ndarray | None = None  # global car indices (a shard's); None: 0..n-1

    def for_cars(self, cars, field):
        d = copy.copy(self)
        d.car_index = np.arange(cars.start, cars.stop)
        return d

    def reset(self, fleet, stage=None, tracker=None):
        """``tracker``: a PathTracker to share with the run's outcomes (one projection per step);
        it also says each car's route (without one, every car is on the stage's first route)."""
        if stage is None:
            raise ValueError("the autopilot driver needs a stage with a route")
        super().reset(fleet, stage)
        self.paths = stage_paths(stage)
        self.solid = bool(getattr(fleet, "collisions", False))  # whether the cars ahead can be hit
        self.tracker = tracker or PathTracker(self.paths, np.zeros(self.n, np.int64), stage.start_s(fleet.n_cars))
        self.car_route = self.tracker.car_route
        self.closed = self.paths.closed[self.car_route]
        self.route_length = self.paths.length[self.car_route]
        self.finish_s = finish_s(self.route_length, self.closed)
        # On a road network cars of every route queue on the carriageways they share.
        self.carriageways = stage.carriageways if getattr(stage, "is_network", False) else None
        index = np.arange(self.n) if getattr(self, "car_index", None) is None else self.car_index
        if len(index) != self.n:
            raise ValueError(f"AutopilotDriver: set up for {len(index)} cars (for_cars), the fleet has {self.n}")
        self.pace = rng.uniform(self.seed, 1, index, 0.85, 1.0)  # a car's pace: a hash of (seed, its index)
        specs = fleet.specs
        self.wheelbase = np.array([s.wheelbase for s in specs])
        self.max_steer = np.radians([s.max_steer_deg for s in specs])
        self.length = np.array([s.body_length for s in specs])
        self.width = np.array([s.body_width for s in specs])
        self.powered = np.array([s.drive.powered for s in specs])  # (n, 4)
        self.radius = np.array([[s.tire_radius_front] * 2 + [s.tire_radius_rear] * 2 for s in specs])
        # Each car keeps the lane it starts in: its lateral offset from the centreline.
        state = fleet.state()
        _, lateral = self.tracker.update(fleet.time, state.position[:, 0], state.position[:, 1])
        margin = np.maximum(self.paths.width[self.car_route] / 2 - 0.5 * self.width - 0.3, 0.0)
        self.lane = np.clip(lateral, -margin, margin)

    def state_dict(self) -> dict:
        return {"lane": self.lane}  # the route tracker is saved with the outcomes it is shared with

    def start_speeds(self, stage, s, gap, index, route=None) -> np.ndarray:
        """(n,) [m/s] the speeds of a spread start's cars at their first step (``StartField.place``):
        at positions ``s`` [m] along their routes ``route`` (default the first) with ``gap`` [m] to
        the car ahead in their lane (bumper to bumper), cars ``index`` (global): the road speed
        (``road_speed``), no faster than keeps the gap GAP_MIN + HEADWAY·v."""
        pace = rng.uniform(self.seed, 1, index, 0.85, 1.0)
        following = np.maximum(np.asarray(gap, float) - self.GAP_MIN, 0.0) / self.HEADWAY
        return np.minimum(self.road_speed(stage, s, pace, route), following)

    def road_speed(self, stage, s, pace, route=None) -> np.ndarray:
        """(n,) [m/s] a car's speed on a free road at positions s along its route on dry tarmac:
        pace × top speed, the speed limit there and the corner speed √(A_LAT·pace/|κ|)."""
        paths = stage_paths(stage)
        route = np.zeros(len(np.atleast_1d(s)), np.int64) if route is None else route
        kappa, limit = paths.sample(np.stack([paths.curvature, paths.speed_limit], axis=1), route, s).T
        corner = np.sqrt(self.A_LAT * pace / np.maximum(np.abs(kappa), 1e-6))
        return np.minimum.reduce([self.top_speed * pace, limit, corner])

    def load_state_dict(self, d: dict) -> None:
        self.lane = np.array(d["lane"])

    def controls(self, t, state):
        paths = self.paths
        # Parked cars have not moved: their route positions are kept, not projected again.
        progress, lateral = self.tracker.update(t, state.position[:, 0], state.position[:, 1], still=state.parked)
        # Cars the kernel does not simulate (parked, off the terrain, diverged) hold still; the rest
        # are driven (a field waiting for its start costs nothing here).
        throttle, brake, steer = np.zeros(self.n), np.ones(self.n), np.zeros(self.n)
        live = np.flatnonzero(~(state.parked | state.off_terrain | state.diverged))
        if live.size == 0:
            return throttle, brake, steer
        s = progress[live]
        route = self.car_route[live]
        position = state.position[live]
        fwd = quat.rotate(state.orientation[live], np.array([1.0, 0.0, 0.0]))
        v = np.einsum("ij,ij->i", state.velocity[live], fwd)
        speed = np.maximum(v, 0.0)
        pace = self.pace[live]
        # Pure pursuit.
        lookahead = np.clip(self.LOOKAHEAD_MIN + self.LOOKAHEAD_TIME * speed, self.LOOKAHEAD_MIN, self.LOOKAHEAD_MAX)
        target, heading = route_points(paths.kernel_tables, paths.point_tables, route, s + lookahead)
        target = target + self.lane[live, None] * np.stack([-np.sin(heading), np.cos(heading)], axis=1)
        to_target = target - position[:, :2]
        alpha = np.arctan2(to_target[:, 1], to_target[:, 0]) - np.arctan2(fwd[:, 1], fwd[:, 0])
        alpha = (alpha + np.pi) % (2 * np.pi) - np.pi
        delta = np.arctan2(2.0 * self.wheelbase[live] * np.sin(alpha), np.linalg.norm(to_target, axis=1))
        steer[live] = np.clip(delta / np.maximum(self.max_steer[live], 1e-6), -1.0, 1.0)
        # Target speed from the road ahead.
        grip = FRICTION[np.clip(state.wheel_surface[live], 0, None)].mean(axis=1)
        grip = np.where(state.wheel_contact[live].any(axis=1), grip, 1.0)
        a_lat = self.A_LAT * grip * pace
        a_brake = self.A_BRAKE * grip * pace
        preview = speed**2 / (2 * a_brake) + lookahead + 10.0
        v_allowed = allowed_speed(paths.kernel_tables, route, s, preview, a_lat, a_brake,
                                  np.linspace(0.0, 1.0, self.PREVIEW))
        if not self.closed.all():  # an open route ends: be able to stop before its end
            end = np.sqrt(2 * a_brake * np.maximum(self.route_length[live] - s - 5.0, 0.0))
            v_allowed = np.where(self.closed[live], v_allowed, np.minimum(v_allowed, end))
        v_target = np.minimum(self.top_speed * pace, v_allowed)
        finished = ~self.closed & (progress >= self.finish_s)
        v_target = self.following(live, state, progress, lateral, speed, v_target, finished, a_brake)
        v_target = np.where(finished[live], 0.0, v_target)
        throttle[live], brake[live] = self.pedals(v_target, v)
        mask = state.sim[live]
        if mask.any():  # traction control (class docstring); classic cars' rows are left as they are
            sim, v_sim = live[mask], np.abs(v[mask])[:, None]
            slip_long = state.wheel_spin_rate[sim] * self.radius[sim] - v[mask][:, None]  # ω·r − v [m/s]
            slip_lat = np.where(v_sim > TC_SPEED, np.tan(state.slip_angle[sim]) * v_sim, 0.0)  # v_y [m/s]
            allowed = PEAK_SLIP[np.clip(state.wheel_surface[sim], 0, None)] * np.maximum(v_sim, TC_SPEED)
            ratio = np.hypot(slip_long, slip_lat) / allowed
            ratio = np.where(self.powered[sim] & state.wheel_contact[sim], ratio, 0.0).max(axis=1)
            cap = np.clip((TC_SLIP_HIGH - ratio) / (TC_SLIP_HIGH - TC_SLIP_LOW), 0.0, 1.0)
            # Stability control: a car sliding sideways beyond SLIDE_ANGLE (body slip angle β, its
            # velocity's angle to its heading) gets no throttle and its front wheels pointed along
            # its velocity (countersteer), blended in over another SLIDE_ANGLE.
            left = quat.rotate(state.orientation[sim], np.array([0.0, 1.0, 0.0]))
            v_side = np.einsum("ij,ij->i", state.velocity[sim], left)
            beta = np.arctan2(v_side, np.maximum(np.abs(v[mask]), 1e-6))
            sliding = np.clip((np.abs(beta) - SLIDE_ANGLE) / SLIDE_ANGLE, 0.0, 1.0) * (np.abs(v[mask]) > SLIDE_SPEED)
            throttle[sim] = np.minimum(throttle[sim], cap) * (1.0 - sliding)
            countersteer = np.clip(beta / np.maximum(self.max_steer[sim], 1e-6), -1.0, 1.0)
            steer[sim] = (1.0 - sliding) * steer[sim] + sliding * countersteer
        return throttle, brake, steer

    def pedals(self, v_target, v):
        """(throttle, brake) towards v_target [m/s] from the forward speed v: proportional to the
        speed error, coasting (neither pedal) within 0.5 m/s above the target."""
        error = v_target - v
        return np.clip(0.5 * error, 0.0, 1.0), np.clip(-0.4 * (error + 0.5), 0.0, 1.0)

    def blocking(self, state, finished) -> np.ndarray:
        """(n,) the cars in the way of those behind them: with car-to-car contact every car on the
        road (a run parks cars that are done aside: runs/start.py); without it, cars still in the
        race (finished and rolled cars are passed through)."""
        gone = state.off_terrain | state.parked | state.diverged
        return ~gone if self.solid else ~(finished | state.rolled | gone)

    def following(self, live, state, progress, lateral, speed, v_road, finished, a_brake):
        """The target speed of the ``live`` cars: v_road, or less to keep the gap of GAP_MIN +
        HEADWAY·v to the car ahead in its lane, closing the gap error in HEADWAY; and never more
        than a speed from which braking at ``a_brake`` [m/s²] (its planning deceleration, per car)
        stops it GAP_MIN behind where the car ahead would stop braking as hard:
        v² ≤ v_ahead² + 2·a_brake·(gap − GAP_MIN) (a Gipps-style safe speed, so a queue or a crash
        ahead is braked for in time, not once the gap is already short)."""
        speeds = np.zeros(self.n)
        speeds[live] = speed
        ahead, gap = self.leaders(live, progress, lateral, self.blocking(state, finished))
        desired = self.GAP_MIN + self.HEADWAY * speed
        v_ahead = speeds[ahead]
        follow = np.maximum(v_ahead + (gap - desired) / self.HEADWAY, 0.0)
        safe = np.sqrt(v_ahead**2 + 2.0 * a_brake * np.maximum(gap - self.GAP_MIN, 0.0))
        return np.minimum(v_road, np.where(np.isfinite(gap), np.minimum(follow, safe), np.inf))

    def leaders(self, query, progress, lateral, blocking, queues=None):
        """(ahead, gap) for the cars ``query`` (indices): the nearest blocking car ahead in its lane
        (among the next FOLLOW_CANDIDATES cars of its queue, the first whose body overlaps it
        sideways: ``sideways``) and the gap to it, bumper to bumper [m] (np.inf and any index where
        there is none), by the kernel of ``kernels.queues``. progress, lateral, blocking: (n,),
        every car; ``queues``: (key, position, period) of every car, if not ``queues(progress)``
        (e.g. positions flipped, to find the cars behind)."""
        key, pos, period = self.queues(progress) if queues is None else queues
        mode, target, margin = self.sideways(lateral)
        return queue_kernel.leaders(self.queue_order(key, pos, blocking), key, pos, period, lateral, target,
                                    self.width, self.length, query, mode, margin, self.FOLLOW_CANDIDATES)

    def sideways(self, lateral) -> tuple[int, np.ndarray, float]:
        """How the leader search tells that a car ahead is in a car's lane (``kernels.queues``):
        their offsets closer than half their widths + 0.3 m (OVERLAP)."""
        return queue_kernel.OVERLAP, lateral, 0.3

    def queue_order(self, key, pos, blocking) -> queue_kernel.SortedQueues:
        """The ``blocking`` cars sorted by queue ``key``, then along it by ``pos`` (a stable sort),
        kept for the last few (key, pos) arrays: a control step asks for the same order many times
        (the car-following, MOBIL's searches ahead and behind in each lane)."""
        cache = self.__dict__.setdefault("_queue_orders", [])
        for k, p, b, order in cache:
            if k is key and p is pos and np.array_equal(b, blocking):
                return order
        order = queue_kernel.SortedQueues(key, pos, blocking)
        cache.insert(0, (key, pos, blocking.copy(), order))
        del cache[QUEUE_ORDERS:]
        return order

    def on_roads(self, progress) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """On a road network, (carriageway key, position, period, leg) of every car at route
        positions ``progress`` (``Carriageways.position``), computed once per tracker update for
        the tracker's own progress (``PathTracker.on_roads``: a control step asks many times)."""
        if progress is self.tracker.progress:
            return self.tracker.on_roads(self.carriageways)
        return self.carriageways.position(self.car_route, progress)

    def queues(self, progress) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(key, position, period) per car: cars with one key queue on one carriageway, ordered by
        position [m] along it, wrapping every ``period`` [m] (inf: an open road). Here each route
        is a queue of its own (its cars' route positions, wrapped on a closed route); on a road
        network each carriageway is (``Stage.carriageways``)."""
        if self.carriageways is not None:
            key, pos, period, _ = self.on_roads(progress)
            return key, pos, period
        cached = getattr(self, "_route_queues", None)
        if cached is None or cached[0] is not progress:
            pos = np.where(self.closed, np.mod(progress, self.route_length), progress)
            self._route_queues = (progress, (self.car_route, pos, np.where(self.closed, self.route_length, np.inf)))
        return self._route_queues[1]
