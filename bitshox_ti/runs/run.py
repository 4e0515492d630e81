"""The main job: a fleet driven along a stage, with outcomes, a Rerun recording and a JSON summary.

``run(stage, specs, ...)`` is what ``bitshox run`` calls; its settings are :class:`RunOptions`.
Output files appear complete or not at all: they are written under a temporary name and renamed
when finished. Ctrl-C (KeyboardInterrupt) ends the run cleanly: the recording and the summary still
cover what ran, and the summary is marked ``interrupted`` with the simulated time reached.

``run(..., shard=Shard(K, N, cars))`` (``bitshox run ... --shard K/N``) runs one shard of a field:
``specs`` and ``names`` are the whole field's, the process simulates only the shard's block of cars
and writes their outcomes under their global indices (see ``bitshox_ti.runs.shard``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..base.files import write_json
from ..fleet import Fleet
from ..kernels import runtime
from ..model.spec import CarSpec
from .checkpoint import damaged, load_checkpoint, write_checkpoint
from .drivers import AutopilotDriver, ControlLog
from .options import RunOptions
from .outcomes import Outcomes
from .shard import recording_id as derive_recording_id
from .start import StartField
from .summary import run_facts, run_summary
from .trajectory import Trajectories

# What a progress bar shows while run's first step compiles the kernels (its progress dict's
# ``compiling``): seconds with Taichi's offline cache warm, up to a minute with it empty.
COMPILING = "compiling kernels…"


def run(stage, specs: Sequence[CarSpec] | None, options: RunOptions | None = None, **settings) -> dict:
    """Run ``specs`` (one per car) on ``stage``; returns the summary dict (also written to
    ``summary`` if given). The settings are :class:`RunOptions`' fields, given as keywords
    (``run(stage, specs, seconds=60, driver=AutopilotDriver())``) or as one RunOptions.

    ``progress`` is called about every 0.1 s of wall time with a dict of sim_time, wall_time,
    real_time_factor, finished, rolled, cars and compiling (True in a call made just before the
    first step compiles the kernels: the wait that follows is the compile, seconds to a minute,
    once per machine).

    ``checkpoint``/``checkpoint_every``: save the whole run (fleet, driver, outcomes, start queue)
    to that .npz every so many simulated seconds (at a control step, where everything is
    consistent). ``resume``: continue such a checkpoint (``specs``, ``names``, ``dt``, ``seed``,
    ``laps`` and ``collisions`` come from it) up to ``seconds`` in all, bit-identically to a run that never stopped; a
    recording covers the resumed part. ``meta``: JSON-ready facts stored in checkpoints (the CLI
    keeps its arguments there).

    ``shard``: a ``Shard`` or ``(K, N)`` (shard K, 0-based, of N): ``specs`` and ``names`` (and
    ``track``: global indices) are the whole field's; only the shard's block of cars is simulated,
    with the positions, specs, names, paces and seeds they have in the whole run (the driver is
    ``driver.for_cars(block, field)``), and the summary holds their results under their global
    indices, with ``shard`` set (see ``bitshox_ti.runs.shard`` for what differs from an unsharded
    run). A shard's recording has the run's ``recording_id`` (default: derived from the run's
    settings, the same in every shard) and entity paths of its own, for ``rerun rrd merge``. Not
    with ``resume`` or ``checkpoint_every``. ``recording_id``: the recording's Rerun recording id
    (default for an unsharded run: a random one).

    ``routes``: on a road network, each car's route, a name or an index of the stage's routes, one
    per car of the field (``Stage.with_routes``; default: each car the route of its start slot).

    ``collisions``: car-to-car contact (``Fleet(collisions=...)``, default on); the contacts each
    step call begins are counted in the outcomes (each car's ``collisions`` and
    ``max_collision_speed_mps``, the run's ``aggregates.collisions``) and go to the recording."""
    if options is not None and settings:
        raise TypeError("run: give the settings as one RunOptions or as keywords, not both")
    if options is None:
        try:
            options = RunOptions(**settings)
        except TypeError as e:  # a missing or unknown setting: named as run()'s keyword
            raise TypeError(str(e).replace("RunOptions.__init__()", "run()")) from None
    opts = options.validate()
    job = Run(stage, specs, opts)
    job.open_outputs()
    job.loop()
    job.close_outputs()
    return job.summary()


class Run:
    """One run's parts, built in the order ``run`` reads: the field (fleet, start, driver,
    outcomes), the outputs (recording, control log), the loop, the summary."""

    def __init__(self, stage, specs: Sequence[CarSpec] | None, opts: RunOptions):
        if opts.start is not None or opts.density is not None:
            stage = stage.with_start(opts.start, opts.density)
        if opts.routes is not None:
            stage = stage.with_routes(opts.routes)
        self.stage, self.opts = stage, opts
        specs = None if specs is None else list(specs)
        self.shard = opts.field_shard(specs)
        runtime.ensure_init()
        saved = load_checkpoint(opts.resume) if opts.resume else None
        if saved is not None:
            self._resume_field(saved)
        else:
            self._new_field(specs)
        n = self.fleet.n_cars
        self.field = self.shard.cars if self.shard is not None else n  # the whole run's cars
        self.first = self.shard.first if self.shard is not None else 0  # this fleet's car 0 among them
        self._check_track()
        self._setup_driver_and_outcomes(saved)
        self.resumed = saved is not None
        self.log = self.recording = self.contact_sink = self.trajectories = None  # open_outputs
        self.interrupted, self.compiled_at, self.wall = False, None, 0.0  # loop

    # -- the field -------------------------------------------------------------------------------

    def _new_field(self, specs: list[CarSpec]) -> None:
        opts = self.opts
        names = list(opts.names) if opts.names is not None else [s.name for s in specs]
        if len(names) != len(specs):
            raise ValueError(f"names: {len(names)} names for {len(specs)} cars (one per car)")
        block = self.shard.range if self.shard is not None else range(len(specs))
        self.field_specs, self.field_names = specs, names
        self.names = names[block.start:block.stop]
        self.seed, self.laps = opts.seed, opts.laps
        self.fleet = Fleet(self.stage.terrain, specs[block.start:block.stop], dt=opts.dt, collisions=opts.collisions)
        self.start = StartField.place(self.fleet, self.stage, self.seed, field_cars=len(specs), first=block.start,
                                      driver=opts.driver)

    def _resume_field(self, saved: dict) -> None:
        opts = self.opts
        if saved["driver_type"] != type(opts.driver).__name__:
            raise ValueError(f"{opts.resume}: the checkpoint was driven by {saved['driver_type']}, "
                             f"not {type(opts.driver).__name__}")
        self.fleet = saved["fleet"]
        if not opts.collisions and self.fleet.collisions:
            raise ValueError(f"collisions=False: {opts.resume} is of a run with car-to-car contact on; "
                             f"a resumed run keeps its checkpoint's setting")
        run_state = saved["run"]
        self.names, self.seed, self.laps = run_state["names"], run_state["seed"], run_state["laps"]
        self.start = StartField.from_state_dict(run_state)

    def _check_track(self) -> None:
        self.track = list(self.opts.track)
        bad = [i for i in self.track if not 0 <= i < self.field]
        if bad:
            raise ValueError(f"track: car {bad[0]} does not exist; the fleet has cars 0-{self.field - 1}")

    def _setup_driver_and_outcomes(self, saved: dict | None) -> None:
        fleet, shard, driver, field = self.fleet, self.shard, self.opts.driver, self.field
        self.outcomes = Outcomes(self.stage, fleet.n_cars, laps=self.laps, field=field, routes=self.start.route)
        if shard is not None:
            if not callable(getattr(driver, "for_cars", None)):
                raise ValueError(f"driver {type(driver).__name__}: cannot drive a shard (it has no for_cars)")
            driver = driver.for_cars(shard.range, field)
        if isinstance(driver, AutopilotDriver):
            driver.reset(fleet, self.stage, tracker=self.outcomes.tracker)  # one route projection per step for both
        else:
            driver.reset(fleet, self.stage)
        self.driver = driver
        if saved is not None:
            try:
                self.outcomes.load_state_dict(saved["outcomes"])
                driver.load_state_dict(saved["driver"])
            except (KeyError, TypeError, IndexError, AttributeError, ValueError) as e:
                raise damaged(self.opts.resume, e) from None
        else:
            self.start.hold(self.outcomes)

    # -- outputs ---------------------------------------------------------------------------------

    def open_outputs(self) -> None:
        """The recording (under its temporary name) and the control log, if asked for."""
        opts, shard = self.opts, self.shard
        self.log = ControlLog() if opts.control_log else None
        if opts.trajectory:
            self.trajectories = Trajectories(opts.trajectory, hz=opts.trajectory_hz, control_hz=self.driver.control_hz,
                                             stage=self.stage, start=self.start, names=self.names, first=self.first,
                                             field=self.field)
        if not opts.record:
            return
        from ..outputs.telemetry import Recording

        path = Path(opts.record)
        if shard is not None:
            recording_id = opts.recording_id
            if recording_id is None:
                recording_id = derive_recording_id(run_facts(
                    self.stage, self.field_specs, self.field_names, self.seed, opts.seconds, self.fleet.dt,
                    self.laps, self.driver, opts.record_hz, self.track, shard.count))
            self.recording = Recording(path, self.fleet, stage=self.stage, track=self.track,
                                       class_names=self.field_names, recording_id=recording_id, shard=shard,
                                       field_specs=self.field_specs)
        else:
            self.recording = Recording(path, self.fleet, stage=self.stage, track=self.track, class_names=self.names,
                                       recording_id=opts.recording_id)
        # The contacts each step call began, as the recording's contact markers (when it has them):
        # Recording.contact_events(dt, car, other, step, speed).
        self.contact_sink = getattr(self.recording, "contact_events", None)

    def close_outputs(self) -> None:
        """The recording closed and renamed into place, the control log saved, the last progress."""
        opts = self.opts
        if self.recording is not None:
            if self.interrupted:
                self.recording.event(f"run interrupted at t = {self.fleet.time:.2f} s", level="WARN")
            self.recording.close()  # and renamed from its part name
        if self.log is not None:
            self.log.save(opts.control_log)
        if self.trajectories is not None:
            self.trajectories.close()
        if opts.progress is not None:
            opts.progress(self._progress(self.wall))

    # -- the loop --------------------------------------------------------------------------------

    def loop(self) -> None:
        """Control, step and outcomes, in launches that end at each control step and each frame of
        the recording, until ``seconds`` of simulated time (or every car has finished); Ctrl-C ends it
        cleanly."""
        fleet, opts, recording = self.fleet, self.opts, self.recording
        per_control = max(1, round(1.0 / (self.driver.control_hz * fleet.dt)))
        total = int(math.ceil(opts.seconds / fleet.dt - 1e-9))
        # Launches end at control steps and, when recording, at frames (the contacts counted do not
        # depend on where launches end: kernels/contact.py).
        per_frame = max(1, round(1.0 / (opts.record_hz * fleet.dt))) if recording is not None else per_control
        next_checkpoint = (fleet.time + opts.checkpoint_every) if opts.checkpoint and opts.checkpoint_every else math.inf
        wall0 = time.perf_counter()
        last_progress = 0.0
        try:
            state = fleet.state()
            if not self.resumed:
                self.outcomes.update(fleet.time, state)
            self._sample(state)
            if opts.progress is not None and not fleet.kernels_compiled:
                opts.progress(self._progress(time.perf_counter() - wall0, compiling=True))
            while fleet.steps < total:
                control_step = fleet.steps % per_control == 0
                if control_step and fleet.time >= next_checkpoint - 1e-9:
                    self.save_checkpoint()
                    next_checkpoint += opts.checkpoint_every
                if control_step:
                    self._control(state)
                if recording is not None and fleet.steps % per_frame == 0:
                    self._frame(state)
                k = fleet.steps
                self._step(min(per_control - k % per_control, per_frame - k % per_frame, total - k))
                if self.compiled_at is None:
                    self.compiled_at = (time.perf_counter(), fleet.steps)
                if fleet.steps % per_control == 0 or fleet.steps == total:
                    state = self.start.after_control_step(fleet, self.outcomes, recording)
                    self._sample(state)
                elif recording is not None:  # for the frame (the driver's next state is a control step's)
                    state = fleet.state()
                now = time.perf_counter()
                if opts.progress is not None and now - last_progress > 0.1:
                    last_progress = now
                    opts.progress(self._progress(now - wall0))
                if opts.stop_when_finished and self.outcomes.finished.all():
                    break
            if recording is not None:
                self._frame(state)
        except KeyboardInterrupt:
            self.interrupted = True
        self.wall = time.perf_counter() - wall0

    def _step(self, n: int) -> None:
        """n physics steps; the contacts they began to the outcomes (and the recording)."""
        fleet = self.fleet
        fleet.step(n)
        events = fleet.contact_events
        self.outcomes.contact_events(*events)
        if self.contact_sink is not None:
            self.contact_sink(fleet.dt, *events)

    def _sample(self, state) -> None:
        if self.trajectories is not None:
            self.trajectories.after_control_step(self.fleet.time, state, self.outcomes)

    def _control(self, state) -> None:
        fleet = self.fleet
        fleet.set_controls(*self.driver.controls(fleet.time, state))
        if self.log is not None:
            self.log.append(fleet.time, *fleet.ctrl[:, :3].T)

    def _frame(self, state) -> None:
        fleet, outcomes = self.fleet, self.outcomes
        series = {"mean_speed": float(np.linalg.norm(state.velocity, axis=1).mean()),
                  "finished": float(outcomes.finished.sum()), "rolled": float(state.rolled.sum()),
                  "off_road": float(outcomes.off_road.sum())}
        self.recording.log(fleet, step=fleet.steps, controls=fleet.ctrl[:, :3], fleet_series=series)

    def save_checkpoint(self) -> None:
        opts = self.opts
        run_state = {"names": self.names, "seed": self.seed, "laps": self.laps, **self.start.state_dict(),
                     "stage": str(self.stage.path), "meta": opts.meta or {}}
        write_checkpoint(opts.checkpoint, self.fleet, run_state, type(self.driver).__name__,
                         self.driver.state_dict(), self.outcomes.state_dict())

    def _progress(self, wall: float, compiling: bool = False) -> dict:
        fleet, outcomes = self.fleet, self.outcomes
        return {"sim_time": fleet.time, "seconds": self.opts.seconds, "wall_time": wall,
                "real_time_factor": fleet.time / wall if wall > 0 else 0.0,
                "finished": int(outcomes.finished.sum()), "rolled": int(outcomes.rolled.sum()), "cars": fleet.n_cars,
                "compiling": compiling}

    # -- the summary -----------------------------------------------------------------------------

    def summary(self) -> dict:
        """The run's summary (bitshox_ti.runs.summary), written to ``summary`` if asked for."""
        opts, fleet, shard = self.opts, self.fleet, self.shard
        timed_steps = fleet.steps - self.compiled_at[1] if self.compiled_at else 0
        timed_wall = time.perf_counter() - self.compiled_at[0] if self.compiled_at else 0.0
        records = self.outcomes.records(self.names, first=self.first)
        result = run_summary(
            self.stage, fleet, self.driver, records, names=self.names, seed=self.seed, laps=self.laps,
            seconds=opts.seconds, wall=self.wall,
            rate=round(timed_steps * fleet.n_cars / timed_wall) if timed_wall > 0 else None,
            interrupted=self.interrupted, resume=opts.resume, checkpoint=opts.checkpoint,
            record=Path(opts.record) if opts.record else None,  # as given, normalised (./run.rrd: run.rrd)
            recording_id=self.recording.recording_id if self.recording is not None else None, shard=shard)
        if opts.summary:
            write_json(opts.summary, result)
        return result
