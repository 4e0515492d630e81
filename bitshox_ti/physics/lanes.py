"""Lane groups: W cars stepped together by one CPU thread, so LLVM vectorises across cars.

Taichi's CPU loops are scalar, but it compiles arithmetic on ``ti.Vector`` values to element-wise
code that LLVM packs into SIMD registers. A kernel that runs one lane group (W consecutive cars)
per loop iteration, with every per-car quantity a W-vector and branches turned into ``ti.select``,
does the same work W cars at a time (docs/benchmarks.md has the measured gain).

Conventions in lane code (the helpers below also take one car's plain scalars and (3,) vectors,
so terrain queries are written once for both kernels):
- a per-car scalar is a ``ti.Vector`` of W lanes (f32, or i32 for ids, flags and masks);
- a per-car 3-vector is a (3, W) ``ti.Matrix``: row k holds component k of every car; a rotation
  matrix is (9, W), row 3·i + j holding element (i, j);
- ``W`` is a compile-time constant (``ti.template()``); W = 1 is the scalar path, the same code one
  car at a time, and gives bit-identical results (the tests check it).
The arithmetic is written in the same order as the scalar formulas it replaces, element by element,
so every lane computes exactly what a one-car step computes.

Loads gather one column of W consecutive cars of a packed buffer (``layout``); a group's lanes past
the end of the fleet read the last car and are never stored (``store*`` takes the lanes' mask).
The loads and stores also take a local copy of a buffer's rows (``is_local``), which the kernels
keep for a launch instead of storing to the buffer at every step: a per-wheel buffer's as a
(4·columns, W) matrix for a lane group, a (4·columns,) vector for one car, wheel w's column col
in row w·columns + col; a per-car buffer's as (columns, W) or (columns,). LLVM keeps them in
registers and on the stack (a wheel loop's runtime index makes one a stack array, read and written
W lanes at a time), where a store to a buffer argument costs a scalar store per lane and makes
LLVM reload every buffer's address and shape.
"""

# No `from __future__ import annotations`: Taichi reads the ti.template() annotations as objects.
import taichi as ti
from taichi.lang.any_array import AnyArray
from taichi.lang.expr import Expr

LANE_CHOICES = (1, 4, 8)  # cars per lane group the step kernels are built for (1: the scalar path)


def _shape(x) -> tuple:
    """Compile-time shape of a Taichi value inside a ti.func: () for a scalar."""
    if isinstance(x, ti.Matrix):
        return tuple(x.get_shape())
    if isinstance(x, Expr) and x.ptr.is_tensor():
        return tuple(x.get_shape())
    return ()


def is_lanes(x) -> bool:
    """True for a W-vector (a lane group's per-car scalar), false for one car's scalar."""
    return len(_shape(x)) == 1


def is_local(a) -> bool:
    """True for a local copy of a buffer's rows (module docstring), false for a kernel's buffer argument."""
    return not isinstance(a, AnyArray)


def is_lane3(v) -> bool:
    """True for a lane matrix ((3, W) 3-vectors, (4, W) quaternions), false for one car's vector."""
    return len(_shape(v)) == 2


@ti.func
def lane_ids(c0, n, W: ti.template()):
    """The cars of the group starting at car c0: (ids clamped to [0, n−1], valid mask) as i32 W-vectors."""
    ids = ti.Vector([c0 + k for k in ti.static(range(W))])
    return ti.min(ids, n - 1), ids < n


@ti.func
def load(a: ti.template(), c, col):
    """a[c, col] of a (N, columns) buffer: a W-vector for lane ids c (of a local copy: its row col)."""
    if ti.static(is_local(a) and is_lanes(c)):
        return ti.Vector([a[col, k] for k in ti.static(range(c.n))])
    elif ti.static(is_local(a)):
        return a[col]
    elif ti.static(is_lanes(c)):
        return ti.Vector([a[c[k], col] for k in ti.static(range(c.n))])
    else:
        return a[c, col]


@ti.func
def load_w(a: ti.template(), c, w, col):
    """a[c, w, col] of a (N, 4, columns) per-wheel buffer: a W-vector for lane ids c (of a local
    matrix, is_local: its row w·columns + col)."""
    if ti.static(is_local(a) and is_lanes(c)):
        return ti.Vector([a[w * ti.static(_shape(a)[0] // 4) + col, k] for k in ti.static(range(c.n))])
    elif ti.static(is_local(a)):
        return a[w * ti.static(_shape(a)[0] // 4) + col]
    elif ti.static(is_lanes(c)):
        return ti.Vector([a[c[k], w, col] for k in ti.static(range(c.n))])
    else:
        return a[c, w, col]


@ti.func
def load_n(a: ti.template(), c, col, n: ti.template()):
    """a[c, col:col+n]: an (n, W) lane matrix for lane ids c, one car's n-vector otherwise."""
    if ti.static(is_lanes(c)):
        return ti.Matrix([[a[c[k], col + i] for k in ti.static(range(c.n))] for i in ti.static(range(n))])
    else:
        return ti.Vector([a[c, col + i] for i in ti.static(range(n))])


@ti.func
def load3_w(a: ti.template(), c, w, col):
    """a[c, w, col:col+3]: a (3, W) lane 3-vector for lane ids c, one car's vec3 otherwise."""
    if ti.static(is_lanes(c)):
        return ti.Matrix.rows([load_w(a, c, w, col + i) for i in ti.static(range(3))])
    else:
        return ti.Vector([load_w(a, c, w, col + i) for i in ti.static(range(3))])


@ti.func
def load_flags(a: ti.template(), c):
    """a[c] of an (N,) buffer: a W-vector for lane ids c."""
    return gather1(a, c)


@ti.func
def store(a: ti.template(), c, mask, col, v):
    """a[c, col] = v where mask is set (per lane for lane ids c; of a local copy, as load)."""
    if ti.static(is_local(a) and is_lanes(c)):
        for k in ti.static(range(c.n)):
            a[col, k] = ti.select(mask[k], v[k], a[col, k])
    elif ti.static(is_local(a)):
        if mask:
            a[col] = v
    elif ti.static(is_lanes(c)):
        for k in ti.static(range(c.n)):  # branch-free: a masked lane writes back what is there
            a[c[k], col] = ti.select(mask[k], v[k], a[c[k], col])
    else:
        if mask:
            a[c, col] = v


@ti.func
def store_w(a: ti.template(), c, mask, w, col, v):
    """a[c, w, col] = v where mask is set (per lane for lane ids c; of a local matrix, as load_w)."""
    if ti.static(is_local(a) and is_lanes(c)):
        r = w * ti.static(_shape(a)[0] // 4) + col
        for k in ti.static(range(c.n)):
            a[r, k] = ti.select(mask[k], v[k], a[r, k])
    elif ti.static(is_local(a)):
        if mask:
            a[w * ti.static(_shape(a)[0] // 4) + col] = v
    elif ti.static(is_lanes(c)):
        for k in ti.static(range(c.n)):  # branch-free, as store
            a[c[k], w, col] = ti.select(mask[k], v[k], a[c[k], w, col])
    else:
        if mask:
            a[c, w, col] = v


@ti.func
def store_n(a: ti.template(), c, mask, col, v, n: ti.template()):
    """a[c, col:col+n] = v (n rows) where mask is set."""
    for i in ti.static(range(n)):
        store(a, c, mask, col + i, row(v, i))


@ti.func
def store3_w(a: ti.template(), c, mask, w, col, v):
    """a[c, w, col:col+3] = v where mask is set."""
    for i in ti.static(range(3)):
        store_w(a, c, mask, w, col + i, row(v, i))


@ti.func
def store_flags(a: ti.template(), c, mask, v):
    """a[c] = v where mask is set."""
    if ti.static(is_lanes(c)):
        for k in ti.static(range(c.n)):
            if mask[k]:
                a[c[k]] = v[k]
    else:
        if mask:
            a[c] = v


@ti.func
def gather(a: ti.template(), i, j):
    """a[i, j] of a 2-D grid for each lane's (i, j), as a W-vector (a[i, j] for one car)."""
    if ti.static(is_lanes(i)):
        return ti.Vector([a[i[k], j[k]] for k in ti.static(range(i.n))])
    else:
        return a[i, j]


@ti.func
def gather1(a: ti.template(), i):
    """a[i] of a 1-D table for each lane's i, as a W-vector (a[i] for one car)."""
    if ti.static(is_lanes(i)):
        return ti.Vector([a[i[k]] for k in ti.static(range(i.n))])
    else:
        return a[i]


@ti.func
def any_lane(mask):
    """True if any lane of an i32/bool mask is set."""
    if ti.static(is_lanes(mask)):
        m = ti.cast(mask, ti.i32)
        r = m[0]
        for k in ti.static(range(1, m.n)):
            r |= m[k]
        return r != 0
    else:
        return mask != 0


@ti.func
def lane_max(x):
    """The largest lane of a W-vector (x itself for one car)."""
    if ti.static(is_lanes(x)):
        r = x[0]
        for k in ti.static(range(1, x.n)):
            r = ti.max(r, x[k])
        return r
    else:
        return x


@ti.func
def row(m, i: ti.template()):
    """Component i of a vector: of every lane (a W-vector) for a lane matrix."""
    if ti.static(is_lane3(m)):
        return ti.Vector([m[i, k] for k in ti.static(range(_shape(m)[1]))])
    else:
        return m[i]


@ti.func
def vec3(x, y, z):
    """The 3-vector (x, y, z): a (3, W) lane 3-vector from three W-vectors."""
    if ti.static(is_lanes(x)):
        return ti.Matrix.rows([x, y, z])
    else:
        return ti.Vector([x, y, z])


@ti.func
def scale(v, s):
    """v·s: a lane 3-vector times a W-vector."""
    return vec3(row(v, 0) * s, row(v, 1) * s, row(v, 2) * s)


@ti.func
def select_v(mask, a, b):
    """a where mask is set, else b, for vectors of any length (a W-vector mask for lane matrices)."""
    if ti.static(is_lane3(a)):
        return ti.Matrix.rows([ti.select(mask, row(a, i), row(b, i)) for i in ti.static(range(_shape(a)[0]))])
    else:
        return ti.select(mask, a, b)


@ti.func
def dot(a, b):
    """a·b, as Taichi's Vector.dot sums it: (a0·b0 + a1·b1) + a2·b2."""
    return row(a, 0) * row(b, 0) + row(a, 1) * row(b, 1) + row(a, 2) * row(b, 2)


@ti.func
def cross(a, b):
    """a × b, component by component as Taichi's Vector.cross."""
    a0, a1, a2 = row(a, 0), row(a, 1), row(a, 2)
    b0, b1, b2 = row(b, 0), row(b, 1), row(b, 2)
    return vec3(a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


@ti.func
def norm(a):
    """|a|."""
    return ti.sqrt(dot(a, a))


@ti.func
def normalized(a, eps):
    """a / (|a| + eps), as Taichi's Vector.normalized(eps): a times the reciprocal."""
    return scale(a, 1.0 / (norm(a) + eps))


@ti.func
def rotate(r, v):
    """r·v: r a (9, W) lane rotation matrix, or one car's 3×3."""
    if ti.static(not is_lane3(v)):
        return r @ v
    v0, v1, v2 = row(v, 0), row(v, 1), row(v, 2)
    return vec3(row(r, 0) * v0 + row(r, 1) * v1 + row(r, 2) * v2,
                row(r, 3) * v0 + row(r, 4) * v1 + row(r, 5) * v2,
                row(r, 6) * v0 + row(r, 7) * v1 + row(r, 8) * v2)


@ti.func
def rotate_t(r, v):
    """rᵀ·v: r a (9, W) lane rotation matrix, or one car's 3×3."""
    if ti.static(not is_lane3(v)):
        return r.transpose() @ v
    v0, v1, v2 = row(v, 0), row(v, 1), row(v, 2)
    return vec3(row(r, 0) * v0 + row(r, 3) * v1 + row(r, 6) * v2,
                row(r, 1) * v0 + row(r, 4) * v1 + row(r, 7) * v2,
                row(r, 2) * v0 + row(r, 5) * v1 + row(r, 8) * v2)


@ti.func
def zero3(like):
    """The zero 3-vector, shaped like ``like`` (one car's or a lane group's)."""
    if ti.static(is_lane3(like)):
        return ti.Matrix([[0.0 for _ in ti.static(range(_shape(like)[1]))] for _ in ti.static(range(3))])
    else:
        return ti.Vector([0.0, 0.0, 0.0])


@ti.func
def zeros(like):
    """0.0 shaped like ``like``: a W-vector for lanes, a scalar for one car."""
    if ti.static(is_lanes(like)):
        return ti.Vector([0.0 for _ in ti.static(range(like.n))])
    else:
        return 0.0


@ti.func
def div3(v, s):
    """v / s, component by component (s a W-vector for lane 3-vectors)."""
    return vec3(row(v, 0) / s, row(v, 1) / s, row(v, 2) / s)


@ti.func
def local_rows(like, rows: ti.template()):
    """A zeroed local array of ``rows`` values per car, shaped for ``like``'s cars (a lane group's
    3-vector or one car's): (rows, W) or (rows,); read and written with load/store (is_local)."""
    if ti.static(is_lane3(like)):
        return ti.Matrix.zero(ti.f32, rows, ti.static(_shape(like)[1]))
    else:
        return ti.Vector.zero(ti.f32, rows)


@ti.func
def unit_x(like):
    """(1, 0, 0), shaped like the 3-vector ``like`` (a lane group's or one car's)."""
    z = zeros(row(like, 0))
    return vec3(z + 1.0, z, z)
