"""Tire shape contact (issue #7 §5, raycast.tire_profile and tire_contact): against float64 brute
force on small random terrains, the single-ray case against the classic ray exactly, and a sim
car meeting a 10 cm step at 5 m/s (issue #7 §7; the spec's complaint §4.1: the single ray clips
through the edge)."""

import numpy as np
import pytest
import taichi as ti
from brute import first_hits, triangles

import bitshox_ti as bs
from bitshox_ti.kernels.launch import kernel_once, launch
from bitshox_ti.physics import raycast as rc
from bitshox_ti.physics.suspension import spring_length

F2 = ti.types.ndarray(dtype=ti.f32, ndim=2)
I2 = ti.types.ndarray(dtype=ti.i32, ndim=2)

# tire_contact's input columns: mount (3), axis (3), forward (3), side (3), rest, radius, width, sections.
MOUNT, AXIS, FORWARD, SIDE, REST, RADIUS, WIDTH, SECTIONS = 0, 3, 6, 9, 12, 13, 14, 15
N_IN = 16


@ti.kernel
def _profile(heights: F2, surfaces: I2, cell: ti.f32, ox: ti.f32, oy: ti.f32, inp: F2, out: F2):
    for i in range(inp.shape[0]):
        found, z, x, sf = rc.tire_profile(heights, surfaces, cell, ox, oy, inp[i, 0], inp[i, 1], inp[i, 2],
                                          inp[i, 3], inp[i, 4])
        out[i, 0] = ti.cast(found, ti.f32)
        out[i, 1] = z
        out[i, 2] = x
        out[i, 3] = ti.cast(sf, ti.f32)


@ti.kernel
def _contact(heights: F2, surfaces: I2, cell: ti.f32, ox: ti.f32, oy: ti.f32, inp: F2, out: F2):
    for i in range(inp.shape[0]):
        m = ti.Vector([inp[i, MOUNT], inp[i, MOUNT + 1], inp[i, MOUNT + 2]])
        a = ti.Vector([inp[i, AXIS], inp[i, AXIS + 1], inp[i, AXIS + 2]])
        f = ti.Vector([inp[i, FORWARD], inp[i, FORWARD + 1], inp[i, FORWARD + 2]])
        s = ti.Vector([inp[i, SIDE], inp[i, SIDE + 1], inp[i, SIDE + 2]])
        rest, radius = inp[i, REST], inp[i, RADIUS]
        hit, length, p, n, sf = rc.tire_contact(heights, surfaces, cell, ox, oy, m, a, f, s, rest, radius,
                                                inp[i, WIDTH], ti.cast(inp[i, SECTIONS], ti.i32))
        out[i, 0] = ti.cast(hit, ti.f32)
        out[i, 1] = length
        for j in ti.static(range(3)):
            out[i, 2 + j] = p[j]
            out[i, 5 + j] = n[j]
        out[i, 8] = ti.cast(sf, ti.f32)
        # The classic model's single ray and spring length (step.py), for comparison.
        h1, t1, p1, n1, s1 = rc.raycast(heights, surfaces, cell, ox, oy, m, a, rest + radius)
        out[i, 9] = ti.cast(h1, ti.f32)
        out[i, 10] = spring_length(h1, t1, radius, rest)
        for j in ti.static(range(3)):
            out[i, 11 + j] = p1[j]
            out[i, 14 + j] = n1[j]
        out[i, 17] = ti.cast(s1, ti.f32)


def _grid(terrain):
    return (np.ascontiguousarray(terrain.heights, np.float32), np.ascontiguousarray(terrain.surfaces, np.int32),
            terrain.cell, *terrain.origin)


def profile(terrain, inp):
    inp = np.ascontiguousarray(inp, dtype=np.float32)
    out = np.zeros((len(inp), 4), np.float32)
    _profile(*_grid(terrain), inp, out)
    return out


def _contact_kernel():
    return _contact


def contact(terrain, inp):
    """The contact kernel's outputs, compiled as the step kernels are (kernels.launch: no fast
    math, so that the classic ray in it and the shape contact's are compiled alike)."""
    inp = np.ascontiguousarray(inp, dtype=np.float32)
    out = np.zeros((len(inp), 18), np.float32)
    launch(kernel_once(_contact_kernel), *_grid(terrain), inp, out)
    return out


# --- float64 brute force ---

def brute_profile(terrain, cx, cy, dx, dy, radius, n=4001):
    """z* = max over x in [−r, r] of h(c + x·d) + √(r² − x²), points on the grid only: sampled
    densely plus every break of the triangulated profile (the footprint's crossings of grid lines
    and cell diagonals, where h's slope jumps). Between breaks h is linear and h + √(r² − x²)
    concave and smooth, so the dense samples find its interior maximum to second order.
    Returns (found, z*, x*)."""
    (nx, ny), (ox, oy), cell = terrain.shape, terrain.origin, terrain.cell
    xs = [np.linspace(-radius, radius, n)]
    gx0, gy0 = (cx - ox) / cell, (cy - oy) / cell
    for g0, slope in ((gx0, dx / cell), (gy0, dy / cell), (gx0 - gy0, (dx - dy) / cell)):
        if abs(slope) > 1e-9:
            lo, hi = sorted((g0 - radius * slope, g0 + radius * slope))
            xs.append((np.arange(np.ceil(lo), np.floor(hi) + 1) - g0) / slope)
    x = np.clip(np.concatenate(xs), -radius, radius)
    px, py = cx + x * dx, cy + x * dy
    gx, gy = (px - ox) / cell, (py - oy) / cell
    eps = 1e-9  # the grid's edge itself counts (a footprint's break on it may round just outside)
    on = (gx >= -eps) & (gx <= nx - 1 + eps) & (gy >= -eps) & (gy <= ny - 1 + eps)
    if not on.any():
        return False, 0.0, 0.0
    value = terrain.height(px[on], py[on]) + np.sqrt(np.maximum(radius * radius - x[on] ** 2, 0.0))
    k = int(np.argmax(value))
    return True, float(value[k]), float(x[on][k])


def brute_contact(terrain, row, tris):
    """tire_contact's docstring in float64: per section, the strut ray's L0 (brute-force ray) and,
    for a downward strut, the circle's L = (z* − z_o)/a_z where z* lifts the centre by more than
    LIFT_TOLERANCE (brute_profile). Returns (hit, L, margin): margin, how far the decisive
    quantities are from a threshold (a ray ending at the ground, a lift at LIFT_TOLERANCE)."""
    m, a, f, s = (row[c:c + 3] for c in (MOUNT, AXIS, FORWARD, SIDE))
    rest, radius, width, sections = row[REST], row[RADIUS], row[WIDTH], int(row[SECTIONS])
    heading = f[:2] / np.linalg.norm(f[:2])
    n = max(sections, 1)
    ys = np.linspace(-width / 2, width / 2, n) if n > 1 else np.zeros(1)
    hit, best, margin = False, rest, np.inf
    for y in ys:
        o = m + y * s
        t = float(first_hits(tris, o[None], a[None], rest + radius, eps=1e-7)[0])
        base = t - radius if np.isfinite(t) else rest
        if np.isfinite(t):
            hit, best = True, min(best, base)
            margin = min(margin, rest + radius - t)
        if sections > 0 and a[2] < -0.5:
            centre = o + a * base
            found, z, _ = brute_profile(terrain, centre[0], centre[1], heading[0], heading[1], radius)
            if found:
                margin = min(margin, abs(z - centre[2] - rc.LIFT_TOLERANCE))
                if z > centre[2] + rc.LIFT_TOLERANCE:
                    hit, best = True, min(best, (z - o[2]) / a[2])
    return hit, best, margin


# --- random inputs ---

def random_terrain(seed, shape=(12, 14), cell=0.3, relief=0.5):
    rng = np.random.default_rng(seed)
    return bs.Terrain.from_heights(rng.uniform(0, relief, shape), cell, (-1.1, 0.4), rng.integers(0, 7, shape))


def random_directions(rng, n):
    """Unit (dx, dy): mostly arbitrary, some along the grid axes and diagonals (the walk's special cases)."""
    ang = rng.uniform(0, 2 * np.pi, n)
    special = rng.random(n) < 0.3
    ang[special] = rng.integers(0, 8, special.sum()) * np.pi / 4
    return np.cos(ang), np.sin(ang)


def random_wheels(terrain, rng, n, sections=None, tilt=0.2):
    """Struts tilted ~``tilt`` rad from the vertical, forward perpendicular to them, mounts above
    the highest terrain (every ray starts above the ground) so some wheels touch and some not."""
    (x0, x1), (y0, y1) = terrain.extent
    margin = 1.0
    axis = np.column_stack([rng.normal(0, tilt, (n, 2)), -np.ones(n)])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    dx, dy = random_directions(rng, n)
    fwd = np.column_stack([dx, dy, np.zeros(n)])
    fwd -= np.sum(fwd * axis, 1, keepdims=True) * axis
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    side = np.cross(axis, fwd)
    rest = rng.uniform(0.2, 0.5, n)
    radius = rng.uniform(0.2, 0.45, n)
    width = rng.uniform(0.1, 0.35, n)
    x = rng.uniform(x0 + margin, x1 - margin, n)
    y = rng.uniform(y0 + margin, y1 - margin, n)
    z = float(terrain.heights.max()) + rng.uniform(0.05, 0.8, n)
    sec = rng.integers(0, 6, n) if sections is None else np.full(n, sections)
    return np.column_stack([x, y, z, *axis.T, *fwd.T, *side.T, rest, radius, width, sec]).astype(np.float32)


@pytest.mark.parametrize("seed", range(3))
def test_tire_profile_matches_brute_force(seed):
    """The lowest centre height at which the circle clears the triangulated terrain, its place and
    surface; footprints wholly inside, partly off and wholly off the grid."""
    terrain = random_terrain(seed)
    rng = np.random.default_rng(200 + seed)
    n = 400
    (x0, x1), (y0, y1) = terrain.extent
    cx = rng.uniform(x0 - 0.5, x1 + 0.5, n)
    cy = rng.uniform(y0 - 0.5, y1 + 0.5, n)
    dx, dy = random_directions(rng, n)
    radius = rng.uniform(0.15, 0.45, n)
    inp = np.column_stack([cx, cy, dx, dy, radius]).astype(np.float32)
    out = profile(terrain, inp)
    x = inp.astype(np.float64)
    want = [brute_profile(terrain, *row) for row in x]
    found = np.array([w[0] for w in want])
    assert 0.6 * n < found.sum() < n  # some footprints miss the grid
    np.testing.assert_array_equal(out[:, 0] != 0, found)
    z = np.array([w[1] for w in want])
    np.testing.assert_allclose(out[found, 1], z[found], atol=5e-5, rtol=0)
    # Where it is reached: on the footprint, and the circle's value there is z*.
    xs = out[found, 2].astype(np.float64)
    assert (np.abs(xs) <= x[found, 4] * (1 + 1e-5)).all()
    px, py = x[found, 0] + xs * x[found, 2], x[found, 1] + xs * x[found, 3]
    value = terrain.height(px, py) + np.sqrt(np.maximum(x[found, 4] ** 2 - xs ** 2, 0))
    np.testing.assert_allclose(value, z[found], atol=2e-4)
    # The surface there is that of a cell holding the point (on a cell's border, either side).
    g = [((px - terrain.origin[0]) / terrain.cell, terrain.shape[0]), ((py - terrain.origin[1]) / terrain.cell,
                                                                      terrain.shape[1])]
    cells = [[np.clip(np.floor(c + e), 0, n - 2).astype(int) for e in (-1e-4, 1e-4)] for c, n in g]
    match = np.zeros(len(px), bool)
    for i in cells[0]:
        for j in cells[1]:
            match |= terrain.surfaces[i, j] == out[found, 3]
    assert match.all()
    assert not out[~found].any()


@pytest.mark.parametrize("seed", range(3))
def test_tire_contact_matches_its_docstring_in_float64(seed):
    terrain = random_terrain(10 + seed)
    tris = triangles(terrain)[0]
    inp = random_wheels(terrain, np.random.default_rng(300 + seed), 200)
    out = contact(terrain, inp)
    x = inp.astype(np.float64)
    want = [brute_contact(terrain, row, tris) for row in x]
    ok = np.array([w[2] > 2e-5 for w in want])  # leave out the few that sit on a threshold in f32
    assert ok.sum() > 185
    hit = np.array([w[0] for w in want])
    length = np.array([w[1] for w in want])
    np.testing.assert_array_equal(out[ok, 0] != 0, hit[ok])
    assert 0.2 * ok.sum() < hit[ok].sum() < 0.9 * ok.sum()
    np.testing.assert_allclose(out[ok, 1], length[ok], atol=2e-4, rtol=0)
    # The circle lifts many wheels above where their single ray puts them (or touches where it misses).
    lifted = ok & hit & (x[:, SECTIONS] > 0) & ((out[:, 9] == 0) | (out[:, 10] > out[:, 1] + 1e-3))
    assert lifted.sum() > 20
    # The contact point is on the terrain; the normal a unit vector pointing up, out of the ground.
    touching = ok & hit
    p = out[touching, 2:5].astype(np.float64)
    np.testing.assert_allclose(terrain.height(p[:, 0], p[:, 1]), p[:, 2], atol=3e-4)
    np.testing.assert_allclose(np.linalg.norm(out[touching, 5:8], axis=1), 1.0, atol=1e-5)
    assert (out[touching, 7] > 0).all()
    missed = ok & ~hit
    np.testing.assert_array_equal(out[missed, 1], inp[missed, REST])
    assert not out[missed, 2:9].any()


def test_every_section_clears_the_terrain_and_one_touches():
    """Vertical struts (the circle's centre moves straight up): with the centre at mount + L·axis,
    every section's circle clears the terrain (its centre at or above that section's z*, by
    brute_profile, less the LIFT_TOLERANCE it may sink), and where the circle, not the ray, sets
    L, the deciding section touches."""
    terrain = random_terrain(7)
    inp = random_wheels(terrain, np.random.default_rng(107), 300, tilt=0.0)
    inp[:, SECTIONS] = np.random.default_rng(8).integers(1, 6, len(inp))
    out = contact(terrain, inp)
    x = inp.astype(np.float64)
    touching = []
    for i in np.flatnonzero((out[:, 0] != 0) & ((out[:, 9] == 0) | (out[:, 10] > out[:, 1] + 1e-3))):
        n = int(x[i, SECTIONS])
        ys = np.linspace(-x[i, WIDTH] / 2, x[i, WIDTH] / 2, n) if n > 1 else np.zeros(1)
        heading = x[i, FORWARD:FORWARD + 2] / np.linalg.norm(x[i, FORWARD:FORWARD + 2])
        section_gaps = []
        for y in ys:
            c = x[i, MOUNT:MOUNT + 3] + y * x[i, SIDE:SIDE + 3] + out[i, 1] * x[i, AXIS:AXIS + 3]
            found, z, _ = brute_profile(terrain, c[0], c[1], heading[0], heading[1], x[i, RADIUS])
            assert found
            section_gaps.append(c[2] - z)
        gaps = np.array(section_gaps)
        assert (gaps > -rc.LIFT_TOLERANCE - 5e-5).all(), i
        touching.append(gaps.min())
    assert len(touching) > 30
    # The deciding section touches: its circle (gap 0), or its ray, its circle then sunk by less
    # than LIFT_TOLERANCE.
    assert (np.array(touching) < 5e-5).all()
    assert (np.abs(touching) < 5e-5).mean() > 0.9


def test_no_section_is_the_classic_single_ray_exactly():
    """contact_samples = 0: the ray from the mount along the strut for rest + r, and L = t − r on a
    hit (rest on a miss): the classic model's ray and spring length, to the bit."""
    for seed in range(3):
        terrain = random_terrain(20 + seed)
        inp = random_wheels(terrain, np.random.default_rng(120 + seed), 400, sections=0)
        out = contact(terrain, inp)
        assert 50 < (out[:, 0] != 0).sum() < 350
        np.testing.assert_array_equal(out[:, :9], out[:, 9:])


@pytest.mark.parametrize("slope", [0.0, 0.2, 0.7])
def test_on_a_plane_the_circle_adds_nothing(slope):
    """On a plane rising along the heading at tan φ, a strut perpendicular to it: the single ray
    puts the centre r from the plane, the circle's tangent position (its lowest clear height
    above the point below it is h + r·√(1 + tan²φ) = h + r/cos φ, where the ray's centre already
    is): no section lifts the wheel, so L is the single ray's."""
    n = 60
    cell = 0.25
    g = np.arange(n) * cell
    terrain = bs.Terrain.from_heights(np.repeat((g * slope)[:, None], n, axis=1), cell)
    phi = np.arctan(slope)
    normal = np.array([-np.sin(phi), 0.0, np.cos(phi)])
    along = np.array([np.cos(phi), 0.0, np.sin(phi)])
    rows = []
    rng = np.random.default_rng(9)
    for _ in range(50):
        r, rest = rng.uniform(0.25, 0.4), rng.uniform(0.25, 0.4)
        foot = np.array([rng.uniform(4, 10), rng.uniform(4, 10), 0.0])
        foot[2] = foot[0] * slope
        mount = foot + normal * (rest - rng.uniform(0.02, 0.15) + r)  # the spring compressed a little
        row = np.zeros(N_IN)
        row[MOUNT:MOUNT + 3], row[AXIS:AXIS + 3], row[FORWARD:FORWARD + 3] = mount, -normal, along
        row[SIDE:SIDE + 3] = np.cross(-normal, along)
        row[REST], row[RADIUS], row[WIDTH], row[SECTIONS] = rest, r, 0.2, rng.integers(1, 6)
        rows.append(row)
    out = contact(bs.Terrain.from_heights(terrain.heights, cell), np.array(rows))
    assert (out[:, 0] == 1).all()
    # The rays' L (the sections' rays differ from the centre's by f32 rounding) and ground normal;
    # a lift by the circle would be at least LIFT_TOLERANCE.
    np.testing.assert_allclose(out[:, 1], out[:, 10], atol=2e-6, rtol=0)
    np.testing.assert_allclose(out[:, 5:8], out[:, 14:17], atol=1e-6, rtol=0)
    single = out[:, 1] == out[:, 10]
    assert single[np.array([row[SECTIONS] == 1 for row in rows])].all()  # one section: to the bit


# --- a sim car meeting a step ---

CELL = 0.02  # [m] a sharp step: it rises within one 2 cm cell
STEP_X = 8.0  # [m]
STEP_H = 0.10  # [m]
SPEED = 5.0  # [m/s]

SIM = dict(model="sim", throttle_force=None, wheel_inertia_front=1.2, wheel_inertia_rear=1.2,
           engine_rpm=(1000, 2000, 3000, 4000, 5000, 6000, 7000), engine_torque=(250, 380, 430, 440, 420, 380, 320),
           idle_rpm=1000, redline_rpm=7000, engine_brake_torque=60.0, clutch_torque=650.0, launch_rpm=3000,
           gear_ratios=(2.92, 2.05, 1.56, 1.24, 1.0), reverse_ratio=3.0, final_drive=4.4, shift_up_rpm=6800,
           shift_down_rpm=3500, shift_time=0.1,
           # Vertical struts: the tire's circle then lies in the vertical plane of travel, where the
           # step's profile is a plain polyline (the penetration below is measured in that plane).
           strut_angle_deg_front=0.0, strut_angle_deg_rear=0.0)


def step_terrain():
    nx, ny = int(round(14.0 / CELL)) + 1, int(round(4.0 / CELL)) + 1
    x = np.arange(nx) * CELL
    profile = np.where(x > STEP_X + 1e-9, STEP_H, 0.0)
    return bs.Terrain.from_heights(np.repeat(profile[:, None], ny, axis=1), CELL), x, profile


def penetration(centre_x, centre_z, radius, x, profile):
    """How deep the terrain's profile reaches into the tire's circle [m]: r − the distance from the
    centre to the polyline (x, profile) (the terrain is the same at every y, so its triangulated
    height along x is exactly this polyline); 0 when clear."""
    lo = max(int((centre_x - radius) / CELL) - 1, 0)
    hi = min(int((centre_x + radius) / CELL) + 2, len(x) - 1)
    ax, az, bx, bz = x[lo:hi], profile[lo:hi], x[lo + 1:hi + 1], profile[lo + 1:hi + 1]
    dx, dz = bx - ax, bz - az
    t = np.clip(((centre_x - ax) * dx + (centre_z - az) * dz) / (dx * dx + dz * dz), 0.0, 1.0)
    return max(radius - np.hypot(ax + t * dx - centre_x, az + t * dz - centre_z).min(), 0.0)


def drive_over_step(contact_samples, steps=340):
    """A sim car placed at rest height, rolling at 5 m/s on the flat, both axles over the step;
    returns each wheel's largest penetration over the run (measured from the wheel centres the
    step reports), its largest spring compression as a fraction of its travel, and the car's
    final state."""
    terrain, x, profile = step_terrain()
    spec = bs.CarSpec.preset("rally").replace(**SIM, contact_samples=contact_samples)
    fleet = bs.Fleet(terrain, spec)
    fleet.place(4.0, 2.0, 0.0, speed=SPEED)
    radius = spec.tire_radius_front
    assert spec.tire_radius_rear == radius
    worst = np.zeros(4)
    compression = np.zeros(4)
    for _ in range(steps):
        fleet.step(1)
        centre = fleet.wheel_o[0, :, bs.layout.CENTER:bs.layout.CENTER + 3].astype(np.float64)
        for w in range(4):
            worst[w] = max(worst[w], penetration(centre[w, 0], centre[w, 2], radius, x, profile))
        compression = np.maximum(compression, fleet.wheel_o[0, :, bs.layout.COMPRESSION])
    travel = np.array([spec.travel_front] * 2 + [spec.travel_rear] * 2)
    return worst, compression / travel, fleet.state()


def test_single_ray_clips_through_the_step_edge():
    """The spec's complaint (§4.1): one ray at the tire's bottom sees the step only when the wheel
    centre is over it; until then the edge is inside the tire. With the centre at the ride
    height r above the floor just before the step, the edge (x_s, h) lies r − √(d² + (r − h)²)
    deep for a horizontal distance d to the centre: → h = 10 cm as d → 0, nearly the whole step."""
    worst, _, state = drive_over_step(0)
    assert state.position[0, 0] > STEP_X + 3.0 and not state.diverged[0]  # both axles crossed
    assert (worst > 0.08).all(), worst  # every wheel clips ~8-10 cm into the edge


@pytest.mark.parametrize("sections", [1, 3])
def test_shape_contact_never_penetrates_a_10cm_step_by_more_than_1cm(sections):
    """Issue #7 §7. The circle test is exact on the triangulation: each step the centre is put at
    the lowest height z* at which the circle clears the profile under it, or left where the ray
    put it when that lifts it by no more than LIFT_TOLERANCE (0.1 mm). So the edge is never
    deeper in the tire than that, as long as the spring does not bottom out (the centre then
    stays at the bump stop; the step needs 10 cm of the 12 cm of travel left at rest). Far
    inside the issue's 1 cm."""
    worst, compression, state = drive_over_step(sections)
    assert state.position[0, 0] > STEP_X + 3.0 and not state.diverged[0]
    assert (compression < 1).all(), compression  # never at the bump stop
    assert (worst <= rc.LIFT_TOLERANCE + 2e-5).all(), worst
    assert (worst <= 0.01).all()
