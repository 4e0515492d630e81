"""Launching the step kernels (bitshox_ti.kernels.launch): the direct launch and its kept launch
context give, to the bit, what Taichi's own kernel call gives."""

import numpy as np
from fleets import mixed_fleet


def _plain_step(fleet, n):
    """n steps of a classic fleet through Taichi's own kernel call (no launch.launch), compiled with
    the classic kernel's options as launch.launch compiles it."""
    from bitshox_ti.kernels import launch

    with launch._compile_config(launch.LANE_COMPILE):
        fleet._classic_kernel()(*fleet._classic_args(n))


def test_direct_launch_matches_the_plain_kernel_call():
    # Fleet.step launches the compiled kernel directly after the first call (launch.launch); the
    # result must be the plain Taichi call's, to the bit.
    from bitshox_ti.kernels import launch

    a, b = mixed_fleet("rock_garden", 64, seed=9), mixed_fleet("rock_garden", 64, seed=9)
    a.step(3)
    assert launch._compiled.get(a._classic_kernel()) is not None  # the direct path is in use
    for _ in range(3):
        _plain_step(b, 1)
    for name in ("body", "wheel_s", "wheel_o", "flags"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_kept_launch_context_follows_the_buffers():
    # launch.launch keeps the launch context of the buffers last passed (launch._Prepared); fleets
    # stepped in turn must each get their own results, to the bit, as when stepped alone.
    from bitshox_ti.kernels import launch

    alone = mixed_fleet("rock_garden", 48, seed=11)
    for _ in range(4):
        alone.step(2)
    a, b = mixed_fleet("rock_garden", 48, seed=11), mixed_fleet("rock_garden", 80, seed=12)
    a.step(2)
    kernel = a._classic_kernel()
    kept = launch._prepared[kernel]
    a.step(2)
    assert launch._prepared[kernel] is kept  # same buffers: the context is reused
    b.step(2)  # other buffers: a new context, then back to a's
    a.step(2)
    b.step(2)
    a.step(2)
    for name in ("body", "wheel_s", "wheel_o", "flags"):
        np.testing.assert_array_equal(getattr(a, name), getattr(alone, name))
    del b
    c = mixed_fleet("rock_garden", 80, seed=12)  # may reuse b's memory: matched by object, not address
    c.step(2)
    c.step(2)
    d = mixed_fleet("rock_garden", 80, seed=12)
    d.step(2)
    _plain_step(d, 2)
    for name in ("body", "wheel_s", "wheel_o", "flags"):
        np.testing.assert_array_equal(getattr(c, name), getattr(d, name))
