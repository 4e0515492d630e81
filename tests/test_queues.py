"""kernels/queues.py: the leader search as a Taichi kernel against its NumPy reference
(tests/leaders_reference.py), to the bit, on random queues: closed and open, dense enough that
cars share places and lanes, query cars inside and outside the blocking set, both sideways tests."""

import numpy as np
import pytest
from leaders_reference import leaders as numpy_leaders

from bitshox_ti.kernels import queues, runtime

RNG = np.random.default_rng(5)


def random_queues(n, keys):
    key = RNG.integers(0, keys, n)
    length = RNG.uniform(100.0, 900.0, keys)
    closed = RNG.random(keys) < 0.5
    pos = RNG.uniform(0.0, 1.0, n) * length[key]
    pos[RNG.random(n) < 0.05] = 0.0  # ties: cars at one place
    same = RNG.random(n) < 0.05
    pos[same] = pos[RNG.integers(0, n, same.sum())]
    period = np.where(closed, length, np.inf)[key]
    lateral = RNG.choice([-3.5, 0.0, 3.5], n) + RNG.normal(0.0, 0.4, n)
    target = lateral + RNG.choice([0.0, 0.0, 3.5, -3.5], n)
    width, car_length = RNG.uniform(1.6, 2.6, n), RNG.uniform(3.5, 12.0, n)
    return key, pos, period, lateral, target, width, car_length


@pytest.mark.parametrize("mode, margin", [(queues.OVERLAP, 0.3), (queues.SPAN, 1.0)])
@pytest.mark.parametrize("n, keys", [(2000, 7), (400, 60), (50, 3)])
def test_the_kernel_is_the_numpy_search_to_the_bit(mode, margin, n, keys):
    runtime.ensure_init()
    key, pos, period, lateral, target, width, length = random_queues(n, keys)
    blocking = RNG.random(n) < 0.8
    query = np.flatnonzero(RNG.random(n) < 0.7)  # some not blocking themselves
    got = queues.leaders(queues.SortedQueues(key, pos, blocking), key, pos, period, lateral, target, width, length,
                         query, mode, margin, 6)
    want = numpy_leaders(blocking, key, pos, period, lateral, target, width, length, query, mode, margin, 6)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    assert np.isfinite(got[1]).mean() > 0.3  # the search found cars ahead for many


def test_nobody_blocking_gives_no_leaders():
    runtime.ensure_init()
    key, pos, period, lateral, target, width, length = random_queues(20, 2)
    none = np.zeros(20, bool)
    ahead, gap = queues.leaders(queues.SortedQueues(key, pos, none), key, pos, period, lateral, target, width, length,
                                np.arange(20), queues.OVERLAP, 0.3, 6)
    assert np.isinf(gap).all()
