"""The fleet's state by name (bitshox_ti.state): FleetView (fleet.view, the live buffers, no copies)
holds exactly the numbers FleetState (the snapshot) holds, read-only, and follows the fleet."""

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.state import FleetView

SHARED = ("position", "orientation", "velocity", "angular_velocity", "wheel_center", "wheel_compression",
          "suspension_force", "lateral_force", "throttle_force", "brake_force", "wheel_steer", "wheel_spin")
SIM_SHARED = ("engine_rpm", "clutch", "slip_ratio", "slip_angle", "tire_force_long", "tire_force_lat")


@pytest.fixture(scope="module")
def fleet():
    stage = bs.Stage.load("rock_garden")
    specs = [bs.CarSpec.preset(name) for name in ("rally", "rally_sim", "family", "sports_sim", "crawler")]
    fleet = bs.Fleet(stage.terrain, specs)
    x, y, yaw = stage.spawn(len(specs), seed=4)
    fleet.place(x, y, yaw)
    fleet.set_controls(throttle=np.linspace(0.2, 1.0, 5), steer=0.2, brake=0.05)
    fleet.step(120)
    return fleet


def test_view_fields_are_the_snapshots_numbers(fleet):
    view, state = fleet.view, fleet.state()
    for name in SHARED:
        got = getattr(view, name)
        assert got.dtype == np.float32, name
        np.testing.assert_array_equal(got.astype(np.float64), getattr(state, name), err_msg=name)
    np.testing.assert_array_equal(view.pose, np.concatenate([view.position, view.orientation], axis=1))
    np.testing.assert_array_equal(view.wheel_surface.astype(np.int32), state.wheel_surface)
    assert view.sim.tolist() == state.sim.tolist() == [False, True, False, True, False]
    rows = view.sim_cars
    assert rows.tolist() == [1, 3]
    for name in SIM_SHARED:  # the view's sim fields are the sim cars' rows; the snapshot's, per car
        np.testing.assert_array_equal(getattr(view, name).astype(np.float64), getattr(state, name)[rows],
                                      err_msg=name)
    np.testing.assert_array_equal(view.gear.astype(np.int32), state.gear[rows])
    assert view.gears.tolist() == [len(fleet.specs[1].gear_ratios), len(fleet.specs[3].gear_ratios)]
    np.testing.assert_array_equal(view.controls[:, 0], np.linspace(0.2, 1.0, 5).astype(np.float32))
    assert view.time == state.time and view.steps == fleet.steps


def test_view_is_read_only_and_copies_nothing(fleet):
    view = fleet.view
    with pytest.raises(ValueError, match="read-only"):
        view.position[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        view.controls[:] = 0.0
    assert np.shares_memory(view.pose, fleet.body) and np.shares_memory(view.engine_rpm, fleet.sim_o)
    assert fleet.body.flags.writeable  # the fleet's own buffers stay writable


def test_a_view_follows_the_fleet_a_snapshot_does_not(fleet):
    view, before = fleet.view, fleet.state()
    position = view.position
    fleet.step(20)
    assert not np.array_equal(position.astype(np.float64), before.position)  # the live buffer moved on
    np.testing.assert_array_equal(position.astype(np.float64), fleet.state().position)


def test_rows_keep_a_few_cars_fields_frame_by_frame(fleet):
    """view.rows copies the buffer rows of some cars; FleetView.of_rows names their fields, and over
    rows stacked frame by frame each field gets the frames' axis in front."""
    cars, sim_rows = np.array([3, 0, 1]), np.array([1, 0])
    frames = []
    for _ in range(3):
        frames.append((fleet.view.rows(cars, sim_rows), fleet.state()))
        fleet.step(5)
    stacked = FleetView.of_rows({k: np.array([f[0][k] for f in frames]) for k in frames[0][0]})
    for k, (rows, state) in enumerate(frames):
        one = FleetView.of_rows(rows)
        np.testing.assert_array_equal(one.position.astype(np.float64), state.position[cars])
        np.testing.assert_array_equal(stacked.wheel_compression[k], one.wheel_compression)
        np.testing.assert_array_equal(stacked.engine_rpm[k].astype(np.float64), state.engine_rpm[[3, 1]])
        np.testing.assert_array_equal(stacked.handbrake[k], fleet.ctrl[cars, 3])  # held over the frames
    assert stacked.pose.shape == (3, 3, 7) and stacked.slip_ratio.shape == (3, 2, 4)
