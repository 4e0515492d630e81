"""The traffic driver: car-following by the Intelligent Driver Model on the stage's roads.

``TrafficDriver`` steers as the autopilot does (pure pursuit along its lane) and sets its speed by
the IDM (runs/idm.py): each control step, the car's acceleration a = IDM(v, v0, s, Δv) towards the
nearest car ahead in its lane (s bumper to bumper, Δv = v − v_ahead), with desired speed
v0 = min(road limit, ``desired_speed``) × the car's pace, capped by the speed the road's curves
allow (the autopilot's preview). The pedals follow a speed target v + a·τ (τ = ``RESPONSE``) through
the autopilot's throttle and brake law (``pedals``: a car asked to stop brakes to a standstill and
holds it), so the car's acceleration tracks the IDM's approximately (the car's own drive, brakes
and tires limit it).

Every IDM and MOBIL parameter is per car: a scalar for all, or an (n,) array.

Driver noise (``noise`` σ [m/s²], off by default): each car's acceleration is the IDM's plus its
own noise ξ, an Ornstein–Uhlenbeck process of standard deviation σ and correlation time
``noise_time`` τ, advanced once per control step Δt: ξ ← ρ·ξ + σ·√(1 − ρ²)·η, ρ = exp(−Δt/τ), η a
standard normal from a hash of (seed, car, control step) (reproducible, whatever the threads or
shards). Human drivers' accelerations scatter about any car-following law; Treiber & Kesting
("The Intelligent Driver Model with stochasticity", ISTTT 22, 2017, arXiv:1708.06952) show that
such noise is what turns a marginally stable uniform flow into the waves of the ring-road
experiment within minutes.

On a road network the driver also keeps a lane and changes lanes by MOBIL, takes the turn's lane
before a turn and follows the cars just past a turn or merge it is about to make (runs/lanes.py),
and stops where the junction rules and lights say (runs/junctions.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..base import quat, rng
from ..kernels.queues import SPAN
from .drivers import DEFAULT_CONTROL_HZ, AutopilotDriver
from .idm import IDMParams, MOBILParams, equilibrium_speed, idm_acceleration
from .junctions import JunctionRules
from .lanes import LANE_RATE, LaneChoice, changes, look_through

RESPONSE = 0.6  # [s] τ: the speed target is v + a·τ
STOP_SPEED = 0.05  # [m/s] a speed target below this is a stop: the brake is held
HOLD_BRAKE = 0.3  # the brake pedal held at a stop (keeps a car still on a slope)
LOOK_THROUGH = 60.0  # [m] before a leg's end, where a car also follows the cars on the road it goes on to
SIDE_MARGIN = 1.0  # [m] beyond half their widths, how close sideways two cars on a network are in one lane
NOISE_STREAM = 2  # rng stream of the driver noise (stream 1: the autopilot's paces)


class TrafficDriver(AutopilotDriver):
    """IDM car-following along the stage's route (module docstring). ``idm``: the parameters,
    each field a scalar or one value per car; ``desired_speed`` [m/s] where the road has no limit
    (× the car's pace, a hash of (seed, car) in [0.85, 1]); ``noise`` [m/s²] and ``noise_time`` [s]:
    the driver noise (module docstring), off at noise = 0."""

    def __init__(self, *, idm: IDMParams | None = None, mobil: MOBILParams | None = None, desired_speed: float = 30.0,
                 noise: float = 0.0, noise_time: float = 2.0, seed: int = 0, control_hz: float = DEFAULT_CONTROL_HZ):
        super().__init__(seed=seed, top_speed=desired_speed, control_hz=control_hz)
        self.idm = validate_per_car(idm or IDMParams())
        self.mobil = validate_per_car(mobil or MOBILParams())
        if not (isinstance(noise, (int, float)) and np.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise={noise!r}: must be a number >= 0 [m/s²]")
        if not (isinstance(noise_time, (int, float)) and np.isfinite(noise_time) and noise_time > 0):
            raise ValueError(f"noise_time={noise_time!r}: must be a number > 0 [s]")
        self.noise, self.noise_time = float(noise), float(noise_time)

    @classmethod
    def load(cls, path, *, seed: int = 0, control_hz: float = DEFAULT_CONTROL_HZ) -> "TrafficDriver":
        """A traffic driver from a TOML file of IDM and MOBIL parameters (IDMParams' and
        MOBILParams' fields, each a number or a list of one per car), ``desired_speed``, ``noise``
        and ``noise_time`` (numbers); missing keys keep their defaults."""
        import tomllib

        from ..base.files import open_data_file

        with open_data_file(path, "traffic driver file") as fh:
            table = tomllib.load(fh)
        idm_fields = {f.name for f in dataclasses.fields(IDMParams)}
        mobil_fields = {f.name for f in dataclasses.fields(MOBILParams)}
        scalars = ("desired_speed", "noise", "noise_time")
        for key in table:
            if key not in idm_fields | mobil_fields | set(scalars):
                allowed = scalars + tuple(sorted(idm_fields)) + tuple(sorted(mobil_fields))
                raise ValueError(f"{path}: unknown key {key!r}; allowed: {', '.join(allowed)}")
        values = {k: (np.asarray(v, float) if isinstance(v, list) else v) for k, v in table.items()}
        try:
            return cls(idm=IDMParams(**{k: v for k, v in values.items() if k in idm_fields}),
                       mobil=MOBILParams(**{k: v for k, v in values.items() if k in mobil_fields}),
                       **{k: table[k] for k in scalars if k in table}, seed=seed, control_hz=control_hz)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: {e}") from None

    def reset(self, fleet, stage=None, tracker=None):
        super().reset(fleet, stage, tracker=tracker)
        self.per_car = per_car_table(self.idm, self.n)
        self.mobil_per_car = per_car_table(self.mobil, self.n)
        self.xi = np.zeros(self.n)  # [m/s²] each car's driver noise
        network = getattr(stage, "is_network", False)
        self.rules = JunctionRules(stage.network, stage.carriageways) if network else None
        self.lane_choice = LaneChoice(stage.network, stage.carriageways) if network else None
        self.time = fleet.time
        if network:  # each car's lane on its carriageway, from where it starts
            progress, lateral = self.tracker.progress, self.tracker.lateral
            key, _, _, self.leg_now = self.carriageways.position(self.car_route, progress)
            self.lane_index = self.lane_choice.lane_of(key // 2, lateral)
            self.lane_target = lateral.copy()

    LANE_STATE = ("lane_index", "lane_target", "leg_now")  # a network run's lanes, for checkpoints

    def state_dict(self) -> dict:
        lanes = {k: getattr(self, k) for k in self.LANE_STATE} if self.lane_choice is not None else {}
        return {**super().state_dict(), "xi": self.xi, **lanes}

    def load_state_dict(self, d: dict) -> None:
        super().load_state_dict(d)
        self.xi = np.array(d.get("xi", np.zeros(self.n)))
        if self.lane_choice is not None:
            for k in self.LANE_STATE:
                setattr(self, k, np.array(d[k]))

    def controls(self, t, state):
        self.time = t  # the lights' phase (following)
        if self.noise > 0:
            self.advance_noise(t)
        if self.lane_choice is not None:
            self.choose_lanes(t, state)
        return super().controls(t, state)

    def choose_lanes(self, t, state) -> None:
        """On a network: each car's lane (runs/lanes.py) and its lateral offset eased towards it."""
        progress, lateral = self.tracker.update(t, state.position[:, 0], state.position[:, 1], still=state.parked)
        live = np.flatnonzero(~(state.parked | state.off_terrain | state.diverged))
        if live.size == 0:
            return
        choice = self.lane_choice
        key, _, _, leg = self.on_roads(progress)
        road = key // 2
        entered = leg != self.leg_now  # on a new leg's road since the last control step
        lane = np.where(entered, choice.entry_lane(self.car_route, leg, road, self.lane_index), self.lane_index)
        lane = np.minimum(lane, choice.lanes[road] - 1)
        self.leg_now = leg
        want, self.to_turn = choice.wanted(self.car_route, leg, progress, road, lane)
        fwd = quat.rotate(state.orientation[live], np.array([1.0, 0.0, 0.0]))
        speeds = np.zeros(self.n)
        speeds[live] = np.maximum(np.einsum("ij,ij->i", state.velocity[live], fwd), 0.0)
        multi = choice.lanes[road[live]] > 1  # a car on a one-lane carriageway has no lane to change to
        if multi.any():
            on = live[multi]
            limit = self.paths.sample(self.paths.speed_limit, self.car_route[on], progress[on])
            v0 = np.maximum(np.minimum(self.top_speed * self.pace[on], limit), 0.1)
            p_on = IDMParams(**{k: v[on] for k, v in self.per_car.items()})
            m_on = MOBILParams(**{k: v[on] for k, v in self.mobil_per_car.items()})
            finished = ~self.closed & (progress >= self.finish_s)
            lane[on] = changes(self, on, state, progress, lateral, speeds, finished, p_on, v0, m_on,
                               road, lane, want, self.blocking(state, finished))
        self.lane_index = lane
        self.wrong_lane = want != lane  # (n,) not yet in the lane its turn needs: it waits at the turn
        target = choice.offset(road[live], lane[live])
        self.lane_target[live] = target
        step = LANE_RATE / self.control_hz
        self.lane[live] = self.lane[live] + np.clip(target - self.lane[live], -step, step)

    def advance_noise(self, t: float) -> None:
        """ξ one control step on (module docstring); η from (seed, global car, control step)."""
        step = np.uint64(round(t * self.control_hz))
        cars = np.arange(self.n) if self.car_index is None else self.car_index
        eta = rng.normal(self.seed, NOISE_STREAM, cars.astype(np.uint64) + (step << np.uint64(32)))
        rho = np.exp(-1.0 / (self.control_hz * self.noise_time))
        self.xi = rho * self.xi + self.noise * np.sqrt(1.0 - rho * rho) * eta

    def for_cars(self, cars, field):
        d = super().for_cars(cars, field)
        d.idm, d.mobil = (type(p)(**{f.name: slice_per_car(getattr(p, f.name), cars, field) for f in dataclasses.fields(p)})
                          for p in (self.idm, self.mobil))
        return d

    def start_speeds(self, stage, s, gap, index, route=None) -> np.ndarray:
        """The IDM's equilibrium speed for each car's gap (``idm.equilibrium_speed``), its desired
        speed v0 the road speed there (the autopilot's ``road_speed``): a spread field starts as a
        uniform flow; on a network no faster than stops it at its next stop line at its comfortable
        deceleration b (a car started just before a red light can stop for it)."""
        pace = rng.uniform(self.seed, 1, index, 0.85, 1.0)
        p = IDMParams(**{f.name: per_car_at(getattr(self.idm, f.name), index) for f in dataclasses.fields(IDMParams)})
        v = equilibrium_speed(gap, self.road_speed(stage, s, pace, route), p)
        if getattr(stage, "is_network", False):  # able to stop at the next stop line comfortably
            rules = JunctionRules(stage.network, stage.carriageways)
            key, pos, _, _ = stage.carriageways.position(route, s)
            nxt, _ = rules.nearby(key, pos)
            line = np.where(nxt >= 0, rules.pos[nxt] - rules.reach[nxt] - pos, np.inf)
            v = np.minimum(v, np.sqrt(2.0 * p.comfort_decel * np.maximum(line, 0.0)))
        return v

    def sideways(self, lateral):
        """The autopilot's test, but on a network a car changing lane takes both lanes: from its
        offset to its new lane's (``lane_target``), so the cars in either see it, with SIDE_MARGIN
        for a car at an angle as it changes (cars in neighbouring lanes, 3.5 m apart, still pass):
        ``kernels.queues.SPAN``."""
        if self.lane_choice is None:
            return super().sideways(lateral)
        return SPAN, self.lane_target, SIDE_MARGIN

    def pedals(self, v_target, v):
        """The autopilot's pedals, but a car asked to stop stops: the coasting band above the target
        (0.5 m/s) shrinks to the target itself, and below STOP_SPEED the brake is held at least at
        HOLD_BRAKE (else a queue would creep into its leader at the band's 0.5 m/s)."""
        error = v_target - v
        brake = np.clip(-0.4 * (error + np.minimum(0.5, v_target)), 0.0, 1.0)
        return np.clip(0.5 * error, 0.0, 1.0), np.where(v_target < STOP_SPEED, np.maximum(brake, HOLD_BRAKE), brake)

    def following(self, live, state, progress, lateral, speed, v_road, finished, a_brake):
        """The IDM's speed target for the ``live`` cars: v + a·τ, a from the car ahead in its lane."""
        speeds = np.zeros(self.n)
        speeds[live] = speed
        blocking = self.blocking(state, finished)
        ahead, gap = self.leaders(live, progress, lateral, blocking)
        if self.lane_choice is not None:  # near a turn or a merge: the cars just past it too
            through, through_gap = look_through(self, live, progress, lateral, blocking, LOOK_THROUGH)
            nearer = through_gap < gap
            ahead, gap = np.where(nearer, through, ahead), np.where(nearer, through_gap, gap)
        closing = np.where(np.isfinite(gap), speed - speeds[ahead], 0.0)
        p = IDMParams(**{k: v[live] for k, v in self.per_car.items()})
        v0 = np.maximum(v_road, 0.1)
        a = idm_acceleration(speed, v0, gap, closing, p)
        if self.rules is not None:  # a stop line to stop at: a standing car there
            key, pos, _, leg = self.on_roads(progress)
            present = self.blocking(state, finished)
            slow_lane = self.lane_index == self.lane_choice.lanes[key // 2] - 1
            line = self.rules.stop_gaps(self.time, key, pos, speeds, present, self.car_route, leg, slow_lane)[live]
            line = np.minimum(line, np.where(self.wrong_lane[live], self.to_turn[live], np.inf))
            a = np.minimum(a, idm_acceleration(speed, v0, line - 0.5 * self.length[live], speed, p))
        return np.maximum(speed + (a + self.xi[live]) * RESPONSE, 0.0)


def model_name(p) -> str:
    """"IDM" or "MOBIL": the model of a parameter set, for error messages."""
    return type(p).__name__.removesuffix("Params")


def validate_per_car(p):
    """``p`` (IDMParams or MOBILParams) checked field by field, arrays element by element
    (one-line errors naming the model and the field)."""
    for f in dataclasses.fields(p):
        values = np.atleast_1d(np.asarray(getattr(p, f.name), float))
        if values.ndim != 1 or len(values) == 0:
            raise ValueError(f"{model_name(p)} {f.name}: a number or a 1-D array of one per car, got shape {values.shape}")
        for v in np.unique(values):
            type(p)(**{f.name: float(v)}).validate()
    return p


def per_car_table(p, n: int) -> dict[str, np.ndarray]:
    """{field: (n,) float array} of a parameter set whose fields are scalars or one value per car."""
    out = {}
    for f in dataclasses.fields(p):
        values = np.asarray(getattr(p, f.name), float)
        if values.ndim != 0 and values.shape != (n,):
            raise ValueError(f"{model_name(p)} {f.name}: {len(values)} values for {n} cars")
        out[f.name] = np.full(n, float(values)) if values.ndim == 0 else values.copy()
    return out


def per_car_at(value, index: np.ndarray):
    """A scalar parameter as is; a per-car one at the cars ``index`` (indices into it)."""
    values = np.asarray(value, float)
    return value if values.ndim == 0 else values[index]


def slice_per_car(value, cars: range, field: int):
    """A per-car parameter of a field of ``field`` cars, for the block ``cars`` (a shard)."""
    values = np.asarray(value, float)
    if values.ndim == 0:
        return value
    if values.shape != (field,):
        raise ValueError(f"{len(values)} values of a per-car parameter for a field of {field} cars")
    return values[cars.start:cars.stop]
