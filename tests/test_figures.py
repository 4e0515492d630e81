"""A car's figures from its spec (bitshox_ti.physics.figures): the sim car's power and torque peaks
and its 0-100 km/h estimate against the simulation."""

import numpy as np
import pytest
from simcar import sim_spec

import bitshox_ti as bs
from bitshox_ti.physics import figures


def test_sim_figures_peak_power_and_the_sprint_estimate_against_the_simulation():
    """Peak power of the test car's curve: on 6000-7000 rpm, T = 740 − 0.06·rpm, so P ∝ 740·rpm −
    0.06·rpm² peaks at 6166.7 rpm (T = 370 N·m): 238.9 kW (the other segments peak at their ends).
    The sprint estimate (point mass, traction at the tarmac peak) against the four-wheel-drive
    car's simulated 0-100 km/h at full throttle on flat tarmac: within 10% (it leaves out load
    transfer, load sensitivity and wheel spin)."""
    sim = sim_spec()
    f = figures.car_figures(sim)
    assert f["power_rpm"] == pytest.approx(6000 + 500 / 3, abs=1.0)
    assert f["power_kw"] == pytest.approx(370 * (6000 + 500 / 3) * 2 * np.pi / 60 / 1000, rel=1e-4)
    assert f["torque_nm"] == 440 and f["torque_rpm"] == 4000
    assert figures.car_figures(bs.CarSpec.preset("rally"))["power_kw"] is None
    assert f["brake_g"] == pytest.approx(4 * sim.brake_force / (sim.mass * 9.81), rel=1e-3)  # below the grip
    assert figures.car_figures(sim_spec(brake_force=20000.0))["brake_g"] == pytest.approx(1.0)  # locks: tarmac D = 1
    fleet = bs.Fleet(bs.Terrain.flat(size=(400.0, 40.0), cell=2.0, surface="tarmac"), sim)
    fleet.place(20.0, 20.0, 0.0)
    fleet.step(100)  # settle on the springs
    fleet.set_controls(throttle=1.0)
    start = fleet.time
    while fleet.state().velocity[0, 0] < 100 / 3.6 and fleet.time - start < 20:
        fleet.step(2)
    simulated = fleet.time - start
    assert f["t100"] == pytest.approx(simulated, rel=0.10)
    weak = sim_spec(engine_torque=(60, 70, 75, 75, 70, 60, 50), drag_area=1.5)
    assert figures.sim_sprint(weak, limit=20.0) is None  # too weak to reach 100 km/h in 20 s: no figure
