"""Lane groups (bitshox_ti.physics.lanes): a group's loads, masked stores and vector arithmetic give
each lane exactly what the scalar path (W = 1) gives that car, and match NumPy."""

import numpy as np
import pytest
import taichi as ti

from bitshox_ti.kernels.launch import F2, LANE_COMPILE
from bitshox_ti.kernels.launch import _compile_config as compile_config
from bitshox_ti.physics.lanes import (
    LANE_CHOICES,
    any_lane,
    cross,
    dot,
    lane_ids,
    lane_max,
    load,
    norm,
    row,
    store,
    vec3,
    zeros,
)


@ti.kernel
def _lane_ops(src: F2, dst: F2, W: ti.template()):
    n = src.shape[0]
    for i in range((n + W - 1) // W * W):
        if i % W == 0:
            c, valid = lane_ids(i, n, W)
            a = vec3(load(src, c, 0), load(src, c, 1), load(src, c, 2))
            b = vec3(load(src, c, 3), load(src, c, 4), load(src, c, 5))
            d = dot(a, b)
            store(dst, c, valid, 0, d)
            store(dst, c, valid, 1, row(cross(a, b), 0))
            store(dst, c, valid, 2, norm(a))
            store(dst, c, valid, 3, zeros(d) + lane_max(load(src, c, 6)))
            store(dst, c, valid, 4, zeros(d) + ti.cast(any_lane(load(src, c, 7) > 0.5), ti.f32))
            # The lane's place in its group: what a broken mask would let a lane past the end write
            # over the fleet's last car.
            store(dst, c, valid, 5, ti.Vector([float(k) for k in ti.static(range(W))]))


def _run(src: np.ndarray, lanes: int) -> np.ndarray:
    dst = np.full((len(src), 6), -1.0, np.float32)
    with compile_config(LANE_COMPILE):
        _lane_ops(src, dst, lanes)
    return dst


@pytest.fixture(scope="module")
def src():
    a = np.random.default_rng(5).normal(size=(13, 8)).astype(np.float32)  # 13: not a multiple of 4 or 8
    a[:, 7] = (np.arange(13) == 9)  # only car 9 sets the flag
    return a


@pytest.mark.parametrize("lanes", [w for w in LANE_CHOICES if w > 1])
def test_lane_groups_give_the_scalar_paths_bits(src, lanes):
    one, group = _run(src, 1), _run(src, lanes)
    np.testing.assert_array_equal(group[:, :3], one[:, :3])


def test_lane_arithmetic_matches_numpy(src):
    got = _run(src, 8)
    a, b = src[:, :3].astype(np.float64), src[:, 3:6].astype(np.float64)
    np.testing.assert_allclose(got[:, 0], np.einsum("ij,ij->i", a, b), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(got[:, 1], np.cross(a, b)[:, 0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(got[:, 2], np.linalg.norm(a, axis=1), rtol=1e-6)


@pytest.mark.parametrize("lanes", [w for w in LANE_CHOICES if w > 1])
def test_group_reductions_and_masked_stores(src, lanes):
    got = _run(src, lanes)
    groups = np.arange(len(src)) // lanes
    for g in np.unique(groups):
        cars = groups == g
        # The lanes past the fleet's end read its last car (ids clamped), so they count in a reduction.
        members = np.minimum(np.arange(g * lanes, (g + 1) * lanes), len(src) - 1)
        assert (got[cars, 3] == src[members, 6].max()).all()
        assert (got[cars, 4] == float((src[members, 7] > 0.5).any())).all()
    # Each car holds its own lane's index: the lanes past the end never stored over the last car.
    np.testing.assert_array_equal(got[:, 5], np.arange(len(src)) % lanes)
