"""The broad phase of car-to-car contact: which cars may touch another within a launch.

The step kernels keep each car's state in registers for a whole launch of ``n`` steps, where no
car can see another; so each launch begins by finding the cars that may touch another within it
(*near* cars, with their candidate lists). A uniform grid is rebuilt only once per *window* of
steps (a Verlet list): the cars' boxes swept over the window, with a margin, listed against each
other; each launch then checks that every car's box swept over the launch still lies inside its
window box, and refines each car's window list to the launch. The stages:

1. ``sweep``: each car's box swept over a horizon, axis-aligned: its box now and where its
   velocity takes it, grown by what its spin and an acceleration of ``A_MAX`` could add (its
   slack). Over the launch into ``bounds`` (for the cars with a window list: the others can have no
   candidates); a car whose launch box leaves its window box (or whose mobility changed: parked,
   released, diverged) flags the window as spent.
2. A spent or expired window is rebuilt (``build``): the boxes swept over ``WINDOW`` seconds with
   the slack of an acceleration of ``A_WINDOW``, twice over (so that the later launches' boxes
   stay inside at such accelerations), into ``window``; ``bucket`` / ``scatter`` hash them into
   grid cells as large as the largest box's side (so a car's box meets only those of cars in the
   3 × 3 cells around it) by a counting sort (integer atomics: their counts do not depend on the
   order, and the order inside a cell is never used), each entry keeping its cell so that cars of
   other cells in the same bucket are passed over; ``listed``: each car's window list, the cars
   whose window boxes overlap its own, in ascending index, found by selection over its 3 × 3
   cells (so the list is the same whatever the grid, the threads or the order inside a cell).
3. ``refine``: each car's candidates for the launch, its window list's cars whose launch boxes
   overlap its own and whose boxes, each grown by half of how far the two may move relative to
   each other, overlap by the separating axis test (this drops the neighbours in the next lane,
   moving alike, whose axis-aligned boxes overlap on a diagonal road); for a pair in a contact
   (kernels/contact.py), boxes grown by HOLD/2 more, so that the pair stays candidates at every
   step its boxes are within HOLD of each other, however the steps are cut into launches. ``mark``:
   a car with candidates is *near*.

Every launch box lies inside its window box (checked, not assumed), so the window lists hold
every pair whose launch boxes overlap, and each car's candidates are exactly those a grid built
for the launch would find: the same whenever the window was built (a checkpoint resume builds
one at once). A car that accelerates by more than ``A_MAX`` away from its launch-start velocity
may reach a car it was not near one launch (one control step) late; the contact then begins at
the next launch.
"""

import numpy as np
import taichi as ti

from ..physics import layout as L
from ..physics.body import quat_to_matrix
from ..physics.contact import separating_axis
from .launch import F1, F2, I1, I2, kernel_once, launch

A_MAX = 50.0  # [m/s²] acceleration (5 g) the broad phase allows a car within one launch
SKIN = 0.01  # [m] added to every swept box, for rounding
WINDOW = 0.3  # [s] how long a grid's lists serve (at least one launch)
A_WINDOW = 6.0  # [m/s²] the acceleration (0.6 g) a window's boxes allow for, twice over (a launch's box inside)
HOLD = 0.5  # [m] a contact lasts while the pair's boxes stay within this of each other (kernels/contact.py)
CHUNK = 1024  # cars per iteration of the window kernel's parallel loop
FIRST_CAPACITY = 8  # cars per list the lists start with; they grow when a car has more


@ti.func
def cell_key(ix, iy, size):
    """The hash-table bucket of grid cell (ix, iy) in a table of ``size`` (a power of two, 4^k or
    2·4^k) buckets: the grid folded onto a tile of √size cells (2√(size/2) × √(size/2)), so that
    neighbouring cells are neighbouring buckets, and a scan of a car's 3 × 3 cells reads three runs
    of memory instead of nine far-apart places."""
    width = ti.i32(1) << ((ti.i32(31) - ti.math.clz(size - 1) + 1) // 2)  # 2^⌈log2(size)/2⌉
    return (ix & (width - 1)) + width * (iy & (size // width - 1))


@ti.func
def car_box(car_p: ti.template(), body: ti.template(), i):
    """Car i's box: (centre of mass, body → world rotation, box centre (body), half extents)."""
    pos = ti.Vector([body[i, L.POS + k] for k in ti.static(range(3))])
    q = ti.Vector([body[i, L.QUAT + k] for k in ti.static(range(4))])
    centre = ti.Vector([car_p[i, L.BOX_CENTER + k] for k in ti.static(range(3))])
    half = ti.Vector([car_p[i, L.BOX_HALF + k] for k in ti.static(range(3))])
    return pos, quat_to_matrix(q), centre, half


@ti.func
def mobility(fl):
    """−1 out of contact (diverged, parked aside), 0 an immovable obstacle (parked, off the terrain),
    1 moving."""
    m = 1
    if (fl & (L.DIVERGED | L.ASIDE)) != 0:
        m = -1
    elif (fl & (L.PARKED | L.OFF_TERRAIN)) != 0:
        m = 0
    return m


@ti.func
def cell_of(boxes: ti.template(), i, ox, oy, inv_cell):
    """The grid cell of the centre of car i's box."""
    cx = 0.5 * (boxes[i, L.B_MIN] + boxes[i, L.B_MAX])
    cy = 0.5 * (boxes[i, L.B_MIN + 1] + boxes[i, L.B_MAX + 1])
    return ti.cast(ti.floor((cx - ox) * inv_cell), ti.i32), ti.cast(ti.floor((cy - oy) * inv_cell), ti.i32)


@ti.func
def may_touch(a: ti.template(), i, b: ti.template(), j):
    """Whether the cars of rows a[i] and b[j] (boxes) may be candidates: both in contact, not both
    immovable, their swept boxes (axis-aligned) overlapping."""
    mi = a[i, L.B_MOBILE]
    mj = b[j, L.B_MOBILE]
    ok = (mi >= 0.0) & (mj >= 0.0) & ((mi > 0.0) | (mj > 0.0))
    for k in ti.static(range(3)):
        ok = ok & (a[i, L.B_MIN + k] <= b[j, L.B_MAX + k]) & (b[j, L.B_MIN + k] <= a[i, L.B_MAX + k])
    return ok


@ti.func
def velocity_of(body: ti.template(), bounds: ti.template(), i):
    """Car i's velocity, zero for an immovable car."""
    return ti.Vector([body[i, L.VEL + k] for k in ti.static(range(3))]) * ti.cast(bounds[i, L.B_MOBILE] > 0.0, ti.f32)


@ti.func
def grown_boxes_overlap(car_p: ti.template(), body: ti.template(), i, j, grow):
    """Whether the boxes of cars i and j, each grown by ``grow`` [m], overlap: the separating axis
    test, with the pair's lower-numbered car first, so both cars get the same answer."""
    pa, ra, ca, ha = car_box(car_p, body, ti.min(i, j))
    pb, rb, cb, hb = car_box(car_p, body, ti.max(i, j))
    overlapping, _n, _depth = separating_axis(pa + ra @ ca, ra, ha + grow, pb + rb @ cb, rb, hb + grow)
    return overlapping


@ti.func
def boxes_may_meet(car_p: ti.template(), body: ti.template(), bounds: ti.template(), i, j, horizon, gap):
    """Whether the boxes of cars i and j may come within ``gap`` [m] of each other within
    ``horizon`` [s]: their boxes, each grown by half of the gap and of how far they may move
    relative to each other, |v_i − v_j|·horizon plus both cars' slack, overlap."""
    lo = ti.min(i, j)
    hi = ti.max(i, j)
    reach = (velocity_of(body, bounds, lo) - velocity_of(body, bounds, hi)).norm() * horizon
    grow = 0.5 * (reach + bounds[lo, L.B_SLACK] + bounds[hi, L.B_SLACK] + gap)
    return grown_boxes_overlap(car_p, body, i, j, grow)


@ti.func
def swept_box(car_p: ti.template(), body: ti.template(), flags: ti.template(), i, horizon, accel):
    """Car i's box swept over ``horizon`` [s], axis-aligned: (lower corner, upper corner, mobility,
    slack [m]); its slack: what its spin and an acceleration of 2·``accel`` [m/s²] could add."""
    pos, r, centre, half = car_box(car_p, body, i)
    mobile = mobility(flags[i])
    c0 = pos + r @ centre
    lo, hi, slack = sweep(c0, ti.abs(r) @ half, centre.norm() + half.norm(), body, i, mobile, horizon, accel)
    return lo, hi, mobile, slack


@ti.func
def sweep(c0, extent, reach, body: ti.template(), i, mobile, horizon, accel):
    """The box of centre c0 and half extents ``extent`` (world axes) of car i swept over ``horizon``
    by its velocity, grown by its slack: SKIN, and for a moving car reach·|ω|·horizon (its spin)
    + accel·horizon² (an acceleration of 2·accel); and by HOLD, so that two cars whose boxes come
    within HOLD of each other have overlapping swept boxes (an axis-aligned box of a box grown by
    HOLD/2 grows by at most √3·HOLD/2). Returns (lower corner, upper corner, slack)."""
    c1 = c0
    slack = SKIN
    if mobile > 0:
        vel = ti.Vector([body[i, L.VEL + k] for k in ti.static(range(3))])
        omega = ti.Vector([body[i, L.OMEGA + k] for k in ti.static(range(3))])
        c1 = c0 + horizon * vel
        slack += reach * omega.norm() * horizon + accel * horizon * horizon
    return ti.min(c0, c1) - extent - (slack + HOLD), ti.max(c0, c1) + extent + (slack + HOLD), slack


@ti.func
def store_box(boxes: ti.template(), i, lo, hi, mobile, slack):
    for k in ti.static(range(3)):
        boxes[i, L.B_MIN + k] = lo[k]
        boxes[i, L.B_MAX + k] = hi[k]
    boxes[i, L.B_MOBILE] = ti.cast(mobile, ti.f32)
    boxes[i, L.B_SLACK] = slack


@ti.func
def outside(window: ti.template(), i, lo, hi, mobile):
    """Whether the box [lo, hi] leaves car i's window box, or its mobility is not the window's."""
    out = ti.cast(mobile, ti.f32) != window[i, L.B_MOBILE]
    for k in ti.static(range(3)):
        out |= (lo[k] < window[i, L.B_MIN + k]) | (hi[k] > window[i, L.B_MAX + k])
    return out


@ti.func
def bounding_sweep(window: ti.template(), body: ti.template(), flags: ti.template(), i, horizon, accel):
    """A box that holds car i's swept_box, from its body row and its window row only (no rotation
    matrix): turned by θ since the window began (cos(θ/2) = |q·q0|), ‖R − R0‖ = 2·sin(θ/2) = τ, so
    a box's centre moves by at most τ·|centre| from p + R0·centre and its half extents grow by at
    most τ·|half| (each row of R − R0 has a norm ≤ τ): the window-start offset and extents grown by
    τ·reach hold it. Returns (lower corner, upper corner, mobility)."""
    mobile = mobility(flags[i])
    q = ti.Vector([body[i, L.QUAT + k] for k in ti.static(range(4))])
    q0 = ti.Vector([window[i, L.W_QUAT + k] for k in ti.static(range(4))])
    d = q.dot(q0)
    turn = 2.0 * ti.sqrt(ti.max(1.0 - d * d, 0.0))  # τ = 2·sin(θ/2)
    reach = window[i, L.W_REACH]
    pos = ti.Vector([body[i, L.POS + k] for k in ti.static(range(3))])
    c0 = pos + ti.Vector([window[i, L.W_OFFSET + k] for k in ti.static(range(3))])
    extent = ti.Vector([window[i, L.W_EXTENT + k] for k in ti.static(range(3))]) + turn * reach
    lo, hi, _slack = sweep(c0, extent, reach, body, i, mobile, horizon, accel)
    return lo, hi, mobile


def _window_kernel():
    @ti.kernel
    def window_kernel(car_p: F2, body: F2, flags: I1, window: F2, largest: F1, horizon: ti.f32, accel: ti.f32):
        """Each car's window box (swept_box over ``horizon``) and the car's box as the window
        begins into window; the largest horizontal side into largest[0] (a max: exact in any order;
        one per chunk of cars, not one per car, which would contend)."""
        n = body.shape[0]
        for chunk in range((n + CHUNK - 1) // CHUNK):
            side = 0.0
            for i in range(chunk * CHUNK, ti.min(n, chunk * CHUNK + CHUNK)):
                pos, r, centre, half = car_box(car_p, body, i)
                mobile = mobility(flags[i])
                offset = r @ centre
                extent = ti.abs(r) @ half
                reach = centre.norm() + half.norm()
                lo, hi, slack = sweep(pos + offset, extent, reach, body, i, mobile, horizon, accel)
                store_box(window, i, lo, hi, mobile, slack)
                for k in ti.static(range(3)):
                    window[i, L.W_OFFSET + k] = offset[k]
                    window[i, L.W_EXTENT + k] = extent[k]
                for k in ti.static(range(4)):
                    window[i, L.W_QUAT + k] = body[i, L.QUAT + k]
                window[i, L.W_REACH] = reach
                if mobile >= 0:
                    side = ti.max(side, hi[0] - lo[0], hi[1] - lo[1])
            ti.atomic_max(largest[0], side)

    return window_kernel


def _sweep_kernel():
    @ti.kernel
    def sweep_kernel(car_p: F2, body: F2, flags: I1, window: F2, listed_n: I1, bounds: F2, spent: I1,
                     horizon: ti.f32, accel: ti.f32):
        """The launch's check: spent[0] = 1 if a car's box swept over ``horizon`` [s] leaves its
        window box or its mobility is not the window's (a plain store of the same value from any
        thread). A car with a window list gets its launch box (swept_box) into bounds, for refine;
        the others are checked with bounding_sweep, which holds it and needs no car_p."""
        for i in range(body.shape[0]):
            if listed_n[i] > 0:
                lo, hi, mobile, slack = swept_box(car_p, body, flags, i, horizon, accel)
                store_box(bounds, i, lo, hi, mobile, slack)
                if outside(window, i, lo, hi, mobile):
                    spent[0] = 1
            else:
                lo, hi, mobile = bounding_sweep(window, body, flags, i, horizon, accel)
                if outside(window, i, lo, hi, mobile):
                    spent[0] = 1

    return sweep_kernel


def _bucket_kernel():
    @ti.kernel
    def bucket_kernel(bounds: F2, keys: I2, counts: I1, ox: ti.f32, oy: ti.f32, inv_cell: ti.f32):
        """Each car's (bucket, cell x, cell y) into keys (bucket −1: out of contact), and the cars
        per bucket into counts."""
        size = counts.shape[0]
        for i in range(bounds.shape[0]):
            k = -1
            ix, iy = cell_of(bounds, i, ox, oy, inv_cell)
            if bounds[i, L.B_MOBILE] >= 0.0:
                k = cell_key(ix, iy, size)
                ti.atomic_add(counts[k], 1)
            keys[i, 0] = k
            keys[i, 1] = ix
            keys[i, 2] = iy

    return bucket_kernel


def _scatter_kernel():
    @ti.kernel
    def scatter_kernel(keys: I2, start: I1, fill: I1, cars: I2):
        """cars[start[k] ...]: the cars of bucket k (car, cell x, cell y), in any order."""
        for i in range(keys.shape[0]):
            k = keys[i, 0]
            if k >= 0:
                e = start[k] + ti.atomic_add(fill[k], 1)
                cars[e, 0] = i
                cars[e, 1] = keys[i, 1]
                cars[e, 2] = keys[i, 2]

    return scatter_kernel


def _listed_kernel():
    @ti.kernel
    def listed_kernel(window: F2, start: I1, cars: I2, listed: I2, listed_n: I1, ox: ti.f32, oy: ti.f32,
                      inv_cell: ti.f32):
        """Each car's window list, ascending, into listed (the first listed.shape[1]) and its
        length into listed_n: the cars whose window boxes overlap its own, in its 3 × 3 cells."""
        n = window.shape[0]
        size = start.shape[0] - 1
        capacity = listed.shape[1]
        for i in range(n):
            count = 0
            if window[i, L.B_MOBILE] >= 0.0:
                ix, iy = cell_of(window, i, ox, oy, inv_cell)
                prev = -1
                while True:  # the next car by index whose box overlaps, one cell scan each
                    best = n
                    for d in range(9):
                        cx = ix + d % 3 - 1
                        cy = iy + d // 3 - 1
                        k = cell_key(cx, cy, size)
                        for e in range(start[k], start[k + 1]):
                            j = cars[e, 0]
                            if (cars[e, 1] == cx) & (cars[e, 2] == cy) & (j > prev) & (j < best) & (j != i):
                                if may_touch(window, i, window, j):
                                    best = j
                    if best == n:
                        break
                    if count < capacity:
                        listed[i, count] = best
                    count += 1
                    prev = best
            listed_n[i] = count

    return listed_kernel


@ti.func
def partnered(touch: ti.template(), i, j):
    """Whether cars i and j are in a contact (either lists the other among its partners)."""
    found = False
    for p in ti.static(range(L.PARTNERS)):
        found = found | (touch[i, L.T_PARTNER + p] == j) | (touch[j, L.T_PARTNER + p] == i)
    return found


def _refine_kernel():
    @ti.kernel
    def refine_kernel(car_p: F2, body: F2, bounds: F2, listed: I2, listed_n: I1, cand: I2, cand_n: I1,
                      touch: I2, horizon: ti.f32, hold: ti.f32):
        """Each car's candidates for the launch, ascending, into cand and their number into cand_n:
        the cars of its window list that may meet it within ``horizon`` [s], and those in a contact
        with it that may come within ``hold`` [m] of it (so that the contact's end is found at the
        step it happens, however long the launch)."""
        for i in range(bounds.shape[0]):
            count = 0
            if bounds[i, L.B_MOBILE] >= 0.0:
                for slot in range(listed_n[i]):
                    j = listed[i, slot]
                    if may_touch(bounds, i, bounds, j):
                        gap = ti.select(partnered(touch, i, j), hold, 0.0)
                        if boxes_may_meet(car_p, body, bounds, i, j, horizon, gap):
                            cand[i, count] = j
                            count += 1
            cand_n[i] = count

    return refine_kernel


def _mark_kernel():
    @ti.kernel
    def mark_kernel(cand_n: I1, contact: F2, touch: I2):
        """The NEAR column of each car (whether it has candidates); this launch's events reset; the
        outputs of a car near no more cleared (those of a car never near stay clear). After refine,
        which reads the partners of other cars."""
        for i in range(cand_n.shape[0]):
            if cand_n[i] > 0:
                contact[i, L.C_NEAR] = 1.0
                touch[i, L.T_EV_N] = 0
            elif contact[i, L.C_NEAR] != 0.0:
                contact[i, L.C_NEAR] = 0.0
                for k in ti.static(range(L.C_COUNT + 1)):
                    contact[i, k] = 0.0
                for p in ti.static(range(L.PARTNERS)):
                    touch[i, L.T_PARTNER + p] = -1
                touch[i, L.T_EV_N] = 0

    return mark_kernel


class BroadPhase:
    """The broad phase's buffers for ``n`` cars: ``bounds`` (n, CAR_BOUNDS) the launch boxes,
    ``window`` (n, CAR_WINDOW) the window boxes, the grid's hash table (``keys`` (n, 3), ``counts``,
    ``start``, ``fill``, ``cars`` (n, 3)), ``listed`` (n, capacity) / ``listed_n`` (n,) the window
    lists, ``cand`` (n, capacity) / ``cand_n`` (n,) the launch's candidates. ``builds``: how many
    grids it has built."""

    def __init__(self, n: int):
        self.bounds = np.zeros((n, L.CAR_BOUNDS), np.float32)
        self.window = np.zeros((n, L.CAR_WINDOW), np.float32)
        self.keys = np.zeros((n, 3), np.int32)
        size = 1 << max(1, int(2 * n - 1).bit_length())  # a power of two ≥ 2n buckets
        self.counts = np.zeros(size, np.int32)
        self.start = np.zeros(size + 1, np.int32)
        self.fill = np.zeros(size, np.int32)
        self.cars = np.zeros((n, 3), np.int32)
        self.listed = np.zeros((n, FIRST_CAPACITY), np.int32)
        self.listed_n = np.zeros(n, np.int32)
        self.cand = np.zeros((n, FIRST_CAPACITY), np.int32)
        self.cand_n = np.zeros(n, np.int32)
        self._largest = np.zeros(1, np.float32)
        self._spent = np.zeros(1, np.int32)
        self.window_end = -1  # the step the window's lists serve until
        self.builds = 0
        self.listing = False  # whether any car has a window list
        self.near = True  # whether any car was near in the last launch (True: not known)

    def forget(self) -> None:
        """Spend the window: the next launch builds a grid (and refines every car's lists)."""
        self.window_end = -1
        self.near = True

    def find(self, car_p, body, flags, contact, touch, origin, dt: float, n: int, step: int) -> bool:
        """Mark the cars that may touch another within the launch of ``n`` steps of ``dt`` [s]
        from ``step`` near, with their candidates; clear the others' outputs (``contact``,
        ``touch``). Returns whether any car is near."""
        horizon = n * dt
        self._spent[0] = 0
        launch(kernel_once(_sweep_kernel), car_p, body, flags, self.window, self.listed_n, self.bounds, self._spent,
               float(horizon), 0.5 * A_MAX)
        if self._spent[0] or step + n > self.window_end:
            self.build(car_p, body, flags, origin, dt, n, step)
            # The cars listed now need their launch boxes, from this kernel like every launch's
            # (not from the window kernel, whose arithmetic may round differently).
            launch(kernel_once(_sweep_kernel), car_p, body, flags, self.window, self.listed_n, self.bounds,
                   self._spent, float(horizon), 0.5 * A_MAX)
        if self.listing or self.near:  # with no lists and no car near before, refine has nothing to do
            launch(kernel_once(_refine_kernel), car_p, body, self.bounds, self.listed, self.listed_n, self.cand,
                   self.cand_n, touch, float(horizon), HOLD)
            launch(kernel_once(_mark_kernel), self.cand_n, contact, touch)
            self.near = bool(self.cand_n.any())
        return self.near

    def build(self, car_p, body, flags, origin, dt: float, n: int, step: int) -> None:
        """A grid for the window from ``step`` that serves at least a launch of ``n`` steps: the
        window boxes (each holding the launch's box at least), hashed, and each car's window list."""
        steps = max(n, round(WINDOW / dt))
        horizon = steps * dt
        accel = A_WINDOW + 0.5 * A_MAX * (n / steps) ** 2
        self._largest[0] = 0.0
        launch(kernel_once(_window_kernel), car_p, body, flags, self.window, self._largest, float(horizon), accel)
        inv_cell = 1.0 / max(float(self._largest[0]), 1.0)
        ox, oy = float(origin[0]), float(origin[1])
        self.counts[...] = 0
        launch(kernel_once(_bucket_kernel), self.window, self.keys, self.counts, ox, oy, inv_cell)
        np.cumsum(self.counts, out=self.start[1:])
        self.fill[...] = 0
        launch(kernel_once(_scatter_kernel), self.keys, self.start, self.fill, self.cars)
        while True:
            launch(kernel_once(_listed_kernel), self.window, self.start, self.cars, self.listed, self.listed_n,
                   ox, oy, inv_cell)
            most = int(self.listed_n.max())
            if most <= self.listed.shape[1]:
                break
            width = 1 << (most - 1).bit_length()
            self.listed = np.zeros((len(self.listed), width), np.int32)
            self.cand = np.zeros((len(self.cand), width), np.int32)
        self.window_end = step + steps
        self.listing = most > 0
        self.builds += 1
