"""Per-car outcomes (bitshox_ti.runs.outcomes) from synthetic states whose answers are known: a car
driven along the route at constant speed, one on a circle, one that rolls; and the summary figures
recomputed from the records."""

import math

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.base import quat
from bitshox_ti.physics import layout as L
from bitshox_ti.runs.outcomes import Outcomes, aggregates, per_preset
from bitshox_ti.state import FleetState


@pytest.fixture(scope="module")
def straight():
    return bs.Stage.load("proving_ground")  # an open, straight tarmac route


def _state(t, xy, yaw, speed, flags=0, z=0.5):
    """A FleetState of cars at (x, y) heading ``yaw`` at ``speed`` [m/s] along it."""
    xy = np.atleast_2d(xy)
    n = len(xy)
    body = np.zeros((n, L.BODY), np.float32)
    body[:, L.POS:L.POS + 2] = xy
    body[:, L.POS + 2] = z
    body[:, L.QUAT:L.QUAT + 4] = quat.from_yaw_pitch_roll(np.broadcast_to(yaw, (n,)), 0.0, 0.0)
    body[:, L.VEL] = speed * np.cos(yaw)
    body[:, L.VEL + 1] = speed * np.sin(yaw)
    return FleetState(t, body, np.zeros((n, 4, L.WHEEL_O), np.float32), np.zeros((n, 4, L.WHEEL_S), np.float32),
                      np.full(n, flags, np.int32))


def _drive(stage, outcomes, s0, speed, times):
    """Update ``outcomes`` with one car at route position s0 + speed·t at each time."""
    events = []
    for t in times:
        xy, heading, _ = stage.route.at(np.array([s0 + speed * t]))
        events += outcomes.update(t, _state(t, xy, heading[0], speed))
    return events


def test_a_car_at_constant_speed_finishes_when_the_line_says(straight):
    """Along a straight route at v: distance = v·t, progress = (s − start)/(finish − start), and the
    finish time is where s = finish, interpolated between updates: (finish − s0)/v."""
    o = Outcomes(straight, 1)
    v, s0 = 20.0, o.start_s - 5.0
    t_finish = (o.finish_s[0] - s0) / v
    times = np.arange(0.0, t_finish + 1.0, 0.2)
    events = _drive(straight, o, s0, v, times)
    assert o.finished[0] and o.finish_time[0] == pytest.approx(t_finish, abs=1e-3)
    assert [text for _, text in events] == [f"finished at t = {o.finish_time[0]:.2f} s, stage time "
                                            f"{o.stage_time[0]:.2f} s"]
    assert o.distance[0] == pytest.approx(v * times[times <= t_finish + 0.2][-1], rel=1e-5)
    assert o.progress[0] == 1.0 and o.max_speed[0] == pytest.approx(v, rel=1e-6)
    assert o.time_off_road[0] == 0.0 and not o.out[0]
    rec = o.records(["rally"])[0]
    assert rec["finished"] and rec["stage_time_s"] == pytest.approx(t_finish, abs=1e-3)


def test_progress_part_way_and_a_car_off_the_road(straight):
    o = Outcomes(straight, 1)
    v, s0 = 10.0, o.start_s
    times = np.arange(0.0, 10.01, 0.5)
    for t in times:
        xy, heading, _ = straight.route.at(np.array([s0 + v * t]))
        left = np.array([-math.sin(heading[0]), math.cos(heading[0])])
        off = t >= 5.0  # from t = 5 s, a road width to the left of the centreline
        o.update(t, _state(t, xy + (straight.route.width * left if off else 0.0), heading[0], v))
    assert o.progress[0] == pytest.approx(100.0 / (o.finish_s[0] - o.start_s), rel=1e-4)
    # Each update charges the interval since the last one by the state it sees: off the road at the
    # updates t = 5.0, 5.5, ..., 10.0, so the 11 half-second intervals ending there.
    assert o.time_off_road[0] == pytest.approx(11 * 0.5) and o.off_road[0]
    assert not o.finished[0] and math.isnan(o.stage_time[0])


def test_lateral_acceleration_on_a_circle(straight):
    """On a circle at speed v and yaw rate ω, the finite-difference acceleration between updates dt
    apart, projected on the car's left axis at the later one, is v·sin(ω·dt)/dt (→ v·ω = v²/R)."""
    o = Outcomes(straight, 1)
    v, radius, dt = 15.0, 30.0, 0.1
    omega = v / radius
    for t in np.arange(0.0, 3.0, dt):
        yaw = omega * t
        centre = np.array([300.0, 300.0])
        xy = centre + radius * np.array([math.sin(yaw), -math.cos(yaw)])
        o.update(t, _state(t, xy, yaw, v))
    assert o.max_lateral_acceleration[0] == pytest.approx(v * math.sin(omega * dt) / dt, rel=1e-4)


def test_rolling_is_an_event_once_and_takes_the_car_out(straight):
    o = Outcomes(straight, 2)
    xy, heading, _ = straight.route.at(np.array([o.start_s, o.start_s]))
    e0 = o.update(0.0, _state(0.0, xy, heading[0], 0.0))
    rolled = _state(1.0, xy, heading[0], 0.0, flags=L.ROLLED)
    e1 = o.update(1.0, rolled)
    e2 = o.update(2.0, _state(2.0, xy, heading[0], 0.0, flags=L.ROLLED))
    assert e0 == [] and e2 == []
    assert e1 == [(0, "rolled at t = 1.00 s"), (1, "rolled at t = 1.00 s")]
    assert o.out.all() and (o.rolled_time == 1.0).all()


def test_a_resumed_outcome_continues_exactly(straight):
    a, b = Outcomes(straight, 1), Outcomes(straight, 1)
    v, s0 = 18.0, a.start_s
    times = np.arange(0.0, 30.0, 0.25)
    _drive(straight, a, s0, v, times)
    _drive(straight, b, s0, v, times[:40])
    c = Outcomes(straight, 1)
    c.load_state_dict(b.state_dict())
    _drive(straight, c, s0, v, times[40:])
    assert c.records(["x"]) == a.records(["x"])


def test_aggregates_and_per_preset_from_records():
    def rec(car, preset, time=None, rolled=False, progress=0.5, speed=10.0):
        return {"car": car, "preset": preset, "finished": time is not None, "start_time_s": 0.0,
                "finish_time_s": time, "stage_time_s": time, "progress": 1.0 if time else progress,
                "distance_m": 100.0 * car, "max_speed_mps": speed, "mean_speed_mps": 5.0,
                "max_lateral_acceleration_mps2": float(car), "time_off_road_s": 0.5, "rolled": rolled,
                "off_terrain": False, "diverged": False}

    records = [rec(0, "rally", 80.0), rec(1, "family", None, rolled=True, progress=0.25, speed=30.0),
               rec(2, "rally", 70.0), rec(3, "rally", 90.0)]
    agg = aggregates(records)
    assert (agg["finished"], agg["rolled"], agg["started"]) == (3, 1, 4)
    assert agg["best_stage_time_s"] == 70.0 and agg["median_stage_time_s"] == 80.0
    assert agg["mean_progress"] == pytest.approx((1 + 0.25 + 1 + 1) / 4)
    assert agg["mean_distance_m"] == 150.0 and agg["max_speed_mps"] == 30.0
    assert agg["max_lateral_acceleration_mps2"] == 3.0 and agg["total_time_off_road_s"] == 2.0
    pp = per_preset(records)
    assert list(pp) == ["rally", "family"]  # in order of first appearance
    assert pp["rally"] == {"cars": 3, "finished": 3, "rolled": 0, "best_stage_time_s": 70.0, "mean_progress": 1.0,
                           "max_speed_mps": 10.0}
    assert pp["family"]["best_stage_time_s"] is None and pp["family"]["rolled"] == 1


def test_contacts_count_for_both_cars_with_the_highest_closing_speed(straight):
    """Each contact begun (fleet.contact_events: each pair once) counts for both of its cars; a car
    keeps the highest closing speed at first touch; a call without contacts changes nothing."""
    o = Outcomes(straight, 4)
    none = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.float32))
    o.contact_events(*none)
    assert not o.collisions.any() and not o.max_collision_speed.any()
    o.contact_events(np.array([0, 1]), np.array([2, 3]), np.array([10, 10]), np.array([3.0, 1.5], np.float32))
    o.contact_events(np.array([0]), np.array([2]), np.array([25]), np.array([5.0], np.float32))  # 0 and 2 again
    o.contact_events(np.array([0]), np.array([1]), np.array([30]), np.array([0.5], np.float32))
    assert o.collisions.tolist() == [3, 2, 2, 1]
    assert o.max_collision_speed.tolist() == [5.0, 1.5, 5.0, 1.5]
    recs = o.records(["rally"] * 4)
    assert [(r["collisions"], r["max_collision_speed_mps"]) for r in recs] == [(3, 5.0), (2, 1.5), (2, 5.0), (1, 1.5)]
    assert aggregates(recs)["collisions"] == 4  # pair contacts: (0, 2), (1, 3), (0, 2), (0, 1)
    assert Outcomes(straight, 2).records(["a", "b"])[1]["max_collision_speed_mps"] == 0.0  # none: 0.0


def test_contact_counts_survive_a_checkpoint_and_old_ones_count_none(straight):
    a = Outcomes(straight, 3)
    a.contact_events(np.array([0]), np.array([2]), np.array([4]), np.array([2.25], np.float32))
    b = Outcomes(straight, 3)
    b.load_state_dict(a.state_dict())
    assert b.records(["x"] * 3) == a.records(["x"] * 3) and b.collisions.tolist() == [1, 0, 1]
    old = {k: v for k, v in a.state_dict().items() if k not in ("collisions", "max_collision_speed")}
    c = Outcomes(straight, 3)
    c.contact_events(np.array([0]), np.array([1]), np.array([1]), np.array([1.0], np.float32))
    c.load_state_dict(old)  # a checkpoint from before car-to-car contact: nobody touched anybody
    assert not c.collisions.any() and not c.max_collision_speed.any()


def test_collisions_aggregate_over_shards_as_their_sum():
    """aggregates' collisions is half the cars' counts, so the records of shards joined give the sum
    of the shards' (both cars of a pair are always in one shard); records without the field count 0."""
    def rec(car, collisions):
        return {"car": car, "preset": "rally", "finished": False, "start_time_s": 0.0, "finish_time_s": None,
                "stage_time_s": None, "progress": 0.5, "distance_m": 1.0, "max_speed_mps": 1.0, "mean_speed_mps": 1.0,
                "max_lateral_acceleration_mps2": 1.0, "time_off_road_s": 0.0, "rolled": False, "off_terrain": False,
                "diverged": False, "collisions": collisions, "max_collision_speed_mps": 1.0 if collisions else 0.0}

    shard0, shard1 = [rec(0, 2), rec(1, 1), rec(2, 1)], [rec(3, 3), rec(4, 3)]
    assert aggregates(shard0)["collisions"] == 2 and aggregates(shard1)["collisions"] == 3
    assert aggregates(shard0 + shard1)["collisions"] == 5
    old = [{k: v for k, v in r.items() if k not in ("collisions", "max_collision_speed_mps")} for r in shard0]
    assert aggregates(old)["collisions"] == 0
