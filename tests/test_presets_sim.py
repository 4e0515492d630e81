"""The sim-model presets (family_sim, sports_sim, rally_sim, crawler_sim): each is its classic twin's
real car with the sim fields; its figures against the published ones (engine power and torque from
the torque curve, gearing against the top speed, 0-100 km/h and top speed driven on flat tarmac),
and a short autopilot drive on every bundled stage. The published figures and their sources are
in the preset files' headers."""

import math

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.model.spec import SIM_FIELDS, CarModel, CarSpec
from bitshox_ti.physics import figures
from bitshox_ti.runs import drivers
from bitshox_ti.runs.run import run

# Published figures (the presets' [tags]): power [kW], peak torque [N·m], 0-100 km/h [s], top
# speed [km/h]. "typical": not confirmed against a source (see the preset headers).
PUBLISHED = {
    "family_sim": dict(twin="family", kw=110.0, nm=250.0, t100=8.9, vmax=209.0),  # vmax typical
    "sports_sim": dict(twin="sports", kw=135.0, nm=205.0, t100=6.5, vmax=219.0),  # vmax typical
    "rally_sim": dict(twin="rally", kw=214.0, nm=425.0, t100=4.0, vmax=190.0),  # t100, vmax typical
    "crawler_sim": dict(twin="crawler", kw=147.0, nm=450.0, t100=11.94, vmax=160.0),
}
NAMES = list(PUBLISHED)
RPM = 2 * math.pi / 60
# Fields a sim preset sets for itself: identity, the sim model's own fields, and brake_force (the
# sim brake acts as a torque at every wheel with no front/rear balance, so the ABS presets size it
# to lock the loaded front wheel; see the files). Everything else is the classic twin's.
OWN = {"name", "description", "color", "model", "throttle_force", "brake_force"} | set(SIM_FIELDS)


def spec(name: str) -> CarSpec:
    return CarSpec.preset(name)


def power_curve(s: CarSpec) -> tuple[np.ndarray, np.ndarray]:
    """Engine speed [rad/s] up to the redline and the full-throttle power T·ω [W] there (the
    kernel's curve: linear between the points)."""
    omega = np.linspace(s.idle_rpm, s.redline_rpm, 2000) * RPM
    torque = np.interp(omega, np.array(s.engine_rpm) * RPM, s.engine_torque)
    return omega, torque * omega


@pytest.mark.parametrize("name", NAMES)
def test_preset_loads_as_a_sim_twin_of_its_classic_car(name, tmp_path):
    s = spec(name)
    twin = spec(PUBLISHED[name]["twin"])
    assert s.name == name and s.model is CarModel.SIM and s.throttle_force is None
    assert twin.model is CarModel.CLASSIC
    for field in s.to_dict():
        if field not in OWN:
            assert getattr(s, field) == getattr(twin, field), field  # same body, layout, suspension, tires
    s.to_toml(tmp_path / "car.toml")
    assert CarSpec.from_toml(tmp_path / "car.toml") == s
    assert s.contact_samples >= 1  # the sim presets use tire shape contact
    assert s.abs is (name != "rally_sim")  # road cars have ABS; the Rally2 car has none
    if name == "rally_sim":
        assert s.handbrake_torque > 0 and s.diff_centre.value == "lsd"


@pytest.mark.parametrize("name", NAMES)
def test_torque_curve_gives_the_published_power_and_torque(name):
    """Peak of T·ω over the curve within ±10 % of the published kW; peak torque within ±2 %."""
    s, pub = spec(name), PUBLISHED[name]
    _, power = power_curve(s)
    assert power.max() / 1000 == pytest.approx(pub["kw"], rel=0.10)
    assert max(s.engine_torque) == pytest.approx(pub["nm"], rel=0.02)


@pytest.mark.parametrize("name", NAMES)
def test_gearing_reaches_the_published_top_speed(name):
    """At the redline the top gear is faster than the published top speed (the car is not
    rev-limited below it), and the power balance η·P(ω) = (½ρ·C_d·A·v² + c_rr·m·g)·v over the gears
    puts the drag-limited top speed within -10 %/+15 % of the published figure (the crawler's
    160 km/h is what Jeep quotes; its mud tires' speed rating, not the power, sets it)."""
    s, pub = spec(name), PUBLISHED[name]
    r = s.tire_radius_rear if s.drive.value == "rwd" else s.tire_radius_front
    v_redline = s.redline_rpm * RPM * r / (s.gear_ratios[-1] * s.final_drive)
    assert v_redline * 3.6 > pub["vmax"]
    c_rr = float(bs.surfaces.ROLLING_RESISTANCE[bs.Surface.TARMAC])
    best = 0.0
    for v in np.arange(20.0, 100.0, 0.1):
        resist = (0.5 * bs.aero.AIR_DENSITY * s.drag_area * v * v + c_rr * s.mass * 9.81) * v
        for g in s.gear_ratios:
            omega = v * g * s.final_drive / r
            if omega <= s.redline_rpm * RPM:
                p = s.drivetrain_efficiency * np.interp(omega, np.array(s.engine_rpm) * RPM, s.engine_torque) * omega
                if p >= resist:
                    best = v
    assert 0.90 * pub["vmax"] <= best * 3.6 <= 1.15 * pub["vmax"]


@pytest.mark.parametrize("name", NAMES)
def test_preset_ride_frequency_damping_and_sag_are_realistic(name):
    """As the classic presets (tests/test_spec.py): f = √(s_k/m_c)/2π in 1-2.5 Hz, ζ in 0.2-0.6,
    sag inside the travel; and the anti-roll bars keep the suspension far inside the integrator's
    stability bound at the default step."""
    s = spec(name)
    sag = figures.static_compression([s])[0]
    for axle, load, c in zip(("front", "rear"), figures.axle_loads(s), (sag[0], sag[2])):
        m_c = load / 9.81
        k, d = s.axle("spring", axle), s.axle("damper", axle)
        assert 1.0 <= math.sqrt(k / m_c) / (2 * math.pi) <= 2.5
        assert 0.2 <= d / (2 * math.sqrt(k * m_c)) <= 0.6
        assert c < 0.7 * s.axle("travel", axle)
    assert figures.stability_number(s, bs.DEFAULT_DT)[0] < 0.25


@pytest.fixture(scope="module")
def flat_drive():
    """The four presets side by side on flat tarmac at the default step: 1 s at rest (settled),
    1 s watched at rest, then full throttle until the speeds level off (at most 120 s)."""
    specs = [spec(n) for n in NAMES]
    n = len(specs)
    fleet = bs.Fleet(bs.Terrain.flat(size=(8200.0, 20.0 * n + 20), cell=4.0), specs)
    assert fleet.dt == bs.DEFAULT_DT
    fleet.place(20.0, 20.0 + 20.0 * np.arange(n), 0.0)
    fleet.set_controls(0.0, 0.0, 0.0)
    fleet.step(200)
    p0 = fleet.state().position.copy()
    rest_speed = np.zeros(n)
    for _ in range(20):
        fleet.step(10)
        rest_speed = np.maximum(rest_speed, np.linalg.norm(fleet.state().velocity[:, :2], axis=1))
    rest_drift = np.linalg.norm(fleet.state().position[:, :2] - p0[:, :2], axis=1)
    fleet.set_controls(throttle=1.0)
    t0, t100, speeds = fleet.time, np.full(n, np.nan), []
    while fleet.time - t0 < 120.0:
        fleet.step(20)
        st = fleet.state()
        v = st.velocity[:, 0]
        t100[np.isnan(t100) & (v >= 100 / 3.6)] = fleet.time - t0
        speeds.append(v.copy())
        if len(speeds) > 100 and np.all(np.abs(speeds[-1] - speeds[-100]) < 0.05):  # < 0.05 m/s in 10 s
            break
    return dict(rest_speed=rest_speed, rest_drift=rest_drift, t100=t100, vmax=np.max(speeds, axis=0) * 3.6,
                state=fleet.state())


def test_presets_stand_still_at_rest(flat_drive):
    """Idling in gear with no brake on flat ground: no jitter, no creep."""
    assert np.all(flat_drive["rest_speed"] < 1e-4), flat_drive["rest_speed"]
    assert np.all(flat_drive["rest_drift"] < 1e-4), flat_drive["rest_drift"]


@pytest.mark.parametrize("i,name", list(enumerate(NAMES)))
def test_acceleration_and_top_speed_on_flat_tarmac(flat_drive, i, name):
    """0-100 km/h from rest within ±15 % of the published time (measured here: the family car 6 %
    and the sports car 2 % slower than the makers' figures, the rally car 10 % over the typical 4 s,
    the crawler 11 % quicker than a magazine's measured 11.94 s), and the top speed, reached with
    drag and the gearbox, within -10 %/+15 % of the published one (the crawler's 160 km/h is a
    governed figure; the sim truck reaches ~176 km/h where its drag meets its power)."""
    pub = PUBLISHED[name]
    st = flat_drive["state"]
    assert not st.rolled[i] and not st.diverged[i]
    assert 0.85 * pub["t100"] <= flat_drive["t100"][i] <= 1.15 * pub["t100"]
    assert 0.90 * pub["vmax"] <= flat_drive["vmax"][i] <= 1.15 * pub["vmax"]


@pytest.mark.parametrize("stage_name", ["proving_ground", "tarmac_circuit", "gravel_forest", "snow_pass", "rock_garden"])
def test_short_autopilot_drive_on_every_stage(stage_name):
    """One car of each sim preset, autopiloted for 8 s: none diverges, rolls or leaves the terrain,
    and on the graded roads (all but the rock garden, where the road cars may stall on its 30 %
    rocky grades, as the real ones would) every car makes progress; on the tarmac stages none
    leaves the road."""
    stage = bs.Stage.load(stage_name)
    result = run(stage, [spec(n) for n in NAMES], names=NAMES, seconds=8.0, driver=drivers.AutopilotDriver(seed=1))
    for car in result["car_results"]:
        assert not car["diverged"] and not car["rolled"] and not car["off_terrain"], car
        if stage_name != "rock_garden":
            assert car["distance_m"] > 10.0, car
        if stage_name in ("proving_ground", "tarmac_circuit"):
            assert car["time_off_road_s"] == 0.0, car
