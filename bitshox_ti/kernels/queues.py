"""The car ahead in each car's lane, as one Taichi kernel: the drivers' leader search
(``runs.drivers.AutopilotDriver.leaders``) over queues sorted in NumPy.

Cars queue by a key (a route, or a carriageway of a road network) and a position along it,
wrapping every ``period`` [m] on a closed road. The blocking cars are sorted by (key, position)
once (``idx``); ``order`` = key·span + position is then non-decreasing along ``idx``. For each query
car the kernel finds where its own key·span + position falls in ``order`` (from its own place in
the sorted cars when it is one of them, else by binary search), takes the next ``candidates`` cars
of its queue (wrapping round a closed one), and keeps the nearest whose body overlaps it sideways:
its index and the bumper-to-bumper gap (inf where there is none). Two sideways tests:

- ``OVERLAP`` (the autopilot's): |y_c − y_q| < (w_c + w_q)/2 + margin;
- ``SPAN`` (the traffic driver's on networks): a car changing lane takes the lanes from its offset
  y_c to its target t_c; it is in the way if [min(y_c, t_c) − w_c/2, max(y_c, t_c) + w_c/2]
  overlaps y_q ± (w_q/2 + margin).

Every operation is NumPy's, in float64, in the same order (``numpy_ops``), so the kernel gives the
NumPy search's results to the bit (tests/test_queues.py, against tests/leaders_reference.py); each
query car is computed alone, so the result does not depend on the thread count.
"""

import numpy as np
import taichi as ti

from .launch import kernel_once, launch
from .numpy_ops import floor_mod, is_finite, np_mod

D1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
L1 = ti.types.ndarray(dtype=ti.i64, ndim=1)
OVERLAP, SPAN = 0, 1  # the sideways tests (module docstring)


@ti.func
def search_sorted(values: ti.template(), x, right: ti.template()) -> ti.i64:
    """np.searchsorted(values, x, side="right" if right else "left") of a non-decreasing array."""
    lo, hi = ti.i64(0), ti.i64(values.shape[0])
    while lo < hi:
        mid = (lo + hi) // 2
        if (values[mid] <= x) if ti.static(right) else (values[mid] < x):
            lo = mid + 1
        else:
            hi = mid
    return lo


@ti.func
def alongside(mode: ti.i32, margin: ti.f64, yc: ti.f64, tc: ti.f64, wc: ti.f64, yq: ti.f64, wq: ti.f64) -> ti.i32:
    """Whether candidate c overlaps query car q sideways (module docstring: OVERLAP or SPAN)."""
    out = 0
    if mode == OVERLAP:
        out = ti.abs(yc - yq) < 0.5 * (wc + wq) + margin
    else:
        lo = ti.min(yc, tc) - 0.5 * wc
        hi = ti.max(yc, tc) + 0.5 * wc
        half = 0.5 * wq + margin
        out = (yq + half > lo) and (yq - half < hi)
    return out


def _leaders_kernel():
    @ti.kernel
    def leaders(idx: L1, order: D1, sorted_key: L1, group_first: L1, group_size: L1, rank: L1,
                key: L1, pos: D1, period: D1, lateral: D1, target: D1, width: D1, length: D1,
                query: L1, span: ti.f64, mode: ti.i32, margin: ti.f64, candidates: ti.i32,
                ahead: L1, gap: D1):
        n_sorted = idx.shape[0]
        for i in range(query.shape[0]):
            q = query[i]
            kq = key[q]
            value = ti.cast(kq, ti.f64) * span + pos[q]
            first, size, k0 = ti.i64(0), ti.i64(0), ti.i64(0)
            if rank[q] >= 0:  # one of the sorted cars: its queue and its place are known
                first, size = group_first[rank[q]], group_size[rank[q]]
                k0 = rank[q] + 1
                while k0 < n_sorted and order[k0] <= value:
                    k0 += 1
            else:
                first = search_sorted(sorted_key, kq, False)
                size = search_sorted(sorted_key, kq, True) - first
                k0 = search_sorted(order, value, True)
            wrap = is_finite(period[q])
            best_car, best_gap = ti.i64(0), ti.f64(np.inf)
            for j in range(candidates):
                k = k0 + j
                slot = ti.min(k, first + size - 1)
                if wrap:
                    slot = first + floor_mod(k - first, ti.max(size, 1))
                c = idx[ti.min(ti.max(slot, 0), n_sorted - 1)]
                g = ti.f64(np.inf)
                if wrap:
                    g = np_mod(pos[c] - pos[q], period[q])
                elif k < first + size and size > 0:
                    g = pos[c] - pos[q]
                if not (key[c] == kq and size > 0):
                    g = ti.f64(np.inf)
                if not (alongside(mode, margin, lateral[c], target[c], width[c], lateral[q], width[q]) and c != q):
                    g = ti.f64(np.inf)
                if j == 0 or g < best_gap:  # np.argmin: the first of equal gaps
                    best_car, best_gap = c, g
            ahead[i] = best_car
            gap[i] = best_gap - 0.5 * (length[q] + length[best_car])

    return leaders


class SortedQueues:
    """The blocking cars of queues (key, pos) sorted once, for many leader searches (``leaders``):
    ``idx`` the cars by key then position (a stable sort), each sorted car's queue's first place
    and size, each car's place among them (−1: not blocking)."""

    def __init__(self, key: np.ndarray, pos: np.ndarray, blocking: np.ndarray):
        idx = np.flatnonzero(blocking)
        self.idx = idx[np.lexsort((pos[idx], key[idx]))]
        self.sorted_key = np.ascontiguousarray(key[self.idx], np.int64)
        starts = np.flatnonzero(np.r_[True, self.sorted_key[1:] != self.sorted_key[:-1]]) if len(idx) else idx
        sizes = np.diff(np.r_[starts, len(self.idx)])
        self.group_first = np.repeat(starts, sizes).astype(np.int64)
        self.group_size = np.repeat(sizes, sizes).astype(np.int64)
        self.rank = np.full(len(key), -1, np.int64)
        self.rank[self.idx] = np.arange(len(self.idx))


def leaders(queues: SortedQueues, key, pos, period, lateral, target, width, length, query, mode: int,
            margin: float, candidates: int) -> tuple[np.ndarray, np.ndarray]:
    """(ahead, gap) (len(query),): each query car's nearest blocking car ahead in its lane among
    the next ``candidates`` of its queue, and the gap to it bumper to bumper [m] (inf, and any car,
    where there is none). key, pos, period, lateral, target, width, length: (n,) every car's;
    ``queues`` sorted from the same key and pos."""
    f64 = lambda a: np.ascontiguousarray(a, np.float64)  # noqa: E731
    query = np.ascontiguousarray(query, np.int64)
    ahead, gap = np.zeros(len(query), np.int64), np.full(len(query), np.inf)
    if len(queues.idx) == 0 or len(query) == 0:
        return ahead, gap
    span = float(np.max(pos[queues.idx], initial=0.0)) + float(np.max(pos[query], initial=0.0)) + 1.0
    order = queues.sorted_key * span + pos[queues.idx]
    launch(kernel_once(_leaders_kernel), np.ascontiguousarray(queues.idx, np.int64), f64(order), queues.sorted_key,
           queues.group_first, queues.group_size, queues.rank, np.ascontiguousarray(key, np.int64), f64(pos),
           f64(period), f64(lateral), f64(target), f64(width), f64(length), query, span, int(mode), float(margin),
           int(candidates), ahead, gap)
    return ahead, gap
