"""The run loop's settings (bitshox_ti.runs.options.RunOptions) and the two ways of giving them, and
the start field (bitshox_ti.runs.start): waves on the start slots."""

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.runs.options import RunOptions
from bitshox_ti.runs.run import run
from bitshox_ti.runs.shard import Shard
from bitshox_ti.runs.start import START_CLEARANCE, StartField

WALL = ("wall_seconds", "car_steps_per_second", "real_time_factor")


@pytest.fixture(scope="module")
def stage():
    return bs.Stage.load("proving_ground")


@pytest.mark.parametrize("settings, message", [
    ({"seconds": 0}, r"seconds=0: must be a positive number of simulated seconds"),
    ({"seconds": float("nan")}, r"seconds=nan"),
    ({"seconds": 1.0, "record_hz": 0}, r"record_hz=0: must be in \(0, 1000\] Hz"),
    ({"seconds": 1.0, "record_hz": 2000}, r"record_hz=2000"),
    ({"seconds": 1.0, "checkpoint_every": -1.0}, r"checkpoint_every=-1.0: must be a positive number"),
])
def test_bad_settings_are_refused_naming_the_field(settings, message):
    with pytest.raises(ValueError, match=message):
        RunOptions(driver=bs.ConstantDriver(0.5), **settings).validate()


def test_shard_settings_are_checked_against_the_field():
    specs = [bs.CarSpec.preset("rally")] * 10
    opts = RunOptions(seconds=1.0, driver=bs.ConstantDriver(0.5), shard=(1, 3))
    assert opts.field_shard(specs) == Shard(1, 3, 10)
    assert RunOptions(seconds=1.0, driver=bs.ConstantDriver(0.5)).field_shard(specs) is None
    with pytest.raises(ValueError, match=r"shard=\(1, 2, 3\): must be a Shard or \(K, N\)"):
        RunOptions(seconds=1.0, driver=bs.ConstantDriver(0.5), shard=(1, 2, 3)).field_shard(specs)
    with pytest.raises(ValueError, match=r"shard 0/2 is of a field of 4 cars; specs has 10"):
        RunOptions(seconds=1.0, driver=bs.ConstantDriver(0.5), shard=Shard(0, 2, 4)).field_shard(specs)
    with pytest.raises(ValueError, match=r"a sharded run does not write checkpoints"):
        RunOptions(seconds=1.0, driver=bs.ConstantDriver(0.5), shard=(0, 2), checkpoint_every=1.0).field_shard(specs)


def test_options_as_keywords_or_as_one_object_run_the_same(stage):
    specs = [bs.CarSpec.preset("rally"), bs.CarSpec.preset("family")]
    a = run(stage, specs, seconds=2.0, driver=bs.ConstantDriver(0.6, steer=0.05), seed=3)
    b = run(stage, specs, RunOptions(seconds=2.0, driver=bs.ConstantDriver(0.6, steer=0.05), seed=3))
    assert {k: v for k, v in a.items() if k not in WALL} == {k: v for k, v in b.items() if k not in WALL}
    assert a["car_results"][0]["distance_m"] > 1.0
    with pytest.raises(TypeError, match="not both"):
        run(stage, specs, RunOptions(seconds=1.0, driver=bs.ConstantDriver(0.5)), seed=1)


def test_a_field_larger_than_the_start_starts_in_waves(stage):
    """Cars past start_slots wait, parked on their slot, and are released once the car before them
    on the slot is START_CLEARANCE past the start line."""
    n = stage.start_slots + 2
    fleet = bs.Fleet(stage.terrain, bs.CarSpec.preset("rally"), count=n)
    start = StartField.place(fleet, stage, seed=0)
    assert start.waiting.tolist() == [False] * stage.start_slots + [True, True]
    assert (start.slot_mate[-2:] == [0, 1]).all() and fleet.state().parked[-2:].all()
    outcomes = bs.runs.outcomes.Outcomes(stage, n)
    outcomes.start_time[start.waiting] = np.nan
    outcomes.update(0.0, fleet.state())
    assert start.release(fleet, outcomes) == []  # nobody has left yet
    outcomes.position[0] = outcomes.start_s + START_CLEARANCE + 0.1  # car 0 has cleared its slot
    assert start.release(fleet, outcomes) == [(n - 2, "started at t = 0.00 s")]
    assert start.waiting.tolist()[-2:] == [False, True] and not fleet.state().parked[n - 2]
    assert start.state_dict().keys() == {"spawn_x", "spawn_y", "spawn_yaw", "slot_mate", "waiting"}
    again = StartField.from_state_dict(start.state_dict())
    assert all(np.array_equal(getattr(again, k), getattr(start, k)) for k in ("x", "y", "yaw", "slot_mate", "waiting"))
