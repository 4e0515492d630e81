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
    on the slot is START_CLEARANCE past the start line and, with car-to-car contact, no car stands
    on the slot (later rows drive through the front rows' slots)."""
    n = stage.start_slots + 2
    fleet = bs.Fleet(stage.terrain, bs.CarSpec.preset("rally"), count=n)
    start = StartField.place(fleet, stage, seed=0)
    assert start.waiting.tolist() == [False] * stage.start_slots + [True, True]
    assert (start.slot_mate[-2:] == [0, 1]).all() and fleet.state().parked[-2:].all()
    outcomes = bs.runs.outcomes.Outcomes(stage, n)
    outcomes.start_time[start.waiting] = np.nan
    outcomes.update(0.0, fleet.state())
    assert start.release(fleet, outcomes) == []  # nobody has left yet
    outcomes.position[0] = outcomes.start_s + START_CLEARANCE + 0.1  # car 0 has crossed the line ...
    assert start.release(fleet, outcomes) == []  # ... but its body still stands on the slot
    fleet.place(start.x[0] + 30.0, start.y[0], start.yaw[0], cars=[0])  # (the straight runs along +x)
    assert start.release(fleet, outcomes) == [(n - 2, "started at t = 0.00 s")]
    assert start.waiting.tolist()[-2:] == [False, True] and not fleet.state().parked[n - 2]
    assert start.state_dict().keys() == {"spawn_x", "spawn_y", "spawn_yaw", "slot_mate", "waiting", "route"}
    again = StartField.from_state_dict(start.state_dict())
    assert all(np.array_equal(getattr(again, k), getattr(start, k)) for k in ("x", "y", "yaw", "slot_mate", "waiting", "route"))


# --- car-to-car contact ------------------------------------------------------------------------

# A flat 110 m straight, one lane, 10 m rows: car 1 starts 10 m behind car 0 (2 start slots).
CRASH = """
name = "crash"
[terrain]
kind = "flat"
size = [160.0, 60.0]
cell = 2.0
surface = "tarmac"
[route]
waypoints = [[25.0, 30.0], [135.0, 30.0]]
road_width = 8.0
surface = "tarmac"
[spawn]
layout = "grid"
spacing = 10.0
lanes = 1
"""


@pytest.fixture(scope="module")
def crash(tmp_path_factory):
    path = tmp_path_factory.mktemp("stage") / "crash.toml"
    path.write_text(CRASH)
    return bs.Stage.load(path)


def _rear_end():
    """Car 0 stands braked, car 1 drives into it at full throttle (~8.5 m/s at the touch, ~1.5 s)."""
    return bs.ConstantDriver(throttle=[0.0, 1.0], brake=[1.0, 0.0])


RALLY2 = [bs.CarSpec.preset("rally")] * 2


def test_collisions_are_checked_and_reach_the_fleet(crash):
    from bitshox_ti.runs.run import Run

    with pytest.raises(ValueError, match=r"collisions='no': must be True or False"):
        RunOptions(seconds=1.0, driver=bs.ConstantDriver(0.5), collisions="no").validate()
    for collisions in (True, False):
        opts = RunOptions(seconds=1.0, driver=_rear_end(), collisions=collisions).validate()
        assert Run(crash, RALLY2, opts).fleet.collisions is collisions
    assert Run(crash, RALLY2, RunOptions(seconds=1.0, driver=_rear_end())).fleet.collisions is True  # the default


def test_a_rear_end_counts_for_both_cars_after_every_step_call(crash, monkeypatch, tmp_path):
    """The outcomes get fleet.contact_events after every fleet.step call (the events are the last
    call's only): whether a control step is one launch or one launch per physics step (recorded
    at record_hz = the physics rate), the same contacts are counted, those the fleet reported."""
    import importlib

    run_module = importlib.import_module("bitshox_ti.runs.run")
    seen = []

    class Fleet(run_module.Fleet):
        def step(self, n=1):
            super().step(n)
            seen.append(self.contact_events)

    monkeypatch.setattr(run_module, "Fleet", Fleet)
    per_launch = run(crash, RALLY2, seconds=3.0, driver=_rear_end())
    reported = np.concatenate([car for car, _, _, _ in seen] + [other for _, other, _, _ in seen])
    seen.clear()
    per_step = run(crash, RALLY2, seconds=3.0, driver=_rear_end(), record=tmp_path / "r.rrd", record_hz=200.0)
    assert len(seen) == 600 and per_step["car_results"] == per_launch["car_results"]
    a, b = per_launch["car_results"]
    assert a["collisions"] == b["collisions"] == per_launch["aggregates"]["collisions"] >= 1
    assert np.bincount(reported, minlength=2).tolist() == [a["collisions"], b["collisions"]]
    assert a["max_collision_speed_mps"] == b["max_collision_speed_mps"] == pytest.approx(b["max_speed_mps"], rel=0.1)
    off = run(crash, RALLY2, seconds=3.0, driver=_rear_end(), collisions=False)
    assert off["aggregates"]["collisions"] == 0 and off["car_results"][1]["distance_m"] > 20.0  # through car 0
    assert all(c["collisions"] == 0 and c["max_collision_speed_mps"] == 0.0 for c in off["car_results"])


def test_contact_counts_survive_a_checkpoint(crash, tmp_path):
    """Checkpointed at t = 1.6 s, after the touch, while car 1 pushes on car 0, and resumed: the
    same summary as a run that never stopped (the push stays one contact: a resumed run that forgot
    the pair was in contact would count a second). A resumed run keeps its checkpoint's collisions
    setting."""
    from bitshox_ti.runs.checkpoint import load_checkpoint

    ckpt = tmp_path / "ckpt.npz"
    whole = run(crash, RALLY2, seconds=3.0, driver=_rear_end())
    run(crash, RALLY2, seconds=3.0, driver=_rear_end(), checkpoint=ckpt, checkpoint_every=1.6)
    saved = load_checkpoint(ckpt)
    assert saved["fleet"].time == pytest.approx(1.6)
    assert saved["outcomes"]["collisions"][0] == whole["car_results"][0]["collisions"] == 1
    resumed = run(crash, None, seconds=3.0, driver=_rear_end(), resume=ckpt)
    assert resumed["car_results"] == whole["car_results"] and resumed["aggregates"] == whole["aggregates"]
    with pytest.raises(ValueError, match=r"collisions=False: .*ckpt.npz is of a run with car-to-car contact on"):
        run(crash, None, seconds=3.0, driver=_rear_end(), resume=ckpt, collisions=False)


def test_the_recording_gets_each_step_calls_contacts(crash, tmp_path, monkeypatch):
    """After every step call the run hands the recording that call's contacts:
    Recording.contact_events(dt, car, other, step, speed)."""
    from bitshox_ti.outputs import telemetry

    calls = []
    monkeypatch.setattr(telemetry.Recording, "contact_events",
                        lambda self, dt, car, other, step, speed: calls.append((dt, car, other, step, speed)),
                        raising=False)
    result = run(crash, RALLY2, seconds=2.0, driver=_rear_end(), record=tmp_path / "crash.rrd", record_hz=10.0)
    assert (tmp_path / "crash.rrd").exists() and len(calls) == 100  # 2 s of 50 Hz control steps
    assert all(dt == result["dt_s"] for dt, *_ in calls)
    touches = [(int(c), int(o), int(s), float(v)) for _, car, other, step, speed in calls
               for c, o, s, v in zip(car, other, step, speed)]
    assert len(touches) == result["aggregates"]["collisions"] >= 1
    assert all((c, o) == (0, 1) and 0 < s <= 400 for c, o, s, _ in touches)
    assert max(v for *_, v in touches) == pytest.approx(result["car_results"][0]["max_collision_speed_mps"], abs=1e-3)
