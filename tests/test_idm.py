"""The traffic laws (runs/idm.py) against closed forms derived here from their equations."""

import numpy as np
import pytest

from bitshox_ti.runs.idm import (
    IDMParams,
    MOBILParams,
    desired_gap,
    equilibrium_gap,
    equilibrium_speed,
    idm_acceleration,
    mobil_change,
)

P = IDMParams()


def test_a_car_at_its_equilibrium_gap_keeps_its_speed():
    # a = 0 with Δv = 0 ⇔ (s0 + vT)²/s² = 1 − (v/v0)^δ ⇔ s = s_e(v): at s_e the acceleration vanishes,
    # closer it brakes, further it speeds up.
    rng = np.random.default_rng(0)
    v0 = rng.uniform(5.0, 40.0, 1000)
    v = v0 * rng.uniform(0.0, 0.99, 1000)
    s_e = equilibrium_gap(v, v0, P)
    np.testing.assert_allclose(idm_acceleration(v, v0, s_e, 0.0, P), 0.0, atol=1e-9)
    assert (idm_acceleration(v, v0, 0.9 * s_e, 0.0, P) < 0).all()
    assert (idm_acceleration(v, v0, 1.1 * s_e, 0.0, P) > 0).all()


def test_free_road_and_standstill_limits():
    # No car ahead (s → ∞): a·(1 − (v/v0)^δ): the full a from rest, 0 at v0, −a·(2^δ − 1) at 2·v0.
    assert idm_acceleration(0.0, 20.0, np.inf, 0.0, P) == pytest.approx(P.max_accel)
    assert idm_acceleration(20.0, 20.0, np.inf, 0.0, P) == pytest.approx(0.0)
    assert idm_acceleration(40.0, 20.0, np.inf, 0.0, P) == pytest.approx(-P.max_accel * (2 ** P.exponent - 1))
    # At rest at the minimum gap behind a standing car: s* = s0, so a·(1 − 0 − 1) = 0: it waits.
    assert idm_acceleration(0.0, 20.0, P.min_gap, 0.0, P) == pytest.approx(0.0)


def test_closing_on_a_standing_queue_the_braking_term_takes_over():
    # Far from v0 and closing at Δv = v on a standing car, s* ≈ v²/(2√(ab)) + vT + s0; the IDM's
    # deceleration is then a·(s*/s)²: at s = s* it brakes by a (less the free-road term).
    v, v0 = 15.0, 30.0
    s_star = P.min_gap + v * P.time_headway + v * v / (2 * np.sqrt(P.max_accel * P.comfort_decel))
    assert desired_gap(v, v, P) == pytest.approx(s_star)
    free = 1 - (v / v0) ** P.exponent
    assert idm_acceleration(v, v0, s_star, v, P) == pytest.approx(P.max_accel * (free - 1))
    # The car ahead pulling away fast never makes s* fall below s0.
    assert desired_gap(10.0, -100.0, P) == pytest.approx(P.min_gap)


def test_mobil_changes_only_when_safe_and_worth_it():
    p = MOBILParams(politeness=0.5, threshold=0.2, safe_decel=4.0)
    # Gain 1.0 m/s² for the car, the new follower loses 0.4, the old one gains 0.2:
    # 1.0 + 0.5·(−0.4 + 0.2) = 0.9 > 0.2: change; a selfish gain of 0.25 with the same losses: 0.15 < 0.2.
    assert mobil_change(0.0, 1.0, 0.0, -0.4, 0.0, 0.2, p)
    assert not mobil_change(0.0, 0.25, 0.0, -0.4, 0.0, 0.2, p)
    # The new follower would have to brake by 4.5 m/s² > b_safe: never, whatever the gain.
    assert not mobil_change(0.0, 5.0, 0.0, -4.5, 0.0, 0.0, p)
    # A bias towards the preferred lane lowers the threshold by itself.
    assert mobil_change(0.0, 0.15, 0.0, 0.0, 0.0, 0.0, p, bias=0.1)


@pytest.mark.parametrize("field,value", [("time_headway", 0.0), ("max_accel", -1.0), ("comfort_decel", np.nan),
                                         ("exponent", 0.0), ("min_gap", -0.5)])
def test_bad_idm_parameters_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        IDMParams(**{field: value}).validate()


def test_equilibrium_speed_inverts_the_equilibrium_gap():
    rng = np.random.default_rng(4)
    v0 = rng.uniform(5.0, 40.0, 500)
    v = v0 * rng.uniform(0.0, 0.999, 500)
    gap = equilibrium_gap(v, v0, P)
    np.testing.assert_allclose(equilibrium_speed(gap, v0, P), v, rtol=1e-9, atol=1e-9)
    assert (equilibrium_speed(np.array([0.5, P.min_gap]), 20.0, P) == 0.0).all()  # closer than s0: standing
    assert (equilibrium_speed(1e9, v0, P) < v0).all()
