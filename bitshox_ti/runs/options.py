"""How a run goes: :class:`RunOptions`, every setting of ``run(stage, specs, ...)`` besides the stage
and the cars, keyword-only, in SI units, checked by ``validate()`` before anything is built."""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .drivers import DEFAULT_CONTROL_HZ, Driver
from .shard import Shard
from .trajectory import check_trajectory_hz


def check_seconds(name: str, value) -> None:
    """A positive, finite number of simulated seconds (ValueError naming ``name``)."""
    if not (isinstance(value, numbers.Real) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name}={value!r}: must be a positive number of simulated seconds")


def check_record_hz(value) -> None:
    """Recorded frames per simulated second, in (0, 1000]."""
    if not (isinstance(value, numbers.Real) and math.isfinite(value) and 0 < value <= 1000):
        raise ValueError(f"record_hz={value!r}: must be in (0, 1000] Hz")


@dataclasses.dataclass(kw_only=True)
class RunOptions:
    """Everything about a run but its stage and cars (see ``bitshox_ti.runs.run.run``)."""

    seconds: float  # [s] simulated time at most (the run ends early when every car has finished)
    driver: Driver  # who drives every car
    dt: float | None = None  # [s] physics step (None: fleet.DEFAULT_DT)
    seed: int = 0  # spawn jitter, autopilot paces
    names: Sequence[str] | None = None  # each car's class name (default its spec's name)
    record: str | Path | None = None  # a Rerun recording (.rrd) to write
    record_hz: float = 30.0  # [Hz] recorded frames per simulated second, in (0, 1000]
    track: Sequence[int] = (0,)  # cars (global indices) with detailed telemetry
    summary: str | Path | None = None  # the JSON summary to write
    control_log: str | Path | None = None  # the applied controls (.npz, for ReplayDriver)
    laps: int = 1  # laps on a closed route
    stop_when_finished: bool = True  # end when every car has finished
    checkpoint: str | Path | None = None  # where checkpoint_every saves the whole run (.npz)
    checkpoint_every: float | None = None  # [s] simulated time between checkpoints
    resume: str | Path | None = None  # continue this checkpoint up to ``seconds`` in all
    meta: dict | None = None  # JSON-ready facts stored in checkpoints
    progress: Callable[[dict], None] | None = None  # called about every 0.1 s of wall time
    shard: Shard | tuple[int, int] | None = None  # simulate only this block of the field
    recording_id: str | None = None  # the recording's Rerun id
    collisions: bool = True  # car-to-car contact (a resumed run keeps its checkpoint's)
    start: str | None = None  # "grid" | "spread": the stage's start, or another (Stage.with_start)
    density: float | None = None  # [cars/km/lane] a spread start's density (None: even over the road)
    routes: Sequence[str | int] | None = None  # on a road network, each car's route: name or index (None: drawn)
    trajectory: str | Path | None = None  # the trajectories to write (.parquet, runs/trajectory.py)
    trajectory_hz: float = 1.0  # [Hz] trajectory samples per simulated second, at most the control rate

    def validate(self) -> RunOptions:
        """ValueError naming the first setting that is not allowed; the options otherwise."""
        check_seconds("seconds", self.seconds)
        check_record_hz(self.record_hz)
        every = self.checkpoint_every
        if every is not None and not (math.isfinite(every) and every > 0):  # NumPy scalars welcome
            raise ValueError(f"checkpoint_every={every!r}: must be a positive number of simulated seconds")
        if self.start not in (None, "grid", "spread"):
            raise ValueError(f"start={self.start!r}: must be 'grid' or 'spread' (or None: the stage's own)")
        if self.trajectory is not None:
            check_trajectory_hz(self.trajectory_hz, getattr(self.driver, "control_hz", DEFAULT_CONTROL_HZ))
        if not isinstance(self.collisions, (bool, np.bool_)):
            raise ValueError(f"collisions={self.collisions!r}: must be True or False")
        return self

    def field_shard(self, specs: Sequence | None) -> Shard | None:
        """``shard`` as a Shard of the field ``specs`` (the whole field's), checked against it."""
        if self.shard is None:
            return None
        if specs is None or self.resume:
            raise ValueError("shard: a sharded run cannot resume a checkpoint (run the shard again)")
        if self.checkpoint_every is not None:
            raise ValueError("shard: a sharded run does not write checkpoints (checkpoint_every must be None)")
        shard = self.shard
        if not isinstance(shard, Shard):
            try:
                k, count = shard
            except (TypeError, ValueError):
                raise ValueError(f"shard={shard!r}: must be a Shard or (K, N), shard K (0-based) of N") from None
            shard = Shard(k, count, len(specs))
        if shard.cars != len(specs):
            raise ValueError(f"shard {shard.index}/{shard.count} is of a field of {shard.cars} cars; "
                             f"specs has {len(specs)} (give the whole field's specs)")
        return shard
