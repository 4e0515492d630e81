"""Whole-field starts (Stage.with_start, StartField.place; bitshox run --start grid|spread --density):
where a spread field stands, what a stage holds at a density, and the speeds it starts at."""

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.base import rng
from bitshox_ti.commands.cli import main
from bitshox_ti.runs.drivers import AutopilotDriver
from bitshox_ti.runs.idm import IDMParams, equilibrium_speed
from bitshox_ti.runs.run import run
from bitshox_ti.runs.start import StartField
from bitshox_ti.runs.traffic import TrafficDriver
from bitshox_ti.world.stage import START_MARGIN

RING = bs.Stage.load("ring_road")
FOREST = bs.Stage.load("gravel_forest")


def test_a_spread_field_at_a_density_stands_that_far_apart_in_each_lane():
    stage = FOREST.with_start("spread", density=40.0)
    assert stage.spawn_layout == "spread" and stage.waves(100)[1].max() == 0  # one wave
    s = stage.spread_s(100)
    lanes = stage.spawn_lanes
    for lane in range(lanes):
        np.testing.assert_allclose(np.diff(s[lane::lanes]), 1000.0 / 40.0)  # 25 m apart in a lane
    assert s[0] == pytest.approx(START_MARGIN + 0.5 * 25.0 / lanes)
    even = FOREST.with_start("spread").spread_s(100)  # no density: the whole road, evenly
    assert even[-1] + even[0] == pytest.approx(FOREST.route.length)


def test_capacity_errors_name_the_stage_the_density_and_what_the_road_holds():
    usable = FOREST.route.length - 2 * START_MARGIN
    holds = int(usable // 25.0) * 2  # two lanes, one car every 25 m in each
    stage = FOREST.with_start("spread", density=40.0)
    assert len(stage.spread_s(holds)) == holds
    with pytest.raises(ValueError, match=rf"^stage gravel_forest: {holds + 1} cars do not fit at density=40 "
                                         rf"cars/km/lane: {usable:.0f} m of road × 2 lanes holds {holds} at"):
        stage.spread_s(holds + 1)
    with pytest.raises(ValueError, match=r"density=200: stage ring_road's \[spawn\] spacing=9 m allows at most 111"):
        RING.with_start(density=200.0).spread_s(1)
    with pytest.raises(ValueError, match="only for a spread start"):
        FOREST.with_start(density=10.0)
    with pytest.raises(ValueError, match="start='line': must be 'grid' or 'spread'"):
        FOREST.with_start("line")
    with pytest.raises(ValueError, match="ring_road: 26 cars spread over 230 m of road × 1 lane"):
        RING.spread_s(26)


def test_grid_on_a_spread_stage_is_a_grid_with_waves():
    stage = RING.with_start("grid")
    assert stage.spawn_layout == "grid"
    _, wave = stage.waves(stage.start_slots + 2)
    assert wave.max() == 1


@pytest.mark.parametrize("driver", [TrafficDriver(desired_speed=12.0, seed=2), AutopilotDriver(seed=2)])
def test_a_spread_field_starts_moving_at_the_drivers_speed_for_its_gap(driver):
    """Traffic driver: the IDM's equilibrium speed for the gap (v0 = its desired speed × pace, the
    ring's curve allowing more); autopilot: the speed whose following gap GAP_MIN + HEADWAY·v it is."""
    n = 20
    family = bs.CarSpec.preset("family")
    fleet = bs.Fleet(RING.terrain, [family] * n)
    StartField.place(fleet, RING, seed=0, driver=driver)
    gap = RING.lane_spacing(n) - family.body_length
    pace = rng.uniform(2, 1, np.arange(n), 0.85, 1.0)
    if isinstance(driver, TrafficDriver):
        want = equilibrium_speed(gap, 12.0 * pace, IDMParams())
    else:
        want = np.minimum(30.0 * pace, (gap - driver.GAP_MIN) / driver.HEADWAY)  # below the curve's speed
    speed = np.linalg.norm(fleet.view.velocity, axis=1)
    np.testing.assert_allclose(speed, want, rtol=1e-5)
    assert speed.min() > 1.0


def test_the_cli_refuses_a_field_that_does_not_fit_before_it_starts(capsys, tmp_path):
    out = tmp_path / "t.parquet"
    rc = main(["run", "ring_road", "--cars", "20", "--density", "50", "--quiet", "--trajectory", str(out)])
    assert rc == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "20 cars do not fit at density=50 cars/km/lane: 230 m of road × 1 lane holds 11" in err
    assert main(["run", "gravel_forest", "--density", "20", "--quiet"]) == 2
    assert "--density 20: only with --start spread" in capsys.readouterr().err


def test_the_state_after_each_control_step_is_the_fleets(monkeypatch):
    """after_control_step hands the driver the fleet's state as it is after the releases and the
    clearing (not the state from before them: the last wave's cars would drive a control step as
    parked), with only the body and flags copied again when cars were only parked aside."""
    seen = []
    original = StartField.after_control_step

    def checked(self, fleet, outcomes, recording):
        state = original(self, fleet, outcomes, recording)
        now = fleet.state()
        seen.append(self.waiting.sum())
        for name in ("parked", "position", "velocity", "wheel_compression", "car_contacts"):
            np.testing.assert_array_equal(getattr(state, name), getattr(now, name), err_msg=name)
        return state

    monkeypatch.setattr(StartField, "after_control_step", checked)
    stage = bs.Stage.load("proving_ground")  # 57 start slots: 70 cars start in two waves
    run(stage, [bs.CarSpec.preset("rally")] * 70, seconds=40.0, driver=AutopilotDriver(control_hz=10))
    assert seen[0] > 0 and seen[-1] == 0  # waves waited, and the last was released
