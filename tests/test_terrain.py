"""bitshox_ti.model.terrain: constructors, validation, image import, procedural terrain and NumPy queries."""

import hashlib

import numpy as np
import pytest
from PIL import Image, PngImagePlugin

from bitshox_ti.model import terrain as terrain_module
from bitshox_ti.model.surfaces import Surface
from bitshox_ti.model.terrain import Terrain

# --- flat ---


def test_flat_covers_the_size_with_rounded_up_cells():
    t = Terrain.flat((10.0, 5.0), cell=3.0, surface="gravel", height=1.5)
    assert t.shape == (5, 3)  # ceil(10/3) = 4 and ceil(5/3) = 2 cells
    assert t.origin == (0.0, 0.0)
    assert t.extent == ((0.0, 12.0), (0.0, 6.0))
    assert t.heights.dtype == np.float32 and t.surfaces.dtype == np.int32
    assert (t.heights == 1.5).all() and (t.surfaces == Surface.GRAVEL).all()


def test_flat_exact_multiples_are_not_rounded_up():
    # In float64 4.2 / 0.7 = 6.000000000000001 and 0.6 / 0.2 = 2.9999999999999996.
    assert Terrain.flat((4.2, 2.1), cell=0.7).shape == (7, 4)
    assert Terrain.flat((0.6, 0.61), cell=0.2).shape == (4, 5)
    assert Terrain.flat((0.01, 0.01), cell=1.0).shape == (2, 2)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(size=(0.0, 5.0)), r"size\[0\]=0\.0: must be a finite number > 0"),
        (dict(size=(5.0, -1.0)), r"size\[1\]=-1\.0"),
        (dict(size=5.0), r"size=5\.0: must be a pair"),
        (dict(size=(5.0, 5.0), cell=0.0), r"cell=0\.0: must be a finite number > 0"),
        (dict(size=(5.0, 5.0), cell=float("nan")), r"cell=nan"),
        (dict(size=(5.0, 5.0), cell=True), r"cell=True"),
        (dict(size=(5.0, 5.0), surface="lava"), r"surfaces='lava': unknown surface"),
        (dict(size=(5.0, 5.0), surface=17), r"surfaces=17: unknown surface"),
        (dict(size=(5.0, 5.0), height=float("inf")), r"height=inf"),
    ],
)
def test_flat_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Terrain.flat(**kwargs)


def test_grid_size_limit(monkeypatch):
    with pytest.raises(ValueError, match=r"4097×4097 = 16785409 points exceeds the maximum of 16777216"):
        Terrain.flat((4096.0, 4096.0), cell=1.0)  # refused before anything is allocated
    monkeypatch.setattr(terrain_module, "MAX_POINTS", 20)
    Terrain.from_heights(np.zeros((4, 5)), 1.0)
    with pytest.raises(ValueError, match=r"heights: grid of 5×5 = 25 points exceeds the maximum of 20"):
        Terrain.from_heights(np.zeros((5, 5)), 1.0)
    with pytest.raises(ValueError, match=r"exceeds the maximum of 20"):
        Terrain.procedural((10.0, 10.0), cell=1.0)


# --- from_heights ---


def test_from_heights_copies_to_read_only_float32():
    source = np.arange(12, dtype=np.float64).reshape(3, 4)
    t = Terrain.from_heights(source, 0.5, origin=(-1.0, 2.0))
    source[0, 0] = 99.0
    assert t.heights.dtype == np.float32 and t.heights[0, 0] == 0.0
    assert t.cell == 0.5 and t.origin == (-1.0, 2.0)
    assert t.extent == ((-1.0, 0.0), (2.0, 3.5))
    with pytest.raises(ValueError, match="read-only"):
        t.heights[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        t.surfaces[0, 0] = 1
    assert Terrain(source, 0.5).shape == (3, 4)


def test_from_heights_surfaces_forms():
    h = np.zeros((2, 3))
    assert (Terrain.from_heights(h, 1.0).surfaces == Surface.TARMAC).all()
    assert (Terrain.from_heights(h, 1.0, surfaces="Ice").surfaces == Surface.ICE).all()
    assert (Terrain.from_heights(h, 1.0, surfaces=4).surfaces == Surface.MUD).all()
    assert (Terrain.from_heights(h, 1.0, surfaces=Surface.SNOW).surfaces == Surface.SNOW).all()
    names = np.array([["tarmac", "grass", "mud"], ["snow", "grass", "gravel"]])
    np.testing.assert_array_equal(Terrain.from_heights(h, 1.0, surfaces=names).surfaces, [[0, 5, 4], [2, 5, 1]])
    ids = np.array([[0, 1, 2], [3, 4, 5]], dtype=np.int64)
    s = Terrain.from_heights(h, 1.0, surfaces=ids).surfaces
    assert s.dtype == np.int32
    np.testing.assert_array_equal(s, ids)


@pytest.mark.parametrize(
    "heights, kwargs, match",
    [
        (np.zeros(5), {}, r"heights: shape \(5,\) must be 2-D"),
        (np.zeros((1, 5)), {}, r"heights: grid of 1×5 points; needs at least 2×2"),
        (np.array([[0.0, 1.0], [np.nan, 0.0]]), {}, r"heights\[1, 0\]=nan: 1 value\(s\) not finite"),
        (np.array([[0.0, 1e39], [0.0, 0.0]]), {}, r"heights\[0, 1\]=1e\+39"),  # overflows float32
        (np.array([["a", "b"], ["c", "d"]]), {}, r"heights: dtype <U1 not allowed"),
        (np.zeros((2, 2)), dict(cell=-1.0), r"cell=-1\.0"),
        (np.zeros((2, 2)), dict(origin=(0.0, float("inf"))), r"origin\[1\]=inf"),
        (np.zeros((2, 2)), dict(origin=(1.0, 2.0, 3.0)), r"origin=\(1\.0, 2\.0, 3\.0\): must be a pair"),
        (np.zeros((2, 2)), dict(surfaces=np.zeros((2, 3), int)), r"surfaces: shape \(2, 3\) does not match"),
        (np.zeros((2, 2)), dict(surfaces=[["tarmac", "sand"], ["ice", "ice"]]), r"surfaces='sand': unknown"),
        (np.zeros((2, 2)), dict(surfaces=[[0, 1], [7, 0]]), r"surfaces=7: unknown surface"),
        (np.zeros((2, 2)), dict(surfaces=[[0, 1], [-1, 0]]), r"surfaces=-1: unknown surface"),
        (np.zeros((2, 2)), dict(surfaces=np.zeros((2, 2))), r"surfaces: array dtype float64 not allowed"),
    ],
)
def test_from_heights_validation(heights, kwargs, match):
    kwargs = dict(dict(cell=1.0), **kwargs)
    with pytest.raises(ValueError, match=match):
        Terrain.from_heights(heights, **kwargs)


# --- from_image ---


def test_from_image_8bit_orientation(tmp_path):
    pixels = np.array([[10, 20, 30, 40], [50, 60, 70, 80], [90, 100, 110, 255]], dtype=np.uint8)  # 4 wide, 3 high
    path = tmp_path / "h8.png"
    Image.fromarray(pixels, mode="L").save(path)
    t = Terrain.from_image(path, cell=2.0, height_scale=5.1, origin=(1.0, 1.0), surfaces="snow")
    assert t.shape == (4, 3)
    # Columns run along +x, rows from the top along −y: heights[i, j] = pixels[ny - 1 - j, i].
    np.testing.assert_allclose(t.heights, pixels[::-1].T * (5.1 / 255), rtol=1e-6)
    assert t.heights[0, 2] == pytest.approx(10 * 5.1 / 255)  # top-left pixel: x min, y max
    assert t.heights[3, 0] == pytest.approx(5.1)  # bottom-right pixel: x max, y min
    assert t.height(1.0 + 3 * 2.0, 1.0) == pytest.approx(5.1, rel=1e-6)
    assert (t.surfaces == Surface.SNOW).all()


def test_from_image_16bit(tmp_path):
    pixels = np.array([[0, 1000], [65535, 30000], [123, 4567]], dtype=np.uint16)  # 2 wide, 3 high
    path = tmp_path / "h16.png"
    Image.fromarray(pixels).save(path)
    assert Image.open(path).mode in ("I;16", "I")
    t = Terrain.from_image(str(path), cell=1.0, height_scale=10.0)
    assert t.shape == (2, 3)
    np.testing.assert_allclose(t.heights, pixels[::-1].T * (10.0 / 65535), rtol=1e-6)
    assert t.heights[0, 1] == pytest.approx(10.0)


def test_from_image_16bit_big_endian(tmp_path):
    pixels = np.array([[0, 2000, 4000], [60000, 10, 65535]], dtype=">u2")
    path = tmp_path / "h16b.tiff"
    Image.frombytes("I;16B", (3, 2), pixels.tobytes()).save(path)
    assert Image.open(path).mode == "I;16B"
    t = Terrain.from_image(path, cell=1.0, height_scale=1.0)
    np.testing.assert_allclose(t.heights, pixels[::-1].T / 65535, rtol=1e-6)


def test_from_image_rejects_32bit_values(tmp_path):
    path = tmp_path / "h32.tiff"
    Image.fromarray(np.array([[0, 70000], [5, 6]], dtype=np.int32)).save(path)
    with pytest.raises(ValueError, match=r"h32\.tiff'?: pixel values 0\.\.70000 outside 0\.\.65535"):
        Terrain.from_image(path, cell=1.0, height_scale=1.0)


@pytest.mark.parametrize("mode", ["RGB", "P", "LA", "F"])
def test_from_image_rejects_other_modes(tmp_path, mode):
    path = tmp_path / f"img.{'tiff' if mode == 'F' else 'png'}"
    Image.new(mode, (3, 3)).save(path)
    with pytest.raises(ValueError, match=rf"path=.*img\.\w+': image mode '{mode}' not allowed; must be greyscale"):
        Terrain.from_image(path, cell=1.0, height_scale=1.0)


def test_from_image_rejects_missing_and_non_images(tmp_path):
    with pytest.raises(ValueError, match=r"path=.*nope\.png': no such file"):
        Terrain.from_image(tmp_path / "nope.png", cell=1.0, height_scale=1.0)
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    with pytest.raises(ValueError, match=r"path=.*notes\.png': not a readable image"):
        Terrain.from_image(text, cell=1.0, height_scale=1.0)
    with pytest.raises(ValueError, match=r"path=.*: not a readable image"):
        Terrain.from_image(tmp_path, cell=1.0, height_scale=1.0)  # a directory


def test_from_image_checks_size_before_decoding(tmp_path, monkeypatch):
    path = tmp_path / "big.png"
    Image.new("L", (4, 3)).save(path)
    monkeypatch.setattr(terrain_module, "MAX_POINTS", 11)

    def fail(self):
        raise AssertionError("pixels decoded before the size check")

    monkeypatch.setattr(PngImagePlugin.PngImageFile, "load", fail)
    with pytest.raises(ValueError, match=r"big\.png': grid of 4×3 = 12 points exceeds the maximum of 11"):
        Terrain.from_image(path, cell=1.0, height_scale=1.0)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan")])
def test_from_image_height_scale_validation(tmp_path, scale):
    path = tmp_path / "h.png"
    Image.new("L", (2, 2)).save(path)
    with pytest.raises(ValueError, match=r"height_scale=.*: must be a finite number > 0"):
        Terrain.from_image(path, cell=1.0, height_scale=scale)


# --- procedural ---


def test_procedural_is_deterministic_and_seeded():
    a = Terrain.procedural((40.0, 30.0), cell=0.5, seed=7)
    b = Terrain.procedural((40.0, 30.0), cell=0.5, seed=7)
    c = Terrain.procedural((40.0, 30.0), cell=0.5, seed=8)
    assert a.heights.tobytes() == b.heights.tobytes()
    assert np.abs(a.heights - c.heights).max() > 0.1
    assert a.heights.std() > 0.01


def test_procedural_golden_values():
    # Same seed, same bits on every machine: the heights' digest is pinned.
    t = Terrain.procedural((20.0, 10.0), cell=1.0, seed=12345, hill_wavelength=8.0)
    np.testing.assert_array_equal(t.heights[:2, :2], np.float32([[1.5605954, 1.5738856], [1.5425862, 1.5490073]]))
    digest = hashlib.sha256(t.heights.tobytes()).hexdigest()
    assert digest == "224b2108a203432ea48b041c14a07ec685df15231f0d7340c6fa68f017f4162d"


def test_procedural_larger_size_extends_the_same_landscape():
    small = Terrain.procedural((10.0, 7.0), cell=0.5, seed=3)
    large = Terrain.procedural((25.0, 9.0), cell=0.5, seed=3)
    nx, ny = small.shape
    np.testing.assert_array_equal(large.heights[:nx, :ny], small.heights)


@pytest.mark.parametrize("hill, bump", [(2.0, 0.1), (0.0, 0.5), (3.0, 0.0)])
def test_procedural_amplitude_bounds(hill, bump):
    t = Terrain.procedural((200.0, 200.0), cell=1.0, seed=1, hill_amplitude=hill, hill_wavelength=20.0,
                           bump_amplitude=bump, bump_wavelength=2.5)  # fmt: skip
    h = np.abs(t.heights.astype(np.float64))
    assert h.max() <= (hill + bump) * (1 + 1e-6)
    assert h.max() > 0.5 * (hill + bump)  # the bound is not trivially loose


def test_procedural_zero_amplitudes_are_flat_and_surface_is_set():
    t = Terrain.procedural((5.0, 5.0), hill_amplitude=0.0, bump_amplitude=0.0, surface="grass")
    assert (t.heights == 0.0).all() and (t.surfaces == Surface.GRASS).all()


def test_procedural_bumps_are_smaller_scale_than_hills():
    hills = Terrain.procedural((100.0, 100.0), cell=0.5, seed=2, bump_amplitude=0.0).heights
    bumps = Terrain.procedural((100.0, 100.0), cell=0.5, seed=2, hill_amplitude=0.0, bump_amplitude=2.0).heights
    # Same amplitude scale, but the short wavelength gives much steeper neighbour differences.
    assert np.abs(np.diff(bumps, axis=0)).mean() > 5 * np.abs(np.diff(hills, axis=0)).mean()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(seed=-1), r"seed=-1: must be an integer in \[0, 2\*\*64\)"),
        (dict(seed=2**64), r"seed=18446744073709551616"),
        (dict(seed=1.5), r"seed=1\.5"),
        (dict(seed=True), r"seed=True"),
        (dict(hill_amplitude=-0.1), r"hill_amplitude=-0\.1: must be a finite number >= 0"),
        (dict(bump_amplitude=float("nan")), r"bump_amplitude=nan"),
        (dict(hill_wavelength=0.0), r"hill_wavelength=0\.0: must be a finite number > 0"),
        (dict(bump_wavelength=-3.0), r"bump_wavelength=-3\.0"),
        (dict(surface="sand"), r"surfaces='sand'"),
        (dict(cell=0.0), r"cell=0\.0"),
    ],
)
def test_procedural_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Terrain.procedural((10.0, 10.0), **kwargs)


def test_procedural_accepts_the_largest_seed():
    t = Terrain.procedural((4.0, 4.0), seed=2**64 - 1)
    assert np.isfinite(t.heights).all() and t.heights.std() > 0


# --- queries ---


def test_queries_on_a_plane_are_exact():
    # h = 1 + 0.3x − 0.2y is represented exactly by any triangulation of its grid samples.
    cell, ox, oy = 0.5, -2.0, 3.0
    i, j = np.meshgrid(np.arange(9), np.arange(7), indexing="ij")
    x, y = ox + i * cell, oy + j * cell
    t = Terrain.from_heights(1.0 + 0.3 * x - 0.2 * y, cell, (ox, oy))
    rng = np.random.default_rng(0)
    px, py = rng.uniform(ox, ox + 8 * cell, 500), rng.uniform(oy, oy + 6 * cell, 500)
    np.testing.assert_allclose(t.height(px, py), 1.0 + 0.3 * px - 0.2 * py, atol=1e-6)
    expected = np.array([-0.3, 0.2, 1.0]) / np.linalg.norm([-0.3, 0.2, 1.0])
    np.testing.assert_allclose(t.normal(px, py), np.broadcast_to(expected, (500, 3)), atol=1e-6)


def test_triangulation_uses_the_lower_left_to_upper_right_diagonal():
    # One cell, only corner (1, 0) raised: the diagonal (0,0)-(1,1) makes the upper triangle flat.
    t = Terrain.from_heights([[0.0, 0.0], [1.0, 0.0]], cell=2.0)
    assert t.height(1.5, 0.5) == pytest.approx(0.5)  # lower (u >= v): u − v
    assert t.height(0.5, 1.5) == pytest.approx(0.0)  # upper (v > u): flat
    assert t.height(1.0, 1.0) == pytest.approx(0.0)  # on the diagonal
    np.testing.assert_allclose(t.normal(1.5, 0.5), np.array([-0.5, 0.5, 1.0]) / np.sqrt(1.5))
    np.testing.assert_allclose(t.normal(0.5, 1.5), [0.0, 0.0, 1.0])


def test_height_at_grid_points_and_continuity_across_edges():
    t = Terrain.from_heights(np.random.default_rng(1).uniform(-1, 1, (5, 6)), 0.7, (0.3, -1.1))
    i, j = np.meshgrid(np.arange(5), np.arange(6), indexing="ij")
    np.testing.assert_allclose(t.height(0.3 + i * 0.7, -1.1 + j * 0.7), t.heights, atol=1e-6)
    # Approaching an interior edge and the diagonal from both sides gives the same height.
    for x, y, dx, dy in [(0.3 + 2 * 0.7, -0.5, 1e-9, 0.0), (0.0 + 1.0, -1.1 + 3 * 0.7, 0.0, 1e-9)]:
        assert t.height(x - dx, y - dy) == pytest.approx(t.height(x + dx, y + dy), abs=1e-7)
    x, y = 0.3 + 1.4 + 0.35, -1.1 + 0.7 + 0.35
    assert t.height(x + 1e-9, y) == pytest.approx(t.height(x, y + 1e-9), abs=1e-7)


def test_queries_outside_and_shapes():
    heights = np.zeros((3, 4))
    surfaces = np.arange(12).reshape(3, 4) % 6
    t = Terrain.from_heights(heights, 1.0, (10.0, 20.0), surfaces)
    x = np.array([[10.0, 12.0, 9.99, 12.01], [np.nan, 11.5, 11.5, 11.5]])
    y = np.array([[20.0, 23.0, 21.0, 21.0], [21.0, 19.99, 23.01, np.inf]])
    expected_inside = np.array([[True, True, False, False], [False, False, False, False]])
    np.testing.assert_array_equal(t.contains(x, y), expected_inside)
    h = t.height(x, y)
    assert h.shape == (2, 4) and np.isnan(h[~expected_inside]).all() and (h[expected_inside] == 0.0).all()
    n = t.normal(x, y)
    assert n.shape == (2, 4, 3) and np.isnan(n[~expected_inside]).all()
    np.testing.assert_array_equal(n[expected_inside], [[0.0, 0.0, 1.0]] * 2)
    s = t.surface_at(x, y)
    assert s.dtype == np.int32
    # (10, 20) lies in cell (0, 0); the far corner (12, 23) in the last cell (1, 2).
    np.testing.assert_array_equal(s, [[surfaces[0, 0], surfaces[1, 2], -1, -1], [-1, -1, -1, -1]])
    # Scalars broadcast to 0-d results.
    assert t.height(11.0, 21.0).shape == () and t.contains(11.0, 21.0)


def test_surface_at_uses_the_cells_lower_left_point():
    surfaces = np.array([[0, 1, 2], [3, 4, 5], [1, 2, 3]])
    t = Terrain.from_heights(np.zeros((3, 3)), 2.0, surfaces=surfaces)
    cx, cy = np.meshgrid([0.5, 3.5], [0.5, 3.5], indexing="ij")  # centres of cells (0..1, 0..1)
    np.testing.assert_array_equal(t.surface_at(cx, cy), surfaces[:2, :2])
    # Interior cell edges belong to the cell above/right; the outer max edges to the last cell.
    assert t.surface_at(2.0, 1.0) == surfaces[1, 0] and t.surface_at(1.0, 2.0) == surfaces[0, 1]
    assert t.surface_at(4.0, 4.0) == surfaces[1, 1]


def test_edge_slack_admits_rounded_boundary_coordinates():
    t = Terrain.from_heights(np.zeros((8, 8)), 0.7, (1.3, -2.1))
    (x0, x1), (y0, y1) = t.extent
    xs = np.float32([x0, x1])  # f32 rounding moves these off the exact edge
    assert t.contains(xs.astype(np.float64), np.float64([y0, y1])).all()
    slack = terrain_module.EDGE_SLACK * t.cell
    assert not t.contains(x1 + 2 * slack, y0) and not t.contains(x0, y0 - 2 * slack)


def test_repr_is_short_and_informative():
    r = repr(Terrain.flat((4.0, 2.0), cell=0.5, height=1.0))
    assert r.startswith("Terrain(9×5 points, cell=0.5 m") and "h=[1, 1] m" in r and len(r) < 120
