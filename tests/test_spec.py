"""CarSpec: presets, TOML round trip, replace, and every validation error naming field and value."""

import math

import pytest

import bitshox_ti as bs
from bitshox_ti.model.spec import CarModel, CarSpec, DriveType
from bitshox_ti.physics.figures import axle_loads, static_compression

CLASSIC_PRESETS = ["crawler", "family", "rally", "sports"]  # the spec's laws (model "classic")
SIM_PRESETS = [f"{name}_sim" for name in CLASSIC_PRESETS]  # their cars in the sim model (tests/test_presets_sim.py)
PRESETS = sorted(CLASSIC_PRESETS + SIM_PRESETS)


def test_presets_listed_and_load():
    assert bs.presets() == PRESETS
    for name in PRESETS:
        spec = CarSpec.preset(name)
        assert spec.name == name
        assert isinstance(spec.drive, DriveType)
        assert spec.model is (CarModel.SIM if name in SIM_PRESETS else CarModel.CLASSIC)


def test_preset_drive_types():
    assert CarSpec.preset("family").drive is DriveType.FWD
    assert CarSpec.preset("sports").drive is DriveType.RWD
    assert CarSpec.preset("rally").drive is DriveType.AWD
    assert CarSpec.preset("crawler").drive is DriveType.AWD


@pytest.mark.parametrize("name", PRESETS)
def test_preset_ride_frequency_damping_and_sag_are_realistic(name):
    """Body ride frequency f = √(s_k/m_c)/2π ≈ 1–2.5 Hz and damping ratio ζ = s_d/(2√(s_k·m_c))
    ≈ 0.2–0.6 per axle (m_c: corner mass from the static axle load), sag inside the travel."""
    spec = CarSpec.preset(name)
    sag = static_compression([spec])[0]
    for axle, load, c in zip(("front", "rear"), axle_loads(spec), (sag[0], sag[2])):
        m_c = load / 9.81
        k, d = spec.axle("spring", axle), spec.axle("damper", axle)
        f = math.sqrt(k / m_c) / (2 * math.pi)
        zeta = d / (2 * math.sqrt(k * m_c))
        assert 1.0 <= f <= 2.5, (axle, f)
        assert 0.2 <= zeta <= 0.6, (axle, zeta)
        assert c < 0.7 * spec.axle("travel", axle)


def test_toml_round_trip(tmp_path):
    for name in PRESETS:
        spec = CarSpec.preset(name).replace(inertia=(500.0, 2000.0, 2200.0))
        path = tmp_path / f"{name}.toml"
        spec.to_toml(path)
        assert CarSpec.from_toml(path) == spec
    plain = CarSpec.preset("family")
    plain.to_toml(tmp_path / "plain.toml")
    assert CarSpec.from_toml(tmp_path / "plain.toml") == plain


def test_replace_and_drive_strings():
    spec = CarSpec.preset("family").replace(drive="awd", mass=1600)
    assert spec.drive is DriveType.AWD and spec.mass == 1600.0
    assert DriveType.AWD.powered == (True, True, True, True)
    assert DriveType.FWD.powered == (True, True, False, False)
    assert DriveType.RWD.powered == (False, False, True, True)
    with pytest.raises(ValueError, match="unknown key 'spring_frnot'.*did you mean 'spring_front'"):
        spec.replace(spring_frnot=1.0)


def test_derived_inertia_is_solid_box():
    s = CarSpec.preset("family")
    ix, iy, iz = s.principal_inertia
    m, l, w, h = s.mass, s.body_length, s.body_width, s.body_height
    assert ix == pytest.approx(m * (w * w + h * h) / 12)
    assert iy == pytest.approx(m * (l * l + h * h) / 12)
    assert iz == pytest.approx(m * (l * l + w * w) / 12)


@pytest.mark.parametrize(
    "changes, pattern",
    [
        ({"mass": 0.0}, r"mass=0\.0: must be > 0"),
        ({"mass": -5.0}, r"mass=-5\.0: must be > 0"),
        ({"mass": float("nan")}, r"mass=nan: must be a finite number"),
        ({"spring_front": float("inf")}, r"spring_front=inf: must be a finite number"),
        ({"rest_length_rear": 0.0}, r"rest_length_rear=0\.0: must be > 0"),
        ({"travel_front": 0.5, "rest_length_front": 0.3}, r"travel_front=0\.5: must be in \(0, rest_length_front=0\.3\]"),
        ({"drive": "4wd"}, r"drive='4wd': must be one of 'fwd', 'rwd', 'awd'"),
        ({"drive": 3}, r"drive=3: must be one of"),
        ({"damper_front": -1.0}, r"damper_front=-1\.0: must be >= 0"),
        ({"friction_rear": 0.0}, r"friction_rear=0\.0: must be > 0"),
        ({"max_steer_deg": 80.0}, r"max_steer_deg=80\.0: must be in \[0, 60\]"),
        ({"com_offset": 5.0}, r"com_offset=5\.0: must be between the axles"),
        ({"com_height": -0.1}, r"com_height=-0\.1: must be in \[0, body_height"),
        ({"tire_radius_front": -0.3}, r"tire_radius_front=-0\.3: must be > 0"),
        ({"color": "red"}, r"color='red': must be a hex colour"),
        ({"mass": "heavy"}, r"mass='heavy': must be a number"),
        ({"mass": True}, r"mass=True: must be a number"),
        ({"inertia": (1.0, 1.0, 5.0)}, r"inertia=.*triangle inequality"),
        ({"inertia": (1.0, 2.0)}, r"inertia=.*three numbers"),
        ({"strut_angle_deg_front": 50.0}, r"strut_angle_deg_front=50\.0: must be in \[-45, 45\]"),
    ],
)
def test_validation_errors_name_field_value_and_allowed(changes, pattern):
    with pytest.raises(ValueError, match=pattern):
        CarSpec.preset("rally").replace(**changes)


def test_zero_damping_is_allowed():
    assert CarSpec.preset("rally").replace(damper_front=0.0, damper_rear=0.0).damper_front == 0.0


def test_toml_errors_name_file_and_key(tmp_path):
    good = CarSpec.preset("sports")
    path = tmp_path / "car.toml"
    good.to_toml(path)
    text = path.read_text()
    (tmp_path / "typo.toml").write_text(text.replace("spring_front", "sprng_front"))
    with pytest.raises(ValueError, match=r"typo\.toml: unknown key 'sprng_front' \(did you mean 'spring_front'\?\)"):
        CarSpec.from_toml(tmp_path / "typo.toml")
    (tmp_path / "missing.toml").write_text("\n".join(l for l in text.splitlines() if not l.startswith("mass ")))
    with pytest.raises(ValueError, match=r"missing\.toml: missing key\(s\) mass"):
        CarSpec.from_toml(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text(text.replace('drive = "rwd"', 'drive = "hover"'))
    with pytest.raises(ValueError, match=r"bad\.toml: drive='hover'"):
        CarSpec.from_toml(tmp_path / "bad.toml")
    (tmp_path / "broken.toml").write_text("mass = = 3")
    with pytest.raises(ValueError, match=r"broken\.toml: not valid TOML"):
        CarSpec.from_toml(tmp_path / "broken.toml")
    with pytest.raises(ValueError, match=r"nope\.toml: car file not found"):
        CarSpec.from_toml(tmp_path / "nope.toml")
    with pytest.raises(ValueError, match=r"preset='hovercraft': unknown; available presets: crawler, crawler_sim, family, family_sim, "
                                         r"rally, rally_sim, sports, sports_sim"):
        CarSpec.preset("hovercraft")


def test_spec_is_frozen_and_keyword_only():
    spec = CarSpec.preset("family")
    with pytest.raises(Exception):
        spec.mass = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        CarSpec(1.0)  # type: ignore[misc]
