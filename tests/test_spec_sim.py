"""CarSpec's sim-model fields: defaults, TOML round trip, and each validation error naming the
field, the value and what is allowed."""

import pytest

import bitshox_ti as bs
from bitshox_ti.model.spec import SIM_DEFAULTS, SIM_REQUIRED, CarModel, DiffType

SIM = dict(model="sim", throttle_force=None, wheel_inertia_front=1.1, wheel_inertia_rear=1.0,
           engine_rpm=[800, 3000, 5000, 7000], engine_torque=[200, 300, 320, 280], idle_rpm=900,
           redline_rpm=6800, clutch_torque=500, launch_rpm=2500, gear_ratios=[3.2, 2.1, 1.5, 1.15, 0.95],
           reverse_ratio=3.0, final_drive=4.1, shift_up_rpm=6500, shift_down_rpm=3000)


def sim_spec(**changes):
    return bs.CarSpec.preset("family").replace(**{**SIM, **changes})


def test_defaults_fill_a_sim_spec_and_classic_specs_stay_unset():
    s = sim_spec()
    assert s.model is CarModel.SIM and s.diff_front is DiffType.OPEN and s.abs is False
    assert all(getattr(s, name) == value for name, value in SIM_DEFAULTS.items())
    assert s.engine_rpm == (800.0, 3000.0, 5000.0, 7000.0) and isinstance(s.gear_ratios, tuple)
    classic = bs.CarSpec.preset("family")
    assert classic.model is CarModel.CLASSIC
    assert all(getattr(classic, name) is None for name in SIM_REQUIRED + tuple(SIM_DEFAULTS))
    assert "model" not in classic.to_dict() and "engine_rpm" not in classic.to_dict()  # classic files unchanged


def test_sim_toml_round_trip(tmp_path):
    s = sim_spec(abs=True, diff_rear="lsd", diff_rear_bias=2.0, contact_samples=2)
    s.to_toml(tmp_path / "car.toml")
    assert bs.CarSpec.from_toml(tmp_path / "car.toml") == s


def test_a_sim_spec_lists_its_missing_fields():
    with pytest.raises(ValueError, match=r"model='sim' needs wheel_inertia_front, .*shift_down_rpm"):
        bs.CarSpec.preset("family").replace(model="sim", throttle_force=None)


@pytest.mark.parametrize("changes, pattern", [
    ({"model": "hybrid"}, r"model='hybrid': must be one of 'classic', 'sim'"),
    ({"throttle_force": 3000.0}, r"throttle_force=3000\.0: must be left unset for model='sim'"),
    ({"engine_rpm": [3000, 2000, 5000, 7000]}, r"engine_rpm=.*: must be 2 to 16 increasing positive"),
    ({"engine_rpm": [800, 7000]}, r"engine_torque=.*one torque >= 0 \[N·m\] per engine_rpm point \(2\)"),
    ({"engine_torque": [200, -1, 320, 280]}, r"engine_torque=.*one torque >= 0"),
    ({"engine_torque": [200, "x", 320, 280]}, r"engine_torque=.*a list of finite numbers"),
    ({"idle_rpm": 500}, r"idle_rpm=500\.0: must be in \[engine_rpm\[0\]=800, redline_rpm=6800\)"),
    ({"redline_rpm": 7500}, r"redline_rpm=7500\.0: must be <= engine_rpm\[-1\]=7000"),
    ({"launch_rpm": 800}, r"launch_rpm=800\.0: must be in \(idle_rpm=900, redline_rpm=6800\)"),
    ({"gear_ratios": [2.0, 3.0]}, r"gear_ratios=.*: must be 1 to 8 decreasing positive ratios"),
    ({"gear_ratios": [9, 8, 7, 6, 5, 4, 3, 2, 1]}, r"gear_ratios=.*1 to 8"),
    ({"shift_down_rpm": 5000}, r"shift_down_rpm=5000\.0: must be in \(idle_rpm=900, 4266\).*hunts"),
    ({"diff_front": "welded"}, r"diff_front='welded': must be one of 'open', 'locked', 'lsd'"),
    ({"diff_front_bias": 0.5}, r"diff_front_bias=0\.5: must be >= 1"),
    ({"centre_split": 1.5}, r"centre_split=1\.5: must be in \[0, 1\]"),
    ({"brake_bias_front": -0.1}, r"brake_bias_front=-0\.1: must be in \[0, 1\]"),
    ({"anti_roll_rear": -1.0}, r"anti_roll_rear=-1\.0: must be >= 0"),
    ({"wheel_inertia_front": 0.0}, r"wheel_inertia_front=0\.0: must be > 0"),
    ({"drivetrain_efficiency": 1.2}, r"drivetrain_efficiency=1\.2: must be in \(0, 1\]"),
    ({"contact_samples": -1}, r"contact_samples=-1: must be in \[0, 5\] \(0: the single ray"),
    ({"contact_samples": 2.5}, r"contact_samples=2\.5: must be a whole number"),
    ({"contact_samples": 9}, r"contact_samples=9: must be in \[0, 5\]"),
    ({"abs": "yes"}, r"abs='yes': must be true or false"),
    ({"tire_load_sensitivity": 0.9}, r"tire_load_sensitivity=0\.9: must be in \[0, 0\.5\]"),
    ({"drag_area": float("nan")}, r"drag_area=nan: must be a finite number"),
])
def test_sim_field_errors_name_field_value_and_allowed(changes, pattern):
    with pytest.raises(ValueError, match=pattern):
        sim_spec(**changes)


def test_classic_specs_refuse_sim_fields_and_need_throttle_force():
    with pytest.raises(ValueError, match=r"anti_roll_front=5000\.0: must be left unset for model='classic'"):
        bs.CarSpec.preset("family").replace(anti_roll_front=5000.0)
    with pytest.raises(ValueError, match=r"throttle_force=None: must be given for model='classic'"):
        bs.CarSpec.preset("family").replace(throttle_force=None)
