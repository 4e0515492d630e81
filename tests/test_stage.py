"""bitshox_ti.world.stage (with world.build and world.checks under it): the bundled stages and their
routes, spawn layouts, terrain building and every load error naming the file and the key. Routes on
their own (bitshox_ti.world.route) are tested in test_route.py."""

import dataclasses
import importlib.util
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bitshox_ti.model.surfaces import Surface
from bitshox_ti.world.stage import Stage, stages

REPO = Path(__file__).resolve().parent.parent
BUNDLED = ["gravel_forest", "proving_ground", "ring_road", "rock_garden", "snow_pass", "tarmac_circuit"]
NETWORKS = ["hill_town", "motorway"]  # road networks: tests/test_network.py


@pytest.fixture(scope="module")
def loaded():
    """Each bundled stage once, with its load time [s]."""
    out = {}
    for name in BUNDLED:
        t0 = time.perf_counter()
        stage = Stage.load(name)
        out[name] = (stage, time.perf_counter() - t0)
    return out


# --- the bundled stages' routes ---


def test_route_length_is_the_sample_polyline_length(loaded):
    for stage, _ in loaded.values():
        r = stage.route
        pts = np.vstack([r.points, r.points[:1]]) if r.closed else r.points
        chords = np.hypot(*np.diff(pts, axis=0).T)
        assert r.length == pytest.approx(chords.sum(), rel=1e-12)
        assert np.allclose(r.s, np.r_[0.0, np.cumsum(chords)][: len(r.s)])
        assert 1.5 < chords.min() and chords.max() < 2.5
        assert r.points.flags.writeable is False


@pytest.mark.parametrize("name", ["gravel_forest", "tarmac_circuit"])
def test_project_with_hint_matches_the_full_search(loaded, name):
    route = loaded[name][0].route
    rng = np.random.default_rng(8)
    s_true = rng.uniform(0.0, route.length, 500)
    pts, heading, _ = route.at(s_true)
    offset = rng.uniform(-12.0, 12.0, 500)
    x, y = pts[:, 0] - np.sin(heading) * offset, pts[:, 1] + np.cos(heading) * offset
    s, lateral, index = route.project(x, y)
    hint = index + rng.integers(-40, 41, 500)  # a stale index from a few steps ago
    hint = hint % len(route.points) if route.closed else np.clip(hint, 0, len(route.points) - 1)
    s2, lateral2, index2 = route.project(x, y, hint=hint)
    assert np.allclose(s2, s) and np.allclose(lateral2, lateral) and (index2 == index).all()
    assert np.allclose(lateral, offset, atol=0.05)
    with pytest.raises(ValueError, match="hint: must be 500 integer sample indices"):
        route.project(x, y, hint=hint[:10])


# --- the bundled stages ---


def test_bundled_stages_are_listed():
    assert stages() == sorted(BUNDLED + NETWORKS)


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_stage_loads_and_lies_on_its_terrain(loaded, name):
    stage, seconds = loaded[name]
    assert stage.name == name and stage.description
    assert stage.path.name == f"{name}.toml" and stage.path.is_file()
    assert Stage.load(stage.path).route.length == stage.route.length  # by path too
    t, r = stage.terrain, stage.route
    assert t.shape[0] * t.shape[1] <= 1_500_000 and seconds < 2.0
    (x0, x1), (y0, y1) = t.extent
    x, y = r.points.T
    assert min((x - x0).min(), (x1 - x).min(), (y - y0).min(), (y1 - y).min()) >= 20.0
    assert t.contains(x, y).all()


@pytest.mark.parametrize("name", BUNDLED)
def test_road_cells_carry_the_road_surface(loaded, name):
    stage = loaded[name][0]
    t, r = stage.terrain, stage.route
    normal = np.c_[-np.sin(r.heading), np.cos(r.heading)]
    across = r.width / 2 - t.cell * 0.75  # cells whose centres are on the road
    for offset in np.linspace(-across, across, 5):
        p = r.points + offset * normal
        assert (t.surface_at(*p.T) == r.surface).mean() > 0.99  # patch ends may split a sample
    # Ends of patches aside, the road's own surface is everywhere.
    assert (t.surface_at(*r.points.T) == r.surface).mean() > 0.99


def test_drivable(loaded):
    """Radii >= 12 m (hairpins >= 8 m), grades <= 15 % (rock garden 30 %) over 10 m."""
    for name, (stage, _) in loaded.items():
        r, t = stage.route, stage.terrain
        hairpins = name in ("snow_pass", "rock_garden")  # the others' tightest: 13-16 m
        assert 1.0 / np.abs(r.curvature).max() >= (8.0 if hairpins else 12.0), name
        h = t.height(*r.points.T)
        grade = np.abs(np.convolve(np.diff(h) / np.diff(r.s), np.ones(5) / 5, mode="valid")).max()
        assert grade <= (0.30 if name == "rock_garden" else 0.15), (name, grade)


def test_stage_characters(loaded):
    pg = loaded["proving_ground"][0]
    assert not pg.route.closed and pg.route.length >= 600.0 and np.ptp(pg.terrain.heights) == 0.0
    assert pg.terrain.surface_at(410.0 + 30.0, 180.0) == Surface.TARMAC  # the skid pad ring
    assert pg.terrain.surface_at(410.0, 180.0) == Surface.GRASS  # its middle
    tc = loaded["tarmac_circuit"][0]
    assert tc.route.closed and 2000.0 <= tc.route.length <= 3000.0 and (tc.route.surface == Surface.TARMAC).all()
    gf = loaded["gravel_forest"][0]
    assert not gf.route.closed and 2500.0 <= gf.route.length <= 3500.0
    assert set(np.unique(gf.route.surface)) == {Surface.GRAVEL, Surface.TARMAC}
    assert gf.route.sample(gf.route.speed_limit, [2500.0])[0] == 10.0
    sp = loaded["snow_pass"][0]
    assert set(np.unique(sp.route.surface)) == {Surface.SNOW, Surface.ICE}
    rg = loaded["rock_garden"][0]
    assert 400.0 <= rg.route.length <= 600.0 and set(np.unique(rg.route.surface)) == {Surface.MUD, Surface.GRAVEL}
    # The ring of the Sugiyama experiment: 230 m round, a circle (constant curvature), flat, one lane,
    # 22 cars spread evenly: 230/22 = 10.45 m apart along the road.
    ring = loaded["ring_road"][0]
    assert ring.route.closed and abs(ring.route.length - 230.0) < 0.5 and np.ptp(ring.terrain.heights) == 0.0
    radius = 230.0 / (2 * np.pi)
    assert np.abs(ring.route.curvature * radius - 1.0).max() < 0.02
    assert ring.spawn_layout == "spread" and ring.spawn_lanes == 1
    s, _, _ = ring.route.project(*ring.spawn(22, seed=1)[:2])
    gaps = np.diff(np.sort(s), append=np.sort(s)[0] + ring.route.length)
    np.testing.assert_allclose(gaps, ring.route.length / 22, atol=0.6)  # the seeded jitter


def test_graded_roads_are_flat_across(loaded):
    for name, (stage, _) in loaded.items():
        if name == "rock_garden":
            continue  # not graded: its rocks are the point
        r, t = stage.route, stage.terrain
        normal = np.c_[-np.sin(r.heading), np.cos(r.heading)]
        half = r.width / 2 - 0.5
        left, right = t.height(*(r.points + half * normal).T), t.height(*(r.points - half * normal).T)
        assert (np.abs(left - right) / (2 * half)).max() < 0.01, name


def test_jumps_raise_the_road(loaded):
    gf = loaded["gravel_forest"][0]
    r, t = gf.route, gf.terrain
    for s, height in ((820.0, 0.6), (1310.0, 0.5)):  # on flat straights
        (top, before, after), _, _ = r.at([s, s - 12.0, s + 12.0])
        rise = t.height(*top) - 0.5 * (t.height(*before) + t.height(*after))
        assert rise == pytest.approx(height, abs=0.1)


def test_heightmap_is_reproducible_and_small():
    spec = importlib.util.spec_from_file_location("make_heightmaps", REPO / "scripts" / "make_heightmaps.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    png = REPO / "stages" / "snow_pass.png"
    committed = np.asarray(Image.open(png)).astype(np.int64)
    assert np.abs(module.snow_pass().astype(np.int64) - committed).max() <= 1
    assert png.stat().st_size < 1_000_000


# --- spawning ---


def min_distance(x, y):
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    d[np.diag_indices(len(x))] = np.inf
    return d.min()


LAYOUTS = [("grid", 2), ("grid", 1), ("queue", 1), ("spread", 2)]


@pytest.mark.parametrize("name", BUNDLED)
@pytest.mark.parametrize("layout, lanes", LAYOUTS)
def test_spawn_layouts(loaded, name, layout, lanes):
    stage = dataclasses.replace(loaded[name][0], spawn_layout=layout, spawn_lanes=lanes)
    r, t = stage.route, stage.terrain
    n = 12 if layout == "spread" else min(12, stage.start_slots)  # one wave (see test_start_waves)
    x, y, yaw = stage.spawn(n, seed=3)
    assert x.shape == y.shape == yaw.shape == (n,)
    assert min_distance(x, y) >= stage.spawn_spacing / 2
    s, lateral, _ = r.project(x, y)
    assert t.contains(x, y).all() and (np.abs(lateral) <= r.width / 2 - 0.5).all()
    assert np.isin(t.surface_at(x, y), np.unique(r.surface)).all()
    _, heading, _ = r.at(s)
    assert (np.abs((yaw - heading + np.pi) % (2 * np.pi) - np.pi) < 0.1).all()
    start = stage.start_s(n)
    if layout == "spread":
        assert start == 0.0
    elif r.closed:  # lined up behind the line at s = 0, i.e. at the end of the lap
        assert start == 0.0 and (s > r.length - n * stage.spawn_spacing).all()
    else:  # on the first stretch, behind the start line
        assert (s < start).all() and (s > 10.0).all()
        assert start == math.ceil(n / lanes) * stage.spawn_spacing + 10.0
    if r.closed:
        assert stage.finish_s == r.length
    else:  # a flying finish with room to stop after it
        assert stage.finish_s == r.length - min(100.0, 0.15 * r.length)
    again = stage.spawn(n, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip((x, y, yaw), again))


def test_spawn_grid_order_jitter_and_limits(loaded):
    stage = loaded["proving_ground"][0]  # grid, 3 lanes, 9 m on a 12 m road along +x
    x, y, yaw = stage.spawn(6, seed=0)
    assert np.allclose(yaw, 0.0, atol=1e-9)
    assert np.allclose(y, 60.0 + np.array([4.0, 0.0, -4.0, 4.0, 0.0, -4.0]), atol=0.11)  # lane 0 on the left
    front = 60.0 + stage.start_s(6)
    assert np.allclose(x, front - 9.0 * (np.array([0, 0, 0, 1, 1, 1]) + (np.arange(6) % 3 + 0.5) / 3), atol=0.26)
    x1, y1, _ = stage.spawn(6, seed=1)
    assert not np.allclose(x, x1) and np.allclose(x, x1, atol=0.5)
    # A car's jitter depends on (seed, car) only; a smaller field only moves the start line.
    assert np.allclose(stage.spawn(3, seed=1)[0] - stage.start_s(3), x1[:3] - stage.start_s(6))
    assert stage.spawn(0)[0].shape == (0,)
    assert stage.spawn(300)[0].shape == (300,)  # more than fit: in waves (test_start_waves)
    with pytest.raises(ValueError, match=r"n=-1: must be an integer >= 0"):
        stage.spawn(-1)
    with pytest.raises(ValueError, match=r"seed=-2: must be an integer >= 0"):
        stage.spawn(3, seed=-2)
    spread = dataclasses.replace(stage, spawn_layout="spread")
    with pytest.raises(ValueError, match=r"stage proving_ground: 400 cars spread over 680 m of road × 3 lanes .* allows at most 225 cars"):
        spread.spawn(400)


# --- load errors: each names the file and the key ---

VALID = """
name = "test"
description = "a test stage"
[terrain]
kind = "flat"
size = [200.0, 100.0]
cell = 2.0
surface = "grass"
[route]
waypoints = [[30.0, 50.0], [170.0, 50.0]]
road_width = 8.0
surface = "gravel"
[spawn]
layout = "queue"
spacing = 9.0
"""


def write(tmp_path, text, name="x.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def load_error(path):
    with pytest.raises(ValueError) as info:
        Stage.load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    return message


def test_valid_test_stage(tmp_path):
    stage = Stage.load(write(tmp_path, VALID))
    assert stage.name == "test" and stage.route.length == pytest.approx(140.0)
    assert stage.spawn_layout == "queue" and stage.spawn_lanes == 1 and stage.spawn_spacing == 9.0
    t = stage.terrain
    assert t.surface_at(100.0, 52.0) == Surface.GRAVEL and t.surface_at(100.0, 60.0) == Surface.GRASS


def test_slope_and_paint(tmp_path):
    text = VALID.replace('surface = "grass"', 'surface = "grass"\nslope = [0.1, -0.05]').replace(
        "[spawn]", '[[paint]]\nshape = "rect"\ncenter = [100.0, 80.0]\nsize = [20.0, 6.0]\nangle = 90.0\n'
        'surface = "ice"\n[spawn]')
    t = Stage.load(write(tmp_path, text)).terrain
    assert t.height(100.0, 90.0) == pytest.approx(0.1 * 100.0 - 0.05 * 90.0)  # off the road
    assert t.surface_at(100.0, 89.0) == Surface.ICE and t.surface_at(104.0, 80.0) == Surface.GRASS  # turned 90°
    # The graded road follows the slope along it and is flat across.
    assert t.height(100.0, 47.0) == pytest.approx(t.height(100.0, 53.0), abs=1e-6)
    assert t.height(100.0, 50.0) == pytest.approx(10.0 - 2.5, abs=1e-3)


@pytest.mark.parametrize(
    "old, new, expected",
    [
        ('name = "test"', 'nmae = "test"', "unknown key 'nmae' (did you mean 'name'?)"),
        ("road_width = 8.0", "road_widht = 8.0", "[route] unknown key 'road_widht' (did you mean 'road_width'?)"),
        ("cell = 2.0", "cell = 2.0\nseed = 3", "[terrain] unknown key 'seed'; allowed for kind='flat': kind, cell"),
        ("spacing = 9.0", "spacing = 9.0\nlanes = 2", "[spawn] unknown key 'lanes'; allowed for layout='queue'"),
        ('surface = "gravel"', "", "[route] missing required key 'surface'"),
        ('name = "test"', "", "missing required key 'name'"),
        ('kind = "flat"', "", "[terrain] missing required key 'kind'"),
        ("road_width = 8.0", "road_width = -3.0", "[route] road_width=-3.0: must be > 0"),
        ("road_width = 8.0", 'road_width = "wide"', "[route] road_width='wide': must be a finite number"),
        ('kind = "flat"', 'kind = "hills"', "[terrain] kind='hills': must be one of 'flat', 'procedural', 'heightmap'"),
        ('surface = "gravel"', 'surface = "lava"', "[route] surface='lava': unknown surface; allowed: ['tarmac'"),
        ('surface = "grass"', "surface = 3", "[terrain] surface=3: must be a surface name"),
        ("road_width = 8.0", 'road_width = 8.0\npatches = [[0.0, 50.0, "lava"]]',
         "[route] patches[0] surface='lava': unknown surface"),
        ("road_width = 8.0", "road_width = 8.0\nspeed_limits = [[0.0, 500.0, 10.0]]",
         "[route] speed_limits[0]=[0.0, 500.0, 10.0]: must have 0 <= s_from < s_to <= the route's length 140.0 m"),
        ("road_width = 8.0", "road_width = 8.0\njumps = [[50.0, 1.0]]",
         "[route] jumps[0]=[50.0, 1.0]: must be [s, height, length]"),
        ("road_width = 8.0", "road_width = 8.0\nclosed = 1", "[route] closed=1: must be true or false"),
        ("[[30.0, 50.0], [170.0, 50.0]]", "[[5.0, 50.0], [170.0, 50.0]]",
         "[route] waypoints: the route comes 5.0 m from the terrain's edge at (5.0, 50.0) (s = 0 m); "
         "it must stay >= 20 m inside"),
        ("[[30.0, 50.0], [170.0, 50.0]]", "[[30.0, 50.0]]", "[route] waypoints: 1 given"),
        ('layout = "queue"', 'layout = "grid"\nlanes = 4',
         "[spawn] lanes=4: road_width=8 m gives lanes 2.00 m wide; each must be >= 2.5 m"),
        ("size = [200.0, 100.0]", "size = [200.0]", "[terrain] size=[200.0]: must be a pair [x, y]"),
        ('description = "a test stage"', "paint = 3", "[[paint]] must be an array of tables [[paint]], got 3"),
        ("[spawn]", '[[paint]]\nshape = "square"\n[spawn]', "[[paint]] #1 shape='square': must be one of 'circle', 'rect'"),
        ("[spawn]", '[[paint]]\nshape = "circle"\ncenter = [190.0, 50.0]\nradius = 20.0\nsurface = "ice"\n[spawn]',
         "[[paint]] #1 center=[190.0, 50.0]: the circle must lie on the terrain"),
        ("[spawn]", '[[paint]]\nshape = "rect"\ncenter = [100.0, 50.0]\nradius = 2.0\nsurface = "ice"\n[spawn]',
         "[[paint]] #1 unknown key 'radius'; allowed for shape='rect'"),
        ('name = "test"', "name = ", "not valid TOML"),
    ],
)
def test_load_errors(tmp_path, old, new, expected):
    assert old in VALID
    message = load_error(write(tmp_path, VALID.replace(old, new, 1)))
    assert expected in message, message


HEIGHTMAP = VALID.replace(
    'kind = "flat"\nsize = [200.0, 100.0]\ncell = 2.0', 'kind = "heightmap"\nfile = "{file}"\ncell = 2.0\nheight_scale = 10.0'
)


def test_heightmap_files(tmp_path):
    folder = tmp_path / "stages"
    folder.mkdir()
    Image.fromarray(np.full((60, 110), 30000, dtype=np.uint16)).save(folder / "hills.png")
    stage = Stage.load(write(folder, HEIGHTMAP.format(file="hills.png")))
    assert stage.terrain.shape == (110, 60)
    assert stage.terrain.height(100.0, 50.0) == pytest.approx(10.0 * 30000 / 65535, abs=1e-4)
    (tmp_path / "outside.png").write_bytes((folder / "hills.png").read_bytes())
    for file, expected in [
        ("../outside.png", "[terrain] file='../outside.png': must lie inside the stage file's folder"),
        (str(folder / "hills.png"), "must be a path relative to the stage file's folder, not absolute"),
        ("missing.png", "[terrain] file='missing.png': no such file in the stage file's folder"),
    ]:
        message = load_error(write(folder, HEIGHTMAP.format(file=file)))
        assert expected in message, message
    (folder / "bad.png").write_bytes(b"not an image")
    assert "[terrain] file='bad.png': path=" in load_error(write(folder, HEIGHTMAP.format(file="bad.png")))


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(ValueError, match=re.escape(f"{tmp_path / 'nope.toml'}: stage file not found")):
        Stage.load(tmp_path / "nope.toml")
    with pytest.raises(ValueError, match=r"stage='snow_pas': no bundled stage of that name \(did you mean 'snow_pass'\?\)"):
        Stage.load("snow_pas")


@pytest.mark.parametrize("name", BUNDLED)
def test_start_waves(loaded, name):
    """A field larger than the start area stands in waves on the same slots: car k on slot
    k mod start_slots, wave k // start_slots; the start line is set by the first wave. A spread
    start (traffic) has one wave: every car on its own share of the road."""
    stage = loaded[name][0]
    if stage.spawn_layout == "spread":
        slot, wave = stage.waves(500)
        np.testing.assert_array_equal(slot, np.arange(500))
        assert not wave.any()
        return
    slots = stage.start_slots
    assert slots >= 1 and slots * stage.spawn_spacing / stage.spawn_lanes <= 0.25 * stage.route.length + stage.spawn_spacing
    n = 2 * slots + 3
    slot, wave = stage.waves(n)
    np.testing.assert_array_equal(slot, np.arange(n) % slots)
    np.testing.assert_array_equal(wave, np.arange(n) // slots)
    x, y, _ = stage.spawn(n, seed=0)
    first = np.stack(stage.spawn(slots, seed=0)[:2], 1)
    # Later waves stand on their slot (up to the seeded jitter of ±0.25 m along, ±0.1 m across).
    assert np.linalg.norm(np.stack([x, y], 1) - first[slot], axis=1).max() < 0.6
    assert stage.start_s(n) == stage.start_s(slots)


def test_sample_several_fields_at_once(loaded):
    """Stacked fields (M, k) interpolate column by column exactly as one at a time."""
    route = loaded["gravel_forest"][0].route
    s = np.linspace(-50.0, route.length + 50.0, 997)
    stacked = route.sample(np.stack([route.curvature, route.speed_limit], 1), s)
    assert stacked.shape == (len(s), 2)
    np.testing.assert_array_equal(stacked[:, 0], route.sample(route.curvature, s))
    np.testing.assert_array_equal(stacked[:, 1], route.sample(route.speed_limit, s))
