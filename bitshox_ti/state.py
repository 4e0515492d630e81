"""The fleet's state as its readers see it, by name, never by buffer column: :class:`FleetState`, a
snapshot (copies, float64 fields made on first read), and :class:`FleetView`, the live buffers as
read-only float32 views (no copies), for readers that look every frame (telemetry, drive)."""

from __future__ import annotations

import types

import numpy as np

from .physics import layout as L

assert L.QUAT == L.POS + 3  # the pose (position, quaternion) is one 7-column slice of the body buffer


class _Field:
    """A FleetState field: computed from the snapshot's buffers on first access, then kept."""

    def __init__(self, doc: str, make):
        self.__doc__, self.make = doc, make

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, state, owner=None):
        if state is None:
            return self
        cache = state._cache
        if self.name not in cache:
            cache[self.name] = self.make(state._body, state._wheel_o, state._wheel_s, state._flags)
        return cache[self.name]


def _body3(col):
    return lambda b, wo, ws, f: b[:, col:col + 3].astype(np.float64)


def _wheel3(col):
    return lambda b, wo, ws, f: wo[:, :, col:col + 3].astype(np.float64)


def _wheel(col, dtype=np.float64):
    return lambda b, wo, ws, f: wo[:, :, col].astype(dtype)


def _flag(bit):
    return lambda b, wo, ws, f: (f & bit) != 0


class _SimField(_Field):
    """A FleetState field of the sim model: (N, ...) with the sim cars' values in their rows and
    ``fill`` (NaN or 0) in the classic cars'."""

    def __init__(self, doc: str, make, fill=np.nan, dtype=np.float64):
        super().__init__(doc, make)
        self.fill, self.dtype = fill, dtype

    def __get__(self, state, owner=None):
        if state is None:
            return self
        cache = state._cache
        if self.name not in cache:
            idx, sim_o, simw_o, sim_s = state._sim
            values = self.make(sim_o, simw_o, sim_s)
            out = np.full((len(state._flags),) + values.shape[1:], self.fill, self.dtype)
            out[idx] = values
            cache[self.name] = out
        return cache[self.name]


class _ContactField(_Field):
    """A FleetState field of car-to-car contact, from the snapshot's contact rows (layout.C_*)."""

    def __get__(self, state, owner=None):
        if state is None:
            return self
        cache = state._cache
        if self.name not in cache:
            cache[self.name] = self.make(state._contact)
        return cache[self.name]


class FleetState:
    """A snapshot of the fleet (copies). N cars; wheel order FL, FR, RL, RR; world axes.

    The fleet's buffers are copied when the snapshot is taken; each field below is converted
    (float64 arrays) the first time it is read, so a reader pays only for what it uses.
    """

    __slots__ = ("time", "_body", "_wheel_o", "_wheel_s", "_flags", "_sim", "_contact", "_cache")

    position = _Field("(N, 3) [m] centre of mass", _body3(L.POS))
    orientation = _Field("(N, 4) quaternion (x, y, z, w), body → world",
                         lambda b, wo, ws, f: b[:, L.QUAT:L.QUAT + 4].astype(np.float64))
    velocity = _Field("(N, 3) [m/s] of the centre of mass", _body3(L.VEL))
    angular_velocity = _Field("(N, 3) [rad/s]", _body3(L.OMEGA))
    wheel_contact = _Field("(N, 4) bool", lambda b, wo, ws, f: wo[:, :, L.CONTACT] > 0.5)
    wheel_compression = _Field("(N, 4) [m] spring compression C (spec §4.2)", _wheel(L.COMPRESSION))
    suspension_force = _Field("(N, 4, 3) [N] at the strut base", _wheel3(L.F_SUSPENSION))
    lateral_force = _Field("(N, 4, 3) [N] at the wheel centre", _wheel3(L.F_LATERAL))
    throttle_force = _Field("(N, 4, 3) [N] at the wheel centre", _wheel3(L.F_THROTTLE))
    brake_force = _Field("(N, 4, 3) [N] at the wheel centre", _wheel3(L.F_BRAKE))
    wheel_center = _Field("(N, 4, 3) [m] the spring's end (spec §2.2.2)", _wheel3(L.CENTER))
    wheel_spin = _Field("(N, 4) [rad] spin angle in [0, 2π)",
                        lambda b, wo, ws, f: ws[:, :, L.SPIN].astype(np.float64))
    wheel_spin_rate = _Field("(N, 4) [rad/s]", lambda b, wo, ws, f: ws[:, :, L.SPIN_RATE].astype(np.float64))
    wheel_steer = _Field("(N, 4) [rad] road-wheel steer angle", _wheel(L.STEER_ANGLE))
    contact_point = _Field("(N, 4, 3) [m] (zeros in the air)", _wheel3(L.CONTACT_POINT))
    contact_normal = _Field("(N, 4, 3) unit ground normal (zeros in the air)", _wheel3(L.NORMAL))
    wheel_surface = _Field("(N, 4) int surface id (−1 in the air)", _wheel(L.SURFACE, np.int32))
    rolled = _Field("(N,) bool: upside down (body up axis points below the horizon)", _flag(L.ROLLED))
    off_terrain = _Field("(N,) bool: left the grid; frozen since", _flag(L.OFF_TERRAIN))
    parked = _Field("(N,) bool: waiting, not simulated, until placed again (Fleet.park)", _flag(L.PARKED))
    longitudinal_force = _Field("(N, 4, 3) [N] at the wheel centre: throttle + brake (classic), the tire's "
                                "longitudinal force (sim)",
                                lambda b, wo, ws, f: (wo[:, :, L.F_THROTTLE:L.F_THROTTLE + 3]
                                                      + wo[:, :, L.F_BRAKE:L.F_BRAKE + 3]).astype(np.float64))
    sim = _Field("(N,) bool: a sim-model car (the fields below hold values for these cars only)", _flag(L.SIM))
    engine_rpm = _SimField("(N,) [rpm] engine speed (sim; NaN for classic cars)",
                           lambda so, swo, ss: so[:, L.RPM].astype(np.float64))
    gear = _SimField("(N,) int engaged gear: −1 reverse, 0 neutral or shifting, 1..n (sim; 0 for classic cars)",
                     lambda so, swo, ss: so[:, L.GEAR_O].astype(np.int32), fill=0, dtype=np.int32)
    clutch = _SimField("(N,) clutch engagement in [0, 1] (sim; NaN for classic cars)",
                       lambda so, swo, ss: so[:, L.CLUTCH].astype(np.float64))
    engine_torque = _SimField("(N,) [N·m] (sim; NaN for classic cars)",
                              lambda so, swo, ss: so[:, L.ENGINE_TORQUE].astype(np.float64))
    slip_ratio = _SimField("(N, 4) κ = (ω·r − v_x)/max(|v_x|, V_LOW) (sim; NaN for classic cars)",
                           lambda so, swo, ss: swo[:, :, L.SLIP_RATIO].astype(np.float64))
    slip_angle = _SimField("(N, 4) [rad] α = atan(v_y/max(|v_x|, V_LOW)) (sim; NaN for classic cars)",
                           lambda so, swo, ss: swo[:, :, L.SLIP_ANGLE].astype(np.float64))
    tire_force_long = _SimField("(N, 4) [N] tire force along the rolling direction (sim; NaN for classic cars)",
                                lambda so, swo, ss: swo[:, :, L.F_LONG].astype(np.float64))
    tire_force_lat = _SimField("(N, 4) [N] tire force to the wheel's left (sim; NaN for classic cars)",
                               lambda so, swo, ss: swo[:, :, L.F_LAT].astype(np.float64))
    drive_torque = _SimField("(N, 4) [N·m] from the driveline (sim; NaN for classic cars)",
                             lambda so, swo, ss: swo[:, :, L.DRIVE_TORQUE].astype(np.float64))
    diverged = _Field("(N,) bool: its state blew up (NaN/inf, speed ≥ 150 m/s or spin ≥ 100 rad/s); frozen at "
                      "its last good state, the rest of the fleet unaffected", _flag(L.DIVERGED))
    car_contacts = _ContactField("(N,) int: how many other cars touch it (car-to-car contact)",
                                 lambda c: c[:, L.C_COUNT].astype(np.int32))
    car_contact_force = _ContactField("(N, 3) [N]: the sum of the other cars' forces on it",
                                      lambda c: c[:, L.C_FORCE:L.C_FORCE + 3].astype(np.float64))

    def __init__(self, time: float, body: np.ndarray, wheel_o: np.ndarray, wheel_s: np.ndarray, flags: np.ndarray,
                 sim: tuple | None = None, contact: np.ndarray | None = None):
        """time [s]; copies of the fleet's buffers (see ``bitshox_ti.physics.layout``), which the snapshot owns; sim:
        (sim_idx, sim_o, simw_o, sim_s) copies, None for a fleet without sim cars; contact: the first
        C_COUNT + 1 columns of the contact buffer, None for no car touching."""
        if sim is None:
            sim = (np.zeros(0, np.int32), np.zeros((0, L.SIM_O), np.float32), np.zeros((0, 4, L.SIMW_O), np.float32),
                   np.zeros((0, L.SIM_S), np.float32))
        if contact is None:
            contact = np.zeros((len(flags), L.C_COUNT + 1), np.float32)
        for name, value in (("time", time), ("_body", body), ("_wheel_o", wheel_o), ("_wheel_s", wheel_s),
                            ("_flags", flags), ("_sim", sim), ("_contact", contact), ("_cache", {})):
            object.__setattr__(self, name, value)

    def __setattr__(self, name, value):
        raise AttributeError(f"FleetState is read-only: cannot set {name!r}")

    def with_body(self, body: np.ndarray, flags: np.ndarray) -> "FleetState":
        """This snapshot with new copies of the body and flags buffers, the wheels', the sim cars'
        and the contacts' shared: the fleet's state after ``Fleet.park`` (which changes only those)
        without copying the rest again."""
        return FleetState(self.time, body, self._wheel_o, self._wheel_s, flags, self._sim, self._contact)

    @classmethod
    def field_names(cls) -> list[str]:
        """The names of the snapshot's fields, time first."""
        return ["time"] + [k for k, v in vars(cls).items() if isinstance(v, _Field)]


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class FleetView:
    """The fleet's buffers as they are now, by name: read-only float32 views (no copies), valid until
    the fleet next steps or places cars. N cars, M of them sim cars (rows in ``sim_cars`` order;
    ``sim_cars`` (M,) int32 their car indices); wheel order FL, FR, RL, RR; world axes. The
    fields mean what FleetState's of the same name mean.

    ``rows(cars, sim_rows)`` copies a few cars' buffer rows (the cheapest way to keep their fields
    frame by frame) and ``FleetView.of_rows`` names the fields of such copies, also stacked over
    frames: each field then has the frames' axis in front, (frames, cars, ...)."""

    __slots__ = ("_fleet",)

    def __init__(self, fleet):
        self._fleet = fleet

    def rows(self, cars, sim_rows=()) -> dict[str, np.ndarray]:
        """Copies of the rows of ``cars`` in the per-car buffers and of ``sim_rows`` in the sim
        buffers (their rows in ``sim_cars`` order), for :meth:`of_rows`."""
        f = self._fleet
        out = {"body": f.body[cars], "wheel_o": f.wheel_o[cars], "wheel_s": f.wheel_s[cars], "ctrl": f.ctrl[cars],
               "contact": f.contacts.contact[cars]}
        if len(sim_rows):
            out.update(sim_o=f.sim_o[sim_rows], simw_o=f.simw_o[sim_rows])
        return out

    @classmethod
    def of_rows(cls, rows: dict[str, np.ndarray]) -> FleetView:
        """The named fields of :meth:`rows` copies (as given, or stacked over frames)."""
        return cls(types.SimpleNamespace(**rows))

    @property
    def time(self) -> float:
        """[s] simulated time."""
        return self._fleet.time

    @property
    def steps(self) -> int:
        """Physics steps taken."""
        return self._fleet.steps

    # Columns are the last axis of every buffer, so the same slices serve rows stacked over frames.
    def _body(self, col: int, width: int) -> np.ndarray:
        return _read_only(self._fleet.body[..., col:col + width])

    def _wheel(self, col: int, width: int = 0) -> np.ndarray:
        wo = self._fleet.wheel_o
        return _read_only(wo[..., col] if width == 0 else wo[..., col:col + width])

    pose = property(lambda self: self._body(L.POS, 7), doc="(N, 7) position [m] and orientation (x, y, z, w)")
    position = property(lambda self: self._body(L.POS, 3), doc="(N, 3) [m] centre of mass")
    orientation = property(lambda self: self._body(L.QUAT, 4), doc="(N, 4) quaternion (x, y, z, w), body → world")
    velocity = property(lambda self: self._body(L.VEL, 3), doc="(N, 3) [m/s]")
    angular_velocity = property(lambda self: self._body(L.OMEGA, 3), doc="(N, 3) [rad/s]")
    wheel_center = property(lambda self: self._wheel(L.CENTER, 3), doc="(N, 4, 3) [m]")
    wheel_compression = property(lambda self: self._wheel(L.COMPRESSION), doc="(N, 4) [m]")
    suspension_force = property(lambda self: self._wheel(L.F_SUSPENSION, 3), doc="(N, 4, 3) [N]")
    lateral_force = property(lambda self: self._wheel(L.F_LATERAL, 3), doc="(N, 4, 3) [N]")
    throttle_force = property(lambda self: self._wheel(L.F_THROTTLE, 3), doc="(N, 4, 3) [N]")
    brake_force = property(lambda self: self._wheel(L.F_BRAKE, 3), doc="(N, 4, 3) [N]")
    wheel_surface = property(lambda self: self._wheel(L.SURFACE), doc="(N, 4) surface id as float32 (−1 in the air)")
    wheel_steer = property(lambda self: self._wheel(L.STEER_ANGLE), doc="(N, 4) [rad]")
    wheel_spin = property(lambda self: _read_only(self._fleet.wheel_s[..., L.SPIN]), doc="(N, 4) [rad]")
    controls = property(lambda self: _read_only(self._fleet.ctrl),
                        doc="(N, 5) the inputs held: throttle, brake, steer, handbrake, gear request")
    handbrake = property(lambda self: _read_only(self._fleet.ctrl[..., L.HANDBRAKE]), doc="(N,) in [0, 1]")
    gear_request = property(lambda self: _read_only(self._fleet.ctrl[..., L.GEAR]),
                            doc="(N,) 0 automatic, −1 reverse, 1..n that gear")
    sim = property(lambda self: (self._fleet.flags & L.SIM) != 0, doc="(N,) bool: a sim-model car (a new array)")
    car_contacts = property(lambda self: _read_only(self._fleet.contact[..., L.C_COUNT]),
                            doc="(N,) other cars touching it, as float32")
    car_contact_force = property(lambda self: _read_only(self._fleet.contact[..., L.C_FORCE:L.C_FORCE + 3]),
                                 doc="(N, 3) [N] the other cars' force on it")
    sim_cars = property(lambda self: _read_only(self._fleet.sim_idx), doc="(M,) int32: the sim cars, in row order")

    def _sim(self, buf: str, col: int) -> np.ndarray:
        return _read_only(getattr(self._fleet, buf)[..., col])

    engine_rpm = property(lambda self: self._sim("sim_o", L.RPM), doc="(M,) [rpm]")
    clutch = property(lambda self: self._sim("sim_o", L.CLUTCH), doc="(M,) engagement in [0, 1]")
    gear = property(lambda self: self._sim("sim_o", L.GEAR_O), doc="(M,) engaged gear (−1 reverse, 0 neutral)")
    gear_now = property(lambda self: self._sim("sim_s", L.GEAR_NOW), doc="(M,) the gearbox's current gear")
    gear_next = property(lambda self: self._sim("sim_s", L.GEAR_NEXT), doc="(M,) the gear a shift goes to")
    shift_left = property(lambda self: self._sim("sim_s", L.SHIFT_LEFT), doc="(M,) [s] left of the shift")
    gears = property(lambda self: self._sim("sim_p", L.N_GEARS), doc="(M,) forward gears")
    slip_ratio = property(lambda self: self._sim("simw_o", L.SLIP_RATIO), doc="(M, 4)")
    slip_angle = property(lambda self: self._sim("simw_o", L.SLIP_ANGLE), doc="(M, 4) [rad]")
    tire_force_long = property(lambda self: self._sim("simw_o", L.F_LONG), doc="(M, 4) [N]")
    tire_force_lat = property(lambda self: self._sim("simw_o", L.F_LAT), doc="(M, 4) [N]")
