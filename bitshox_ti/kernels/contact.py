"""Car-to-car contact as a stage of the step: the broad phase per launch, the pair forces per step.

Each launch begins with the broad phase (``kernels/broad_phase.py``): the cars that may touch
another within the launch are *near*, each with its candidates in ascending index. Cars that are
not near step the launch as before, all ``n`` steps in registers. Near cars step one step at a
time, each step after ``pairs``: every near car sums ``physics.contact.pair_contact`` over its
candidates in index order into its row of ``contact``, which the step kernels add to the car's
forces (layout, "car-to-car contact"). Each car writes only its own rows: no float atomics, no
cross-car reductions, the same bits on any thread count; and a car steps the same bits one step
at a time as in one launch, so whether it was near does not change its path.

A contact begins at the step a pair starts to touch and lasts while their boxes stay within
``HOLD`` of each other (a pair in a contact stays candidates while that may be so): so the
contacts counted do not depend on how the steps are cut into launches, save for a car that begins
more than ``EVENTS`` contacts within one launch (the first ``EVENTS`` are reported).
"""

import numpy as np
import taichi as ti

from ..physics import layout as L
from ..physics.contact import pair_contact
from .broad_phase import HOLD, BroadPhase, car_box, grown_boxes_overlap, mobility
from .launch import F2, I1, I2, kernel_once, launch


@ti.func
def pair_body(car_p: ti.template(), body: ti.template(), flags: ti.template(), i):
    """Car i as the contact law sees it: (pos, r, vel, omega, box centre, half extents, 1/m, 1/I);
    an immovable car (parked, off the terrain) with no velocity and no inverse mass."""
    pos, r, centre, half = car_box(car_p, body, i)
    moving = ti.cast(mobility(flags[i]) > 0, ti.f32)
    vel = ti.Vector([body[i, L.VEL + k] for k in ti.static(range(3))]) * moving
    omega = ti.Vector([body[i, L.OMEGA + k] for k in ti.static(range(3))]) * moving
    inv_inertia = ti.Vector([car_p[i, L.INV_INERTIA + k] for k in ti.static(range(3))]) * moving
    return pos, r, vel, omega, centre, half, car_p[i, L.INV_MASS] * moving, inv_inertia


@ti.func
def contact_on(car_p: ti.template(), body: ti.template(), flags: ti.template(), i, j, dt):
    """Car j's contact on car i: (force [N], torque about i's centre of mass [N·m], touching points,
    closing speed [m/s]). The law takes the pair's lower-numbered car as its A, whichever car asks,
    so car j's call gets exactly the negative force."""
    lo = ti.min(i, j)
    hi = ti.max(i, j)
    pa, ra, va, wa, ca, ha, ima, iia = pair_body(car_p, body, flags, lo)
    pb, rb, vb, wb, cb, hb, imb, iib = pair_body(car_p, body, flags, hi)
    force, torque, samples, speed = ti.Vector([0.0, 0.0, 0.0]), ti.Vector([0.0, 0.0, 0.0]), 0, 0.0
    gap = (pa + ra @ ca) - (pb + rb @ cb)
    reach = ha.norm() + hb.norm()
    if gap.dot(gap) < reach * reach:  # the bounding spheres meet
        f, t_a, t_b, samples_, speed_ = pair_contact(pa, ra, va, wa, ca, ha, ima, iia, pb, rb, vb, wb, cb, hb, imb,
                                                     iib, dt)
        force = ti.select(i == lo, f, -f)
        torque = ti.select(i == lo, t_a, t_b)
        samples = samples_
        speed = speed_
    return force, torque, samples, speed


def _pairs_kernel():
    @ti.kernel
    def pairs_kernel(car_p: F2, body: F2, flags: I1, cand: I2, cand_n: I1, contact: F2, touch: I2, dt: ti.f32,
                     step: ti.i32):
        """This step's contact force and torque on every near car, its touching count, its partners
        (the cars it touches, and those it touched whose boxes are still within HOLD of its own) and
        the contacts begun (events: a touching car not among its partners) at launch step ``step``."""
        capacity = cand.shape[1]
        for i in range(body.shape[0]):
            if contact[i, L.C_NEAR] != 0.0:
                force = ti.Vector([0.0, 0.0, 0.0])
                torque = ti.Vector([0.0, 0.0, 0.0])
                partners = ti.Vector([-1] * L.PARTNERS)
                kept = 0
                count = 0
                if mobility(flags[i]) >= 0:
                    for slot in range(ti.min(cand_n[i], capacity)):
                        j = cand[i, slot]
                        if mobility(flags[j]) >= 0:
                            f, t, samples, speed = contact_on(car_p, body, flags, i, j, dt)
                            known = False
                            for p in ti.static(range(L.PARTNERS)):
                                known = known | (touch[i, L.T_PARTNER + p] == j)
                            if samples > 0:
                                force += f
                                torque += t
                                count += 1
                                if not known:
                                    ev = touch[i, L.T_EV_N]
                                    if ev < L.EVENTS:
                                        touch[i, L.T_EV_OTHER + ev] = j
                                        touch[i, L.T_EV_STEP + ev] = step
                                        contact[i, L.C_EV_SPEED + ev] = speed
                                    touch[i, L.T_EV_N] = ev + 1
                            # A contact lasts while the pair's boxes stay within HOLD: cars that part
                            # by less and touch again are still in one contact.
                            if (samples > 0 or (known and grown_boxes_overlap(car_p, body, i, j, 0.5 * HOLD))) and kept < L.PARTNERS:
                                partners[kept] = j
                                kept += 1
                for k in ti.static(range(3)):
                    contact[i, L.C_FORCE + k] = force[k]
                    contact[i, L.C_TORQUE + k] = torque[k]
                contact[i, L.C_COUNT] = ti.cast(count, ti.f32)
                for p in ti.static(range(L.PARTNERS)):
                    touch[i, L.T_PARTNER + p] = partners[p]

    return pairs_kernel


class Contacts:
    """A fleet's car-to-car contact for ``n`` cars: the per-car buffers (``contact``, ``touch``:
    layout) and the broad phase (``grid``: its launch boxes ``bounds`` and candidates ``cand`` /
    ``cand_n``)."""

    def __init__(self, n: int):
        self.contact = np.zeros((n, L.CAR_CONTACT), np.float32)
        self.touch = np.zeros((n, L.CAR_TOUCH), np.int32)
        self.touch[:, L.T_PARTNER:L.T_PARTNER + L.PARTNERS] = -1
        self.grid = BroadPhase(n)
        self.near = False  # whether the last broad phase found any near car

    @property
    def bounds(self) -> np.ndarray:
        """(n, CAR_BOUNDS) each car's box swept over the last launch."""
        return self.grid.bounds

    @property
    def cand(self) -> np.ndarray:
        """(n, capacity) each car's candidates in the last launch, ascending (the first ``cand_n``)."""
        return self.grid.cand

    @property
    def cand_n(self) -> np.ndarray:
        """(n,) how many candidates each car had in the last launch."""
        return self.grid.cand_n

    def clear(self) -> None:
        """No car touching, none near (collisions switched off); the broad phase starts afresh."""
        self.contact[...] = 0.0
        self.touch[...] = 0
        self.touch[:, L.T_PARTNER:L.T_PARTNER + L.PARTNERS] = -1
        self.grid.forget()
        self.near = False

    def broad_phase(self, car_p, body, flags, origin, dt: float, n: int = 1, step: int = 0) -> bool:
        """Mark the cars that may touch another within the launch of ``n`` steps of ``dt`` [s]
        from physics step ``step`` near, with their candidates; clear the others' outputs.
        Returns whether any car is near."""
        self.near = self.grid.find(car_p, body, flags, self.contact, self.touch, origin, dt, n, step)
        return self.near

    def pairs(self, car_p, body, flags, dt: float, step: int) -> None:
        """The contact forces on the near cars for the coming physics step, number ``step`` of the launch."""
        launch(kernel_once(_pairs_kernel), car_p, body, flags, self.cand, self.cand_n, self.contact, self.touch,
               float(dt), int(step))

    def events(self, step0: int):
        """The contacts begun in the last launch, which began at physics step ``step0``, each once
        (from its lower-numbered car): (car, other, step, closing speed [m/s]) arrays."""
        n_ev = np.minimum(self.touch[:, L.T_EV_N], L.EVENTS) if self.near else np.zeros(0, np.int32)
        cars = np.flatnonzero(n_ev)
        if not len(cars):
            empty = np.zeros(0, np.int64)
            return empty, empty, empty, np.zeros(0, np.float32)
        counts = n_ev[cars]
        car = np.repeat(cars, counts)
        k = np.concatenate([np.arange(c) for c in counts])
        other = self.touch[car, L.T_EV_OTHER + k].astype(np.int64)
        step = step0 + self.touch[car, L.T_EV_STEP + k].astype(np.int64)
        speed = self.contact[car, L.C_EV_SPEED + k]
        keep = car < other
        return car[keep], other[keep], step[keep], speed[keep]
