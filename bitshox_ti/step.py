"""The fleet step kernel: the spec's simulation loop (Listing 1) for every car in parallel.

Per physics step, in the spec's order:
  1. inputs      — steer angle of the front wheels from the steer control;
  2. suspension  — every wheel's ray, spring, damper and bump stop (spec §4.2);
  3. tires       — every wheel's throttle (§4.1) and lateral (§4.3) force from this step's
                   suspension force, then the brakes;
  4. body        — body-box contact with the terrain and the rigid-body step.
One launch runs ``n_steps`` steps; each car's body state stays in local variables meanwhile and
cars never touch each other's data (no atomics), so results do not depend on the thread count.
"""

import weakref

import numpy as np
import taichi as ti
from taichi.types import primitive_types
from taichi.types.ndarray_type import NdarrayType

from . import layout as L
from .body import GRAVITY, box_contact, integrate, quat_to_matrix
from .raycast import raycast
from .suspension import compression, spring_length, spring_speed, suspension_force
from .tires import brake_force, contact_forward, contact_lateral, lateral_force, throttle_force

F1 = ti.types.ndarray(dtype=ti.f32, ndim=1)
F2 = ti.types.ndarray(dtype=ti.f32, ndim=2)
F3 = ti.types.ndarray(dtype=ti.f32, ndim=3)
I1 = ti.types.ndarray(dtype=ti.i32, ndim=1)
I2 = ti.types.ndarray(dtype=ti.i32, ndim=2)

TWO_PI = 6.283185307179586


@ti.func
def vec3(a: ti.template(), c, col):
    return ti.Vector([a[c, col], a[c, col + 1], a[c, col + 2]])


@ti.func
def wvec3(a: ti.template(), c, w, col):
    return ti.Vector([a[c, w, col], a[c, w, col + 1], a[c, w, col + 2]])


@ti.func
def set_wvec3(a: ti.template(), c, w, col, v):
    for k in ti.static(range(3)):
        a[c, w, col + k] = v[k]


@ti.func
def store_suspension(wheel_s: ti.template(), wheel_o: ti.template(), c, w, hit, length, comp, surface, f, centre,
                     point, n):
    """A wheel's suspension stage results: L_t for the next step, and its contact outputs."""
    wheel_s[c, w, L.LENGTH] = length
    wheel_o[c, w, L.CONTACT] = ti.cast(hit, ti.f32)
    wheel_o[c, w, L.COMPRESSION] = comp
    wheel_o[c, w, L.SURFACE] = ti.cast(ti.select(hit != 0, surface, -1), ti.f32)
    set_wvec3(wheel_o, c, w, L.F_SUSPENSION, f)
    set_wvec3(wheel_o, c, w, L.CENTER, centre)
    set_wvec3(wheel_o, c, w, L.CONTACT_POINT, point)
    set_wvec3(wheel_o, c, w, L.NORMAL, n)


@ti.func
def strut(c, w, wheel_p: ti.template(), wheel_s: ti.template(), wheel_o: ti.template(), mount, axis, hit, length,
          point, n, surface, fresh, dt):
    """Spec §4.2 for one wheel at spring length L_t (from its contact): C, v_s and F_suspension;
    stores the wheel's results (store_suspension) and returns the force."""
    rest = wheel_p[c, w, L.REST]
    travel = wheel_p[c, w, L.TRAVEL]
    comp = compression(rest, length)
    v_s = spring_speed(ti.select(fresh, length, wheel_s[c, w, L.LENGTH]), length, dt)
    f = suspension_force(n, wheel_p[c, w, L.SPRING], wheel_p[c, w, L.DAMPER], comp, v_s,
                         wheel_p[c, w, L.BUMP_K], travel)
    store_suspension(wheel_s, wheel_o, c, w, hit, length, comp, surface, f,
                     mount + axis * ti.max(length, rest - travel), point, n)
    return f


@ti.func
def suspension_stage(c, wheel_p: ti.template(), wheel_s: ti.template(), wheel_o: ti.template(),
                     heights: ti.template(), surfaces: ti.template(), cell, ox, oy, pos, r, fresh, dt):
    """Spec §4.2 for the four wheels; writes each wheel's contact and force, returns the sum
    of the suspension forces and their torque about the COM (applied at the strut bases)."""
    force = ti.Vector([0.0, 0.0, 0.0])
    torque = ti.Vector([0.0, 0.0, 0.0])
    for w in range(4):
        mount = pos + r @ wvec3(wheel_p, c, w, L.MOUNT)
        axis = r @ wvec3(wheel_p, c, w, L.AXIS)
        rest = wheel_p[c, w, L.REST]
        radius = wheel_p[c, w, L.RADIUS]
        hit, t, point, n, surface = raycast(heights, surfaces, cell, ox, oy, mount, axis, rest + radius)
        f = strut(c, w, wheel_p, wheel_s, wheel_o, mount, axis, hit, spring_length(hit, t, radius, rest), point, n,
                  surface, fresh, dt)
        force += f
        torque += (mount - pos).cross(f)
    return force, torque


@ti.func
def tire_stage(c, car_p: ti.template(), wheel_p: ti.template(), wheel_s: ti.template(), wheel_o: ti.template(),
               ctrl: ti.template(), surf_mu: ti.template(), pos, r, vel, omega, f_suspension, steer, heading, dt):
    """Throttle (§4.1), lateral (§4.3), then brake forces at the wheel centres; returns their
    sum and torque about the COM. steer [rad]: the steered wheels' angle; heading: their forward
    direction (cos, sin, 0) in the body frame."""
    mass = car_p[c, L.MASS]
    throttle = ctrl[c, L.THROTTLE]
    brake = ctrl[c, L.BRAKE]
    n_contact = 0.0
    for w in range(4):
        n_contact += wheel_o[c, w, L.CONTACT]
    share = mass / ti.max(n_contact, 1.0)  # each contacting wheel's share of the car's mass
    force = ti.Vector([0.0, 0.0, 0.0])
    torque = ti.Vector([0.0, 0.0, 0.0])
    for w in range(4):
        contact = wheel_o[c, w, L.CONTACT]
        steered = wheel_p[c, w, L.STEERED] != 0.0  # 0 or 1
        delta = ti.select(steered, steer, 0.0)
        n = wvec3(wheel_o, c, w, L.NORMAL)
        p = contact_forward(r @ ti.select(steered, heading, ti.Vector([1.0, 0.0, 0.0])), n)
        z = contact_lateral(n, p)
        arm = wvec3(wheel_o, c, w, L.CENTER) - pos
        v_point = vel + omega.cross(arm)
        load = wvec3(wheel_o, c, w, L.F_SUSPENSION).norm()
        surface = ti.max(ti.cast(wheel_o[c, w, L.SURFACE], ti.i32), 0)
        mu = wheel_p[c, w, L.FRICTION] * surf_mu[surface]
        f_thr = throttle_force(p, throttle, wheel_p[c, w, L.THROTTLE_K]) * (contact * wheel_p[c, w, L.POWERED])
        v_lat = v_point.dot(z)
        # The spec's law; the load is capped so the force never reverses the slip within a step.
        f_lat = lateral_force(z, v_lat, mu, ti.min(load, share / (mu * dt))) * contact
        set_wvec3(wheel_o, c, w, L.F_THROTTLE, f_thr)
        set_wvec3(wheel_o, c, w, L.F_LATERAL, f_lat)
        set_wvec3(wheel_o, c, w, L.FORWARD, p)
        wheel_o[c, w, L.GRIP] = mu * load
        wheel_o[c, w, L.STEER_ANGLE] = delta
        radius = wheel_p[c, w, L.RADIUS]
        rate = ti.select(contact > 0.0, v_point.dot(p) / radius, wheel_s[c, w, L.SPIN_RATE])
        wheel_s[c, w, L.SPIN_RATE] = rate
        wheel_s[c, w, L.SPIN] = ti.math.mod(wheel_s[c, w, L.SPIN] + rate * dt, TWO_PI)
        force += f_thr + f_lat
        torque += arm.cross(f_thr + f_lat)
    # Brakes hold against the velocity each wheel would have at the end of the step without them.
    accel = (f_suspension + force) / mass + ti.Vector([0.0, 0.0, -GRAVITY])
    f_brakes = ti.Vector([0.0, 0.0, 0.0])
    for w in range(4):
        p = wvec3(wheel_o, c, w, L.FORWARD)
        arm = wvec3(wheel_o, c, w, L.CENTER) - pos
        v_pred = (vel + omega.cross(arm) + accel * dt).dot(p)
        limit = ti.min(brake * wheel_p[c, w, L.BRAKE_MAX], wheel_o[c, w, L.GRIP])
        f_b = brake_force(p, v_pred, share, dt, limit) * wheel_o[c, w, L.CONTACT]
        set_wvec3(wheel_o, c, w, L.F_BRAKE, f_b)
        f_brakes += f_b
        torque += arm.cross(f_b)
    return force + f_brakes, torque


@ti.func
def finite(x):
    return ti.abs(x) < 1e30  # false for ±inf and NaN


@ti.func
def diverged(pos, q, vel, omega):
    """A state no car can be in: NaN/inf, or beyond the documented speed and spin bounds."""
    ok = True
    for k in ti.static(range(3)):
        ok = ok and finite(pos[k]) and finite(vel[k]) and finite(omega[k])
    for k in ti.static(range(4)):
        ok = ok and finite(q[k])
    return not (ok and vel.norm() < L.MAX_SPEED and omega.norm() < L.MAX_SPIN)


@ti.func
def clear_non_finite(wheel_o: ti.template(), c):
    """Zero a diverged car's non-finite wheel outputs, so no NaN reaches a recording."""
    for w in ti.static(range(4)):
        for k in range(L.WHEEL_O):
            if not finite(wheel_o[c, w, k]):
                wheel_o[c, w, k] = 0.0


@ti.func
def load_body(body: ti.template(), c):
    """A car's body state (pos, q, vel, omega) from the body buffer."""
    q = ti.Vector([body[c, L.QUAT], body[c, L.QUAT + 1], body[c, L.QUAT + 2], body[c, L.QUAT + 3]])
    return vec3(body, c, L.POS), q, vec3(body, c, L.VEL), vec3(body, c, L.OMEGA)


@ti.func
def store_body(body: ti.template(), c, pos, q, vel, omega):
    for k in ti.static(range(3)):
        body[c, L.POS + k] = pos[k]
        body[c, L.VEL + k] = vel[k]
        body[c, L.OMEGA + k] = omega[k]
    for k in ti.static(range(4)):
        body[c, L.QUAT + k] = q[k]


@ti.func
def chassis_contact(c, car_p: ti.template(), heights: ti.template(), surfaces: ti.template(),
                    surf_mu: ti.template(), cell, ox, oy, pos, r, vel, omega, dt):
    """The body box's contact force and torque (body.box_contact) with this car's parameters."""
    return box_contact(heights, surfaces, surf_mu, cell, ox, oy, pos, r, vel, omega, vec3(car_p, c, L.BOX_CENTER),
                       vec3(car_p, c, L.BOX_HALF), car_p[c, L.INV_MASS], vec3(car_p, c, L.INV_INERTIA),
                       car_p[c, L.CONTACT_K], car_p[c, L.CONTACT_C], dt)


@ti.func
def body_step(c, car_p: ti.template(), flags: ti.template(), wheel_o: ti.template(), pos, q, r, vel, omega,
              force, torque, dt):
    """The rigid-body step under the step's forces, and the car's flags after it: a state that
    diverged is not taken (the car is frozen at its last good state, its non-finite outputs
    zeroed). Returns (pos, q, vel, omega, diverged)."""
    pos2, q2, vel2, omega2 = integrate(pos, q, r, vel, omega, force, torque, car_p[c, L.INV_MASS],
                                       vec3(car_p, c, L.INERTIA), vec3(car_p, c, L.INV_INERTIA), dt)
    bad = diverged(pos2, q2, vel2, omega2)
    if bad:
        flags[c] |= L.DIVERGED
        clear_non_finite(wheel_o, c)
    else:
        pos, q, vel, omega = pos2, q2, vel2, omega2
        up_z = 1.0 - 2.0 * (q[0] * q[0] + q[1] * q[1])
        flags[c] = (flags[c] & ~(L.ROLLED | L.PLACED)) | ti.select(up_z < 0.0, L.ROLLED, 0)
    return pos, q, vel, omega, bad


@ti.kernel
def step_kernel(car_p: F2, wheel_p: F3, body: F2, wheel_s: F3, ctrl: F2, flags: I1, wheel_o: F3,
                heights: F2, surfaces: I2, surf_mu: F1,
                cell: ti.f32, ox: ti.f32, oy: ti.f32, dt: ti.f32, n_steps: ti.i32):
    x_max = ox + (heights.shape[0] - 1) * cell
    y_max = oy + (heights.shape[1] - 1) * cell
    for c in range(body.shape[0]):
        pos, q, vel, omega = load_body(body, c)
        # The controls hold for the whole launch: the steered wheels' direction is computed once.
        steer = ctrl[c, L.STEER] * car_p[c, L.MAX_STEER]
        heading = ti.Vector([ti.cos(steer), ti.sin(steer), 0.0])
        s = 0
        while s < n_steps and (flags[c] & (L.FROZEN | L.SIM)) == 0:  # sim cars: step_sim
            if pos[0] < ox or pos[0] > x_max or pos[1] < oy or pos[1] > y_max:
                flags[c] |= L.OFF_TERRAIN  # frozen from here on
            else:
                r = quat_to_matrix(q)
                fresh = (flags[c] & L.PLACED) != 0
                f_s, t_s = suspension_stage(c, wheel_p, wheel_s, wheel_o, heights, surfaces, cell, ox, oy, pos, r,
                                            fresh, dt)
                f_t, t_t = tire_stage(c, car_p, wheel_p, wheel_s, wheel_o, ctrl, surf_mu, pos, r, vel, omega, f_s,
                                      steer, heading, dt)
                f_b, t_b = chassis_contact(c, car_p, heights, surfaces, surf_mu, cell, ox, oy, pos, r, vel, omega, dt)
                pos, q, vel, omega, _bad = body_step(c, car_p, flags, wheel_o, pos, q, r, vel, omega,
                                                     f_s + f_t + f_b, t_s + t_t + t_b, dt)
            s += 1
        store_body(body, c, pos, q, vel, omega)


_compiled: dict = {}  # kernel → the key of its compiled instance
_prepared: dict = {}  # kernel → _Prepared, its launch context for the buffers last passed


class _Prepared:
    """A compiled kernel's launch context with its arguments set, kept for the next launch.

    Taichi's Python side rebuilds the launch context and converts every argument on every call
    (~5 µs per array, ~0.1-0.2 ms a launch here). Fleet.step passes the same buffers each time, so
    the context is built once; a later launch with the same buffer objects (checked by identity,
    through weak references: a freed buffer never matches) only sets the scalars again."""

    def __init__(self, prog, t_kernel):
        self.prog = prog
        self.ctx = t_kernel.make_launch_context()
        self.arrays = []  # (argument index, weak reference) of the array arguments
        self.scalars = []  # (argument index, setter, conversion) of the scalar arguments

    @classmethod
    def build(cls, kernel, t_kernel, args):
        """The context for these arguments, or None if one is not what it handles as Taichi
        would: C-contiguous NumPy buffers of the annotated dtype, plain numbers, no templates."""
        arguments = kernel._primal.arguments
        if len(arguments) != len(args):
            return None
        self = cls(ti.lang.impl.get_runtime().prog, t_kernel)
        for i, (a, v) in enumerate(zip(arguments, args)):
            kind = id(a.annotation)
            if isinstance(v, bool):
                return None
            if isinstance(a.annotation, NdarrayType):
                dtype = a.annotation.dtype
                if not (isinstance(v, np.ndarray) and v.flags.c_contiguous and dtype is not None
                        and v.dtype == np.dtype(ti.lang.util.to_numpy_type(dtype))):
                    return None
                self.ctx.set_arg_external_array_with_shape((i,), int(v.ctypes.data), v.nbytes, v.shape, 0)
                self.arrays.append((i, weakref.ref(v)))
            elif kind in primitive_types.real_type_ids and isinstance(v, (int, float, np.integer, np.floating)):
                self.scalars.append((i, self.ctx.set_arg_float, float))
            elif kind in primitive_types.integer_type_ids and isinstance(v, (int, np.integer)):
                self.scalars.append((i, self.ctx.set_arg_int, int))
            else:
                return None
        self.compiled = self.prog.compile_kernel(self.prog.config(), self.prog.get_device_caps(), t_kernel)
        return self

    def matches(self, args) -> bool:
        return all(ref() is args[i] for i, ref in self.arrays)

    def launch(self, args) -> None:
        for i, setter, conversion in self.scalars:
            setter((i,), conversion(args[i]))
        self.prog.launch_kernel(self.compiled, self.ctx)


def launch(kernel, *args) -> None:
    """``kernel(*args)``, minus Taichi's per-call work to find the compiled kernel and set up its
    arguments.

    Taichi looks the compiled kernel up from the arguments' types on every call (~0.35 ms here,
    as long as stepping a thousand cars takes): the first call compiles and remembers it, later
    calls launch it directly, through a launch context kept for the same buffers (_Prepared).
    The arguments' types never change (float32/int32 buffers of fixed dimensions, scalars), so
    neither would the lookup. Uses Taichi 1.7's Kernel internals (the version is pinned); falls
    back to a plain call if they are not there.
    """
    primal = getattr(kernel, "_primal", None)
    key = _compiled.get(kernel)
    if key is not None:
        t_kernel = primal.compiled_kernels[key]
        prepared = _prepared.get(kernel)
        if prepared is None or not prepared.matches(args):
            prepared = _prepared[kernel] = _Prepared.build(kernel, t_kernel, args)
            if prepared is None:
                primal.launch_kernel(t_kernel, *args)
                return
        prepared.launch(args)
        return
    kernel(*args)
    if primal is not None and hasattr(primal, "ensure_compiled") and hasattr(primal, "launch_kernel"):
        _compiled[kernel] = primal.ensure_compiled(*args)
