"""The start of a run: every car on its slot of the stage's start layout, and a field larger than
the start area in waves: later cars wait, parked on their slots, until the car before them on the
slot has cleared the start line (or is out of the race). After each control step the outcomes are
updated, cars that are done leave the road (with car-to-car contact), the cars whose slot cleared
start, and the events go to the recording."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..fleet import Fleet, FleetState
from .outcomes import Outcomes

START_CLEARANCE = 5.0  # [m] past the start line before the next car takes the slot
SLOT_MARGIN = 1.0  # [m] with car-to-car contact, between a released car and any car near its slot
CLEARED_SPEED = 0.5  # [m/s] a car that is done (finished, rolled) and this slow leaves the road


@dataclasses.dataclass
class StartField:
    """Where each car starts and who waits. N cars."""

    x: np.ndarray  # (N,) [m] each car's slot
    y: np.ndarray  # (N,) [m]
    yaw: np.ndarray  # (N,) [rad]
    slot_mate: np.ndarray  # (N,) int: the car before it on its slot (negative: none)
    waiting: np.ndarray  # (N,) bool: parked until its slot clears
    route: np.ndarray  # (N,) int: the route each car drives (a road network's; else 0)

    @classmethod
    def place(cls, fleet: Fleet, stage, seed: int, field_cars: int | None = None,
              first: int = 0, driver=None) -> StartField:
        """Put the fleet's cars on their slots of a field of ``field_cars`` (default the fleet's; a
        shard's cars, from ``first`` on, stand where they stand in the whole field) and park those
        that wait. A shard's car whose slot mate is in another shard has none here: it starts at once.
        A spread start's cars move from the first step, at ``driver.start_speeds`` for their gap
        (the driver of the whole field; drivers without it start them at rest). On a road network
        each car drives the route of its slot (``route``)."""
        n = fleet.n_cars
        field = field_cars if field_cars is not None else n
        if fleet.collisions and hasattr(stage, "check_room"):
            stage.check_room(fleet.specs)
        spawn = stage.spawn(field, seed=seed)
        x, y, yaw = (a[first:first + n] for a in spawn)
        spread = getattr(stage, "spawn_layout", None) == "spread"
        route, s = (a[first:first + n] for a in stage.start_plan(field, seed)) if spread else (np.zeros(n, int), None)
        speed = 0.0
        if spread and hasattr(driver, "start_speeds"):
            gap = stage.lane_spacing(field) - np.array([spec.body_length for spec in fleet.specs])
            speed = driver.start_speeds(stage, s, gap, np.arange(first, first + n), route)
        fleet.place(x, y, yaw, speed=speed)
        slot_mate = np.arange(n) - getattr(stage, "start_slots", n)
        if hasattr(stage, "waves"):  # a spread start has one wave, however many cars
            wave = stage.waves(field)[1][first:first + n]
            slot_mate = np.where(wave > 0, slot_mate, -1)
        waiting = slot_mate >= 0
        if waiting.any():  # on the slot of the car before them, so out of its way
            fleet.park(np.flatnonzero(waiting), solid=False)
        return cls(x, y, yaw, slot_mate, waiting, np.asarray(route, np.int64))

    def hold(self, outcomes: Outcomes) -> None:
        """The waiting cars have not started: their start times are NaN until released."""
        outcomes.start_time[self.waiting] = np.nan

    def after_control_step(self, fleet: Fleet, outcomes: Outcomes, recording) -> FleetState:
        """After a control step's physics: the outcomes updated, waiting cars released onto the
        slots that cleared, the events recorded. Returns the fleet's state from then."""
        state = fleet.state()
        events = outcomes.update(fleet.time, state)
        cleared = self.clear_road(fleet, outcomes, state)
        released = self.release(fleet, outcomes) if self.waiting.any() else []
        events += released
        if released:  # cars placed: a new snapshot
            state = fleet.state()
        elif cleared:  # cars parked: their body and flags changed, nothing else
            state = fleet.state_after_park(state)
        if recording is not None:
            for car, text in events:
                recording.event(text, car=car)
        return state

    @staticmethod
    def clear_road(fleet: Fleet, outcomes: Outcomes, state: FleetState) -> bool:
        """With car-to-car contact, cars that are done — finished, or rolled — leave the road once
        they stand still (below CLEARED_SPEED): parked aside (out of contact), as a finished car
        leaves a stage and marshals clear a crash; else they would block every car behind them.
        Returns whether any car was cleared."""
        if not fleet.collisions:
            return False
        speed = np.linalg.norm(state.velocity, axis=1)
        done = np.flatnonzero((outcomes.finished | outcomes.rolled) & ~state.parked & (speed < CLEARED_SPEED))
        if len(done):
            fleet.park(done, solid=False)
        return len(done) > 0

    def release(self, fleet: Fleet, outcomes: Outcomes) -> list[tuple[int, str]]:
        """Start the waiting cars whose slot is clear: the car before them on it has crossed the
        start line (by START_CLEARANCE), or is out of the race (rolled, off the terrain, diverged),
        and, with car-to-car contact, no other car stands on it (slots_free)."""
        mate = np.maximum(self.slot_mate, 0)
        clear = (outcomes.position[mate] > outcomes.start_s + START_CLEARANCE) | outcomes.out[mate]
        go = np.flatnonzero(self.waiting & ~self.waiting[mate] & clear)
        if fleet.collisions and len(go):
            go = go[self.slots_free(fleet, go)]
        if len(go) == 0:
            return []
        fleet.place(self.x[go], self.y[go], self.yaw[go], cars=go)
        self.waiting[go] = False
        t = fleet.time
        outcomes.start_time[go] = t
        return [(int(i), f"started at t = {t:.2f} s") for i in go]

    def slots_free(self, fleet: Fleet, cars: np.ndarray) -> np.ndarray:
        """(len(cars),) bool: whether no car that can be hit stands on the slots of ``cars``: none
        within half their two lengths plus SLOT_MARGIN of the slot (the later rows of a grid drive
        through the front rows' slots on their way to the line; a car put there would be put
        onto them)."""
        lengths = getattr(self, "_lengths", None)
        if lengths is None:
            lengths = self._lengths = np.array([s.body_length for s in fleet.specs])
        others = np.flatnonzero(fleet.solid)
        gap = np.hypot(fleet.view.position[others, 0][None, :] - self.x[cars, None],
                       fleet.view.position[others, 1][None, :] - self.y[cars, None])
        room = 0.5 * (lengths[cars, None] + lengths[others][None, :]) + SLOT_MARGIN
        return ~((gap < room) & (others[None, :] != cars[:, None])).any(axis=1)

    def state_dict(self) -> dict:
        return {"spawn_x": self.x, "spawn_y": self.y, "spawn_yaw": self.yaw, "slot_mate": self.slot_mate,
                "waiting": self.waiting, "route": self.route}

    @classmethod
    def from_state_dict(cls, d: dict) -> StartField:
        route = d.get("route", np.zeros(len(d["waiting"]), np.int64))  # checkpoints of one-road runs lack it
        return cls(d["spawn_x"], d["spawn_y"], d["spawn_yaw"], d["slot_mate"], d["waiting"], np.asarray(route))
