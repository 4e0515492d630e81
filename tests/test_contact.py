"""Car-to-car contact (physics/contact.py, kernels/contact.py): the law against the NumPy reference,
the broad phase against brute force, whole-car collisions against results derived here, and
bit-identical runs."""

import numpy as np
import pytest

import bitshox_ti as bs
from bitshox_ti import reference
from bitshox_ti.physics import layout as L
from bitshox_ti.physics.contact import CAR_CONTACT_OMEGA, CAR_CONTACT_ZETA

FLAT = bs.Terrain.flat((300.0, 60.0), cell=1.0)
PILE_PRESETS = ("family", "rally", "sports", "rally_sim", "family_sim")


def pile_args(n: int, seed: int, size: float = 14.0, dx: float = 0.0) -> tuple:
    """A pile-up: n cars of mixed presets dropped at random into a size × size square of flat ground
    (offset dx along x), boxes overlapping at all angles (pitched, rolled, in the air), moving and
    spinning at random. Returns (specs, place's arguments, velocities, angular velocities)."""
    rng = np.random.default_rng(seed)
    specs = [bs.CarSpec.preset(PILE_PRESETS[k]) for k in rng.integers(0, len(PILE_PRESETS), n)]
    pose = dict(x=150 + dx + rng.uniform(0, size, n), y=30 + rng.uniform(-size / 2, size / 2, n),
                yaw=rng.uniform(-np.pi, np.pi, n), height=rng.uniform(0.5, 2.5, n), pitch=rng.uniform(-0.6, 0.6, n),
                roll=rng.uniform(-1.0, 1.0, n))
    return specs, pose, rng.normal(0, 4, (n, 3)), rng.normal(0, 1, (n, 3))


def pile(n: int, seed: int, size: float = 14.0, lanes: int = 8, dx: float = 0.0, piles: tuple = ()) -> bs.Fleet:
    """The fleet of pile_args(n, seed, size, dx), and of the further piles' pile_args if given."""
    parts = [pile_args(n, seed, size, dx), *piles]
    fleet = bs.Fleet(FLAT, [s for part in parts for s in part[0]])
    fleet.lanes = lanes
    fleet.place(**{k: np.concatenate([part[1][k] for part in parts]) for k in parts[0][1]})
    fleet.body[:, L.VEL:L.VEL + 3] = np.concatenate([part[2] for part in parts])
    fleet.body[:, L.OMEGA:L.OMEGA + 3] = np.concatenate([part[3] for part in parts])
    return fleet


def contact_stage(fleet: bs.Fleet) -> bs.Fleet:
    """The broad phase and the pair forces for the fleet's present state (no step)."""
    c = fleet.contacts
    c.broad_phase(fleet.car_p, fleet.body, fleet.flags, fleet.terrain.origin, fleet.dt)
    c.pairs(fleet.car_p, fleet.body, fleet.flags, fleet.dt, 0)
    return fleet


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_kernel_law_matches_the_numpy_reference_on_random_pileups(seed):
    fleet = pile(40, seed)
    fleet.park([3, 7])  # parked cars are immovable obstacles
    fleet.flags[11] |= L.DIVERGED  # a diverged car is out of contact
    contact_stage(fleet)
    force, torque, count = reference.car_contact(fleet.car_p, fleet.body, fleet.flags, fleet.dt)
    c = fleet.contact
    assert (count > 0).sum() > 20  # a real pile-up
    np.testing.assert_array_equal(c[:, L.C_COUNT], count)
    scale = np.abs(force).max()
    np.testing.assert_allclose(c[:, L.C_FORCE:L.C_FORCE + 3], force, rtol=2e-3, atol=2e-4 * scale)
    np.testing.assert_allclose(c[:, L.C_TORQUE:L.C_TORQUE + 3], torque, rtol=2e-3, atol=2e-4 * np.abs(torque).max())
    assert c[11, L.C_COUNT] == 0 and not c[11, :3].any()


def test_the_contact_is_exactly_equal_and_opposite():
    fleet = contact_stage(pile(40, 5))
    f = fleet.contact[:, L.C_FORCE:L.C_FORCE + 3].astype(np.float64)
    assert (fleet.contact[:, L.C_COUNT] > 0).sum() > 20
    # Pairs: every pair's two forces cancel bit for bit, so the pile's total is zero up to the
    # rounding of summing each car's pairs (float32) — far below any single pair's force.
    assert np.abs(f.sum(0)).max() < 1e-5 * np.abs(f).sum()
    two = bs.Fleet(FLAT, bs.CarSpec.preset("family"), count=2)
    two.place([150.0, 153.0], [30.0, 30.5], [0.2, 2.0], speed=[5.0, -3.0])
    contact_stage(two)
    c = two.contact
    assert c[0, L.C_COUNT] == c[1, L.C_COUNT] == 1
    np.testing.assert_array_equal(c[0, L.C_FORCE:L.C_FORCE + 3], -c[1, L.C_FORCE:L.C_FORCE + 3])


def swept_boxes(fleet: bs.Fleet, horizon: float):
    """Every car's box swept over ``horizon`` [s] (kernels/broad_phase.swept_box, in NumPy): (lower
    corner, upper corner, mobility, slack, box centre, rotation, half extents, velocity)."""
    from bitshox_ti.kernels.broad_phase import A_MAX, HOLD, SKIN

    r = reference.quat_to_matrix(fleet.body[:, L.QUAT:L.QUAT + 4].astype(np.float64))
    pos = fleet.body[:, :3].astype(np.float64)
    centre = fleet.car_p[:, L.BOX_CENTER:L.BOX_CENTER + 3].astype(np.float64)
    half = fleet.car_p[:, L.BOX_HALF:L.BOX_HALF + 3].astype(np.float64)
    box = pos + np.einsum("nij,nj->ni", r, centre)
    extent = np.einsum("nij,nj->ni", np.abs(r), half)
    mobile = np.where(fleet.flags & (L.DIVERGED | L.ASIDE), -1, np.where(fleet.flags & L.FROZEN, 0, 1))
    v = fleet.body[:, L.VEL:L.VEL + 3] * (mobile > 0)[:, None]
    spin = np.linalg.norm(fleet.body[:, L.OMEGA:L.OMEGA + 3], axis=1)
    reach = np.linalg.norm(centre, axis=1) + np.linalg.norm(half, axis=1)
    slack = SKIN + (mobile > 0) * (reach * spin * horizon + 0.5 * A_MAX * horizon ** 2)
    end = box + horizon * v
    lo = np.minimum(box, end) - extent - (slack + HOLD)[:, None]
    hi = np.maximum(box, end) + extent + (slack + HOLD)[:, None]
    return lo, hi, mobile, slack, box, r, half, v


def test_the_broad_phase_finds_exactly_the_cars_that_may_meet_in_index_order():
    """Candidates (brute force over all pairs here): swept boxes (axis-aligned) overlapping, and the
    separating axis test on the two boxes grown by half of |v_i − v_j|·horizon plus both slacks."""
    fleet = pile(300, 3, size=60.0)
    horizon = 10 * fleet.dt
    c = fleet.contacts
    c.broad_phase(fleet.car_p, fleet.body, fleet.flags, fleet.terrain.origin, fleet.dt, 10)
    lo, hi, mobile, slack, box, r, half, v = swept_boxes(fleet, horizon)
    listed = c.grid.listed_n > 0  # the cars the kernel stores launch boxes for
    b = c.bounds[listed]
    np.testing.assert_allclose(b[:, L.B_MIN:L.B_MIN + 3], lo[listed], atol=1e-4)
    np.testing.assert_allclose(b[:, L.B_MAX:L.B_MAX + 3], hi[listed], atol=1e-4)
    np.testing.assert_array_equal(b[:, L.B_MOBILE], mobile[listed])
    n = fleet.n_cars
    i, j = np.nonzero(np.triu(np.ones((n, n), bool), 1))
    ok = (lo[i] <= hi[j]).all(-1) & (lo[j] <= hi[i]).all(-1) & (mobile[i] >= 0) & (mobile[j] >= 0)
    i, j = i[ok], j[ok]
    grow = 0.5 * (np.linalg.norm(v[i] - v[j], axis=1) * horizon + slack[i] + slack[j])
    meet, _ = reference.separating_axis({"box": box[i], "r": r[i], "half": half[i] + grow[:, None]},
                                        {"box": box[j], "r": r[j], "half": half[j] + grow[:, None]})
    pairs = np.zeros((n, n), bool)
    pairs[i[meet], j[meet]] = pairs[j[meet], i[meet]] = True
    assert 50 < meet.sum() < len(meet)  # the box test drops some of the swept boxes' pairs
    for k in range(n):
        expected = np.flatnonzero(pairs[k])
        np.testing.assert_array_equal(c.cand[k, :c.cand_n[k]], expected)
        assert c.contact[k, L.C_NEAR] == (len(expected) > 0)
    # A swept box holds the box now and where its velocity takes it.
    pos = fleet.body[:, :3]
    assert (lo <= pos).all() and (pos <= hi).all()
    assert (lo <= pos + horizon * v).all() and (pos + horizon * v <= hi).all()


def test_a_window_of_launches_finds_what_a_fresh_grid_finds():
    """The grid serves a window of launches: each launch's candidates are those a grid built for
    that launch finds (kernels/broad_phase.py), and a car moved past the fleet's methods (out of
    its window box) makes the next launch build a new grid."""
    from bitshox_ti.kernels.broad_phase import BroadPhase

    fleet = pile(120, 4, size=40.0)
    grid = fleet.contacts.grid
    fresh = BroadPhase(fleet.n_cars)
    builds = []
    for _ in range(6):
        fleet.step(2)
        builds.append(grid.builds)
        contact, touch = fleet.contacts.contact.copy(), fleet.contacts.touch.copy()  # the partners as the launch finds them
        fleet.contacts.broad_phase(fleet.car_p, fleet.body, fleet.flags, fleet.terrain.origin, fleet.dt, 2, fleet.steps)
        fresh.find(fleet.car_p, fleet.body, fleet.flags, contact, touch, fleet.terrain.origin, fleet.dt, 2, fleet.steps)
        fresh.forget()
        np.testing.assert_array_equal(grid.cand_n, fresh.cand_n)
        for k in range(fleet.n_cars):
            np.testing.assert_array_equal(grid.cand[k, :grid.cand_n[k]], fresh.cand[k, :fresh.cand_n[k]])
    assert builds[-1] < len(builds)  # launches shared grids
    assert grid.cand_n.any()
    # Car 0 put beside the last car, far from where it was: a new grid, and the two are candidates.
    before = grid.builds
    fleet.body[0, :3] = fleet.body[-1, :3] + [0.0, 2.0, 0.0]
    fleet.body[0, L.VEL:L.VEL + 3] = fleet.body[-1, L.VEL:L.VEL + 3]
    fleet.contacts.broad_phase(fleet.car_p, fleet.body, fleet.flags, fleet.terrain.origin, fleet.dt, 2, fleet.steps)
    assert grid.builds == before + 1
    assert fleet.n_cars - 1 in grid.cand[0, :grid.cand_n[0]]
    # A car with no window list (checked by bounding_sweep, from its window row) turned a quarter
    # turn where it stands: its box leaves its window box, so the next launch builds a new grid.
    fleet.contacts.broad_phase(fleet.car_p, fleet.body, fleet.flags, fleet.terrain.origin, fleet.dt, 2, fleet.steps)
    alone = int(np.flatnonzero(grid.listed_n == 0)[0])
    before = grid.builds
    q = fleet.body[alone, L.QUAT:L.QUAT + 4].astype(np.float64)
    turn = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # (x, y, z, w) about z
    x, y, z, w = q
    tx, ty, tz, tw = turn
    fleet.body[alone, L.QUAT:L.QUAT + 4] = [tw * x + tx * w + ty * z - tz * y, tw * y - tx * z + ty * w + tz * x,
                                           tw * z + tx * y - ty * x + tz * w, tw * w - tx * x - ty * y - tz * z]
    fleet.contacts.broad_phase(fleet.car_p, fleet.body, fleet.flags, fleet.terrain.origin, fleet.dt, 2, fleet.steps)
    assert grid.builds == before + 1


def mean_pair_mass(spec: bs.CarSpec, fleet: bs.Fleet) -> float:
    """m̄: the law's effective mass averaged over the points of a face-on contact of two such cars,
    each point 1/m = 2·(1/m_car + Σ (arm × n)_k² / I_k) (both cars alike), n along x; the 9 points of
    each front face touch (TOLERANCE makes the coplanar edges count)."""
    p = fleet.car_p[0].astype(np.float64)
    half, centre = p[L.BOX_HALF:L.BOX_HALF + 3], p[L.BOX_CENTER:L.BOX_CENTER + 3]
    arms = np.array([centre + np.array([1, sy, sz]) * half for sy in (-1, 0, 1) for sz in (-1, 0, 1)])
    inv = 1 / p[L.MASS] + (np.cross(arms, [1.0, 0.0, 0.0]) ** 2 / p[L.INERTIA:L.INERTIA + 3]).sum(1)
    return float(np.mean(1 / (2 * inv)))


def predicted_rebound(m_bar: float, mu: float, depth: float, u: float, dt: float) -> tuple[float, float]:
    """The law's 1-D discrete dynamics for a face-on contact: the relative motion μ·u̇ = −m̄·G(d, u)
    stepped as the kernel steps it (force from the state at the step's start, then semi-implicit
    Euler), from the first step in contact until the force lets go. Returns (separation speed,
    the deepest overlap)."""
    w, z = CAR_CONTACT_OMEGA, CAR_CONTACT_ZETA
    deepest = depth
    while depth > 0:
        g = (w * w * depth + (2 * z * w + dt * w * w) * u) / (1 + 2 * z * w * dt + w * w * dt * dt)
        if g <= 0:
            break
        u -= dt * m_bar * g / mu
        depth += dt * u
        deepest = max(deepest, depth)
    return -u, deepest


def box_front_gap(fleet: bs.Fleet) -> float:
    """[m] how far car 0's front face (box) is behind car 1's nearest face, along x (< 0: overlap)."""
    r = reference.quat_to_matrix(fleet.body[:, L.QUAT:L.QUAT + 4].astype(np.float64))
    centre = fleet.body[:, :3] + np.einsum("nij,nj->ni", r, fleet.car_p[:, L.BOX_CENTER:L.BOX_CENTER + 3])
    half = fleet.car_p[:, L.BOX_HALF]
    return float((centre[1, 0] - half[1]) - (centre[0, 0] + half[0]))


@pytest.mark.parametrize("v0, v1, yaw1", [(14.0, -6.0, np.pi), (20.0, 0.0, 0.0)], ids=["head-on", "rear-end"])
def test_a_face_on_crash_conserves_momentum_and_rebounds_as_derived(v0, v1, yaw1):
    """Two equal cars on flat ground, rolling free, meet face on at 20 m/s closing speed.

    Momentum: the pair forces are exactly opposite, so over the contact the x-momentum may change
    only by the tires' and the ground's forces, small over the ~20 ms the contact lasts.
    Rebound: while in contact the two front faces stay parallel, every touching point has the same
    depth d and approach speed u, so the relative motion is 1-D with the law's mean effective mass;
    ``predicted_rebound`` steps it as the kernel does and gives the separation speed (the effective
    restitution e = separation / closing speed that the damping ζ and the step leave) and the
    deepest overlap, from the overlap and closing speed of the first step in contact.
    """
    spec = bs.CarSpec.preset("family")
    fleet = bs.Fleet(FLAT, spec, count=2)
    half = float(fleet.car_p[0, L.BOX_HALF])
    fleet.place([100.0, 100.0 + 2 * half + 0.63], [30.0, 30.0], [0.0, yaw1], speed=[v0, abs(v1)])
    m = fleet.car_p[:, L.MASS].astype(np.float64)
    entry = None
    deepest = 0.0
    for _ in range(80):
        gap = box_front_gap(fleet)
        momentum = float((m * fleet.body[:, L.VEL]).sum())
        closing = float(fleet.body[0, L.VEL] - fleet.body[1, L.VEL])
        fleet.step(1)
        in_contact = fleet.contact[0, L.C_COUNT] > 0
        if entry is None and in_contact:
            entry, before = (-gap, closing), momentum  # the force first acts from this state
        if entry is not None:
            deepest = max(deepest, -gap)
            if not in_contact:
                break
    assert entry is not None and not in_contact
    after = float((m * fleet.body[:, L.VEL]).sum())
    assert abs(after - before) < 0.01 * m[0] * entry[1]
    separation = float(fleet.body[1, L.VEL] - fleet.body[0, L.VEL])
    expected, expected_deepest = predicted_rebound(mean_pair_mass(spec, fleet), m[0] / 2, *entry, fleet.dt)
    assert separation / entry[1] == pytest.approx(expected / entry[1], abs=0.03)  # e to ±0.03
    assert deepest == pytest.approx(expected_deepest, abs=0.01)
    assert deepest <= 20.0 * fleet.dt  # ≤ 10 cm at 20 m/s and 200 Hz


def push(brake_other: float, seconds: float, coast: bool = False) -> tuple[bs.Fleet, np.ndarray]:
    """Car 0 drives at full throttle (4.8 kN at its front wheels) into car 1 standing 0.5 m ahead,
    its brakes at ``brake_other`` (full: 15 kN of hold on four wheels); ``coast``: car 0 rolls in at
    3 m/s instead and brakes as soon as it touches, as a driver would. Returns the fleet and both
    cars' x positions every 0.5 s."""
    fleet = bs.Fleet(FLAT, bs.CarSpec.preset("family"), count=2)
    half = float(fleet.car_p[0, L.BOX_HALF])
    fleet.place([100.0, 100.0 + 2 * half + 0.5], [30.0, 30.0], 0.0, speed=[3.0 if coast else 0.0, 0.0])
    fleet.set_controls(throttle=[0.0 if coast else 1.0, 0.0], brake=[0.0, brake_other])
    xs = []
    for _ in range(int(seconds / 0.05)):
        fleet.step(10)
        if coast and len(fleet.contact_events[0]):
            fleet.set_controls(brake=[1.0, brake_other])
        xs.append(fleet.body[:, L.POS].astype(np.float64).copy())
    return fleet, np.array(xs[9::10])


def test_a_car_driven_into_a_standing_car_pushes_it_unless_its_brakes_hold():
    free, xs = push(0.0, 4.0)
    assert xs[-1, 1] - xs[0, 1] > 3.0  # pushed ahead, the two together
    assert free.contact[0, L.C_COUNT] == 1 and abs(free.body[1, L.VEL] - free.body[0, L.VEL]) < 0.2
    held, xs = push(1.0, 36.0)
    assert held.contact[0, L.C_COUNT] == 1  # still pushing
    assert abs(held.body[0, L.VEL]) < 0.01 and abs(held.body[1, L.VEL]) < 0.01  # the pusher stopped
    # Pushed on at 4.8 kN, the braked car yields by under 5 mm in 30 s (measured: 4.2 mm, at ~0.14
    # mm/s: the classic brake law holds each wheel against the car's translation, not its pitch,
    # which a push at the bumper's height excites; docs/physics.md).
    assert np.abs(xs[-60:] - xs[-60]).max() < 5e-3
    coasted, xs = push(1.0, 36.0, coast=True)
    assert np.abs(coasted.body[:, L.VEL]).max() < 0.01
    assert np.abs(xs[-60:] - xs[-60]).max() < 1e-3  # nothing creeps


def test_two_cars_at_rest_side_by_side_touching_neither_drift_nor_jitter():
    fleet = bs.Fleet(FLAT, bs.CarSpec.preset("family"), count=2)
    width = 2 * float(fleet.car_p[0, L.BOX_HALF + 1])
    fleet.place(150.0, [30.0, 30.0 + width - 0.001], 0.0)  # boxes overlapping by 1 mm
    fleet.set_controls(brake=1.0)
    fleet.step(200)  # settle for 1 s
    start = fleet.body[:, :3].astype(np.float64).copy()
    touched = 0
    lo, hi = start.copy(), start.copy()
    for _ in range(600):  # 60 s
        fleet.step(20)
        p = fleet.body[:, :3].astype(np.float64)
        lo, hi = np.minimum(lo, p), np.maximum(hi, p)
        touched += int(fleet.contact[0, L.C_COUNT] > 0)
    assert np.abs(hi - lo).max() < 1e-3  # no drift, no jitter above 1 mm
    assert not fleet.state().diverged.any()


def rock_pileup(n: int = 200, lanes: int = 8) -> bs.Fleet:
    """n cars dropped close together onto rock_garden, driving at random: a dense pile-up."""
    stage = bs.Stage.load("rock_garden")
    rng = np.random.default_rng(11)
    specs = [bs.CarSpec.preset(PILE_PRESETS[k]) for k in rng.integers(0, len(PILE_PRESETS), n)]
    fleet = bs.Fleet(stage.terrain, specs)
    fleet.lanes = lanes
    x, y, _ = stage.spawn(1)
    fleet.place(x[0] + rng.uniform(-12, 12, n), y[0] + rng.uniform(-12, 12, n), rng.uniform(-np.pi, np.pi, n),
                height=rng.uniform(1.0, 3.0, n))
    fleet.set_controls(throttle=rng.uniform(0, 1, n), steer=rng.uniform(-1, 1, n))
    return fleet


def fingerprint(fleet: bs.Fleet) -> bytes:
    return b"".join(a.tobytes() for a in (fleet.body, fleet.wheel_o, fleet.wheel_s, fleet.flags, fleet.contact,
                                          fleet.contacts.touch, fleet.sim_s, fleet.simw_o))


def test_a_pileup_is_bit_identical_for_every_lane_width_and_loop(monkeypatch):
    from bitshox_ti import fleet as fleet_module

    runs = {}
    for lanes, serial in ((8, False), (4, False), (1, False), (8, True)):
        monkeypatch.setattr(fleet_module, "CLASSIC_SERIAL_BELOW", 10**6 if serial else 0)
        monkeypatch.setattr(fleet_module, "SIM_SERIAL_BELOW", 10**6 if serial else 0)
        fleet = rock_pileup(lanes=lanes)
        touching = 0
        for _ in range(15):
            fleet.step(10)
            touching = max(touching, int((fleet.contact[:, L.C_COUNT] > 0).sum()))
        runs[(lanes, serial)] = fingerprint(fleet)
    assert touching > 100  # dense contact
    assert len(set(runs.values())) == 1


def test_a_pileup_resumed_from_a_checkpoint_is_bit_identical(tmp_path):
    whole = rock_pileup(120)
    for _ in range(6):
        whole.step(10)
    whole.save(tmp_path / "pile.npz")
    for _ in range(6):
        whole.step(10)
    resumed = bs.Fleet.load(tmp_path / "pile.npz")
    for _ in range(6):
        resumed.step(10)
    assert resumed.collisions
    assert fingerprint(resumed) == fingerprint(whole)


def test_fields_that_never_touch_step_the_same_together_or_apart():
    """Two pile-ups 120 m apart: stepped in one fleet or each alone, every car's state is the same
    bits (contact sums run over each car's candidates in index order, whatever else is in the fleet)."""
    a, b = pile(25, 21), pile(25, 22, dx=-120.0)
    both = pile(25, 21, piles=(pile_args(25, 22, dx=-120.0),))
    touched = {}
    for f in (a, b, both):
        touched[id(f)] = 0
        for _ in range(8):
            f.step(10)
            touched[id(f)] += int((f.contact[:, L.C_COUNT] > 0).sum())
    assert touched[id(a)] > 0 and touched[id(b)] > 0
    for name in ("body", "wheel_o", "flags"):
        np.testing.assert_array_equal(getattr(both, name), np.concatenate([getattr(a, name), getattr(b, name)]))


def test_collisions_can_be_switched_off_between_steps_and_refuse_non_booleans():
    fleet = contact_stage(pile(20, 4))
    assert fleet.collisions and (fleet.contact[:, L.C_COUNT] > 0).any()
    fleet.collisions = False
    assert not fleet.contact.any()
    fleet.step(5)
    assert not fleet.contact.any() and not fleet.state().car_contacts.any()
    with pytest.raises(ValueError, match=r"collisions='yes': must be True or False"):
        fleet.collisions = "yes"
    with pytest.raises(ValueError, match=r"collisions=1: must be True or False"):
        bs.Fleet(FLAT, bs.CarSpec.preset("family"), collisions=1)


def test_a_contact_begun_is_reported_once_with_its_closing_speed():
    fleet = bs.Fleet(FLAT, bs.CarSpec.preset("family"), count=3)
    half = float(fleet.car_p[0, L.BOX_HALF])
    fleet.place([100.0, 100.0 + 2 * half + 0.5, 200.0], 30.0, 0.0, speed=[8.0, 0.0, 0.0])
    events = []
    for _ in range(40):
        fleet.step(10)
        events += list(zip(*fleet.contact_events))
    assert len(events) == 1
    car, other, step, speed = events[0]
    assert (car, other) == (0, 1) and speed == pytest.approx(8.0, abs=0.2)
    assert 0 < step * fleet.dt < 0.2
    state = fleet.state()
    assert state.car_contacts.dtype == np.int32 and state.car_contact_force.shape == (3, 3)


def test_a_pileup_is_bit_identical_on_one_and_two_threads():
    import subprocess
    import sys

    code = ("import sys, hashlib\n"
            "sys.path.insert(0, 'tests')\n"
            "import bitshox_ti as bs\n"
            "bs.init(threads=int(sys.argv[1]))\n"
            "from test_contact import rock_pileup, fingerprint\n"
            "f = rock_pileup(200)\n"
            "for _ in range(10): f.step(10)\n"
            "print(hashlib.sha256(fingerprint(f)).hexdigest())\n")
    out = [subprocess.run([sys.executable, "-c", code, str(k)], capture_output=True, text=True, timeout=600)
           for k in (1, 2)]
    for r in out:
        assert r.returncode == 0, r.stderr
    assert out[0].stdout == out[1].stdout and len(out[0].stdout) > 60


def test_a_start_layout_too_tight_for_the_cars_is_refused_in_one_line_before_anything_runs():
    import dataclasses

    from bitshox_ti.runs.start import StartField

    stage = bs.Stage.load("gravel_forest")
    tight = dataclasses.replace(stage, spawn_spacing=4.0)
    spec = bs.CarSpec.preset("family")
    with pytest.raises(ValueError, match=r"^stage gravel_forest: \[spawn\] spacing=4 m leaves 3\.50 m between cars "
                                         r"in a lane, less than car 'family' is long") as e:
        StartField.place(bs.Fleet(tight.terrain, spec, count=4), tight, seed=0)
    assert "\n" not in str(e.value)
    narrow = dataclasses.replace(stage, spawn_lanes=4, spawn_spacing=9.0)
    with pytest.raises(ValueError, match=r"lanes=4 are 1\.55 m wide, narrower than car 'family'"):
        narrow.check_room([spec])
    stage.check_room([spec])  # the bundled layout has room
    fleet = bs.Fleet(tight.terrain, spec, count=4, collisions=False)
    StartField.place(fleet, tight, seed=0)  # without contact, overlapping slots are allowed
    fleet.place(100.0, 100.0, 0.0, cars=[0, 1])  # and place itself allows overlap: the cars push apart


def two_cars(x, y, yaw, speed=0.0, **place) -> bs.Fleet:
    fleet = bs.Fleet(FLAT, bs.CarSpec.preset("family"), count=2)
    fleet.place(x, y, yaw, speed=speed, **place)
    return fleet


def test_a_t_bone_shoves_the_struck_car_along_with_equal_and_opposite_forces():
    """Car 0 at 10 m/s into the middle of car 1's left side: at every step of the hit the two cars'
    contact forces are exact negatives, and car 1 is shoved along +x (its own −y), its tires
    resisting the sideways slide."""
    half = bs.CarSpec.preset("family").body_length / 2
    fleet = two_cars([100.0 - half - 1.5, 100.0], [30.0, 30.0], [0.0, np.pi / 2], speed=[10.0, 0.0])
    steps_in_contact = 0
    for _ in range(60):
        fleet.step(1)
        f = fleet.contact[:, L.C_FORCE:L.C_FORCE + 3]
        np.testing.assert_array_equal(f[0], -f[1])
        steps_in_contact += int(fleet.contact[0, L.C_COUNT])
    assert steps_in_contact > 2 and fleet.body[1, L.VEL] > 1.0


def test_a_side_swipe_pushes_the_cars_apart_sideways():
    """Two cars side by side at 15 m/s, car 0 steering into car 1: they touch along their long
    sides and part again, car 1 pushed to its right, neither rolled nor diverged."""
    width = bs.CarSpec.preset("family").body_width
    fleet = two_cars(100.0, [30.0, 30.0 - width - 0.3], 0.0, speed=15.0)
    fleet.set_controls(steer=[-0.3, 0.0])
    touched = False
    for _ in range(40):
        fleet.step(5)
        touched |= bool(fleet.contact[1, L.C_COUNT])
    st = fleet.state()
    assert touched and st.velocity[1, 1] < -0.3  # car 1 pushed to its right (−y)
    assert not st.rolled.any() and not st.diverged.any()


def test_a_car_on_its_roof_against_another_and_a_stack_come_to_rest():
    """A car upside down on the ground, its side pressed 1 cm into another's, and a car dropped onto
    another's roof: after 6 s of settling no car moves by 1 mm over the next 10 s (no jitter, no
    creep); the stacked car still rests on the lower one."""
    spec = bs.CarSpec.preset("family")
    roof = bs.Fleet(FLAT, spec, count=2)
    roof.place(100.0, 30.0, 0.0, cars=[0])
    roof.place(100.0, 30.0 + spec.body_width - 0.01, 0.0, height=spec.body_height - spec.com_height + 0.02,
               roll=np.pi, cars=[1])
    stack = two_cars([150.0, 150.0], [30.0, 30.0], 0.0, height=[0.6, 2.3])
    for fleet in (roof, stack):
        fleet.set_controls(brake=1.0)
        touched = 0
        for _ in range(60):
            fleet.step(20)
            touched += len(fleet.contact_events[0]) + int(fleet.contact[0, L.C_COUNT])
        start = fleet.body[:, :3].astype(np.float64).copy()
        lo, hi = start.copy(), start.copy()
        for _ in range(100):
            fleet.step(20)
            p = fleet.body[:, :3].astype(np.float64)
            lo, hi = np.minimum(lo, p), np.maximum(hi, p)
        assert touched > 0
        assert np.abs(hi - lo).max() < 1e-3
        assert not fleet.state().diverged.any()
    assert roof.state().rolled[1] and stack.contact[1, L.C_COUNT] == 1 and stack.body[1, L.POS + 2] > 1.5



def jostle(n: int = 60, seed: int = 5) -> bs.Fleet:
    """n cars of mixed presets in four rows on flat ground, 6 m apart nose to tail, driven at random
    throttle and steering: they nudge, rub and part again (no car flung beyond the broad phase's
    A_MAX, so a car steps the same bits however the launches are cut)."""
    rng = np.random.default_rng(seed)
    fleet = bs.Fleet(FLAT, [bs.CarSpec.preset(PILE_PRESETS[k]) for k in rng.integers(0, len(PILE_PRESETS), n)])
    k = np.arange(n)
    fleet.place(20.0 + 6.0 * (k // 4), 24.0 + 4.0 * (k % 4), rng.uniform(-0.4, 0.4, n))
    fleet.set_controls(throttle=rng.uniform(0.1, 0.6, n), steer=rng.uniform(-0.6, 0.6, n))
    return fleet


def test_the_contacts_begun_do_not_depend_on_how_the_steps_are_cut_into_launches():
    """A contact lasts while the pair's boxes stay within HOLD (kernels/contact.py), judged at every
    step: launches of 20 steps, of 1 and of 7 + 6 + 7 report the same contacts at the same steps
    (when a contact lasted while the pair stayed candidates, the shorter launches counted 71 and 57
    where the long ones counted 52), and the cars step the same bits."""
    runs = []
    for cuts in ((20,), (1,) * 20, (7, 6, 7)):
        fleet = jostle()
        events = []
        for _ in range(40):
            for n in cuts:
                fleet.step(n)
                events += [(int(c), int(o), int(s), float(v)) for c, o, s, v in zip(*fleet.contact_events)]
        runs.append((sorted(events), fleet.body.tobytes()))
    assert len(runs[0][0]) > 30
    assert runs[1] == runs[0] and runs[2] == runs[0]
