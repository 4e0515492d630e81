"""Host-side heightfield terrain (NumPy): construction, validation and exact queries.

Grid: ``heights[i, j]`` [m] is the height of point (x, y) = (origin_x + i·cell, origin_y + j·cell),
shape (nx, ny) with nx, ny >= 2. The grid covers x in [origin_x, origin_x + (nx−1)·cell] and y
likewise, closed; anything else is outside. Points up to ``EDGE_SLACK`` (1e-4) cells outside the edge
count as on it (heights extrapolate the edge cell), so that coordinates computed as origin + i·cell
are not lost to rounding.

Surfaces: ``surfaces[i, j]`` is a :class:`~bitshox_ti.model.surfaces.Surface` id (int32) per grid point;
cell (i, j) = [x_i, x_i+1] × [y_j, y_j+1] takes the surface of its lower-left point (i, j). The last
row and column of ``surfaces`` therefore only matter as the grid's shape.

Triangulation: every cell is split by its diagonal from (i, j) to (i+1, j+1). With local
coordinates u = (x − x_i)/cell, v = (y − y_j)/cell in [0, 1]:

* lower triangle (u >= v), vertices (i,j), (i+1,j), (i+1,j+1):
  h = h00 + u·(h10 − h00) + v·(h11 − h10)
* upper triangle (v > u), vertices (i,j), (i+1,j+1), (i,j+1):
  h = h00 + u·(h11 − h01) + v·(h01 − h00)

The normal is the upward unit normal of the triangle's plane, (−∂h/∂x, −∂h/∂y, 1)/norm. A point on
an interior cell edge belongs to the cell above/right of it (floor of its grid coordinate); the
height is continuous, so only the normal and surface depend on that choice.
:mod:`bitshox_ti.physics.raycast` evaluates the same triangulation on the device.
"""

from __future__ import annotations

import math
import numbers
import os
import stat
import warnings
import zlib
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from ..base.rng import splitmix
from .surfaces import Surface

# Largest grid accepted (points): 4096 × 4096, i.e. 64 MiB of float32 heights plus 64 MiB of ids,
# and a few times that transiently while building. Checked before anything that size is allocated.
MAX_POINTS = 16_777_216

# Tolerance [cells] for points just outside the grid edge: absorbs the rounding of coordinates
# computed as origin + i·cell, in f32 too (device state), for grids up to a few thousand cells.
# Shared with bitshox_ti.physics.raycast so host and device agree on what is inside.
EDGE_SLACK = 1e-4

# Image modes read by from_image, with the pixel value that maps to height_scale.
_IMAGE_FULL_SCALE = {"L": 255, "I;16": 65535, "I;16B": 65535, "I": 65535}

# Procedural terrain hashes (seed, octave, lattice i, lattice j) with base.rng.splitmix.


def _number(field: str, value: Any, *, minimum: float | None = None, strict: bool = False) -> float:
    """A finite real number, optionally > minimum (strict) or >= minimum; ValueError otherwise."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
    if ok and minimum is not None:
        ok = value > minimum if strict else value >= minimum
    if not ok:
        bound = "" if minimum is None else f" {'>' if strict else '>='} {minimum:g}"
        raise ValueError(f"{field}={value!r}: must be a finite number{bound}")
    return float(value)


def _pair(field: str, value: Any, *, positive: bool) -> tuple[float, float]:
    """Two finite numbers (positive ones if asked), e.g. an origin or a size [m]."""
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{field}={value!r}: must be a pair of numbers (x, y) [m]") from None
    if positive:
        return _number(f"{field}[0]", a, minimum=0.0, strict=True), _number(f"{field}[1]", b, minimum=0.0, strict=True)
    return _number(f"{field}[0]", a), _number(f"{field}[1]", b)


def _check_grid_size(field: str, nx: int, ny: int) -> None:
    if nx < 2 or ny < 2:
        raise ValueError(f"{field}: grid of {nx}×{ny} points; needs at least 2×2")
    if nx * ny > MAX_POINTS:
        raise ValueError(f"{field}: grid of {nx}×{ny} = {nx * ny} points exceeds the maximum of {MAX_POINTS}")


def _cells(size: float, cell: float) -> int:
    """Cells needed to cover `size`: ceil(size/cell), ignoring excess below 1e-9 cells (rounding)."""
    return max(1, math.ceil(size / cell - 1e-9))


def _surface_grid(surfaces: Any, shape: tuple[int, int]) -> np.ndarray:
    """int32 Surface ids of the given shape from None, one name/id, or an array of names or ids."""
    if surfaces is None:
        return np.full(shape, Surface.TARMAC, dtype=np.int32)
    arr = np.asarray(surfaces)
    if arr.ndim == 0:
        return np.full(shape, Surface.parse(arr.item(), field="surfaces"), dtype=np.int32)
    if arr.shape != shape:
        raise ValueError(f"surfaces: shape {arr.shape} does not match heights shape {shape}")
    if arr.dtype.kind in "iu":
        lo, hi = int(arr.min()), int(arr.max())
        # The ids present (a count over their small range is a pass over the grid; np.unique sorts it).
        present = np.flatnonzero(np.bincount((arr - lo).ravel())) + lo if hi - lo < 4096 else np.unique(arr)
        for value in present:
            Surface.parse(int(value), field="surfaces")
        return arr.astype(np.int32)
    if arr.dtype.kind == "U":
        names, inverse = np.unique(arr, return_inverse=True)
        ids = np.array([Surface.parse(str(name), field="surfaces") for name in names], dtype=np.int32)
        return ids[inverse].reshape(shape)
    raise ValueError(f"surfaces: array dtype {arr.dtype} not allowed; use surface names (str) or integer ids")


def _value_noise(x: np.ndarray, y: np.ndarray, wavelength: float, seed: int, octave: int) -> np.ndarray:
    """Value noise in [−1, 1] on the grid x (nx,) × y (ny,) [m]; lattice spacing `wavelength` [m].

    Lattice values come from a hash of (seed, octave, lattice i, lattice j); in between, quintic
    smoothstep interpolation (C² smooth). Only exactly rounded float64 +, −, × are used, so the
    result is bit-identical on every machine.
    """
    key = splitmix(np.array([seed], dtype=np.uint64) ^ splitmix(np.array([octave], dtype=np.uint64)))

    def axis(coord: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        scaled = coord / wavelength
        lattice = np.floor(scaled)
        f = scaled - lattice
        lattice = lattice.astype(np.int64)
        return lattice, lattice - lattice[0], f * f * f * (f * (f * 6.0 - 15.0) + 10.0)

    li, ai, si = axis(x)
    lj, aj, sj = axis(y)
    if li[-1] - li[0] + 2 <= 2 * len(li) and lj[-1] - lj[0] + 2 <= 2 * len(lj):
        # Lattice indices are >= 0 here; as uint64 they are just counters for the hash.
        ci = np.arange(li[0], li[-1] + 2, dtype=np.int64).astype(np.uint64)
        cj = np.arange(lj[0], lj[-1] + 2, dtype=np.int64).astype(np.uint64)
        ai1, aj1 = ai + 1, aj + 1
    else:
        # A wavelength shorter than the cell: hash only the lattice points next to grid points
        # (at most two per grid coordinate), not the whole lattice between them.
        ci, cj = np.union1d(li, li + 1), np.union1d(lj, lj + 1)
        ai, ai1 = np.searchsorted(ci, li), np.searchsorted(ci, li + 1)
        aj, aj1 = np.searchsorted(cj, lj), np.searchsorted(cj, lj + 1)
        ci, cj = ci.astype(np.uint64), cj.astype(np.uint64)
    h = splitmix(splitmix(key ^ ci)[:, None] ^ cj[None, :])
    lattice_values = (h >> np.uint64(11)).astype(np.float64) * (2.0 / 2**53) - 1.0
    # Interpolate along x on the (small) lattice first, then along y on the full grid.
    rows = lattice_values[ai] * (1.0 - si)[:, None] + lattice_values[ai1] * si[:, None]
    return rows[:, aj] * (1.0 - sj) + rows[:, aj1] * sj


class Terrain:
    """A heightfield: read-only ``heights`` float32 (nx, ny) [m], ``surfaces`` int32 (nx, ny) Surface
    ids, ``cell`` [m] grid spacing, ``origin`` (x, y) [m] of point (0, 0). See the module docstring
    for the grid, triangulation and surface conventions.

    ``Terrain(heights, cell, origin, surfaces)`` is the same as :meth:`from_heights`.
    """

    def __init__(self, heights: Any, cell: float, origin: tuple[float, float] = (0.0, 0.0), surfaces: Any = None):
        self.cell = _number("cell", cell, minimum=0.0, strict=True)
        self.origin = _pair("origin", origin, positive=False)
        arr = np.asarray(heights)
        if arr.ndim != 2:
            raise ValueError(f"heights: shape {arr.shape} must be 2-D (nx, ny)")
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"heights: dtype {arr.dtype} not allowed; must be real numbers")
        _check_grid_size("heights", *arr.shape)
        with np.errstate(over="ignore"):  # values beyond float32 become inf and are reported below
            h32 = arr.astype(np.float32)
        bad = ~np.isfinite(h32)
        if bad.any():
            i, j = (int(k) for k in np.argwhere(bad)[0])
            raise ValueError(
                f"heights[{i}, {j}]={arr[i, j].item()!r}: {int(bad.sum())} value(s) not finite as float32; "
                "all must be finite [m]"
            )
        self.heights = h32
        self.surfaces = _surface_grid(surfaces, h32.shape)
        self.heights.setflags(write=False)
        self.surfaces.setflags(write=False)

    @classmethod
    def from_heights(
        cls, heights: Any, cell: float, origin: tuple[float, float] = (0.0, 0.0), surfaces: Any = None
    ) -> "Terrain":
        """From a height array (nx, ny) [m] (copied to float32).

        surfaces: None (all tarmac), one name/id, or an (nx, ny) array of names (str) or ids.
        """
        return cls(heights, cell, origin, surfaces)

    @classmethod
    def over(cls, heights: np.ndarray, surfaces: np.ndarray, cell: float, origin: tuple[float, float]) -> "Terrain":
        """A terrain over a builder's float32 heights and int32 surfaces as they are: no checks and
        no copies, so it sees the builder's later changes (``world.build`` grades road after road
        into one pair of grids). The grids must be what ``from_heights`` would make of them."""
        self = cls.__new__(cls)
        self.cell, self.origin = cell, origin
        self.heights, self.surfaces = heights.view(), surfaces.view()
        self.heights.setflags(write=False)
        self.surfaces.setflags(write=False)
        return self

    @classmethod
    def flat(
        cls, size: tuple[float, float], cell: float = 1.0, surface: Surface | str | int = "tarmac", height: float = 0.0
    ) -> "Terrain":
        """A flat grid at `height` [m] covering [0, sx] × [0, sy] [m] from origin (0, 0).

        Each axis has ceil(s/cell) cells (excess below 1e-9 cells ignored), so the grid covers at
        least the requested size.
        """
        shape = cls._grid_shape(size, cell)
        return cls(np.full(shape, _number("height", height), dtype=np.float32), cell, surfaces=surface)

    @classmethod
    def from_image(
        cls,
        path: str | os.PathLike,
        cell: float,
        height_scale: float,
        origin: tuple[float, float] = (0.0, 0.0),
        surfaces: Any = None,
    ) -> "Terrain":
        """From a greyscale heightmap image (PNG): height = pixel / full scale · height_scale [m].

        Modes: "L" (8-bit, full scale 255) and "I;16", "I;16B", "I" (16-bit, full scale 65535;
        "I" values must be within 0-65535). Orientation: image columns run along +x and rows from
        the top along −y, i.e. heights[i, j] = pixel[row ny−1−j, column i]; an image W wide and
        H high gives shape (W, H). surfaces as in :meth:`from_heights`, in grid (nx, ny) order.
        """
        scale = _number("height_scale", height_scale, minimum=0.0, strict=True)
        name = f"path={os.fspath(path)!r}"
        try:
            mode = os.stat(path).st_mode
        except FileNotFoundError:
            raise ValueError(f"{name}: no such file") from None
        except ValueError:  # an embedded NUL character
            raise ValueError(f"{name}: not a valid file name (it contains a NUL character)") from None
        except OSError as e:
            raise ValueError(f"{name}: not a readable image ({e})") from None
        if stat.S_ISDIR(mode):
            raise ValueError(f"{name}: not a readable image (a folder)")
        if not stat.S_ISREG(mode):  # a FIFO or device: reading it could block forever
            raise ValueError(f"{name}: not a readable image (not a regular file)")
        try:
            with warnings.catch_warnings():
                # Pillow warns from 89 M pixels (MAX_POINTS, far below, is checked just after) and
                # about damaged headers (the decoding below fails on what matters): no stray output.
                warnings.simplefilter("ignore")
                img = Image.open(path)
        except FileNotFoundError:
            raise ValueError(f"{name}: no such file") from None
        except Image.DecompressionBombError as e:
            raise ValueError(f"{name}: image too large ({e}); the largest grid is {MAX_POINTS} points") from None
        except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError) as e:
            raise ValueError(f"{name}: not a readable image ({e})") from None
        with img:
            full_scale = _IMAGE_FULL_SCALE.get(img.mode)
            if full_scale is None:
                raise ValueError(
                    f"{name}: image mode {img.mode!r} not allowed; must be greyscale: "
                    "'L' (8-bit) or 'I;16', 'I;16B', 'I' (16-bit)"
                )
            # Image.open only read the header: check the size before the pixels are decoded.
            _check_grid_size(name, *img.size)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    pixels = np.asarray(img)
            except (OSError, ValueError, SyntaxError, EOFError, zlib.error) as e:  # truncated or corrupt
                raise ValueError(f"{name}: cannot decode image ({e})") from None
        low, high = int(pixels.min()), int(pixels.max())
        if low < 0 or high > full_scale:
            raise ValueError(f"{name}: pixel values {low}..{high} outside 0..{full_scale} (mode {img.mode!r} is 16-bit)")
        heights = pixels[::-1, :].T.astype(np.float64) * (scale / full_scale)
        return cls(heights, cell, origin, surfaces)

    @classmethod
    def procedural(
        cls,
        size: tuple[float, float],
        cell: float = 1.0,
        seed: int = 0,
        hill_amplitude: float = 2.0,
        hill_wavelength: float = 60.0,
        bump_amplitude: float = 0.1,
        bump_wavelength: float = 3.0,
        surface: Surface | str | int = "tarmac",
    ) -> "Terrain":
        """Seeded rolling terrain over [0, sx] × [0, sy] [m] (grid as in :meth:`flat`).

        h = hill_amplitude·N₁(x, y) + bump_amplitude·N₂(x, y) [m], where N₁, N₂ are independent
        value noises in [−1, 1] with lattice spacings hill_wavelength and bump_wavelength [m], so
        |h| <= hill_amplitude + bump_amplitude. The noise is a function of world position and
        seed (0 <= seed < 2**64) only: the same seed gives bit-identical heights on any machine,
        and a larger size extends the same landscape.
        """
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or not 0 <= seed < 2**64:
            raise ValueError(f"seed={seed!r}: must be an integer in [0, 2**64)")
        hill_a = _number("hill_amplitude", hill_amplitude, minimum=0.0)
        bump_a = _number("bump_amplitude", bump_amplitude, minimum=0.0)
        hill_w = _number("hill_wavelength", hill_wavelength, minimum=0.0, strict=True)
        bump_w = _number("bump_wavelength", bump_wavelength, minimum=0.0, strict=True)
        nx, ny = cls._grid_shape(size, cell)
        x = np.arange(nx) * float(cell)
        y = np.arange(ny) * float(cell)
        across = float(max(x[-1], y[-1]))
        for field, wavelength in (("hill_wavelength", hill_w), ("bump_wavelength", bump_w)):
            if across / wavelength >= 2.0**52:  # lattice coordinates must stay exact integers
                raise ValueError(f"{field}={wavelength!r}: too short for a terrain {across:g} m across; "
                                 f"must be > {across / 2.0**52:.3g} m")
        heights = hill_a * _value_noise(x, y, hill_w, int(seed), 0) + bump_a * _value_noise(x, y, bump_w, int(seed), 1)
        return cls(heights, cell, surfaces=surface)

    @staticmethod
    def _grid_shape(size: tuple[float, float], cell: float) -> tuple[int, int]:
        sx, sy = _pair("size", size, positive=True)
        c = _number("cell", cell, minimum=0.0, strict=True)
        shape = (_cells(sx, c) + 1, _cells(sy, c) + 1)
        _check_grid_size(f"size={size!r} with cell={cell!r}", *shape)
        return shape

    # --- queries (vectorised; x, y broadcast together, results have the broadcast shape) ---

    @property
    def shape(self) -> tuple[int, int]:
        """(nx, ny) grid points."""
        return self.heights.shape

    @property
    def extent(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((xmin, xmax), (ymin, ymax)) [m] covered by the grid."""
        (ox, oy), (nx, ny) = self.origin, self.shape
        return (ox, ox + (nx - 1) * self.cell), (oy, oy + (ny - 1) * self.cell)

    def _planes(self, x: Any, y: Any):
        """Per point: inside mask, cell (i, j), and the containing triangle's plane h00 + a·u + b·v."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        (nx, ny), (ox, oy) = self.shape, self.origin
        gx = (x - ox) / self.cell
        gy = (y - oy) / self.cell
        inside = (gx >= -EDGE_SLACK) & (gx <= nx - 1 + EDGE_SLACK) & (gy >= -EDGE_SLACK) & (gy <= ny - 1 + EDGE_SLACK)
        # Outside (and NaN) points are evaluated at the origin and masked by the callers.
        gx = np.where(inside, gx, 0.0)
        gy = np.where(inside, gy, 0.0)
        i = np.clip(np.floor(gx), 0, nx - 2).astype(np.intp)
        j = np.clip(np.floor(gy), 0, ny - 2).astype(np.intp)
        u = gx - i
        v = gy - j
        h = self.heights
        h00 = h[i, j].astype(np.float64)
        h10 = h[i + 1, j].astype(np.float64)
        h01 = h[i, j + 1].astype(np.float64)
        h11 = h[i + 1, j + 1].astype(np.float64)
        lower = u >= v
        a = np.where(lower, h10 - h00, h11 - h01)
        b = np.where(lower, h11 - h10, h01 - h00)
        return inside, i, j, u, v, h00, a, b

    def contains(self, x: Any, y: Any) -> np.ndarray:
        """bool: whether (x, y) [m] lies on the grid."""
        return self._planes(x, y)[0]

    def height(self, x: Any, y: Any) -> np.ndarray:
        """Triangulated height [m] (float64) at (x, y) [m]; NaN outside."""
        inside, _, _, u, v, h00, a, b = self._planes(x, y)
        return np.where(inside, h00 + a * u + b * v, np.nan)

    def normal(self, x: Any, y: Any) -> np.ndarray:
        """Upward unit normal (..., 3) of the triangle containing (x, y) [m]; NaN outside."""
        inside, *_, a, b = self._planes(x, y)
        n = np.stack([-a, -b, np.full_like(a, self.cell)], axis=-1)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        return np.where(inside[..., None], n, np.nan)

    def surface_at(self, x: Any, y: Any) -> np.ndarray:
        """int32 Surface id of the cell containing (x, y) [m]; −1 outside."""
        inside, i, j, *_ = self._planes(x, y)
        return np.where(inside, self.surfaces[i, j], -1).astype(np.int32)

    def __repr__(self) -> str:
        (x0, x1), (y0, y1) = self.extent
        return (
            f"Terrain({self.shape[0]}×{self.shape[1]} points, cell={self.cell:g} m, "
            f"x=[{x0:g}, {x1:g}], y=[{y0:g}, {y1:g}], h=[{self.heights.min():.3g}, {self.heights.max():.3g}] m)"
        )
