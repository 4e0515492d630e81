"""A fleet of cars on one terrain: parameters, state and controls as struct-of-arrays buffers
(columns in ``bitshox_ti.physics.layout``), stepped by the Taichi kernels of ``bitshox_ti.kernels``
(the classic model's and the sim model's)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .base import quat
from .base.files import read_npz, write_atomic
from .kernels import runtime
from .kernels.contact import Contacts
from .kernels.packing import pack_params, pack_sim_params
from .model.spec import MAX_GEARS, CarModel, CarSpec
from .model.surfaces import FRICTION, tire_table
from .model.terrain import Terrain
from .physics import layout as L
from .physics.figures import check_stability, static_compression
from .physics.lanes import LANE_CHOICES
from .state import FleetState, FleetView

DEFAULT_DT = 1.0 / 200.0  # [s] physics step: 5 ms, stable for every preset (docs/physics.md, "Physics step and stability")
DEFAULT_LANES = 8  # the kernels' lane group (bitshox_ti.physics.lanes; the fastest here, docs/benchmarks.md)
# Below these many cars (classic) or sim cars a kernel runs its loop on the calling thread: Taichi's
# parallel loop gains nothing there and dispatching it costs (docs/benchmarks.md, "What was tried").
CLASSIC_SERIAL_BELOW = 500
SIM_SERIAL_BELOW = 600


class Fleet:
    """N cars on a terrain, each with its own CarSpec, stepped together.

    ``Fleet(terrain, specs)`` with a list of specs (one per car), or ``Fleet(terrain, spec, count=N)``.
    ``dt`` is the physics step [s] (default 5 ms). Place the cars before the first step.
    ``collisions``: whether cars meet (car-to-car contact, ``kernels/contact.py``; on by default,
    switchable between steps through ``fleet.collisions``).
    A spec that cannot be stable at ``dt`` is refused (``check_stability``) unless
    ``allow_unstable`` (for tests of divergence handling).
    """

    def __init__(self, terrain: Terrain, specs: CarSpec | Sequence[CarSpec], count: int | None = None,
                 dt: float | None = None, collisions: bool = True, *, allow_unstable: bool = False):
        if not isinstance(terrain, Terrain):
            raise ValueError(f"terrain: expected a bitshox_ti.Terrain, got {type(terrain).__name__}")
        if isinstance(specs, CarSpec):
            if count is None:
                count = 1
            if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
                raise ValueError(f"count={count!r}: must be a positive integer")
            specs = [specs] * int(count)
        else:
            specs = list(specs)
            if count is not None and count != len(specs):
                raise ValueError(f"count={count!r}: must be None or len(specs)={len(specs)} when specs is a list")
            if not specs:
                raise ValueError("specs: the fleet needs at least one car")
            for i, s in enumerate(specs):
                if not isinstance(s, CarSpec):
                    raise ValueError(f"specs[{i}]: expected a CarSpec, got {type(s).__name__}")
        dt = DEFAULT_DT if dt is None else dt
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or not 0 < dt <= 0.02:
            raise ValueError(f"dt={dt!r}: must be a physics step in (0, 0.02] seconds")
        if not allow_unstable:
            check_stability(specs, float(dt))
        runtime.ensure_init()
        self.terrain = terrain
        self.specs: tuple[CarSpec, ...] = tuple(specs)
        self.dt = float(dt)
        self.steps = 0  # physics steps taken
        n = len(self.specs)
        self.car_p, self.wheel_p = pack_params(self.specs)
        self.body = np.zeros((n, L.BODY), np.float32)
        self.body[:, L.QUAT + 3] = 1.0
        self.wheel_s = np.zeros((n, 4, L.WHEEL_S), np.float32)
        self.ctrl = np.zeros((n, L.CTRL), np.float32)
        self.flags = np.zeros(n, np.int32)
        self.wheel_o = np.zeros((n, 4, L.WHEEL_O), np.float32)
        self.wheel_o[:, :, L.SURFACE] = -1
        self._placed = np.zeros(n, bool)
        self._surf_mu = FRICTION.copy()
        # The sim model's buffers: one row per sim car (layout, "the sim model").
        self.sim_idx = np.flatnonzero([s.model is CarModel.SIM for s in self.specs]).astype(np.int32)
        self.flags[self.sim_idx] |= L.SIM
        self.sim_p, self.simw_p = pack_sim_params([self.specs[i] for i in self.sim_idx])
        m = len(self.sim_idx)
        self.sim_s = np.zeros((m, L.SIM_S), np.float32)
        self.sim_o = np.zeros((m, L.SIM_O), np.float32)
        self.simw_o = np.zeros((m, 4, L.SIMW_O), np.float32)
        self._tire_tab = tire_table()
        # Kernels take C-contiguous buffers in place (Taichi copies anything else back and forth).
        self._heights = np.ascontiguousarray(terrain.heights, dtype=np.float32)
        self._surfaces = np.ascontiguousarray(terrain.surfaces, dtype=np.int32)
        self._lanes = DEFAULT_LANES
        self.contacts = Contacts(n)
        self._collisions = True
        self.collisions = collisions
        self._events = _no_events()

    @property
    def n_cars(self) -> int:
        return len(self.specs)

    @property
    def lanes(self) -> int:
        """Cars the step kernels (classic and sim) step together per thread iteration (SIMD lanes,
        see ``bitshox_ti.physics.lanes``); 1 is the scalar path. Results are bit-identical for every value;
        each value compiles its own kernels once."""
        return self._lanes

    @lanes.setter
    def lanes(self, value: int) -> None:
        if isinstance(value, bool) or value not in LANE_CHOICES:
            raise ValueError(f"lanes={value!r}: must be one of {', '.join(map(str, LANE_CHOICES))}")
        self._lanes = int(value)

    @property
    def contact(self) -> np.ndarray:
        """(N, layout.CAR_CONTACT) float32: the contact buffer (the other cars' force, torque and count)."""
        return self.contacts.contact

    @property
    def collisions(self) -> bool:
        """Whether cars meet: car-to-car contact in the step (on by default). Switching it off
        lets cars pass through each other from the next step on, and forgets who touched whom."""
        return self._collisions

    @collisions.setter
    def collisions(self, value: bool) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"collisions={value!r}: must be True or False")
        if not value:
            self.contacts.clear()
        self._collisions = bool(value)

    @property
    def contact_events(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The car-to-car contacts begun during the last ``step`` call, each pair once: arrays
        (car, other car (> car), physics step it began at (the fleet's step count after it),
        closing speed [m/s] at first touch). At most layout.EVENTS per car and launch are kept."""
        return self._events

    @property
    def time(self) -> float:
        """[s] simulated time (steps × dt, exact in float64)."""
        return self.steps * self.dt

    # -- placing and driving ------------------------------------------------------------------

    def place(self, x, y, yaw=0.0, height=None, *, pitch=0.0, roll=0.0, speed=0.0, cars=None) -> None:
        """Put cars on the terrain, at rest (or moving forward at ``speed`` [m/s]).

        x, y [m]: centre of mass position; yaw [rad] heading (0 = +X, counter-clockwise).
        height None: standing on the ground, body tilted to the terrain under the wheels, springs
        at their static compression. height [m]: centre of mass that far above the ground at (x, y),
        with the given pitch and roll [rad] (intrinsic Z-Y-X: yaw, then pitch nose-down positive,
        then roll left-side-up positive), wheels at full droop.
        Each argument is a scalar or an array of one value per placed car; ``cars`` picks the cars
        (indices; default all).
        """
        idx = np.arange(self.n_cars) if cars is None else _indices(cars, self.n_cars)
        m = len(idx)
        x, y = _per_car(x, m, "x"), _per_car(y, m, "y")
        yaw, pitch, roll = (_per_car(v, m, name, 1e3) for v, name in ((yaw, "yaw"), (pitch, "pitch"), (roll, "roll")))
        speed = _per_car(speed, m, "speed", 0.5 * L.MAX_SPEED)
        if height is not None:
            height = _per_car(height, m, "height", 1e4)
            if (height <= 0).any():
                k = int(np.flatnonzero(height <= 0)[0])
                raise ValueError(f"height[{k}]={height[k]}: must be > 0 (the centre of mass above the ground)")
        inside = self.terrain.contains(x, y)
        if not inside.all():
            k = int(np.flatnonzero(~inside)[0])
            (x0, x1), (y0, y1) = self.terrain.extent
            raise ValueError(f"place: car {int(idx[k])} at x={x[k]}, y={y[k]} is outside the terrain "
                             f"(x in [{x0}, {x1}], y in [{y0}, {y1}])")
        mount = self.wheel_p[idx][:, :, L.MOUNT:L.MOUNT + 3].astype(np.float64)
        axis = self.wheel_p[idx][:, :, L.AXIS:L.AXIS + 3].astype(np.float64)
        radius = self.wheel_p[idx][:, :, L.RADIUS].astype(np.float64)
        rest = self.wheel_p[idx][:, :, L.REST].astype(np.float64)
        ground = self.terrain.height(x, y)
        if height is None:
            length = rest - static_compression([self.specs[i] for i in idx])
            contact_b = mount + axis * (length + radius)[..., None]  # tire bottoms, body frame
            wb = (mount[:, 0, 0] - mount[:, 2, 0])
            tr = 0.5 * ((mount[:, 0, 1] - mount[:, 1, 1]) + (mount[:, 2, 1] - mount[:, 3, 1]))

            def gaps(q):  # centre-of-mass height at which each tire touches the ground
                off = quat.rotate(q[:, None, :], contact_b)
                h = self.terrain.height(x[:, None] + off[..., 0], y[:, None] + off[..., 1])
                return np.where(np.isnan(h), ground[:, None], h) - off[..., 2]  # over the edge: level

            for _ in range(6):  # level the gaps; tilting moves the tires over the ground, so iterate
                gap = gaps(quat.from_yaw_pitch_roll(yaw, pitch, roll))
                pitch = pitch + np.arctan2(0.5 * (gap[:, 2] + gap[:, 3] - gap[:, 0] - gap[:, 1]), wb)
                roll = roll + np.arctan2(0.5 * (gap[:, 0] + gap[:, 2] - gap[:, 1] - gap[:, 3]), tr)
            q = quat.from_yaw_pitch_roll(yaw, pitch, roll)
            z = gaps(q).mean(axis=1)
        else:
            length = rest  # first step replaces it by the ray's length (flag PLACED)
            q = quat.from_yaw_pitch_roll(yaw, pitch, roll)
            z = ground + height
        fwd = quat.rotate(q, np.array([1.0, 0.0, 0.0]))
        body = np.zeros((m, L.BODY))
        body[:, L.POS:L.POS + 3] = np.stack([x, y, z], axis=1)
        body[:, L.QUAT:L.QUAT + 4] = q
        body[:, L.VEL:L.VEL + 3] = fwd * speed[:, None]
        self.body[idx] = body
        self.wheel_s[idx] = 0.0
        self.wheel_s[idx, :, L.LENGTH] = length
        self.wheel_s[idx, :, L.SPIN_RATE] = speed[:, None] / radius
        self.wheel_o[idx] = 0.0
        self.wheel_o[idx, :, L.SURFACE] = -1
        self.flags[idx] = L.PLACED | (self.flags[idx] & L.SIM)
        self._placed[idx] = True
        self._place_sim(idx, speed)

    def _place_sim(self, idx: np.ndarray, speed: np.ndarray) -> None:
        """Sim cars among the placed: engine at idle in first gear, or, moving, in the lowest
        gear that keeps the engine below its upshift speed."""
        rows = np.flatnonzero(np.isin(self.sim_idx, idx))
        if not len(rows):
            return
        speed_of = dict(zip(idx.tolist(), speed.tolist()))
        for k in rows:
            p = self.sim_p[k]
            v = speed_of[int(self.sim_idx[k])]
            wheel = v / float(self.wheel_p[self.sim_idx[k], 0, L.RADIUS])
            gear = 1
            ratios = p[L.GEAR_RATIOS:L.GEAR_RATIOS + int(p[L.N_GEARS])] * p[L.FINAL_DRIVE]
            while gear < len(ratios) and ratios[gear - 1] * wheel > p[L.SHIFT_UP]:
                gear += 1
            self.sim_s[k] = 0.0
            self.sim_s[k, L.ENGINE_SPEED] = max(float(p[L.IDLE]), float(ratios[gear - 1] * wheel))
            self.sim_s[k, L.GEAR_NOW] = self.sim_s[k, L.GEAR_NEXT] = gear
        self.sim_o[rows] = 0.0
        self.sim_o[rows, L.GEAR_O] = self.sim_s[rows, L.GEAR_NOW]
        self.sim_o[rows, L.RPM] = self.sim_s[rows, L.ENGINE_SPEED] * 60 / (2 * math.pi)
        self.simw_o[rows] = 0.0

    @property
    def solid(self) -> np.ndarray:
        """(N,) bool: the cars others can hit (all but those parked aside and diverged ones)."""
        return (self.flags & (L.ASIDE | L.DIVERGED)) == 0

    def park(self, cars, *, solid: bool = True) -> None:
        """Take cars out of the simulation where they stand; ``place`` puts them back in. A parked
        car is an immovable obstacle to the others, or, not ``solid``, out of the way: out of
        car-to-car contact (a start wave waiting in the paddock for a slot another car stands on)."""
        idx = _indices(cars, self.n_cars)
        self.flags[idx] |= L.PARKED | (0 if solid else L.ASIDE)
        self.body[idx, L.VEL:L.VEL + 3] = 0.0
        self.body[idx, L.OMEGA:L.OMEGA + 3] = 0.0

    def set_controls(self, throttle=0.0, brake=0.0, steer=0.0, handbrake=0.0, gear=0) -> None:
        """Driver inputs, held until changed (each call sets them all): scalars or (N,) arrays.

        throttle, brake, handbrake in [0, 1]; steer in [−1, 1], +1 = full left. Values outside
        the range are clamped to it; NaN/inf, a wrong shape or length raise ValueError.
        Sim-model cars only (classic cars ignore them): handbrake, and gear, the gear request:
        0 automatic (the default), −1 reverse, 1..8 hold that gear (clamped to the car's top
        gear); whole numbers only.
        """
        n = self.n_cars
        values = [_per_car(v, n, name) for v, name in ((throttle, "throttle"), (brake, "brake"), (steer, "steer"),
                                                         (handbrake, "handbrake"), (gear, "gear"))]
        bad = (values[4] != np.round(values[4])) | (values[4] < -1) | (values[4] > MAX_GEARS)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(f"gear[{k}]={values[4][k]!r}: must be a whole number in [-1, {MAX_GEARS}] "
                             "(0 automatic, -1 reverse)")
        self.ctrl[:, L.THROTTLE] = np.clip(values[0], 0.0, 1.0)  # all validated before any is set
        self.ctrl[:, L.BRAKE] = np.clip(values[1], 0.0, 1.0)
        self.ctrl[:, L.STEER] = np.clip(values[2], -1.0, 1.0)
        self.ctrl[:, L.HANDBRAKE] = np.clip(values[3], 0.0, 1.0)
        self.ctrl[:, L.GEAR] = values[4]

    def _classic_kernel(self):
        """The classic kernel this fleet's step launches: its lane width's, serial below
        CLASSIC_SERIAL_BELOW cars."""
        from .kernels.classic import step_kernel

        return step_kernel(self._lanes, serial=self.n_cars < CLASSIC_SERIAL_BELOW)

    def _sim_kernel(self):
        """The sim kernel this fleet's step launches (fleets with sim cars): serial below
        SIM_SERIAL_BELOW sim cars."""
        from .kernels.sim import (
            sim_step_kernel,  # compiled only for fleets with sim cars
        )

        return sim_step_kernel(self._lanes, serial=len(self.sim_idx) < SIM_SERIAL_BELOW)

    @property
    def kernels_compiled(self) -> bool:
        """Whether every kernel this fleet's step launches is compiled in this process already; if
        not, the next step compiles them (seconds with Taichi's offline cache warm, up to a
        minute with it empty: once per machine and version)."""
        from .kernels.launch import is_compiled

        kernels = ([self._classic_kernel()] if len(self.sim_idx) < self.n_cars else []) + (
            [self._sim_kernel()] if len(self.sim_idx) else [])
        return all(is_compiled(k) for k in kernels)

    def step(self, n: int = 1) -> None:
        """Advance the fleet by n physics steps of ``dt``: one kernel launch per car model present
        (the classic kernel, the sim kernel), each car's state in registers meanwhile. With
        collisions on, a broad phase first finds the cars that may touch within the n steps; those
        step one step at a time after the contact stage (kernels/contact.py)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n <= MAX_STEPS_PER_CALL:
            raise ValueError(f"n={n!r}: must be an integer number of steps in [0, {MAX_STEPS_PER_CALL}]")
        if not self._placed.all():
            k = int(np.flatnonzero(~self._placed)[0])
            raise RuntimeError(f"car {k} has not been placed: call fleet.place(...) before fleet.step()")
        if n == 0:
            return
        c = self.contacts
        near = self._collisions and c.broad_phase(self.car_p, self.body, self.flags, self.terrain.origin, self.dt, n,
                                                   self.steps)
        self._launch(n, near=False)
        if near:
            for k in range(n):
                c.pairs(self.car_p, self.body, self.flags, self.dt, k)
                self._launch(1, near=True)
        self._events = c.events(self.steps + 1) if near else _no_events()
        self.steps += int(n)

    def _launch(self, n: int, near: bool) -> None:
        """One launch of n steps per car model present, of the near cars or of the others."""
        from .kernels.launch import launch  # compiled on first use, after runtime.init

        if len(self.sim_idx) < self.n_cars:
            launch(self._classic_kernel(), *self._classic_args(n, near))
        if len(self.sim_idx):
            launch(self._sim_kernel(), *self._sim_args(n, near))

    def _terrain_args(self) -> tuple:
        t = self.terrain
        return self._heights, self._surfaces, self._surf_mu, float(t.cell), float(t.origin[0]), float(t.origin[1])

    def _classic_args(self, n: int, near: bool = False) -> tuple:
        """The classic kernel's arguments for ``n`` steps (of the near cars, or the others), in its
        signature's groups."""
        return (self.car_p, self.wheel_p, self.ctrl, self.contacts.contact, self.body, self.wheel_s, self.flags,
                self.wheel_o, *self._terrain_args(), self.dt, int(n), int(near))

    def _sim_args(self, n: int, near: bool = False) -> tuple:
        """The sim kernel's arguments for ``n`` steps (of the near cars, or the others), in its
        signature's groups."""
        return (self.car_p, self.wheel_p, self.sim_idx, self.sim_p, self.simw_p, self._tire_tab, self.ctrl,
                self.contacts.contact, self.body, self.wheel_s, self.flags, self.sim_s, self.wheel_o, self.sim_o,
                self.simw_o, *self._terrain_args(), self.dt, int(n), int(near))

    # -- checkpoints --------------------------------------------------------------------------

    def checkpoint_arrays(self) -> dict[str, np.ndarray]:
        """Everything needed to rebuild this fleet exactly, as named arrays (see ``save``)."""
        unique: dict[CarSpec, int] = {}
        index = np.array([unique.setdefault(s, len(unique)) for s in self.specs], np.int32)
        meta = {"schema": CHECKPOINT_SCHEMA, "dt": self.dt, "steps": self.steps, "collisions": self._collisions,
                "specs": [s.to_dict() for s in unique], "cell": self.terrain.cell,
                "origin": list(self.terrain.origin)}
        return {"meta": np.array(json.dumps(meta)), "spec_index": index, "body": self.body,
                "wheel_s": self.wheel_s, "ctrl": self.ctrl, "flags": self.flags, "wheel_o": self.wheel_o,
                "sim_s": self.sim_s, "sim_o": self.sim_o, "simw_o": self.simw_o,
                "contact": self.contacts.contact, "touch": self.contacts.touch, "placed": self._placed, "heights": self.terrain.heights, "surfaces": self.terrain.surfaces}

    def save(self, path: str | Path) -> None:
        """Checkpoint the fleet (terrain, specs, state, controls) to a .npz file, atomically.
        ``Fleet.load`` continues it bit-identically. Data only: loading evaluates nothing."""
        arrays = self.checkpoint_arrays()
        write_atomic(path, lambda tmp: _savez(tmp, arrays))

    @classmethod
    def load(cls, path: str | Path) -> "Fleet":
        """A fleet from a ``save`` checkpoint."""
        return cls.from_checkpoint_arrays(read_npz(path, "fleet checkpoint"), source=str(path))

    @classmethod
    def from_checkpoint_arrays(cls, data: dict[str, np.ndarray], *, source: str = "checkpoint") -> "Fleet":
        try:
            meta = json.loads(str(data["meta"]))
        except (KeyError, ValueError) as e:
            raise ValueError(f"{source}: not a Bit Shox fleet checkpoint: {e}") from None
        if meta.get("schema") not in READS_SCHEMAS:
            raise ValueError(f"{source}: checkpoint schema {meta.get('schema')!r}; this version reads "
                             f"{', '.join(map(repr, READS_SCHEMAS))}")
        terrain = Terrain.from_heights(data["heights"], meta["cell"], tuple(meta["origin"]), data["surfaces"])
        kinds = [CarSpec.from_dict(d, source=f"{source} spec {k}") for k, d in enumerate(meta["specs"])]
        index = data["spec_index"]
        if index.ndim != 1 or len(index) == 0 or index.min() < 0 or index.max() >= len(kinds):
            raise ValueError(f"{source}: spec_index does not match the {len(kinds)} stored specs")
        # A /2 checkpoint predates contact: its cars touched nobody, and collisions were off.
        fleet = cls(terrain, [kinds[k] for k in index], dt=meta["dt"], collisions=bool(meta.get("collisions", False)),
                    allow_unstable=True)  # checked when made
        names = ("body", "wheel_s", "ctrl", "flags", "wheel_o", "sim_s", "sim_o", "simw_o")
        for name in names + (("contact", "touch") if "touch" in data else ()):
            target = getattr(fleet.contacts if name in ("contact", "touch") else fleet, name)
            if data[name].shape != target.shape or data[name].dtype != target.dtype:
                raise ValueError(f"{source}: {name} has shape {data[name].shape} {data[name].dtype}, "
                                 f"expected {target.shape} {target.dtype}")
            target[...] = data[name]
        if data["placed"].shape != fleet._placed.shape:
            raise ValueError(f"{source}: placed has shape {data['placed'].shape}, expected {fleet._placed.shape}")
        fleet._placed[...] = data["placed"]
        fleet.steps = int(meta["steps"])
        return fleet

    # -- reading ------------------------------------------------------------------------------

    @property
    def view(self) -> FleetView:
        """The fleet's buffers as they are now, by name (read-only float32 views, no copies); valid
        until the next step or placement. For a snapshot that stays, :meth:`state`."""
        return FleetView(self)

    def state_after_park(self, state: FleetState) -> FleetState:
        """A snapshot of the fleet now, from ``state`` (taken since the last step, before cars were
        parked): only the body and flags copied again (``FleetState.with_body``)."""
        if state.time != self.time:
            raise ValueError(f"state_after_park: the snapshot is of t = {state.time} s, the fleet at t = {self.time} s")
        return state.with_body(self.body.copy(), self.flags.copy())

    def state(self) -> FleetState:
        """A snapshot (copies) of the fleet after the last step."""
        sim = (self.sim_idx.copy(), self.sim_o.copy(), self.simw_o.copy(), self.sim_s.copy()) if len(self.sim_idx) else None
        return FleetState(self.time, self.body.copy(), self.wheel_o.copy(), self.wheel_s.copy(), self.flags.copy(), sim,
                          self.contacts.contact[:, :L.C_COUNT + 1].copy())


CHECKPOINT_SCHEMA = "bitshox.fleet-checkpoint/3"  # /2: the sim model's buffers, 5 controls; /3: car contact
READS_SCHEMAS = ("bitshox.fleet-checkpoint/2", CHECKPOINT_SCHEMA)
MAX_STEPS_PER_CALL = 2**31 - 1  # the kernel's step counter is an int32


def _no_events():
    empty = np.zeros(0, np.int64)
    return empty, empty, empty, np.zeros(0, np.float32)


def _savez(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with path.open("wb") as fh:
        np.savez_compressed(fh, **arrays)


def _per_car(value, n: int, name: str, limit: float = 1e30) -> np.ndarray:
    """A float64 (n,) array from a real scalar or a (n,) array-like of reals, each finite and
    within ±limit; ValueError names the argument."""
    try:
        raw = np.asarray(value)
        if raw.dtype.kind not in "biuf":  # no strings, complex numbers, objects or dates
            raise TypeError
        a = raw.astype(np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name}={value!r}: must be a real number or an array of {n} real numbers") from None
    if a.ndim == 0:
        a = np.full(n, float(a))
    elif a.shape != (n,):
        raise ValueError(f"{name}: shape {a.shape} does not match the {n} cars; give a scalar or shape ({n},)")
    bad = ~(np.abs(a) <= limit)  # NaN, ±inf and absurd values
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{k}]={a[k]}: must be finite and within ±{limit:g}")
    return a


def _indices(cars, n: int) -> np.ndarray:
    idx = np.atleast_1d(np.asarray(cars))
    if idx.size == 0:
        return np.zeros(0, np.int64)
    if idx.dtype == bool:
        if idx.shape != (n,):
            raise ValueError(f"cars: a boolean mask must have shape ({n},), got {idx.shape}")
        return np.flatnonzero(idx)
    if not np.issubdtype(idx.dtype, np.integer) or idx.ndim != 1:
        raise ValueError(f"cars={cars!r}: must be car indices (integers) or a boolean mask")
    if ((idx < 0) | (idx >= n)).any():
        raise ValueError(f"cars: index out of range for {n} cars: {idx[(idx < 0) | (idx >= n)][0]}")
    return idx


def __getattr__(name: str):
    """What fleet.py held in 0.1 and now lives elsewhere (bitshox_ti.legacy.MOVED_NAMES)."""
    from .legacy import moved_name

    return moved_name(__name__, name)
