"""world/placement.py: a spread start's slots on road networks: their count without placing them,
the every-route pairs that routes given from Python are assigned from."""

from pathlib import Path

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti.world.placement import assign_routes, slot_count, slots

STAGES = Path(__file__).parent / "stages"


@pytest.mark.parametrize("name", ["crossroads", "t_junction"])
def test_slot_count_is_the_number_of_slots(name):
    network = bs.Stage.load(STAGES / f"{name}.toml").network
    for spacing in (7.0, 12.5, 31.0, 80.0):
        assert slot_count(network, spacing) == len(slots(network, spacing, seed=3).route)


def test_every_route_pairs_hold_each_slots_own_route_and_position():
    stage = bs.Stage.load(STAGES / "t_junction.toml")
    plain = slots(stage.network, 20.0, seed=1)
    pairs = slots(stage.network, 20.0, seed=1, every_route=True)
    for name in ("route", "s", "lateral", "lane_width"):  # the slots themselves unchanged
        np.testing.assert_array_equal(getattr(plain, name), getattr(pairs, name))
    mine = pairs.pair_route == pairs.route[pairs.pair_slot]  # each slot's drawn route is among its pairs
    assert np.array_equal(np.unique(pairs.pair_slot[mine]), np.arange(len(pairs.route)))
    np.testing.assert_array_equal(pairs.pair_s[mine], pairs.s[pairs.pair_slot[mine]])
    # Cars given routes stand on slots those routes drive, one car a slot.
    names = [r.name for r in stage.network.routes]
    wanted = np.arange(30) % len(names)
    route, s, lateral = assign_routes(pairs, wanted, names, 20.0)
    np.testing.assert_array_equal(route, wanted)
    points, heading, _ = stage.paths.at(route, s)
    x, y = points[:, 0] - np.sin(heading) * lateral, points[:, 1] + np.cos(heading) * lateral
    apart = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :]) + 1e9 * np.eye(len(x))
    assert apart.min() > 3.0


def test_no_two_slots_share_a_place_on_a_town_of_loops():
    """hill_town's routes are loops round blocks whose paths start inside a leg: a slot between the
    two samples either side of that seam was put half a lap away, onto another slot (cars ~1 m
    apart at the start, flying apart at the first step). Every lane's slots, mapped back onto their
    carriageway, stand the spacing apart."""
    stage = bs.Stage.load("hill_town")
    spacing = 57.0
    sl = slots(stage.network, spacing, seed=0)
    key, pos, _, _ = stage.carriageways.position(sl.route, sl.s)
    lane = np.round(sl.lateral, 3)
    order = np.lexsort((pos, lane, key))
    same = (key[order][1:] == key[order][:-1]) & (lane[order][1:] == lane[order][:-1])
    gaps = np.diff(pos[order])[same]
    assert len(gaps) > 15000
    assert gaps.min() > 0.99 * spacing
