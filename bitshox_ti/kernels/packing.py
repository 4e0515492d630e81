"""The kernels' static parameter buffers from car specs: car_p and wheel_p for every car, sim_p and
simw_p for the sim model's (columns in ``bitshox_ti.physics.layout``). Cars that share a spec object
share its packing."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..model.spec import CarSpec, DiffType
from ..physics import layout as L
from ..physics.aero import AIR_DENSITY
from ..physics.body import CONTACT_OMEGA, CONTACT_ZETA
from ..physics.figures import BUMP_OMEGA, RPM, axle_loads, distinct

WHEEL_X = (1.0, 1.0, -1.0, -1.0)  # front/rear sign of each wheel, order FL, FR, RL, RR
WHEEL_Y = (1.0, -1.0, 1.0, -1.0)  # left/right sign


def pack_params(specs: Sequence[CarSpec]) -> tuple[np.ndarray, np.ndarray]:
    """The static buffers car_p (N, CAR_P) and wheel_p (N, 4, WHEEL_P) of a list of specs."""
    specs, index = distinct(specs)
    n = len(specs)
    car_p = np.zeros((n, L.CAR_P), np.float64)
    wheel_p = np.zeros((n, 4, L.WHEEL_P), np.float64)
    for i, s in enumerate(specs):
        inertia = np.array(s.principal_inertia)
        car_p[i, L.MASS] = s.mass
        car_p[i, L.INV_MASS] = 1.0 / s.mass
        car_p[i, L.INERTIA:L.INERTIA + 3] = inertia
        car_p[i, L.INV_INERTIA:L.INV_INERTIA + 3] = 1.0 / inertia
        car_p[i, L.BOX_HALF:L.BOX_HALF + 3] = (s.body_length / 2, s.body_width / 2, s.body_height / 2)
        car_p[i, L.BOX_CENTER:L.BOX_CENTER + 3] = (-s.com_offset, 0.0, s.body_height / 2 - s.com_height)
        car_p[i, L.MAX_STEER] = math.radians(s.max_steer_deg)
        k = s.mass * CONTACT_OMEGA**2 / 4
        car_p[i, L.CONTACT_K] = k
        car_p[i, L.CONTACT_C] = 2 * CONTACT_ZETA * math.sqrt(k * s.mass / 4)
        powered = s.drive.powered
        for w in range(4):
            axle = "front" if w < 2 else "rear"
            a = lambda f: s.axle(f, axle)  # noqa: E731
            track = s.track_front if w < 2 else s.track_rear
            angle = math.radians(a("strut_angle_deg"))
            wp = wheel_p[i, w]
            wp[L.MOUNT:L.MOUNT + 3] = (WHEEL_X[w] * s.wheelbase / 2 - s.com_offset, WHEEL_Y[w] * track / 2,
                                       s.mount_height - s.com_height)
            wp[L.AXIS:L.AXIS + 3] = (0.0, WHEEL_Y[w] * math.sin(angle), -math.cos(angle))
            wp[L.REST] = a("rest_length")
            wp[L.TRAVEL] = a("travel")
            wp[L.SPRING] = a("spring")
            wp[L.DAMPER] = a("damper")
            wp[L.RADIUS] = a("tire_radius")
            wp[L.WIDTH] = a("tire_width")
            wp[L.FRICTION] = a("friction")
            wp[L.POWERED] = float(powered[w])
            wp[L.STEERED] = 1.0 if w < 2 else 0.0
            wp[L.THROTTLE_K] = s.throttle_force or 0.0  # None for sim cars (the engine drives them)
            wp[L.BRAKE_MAX] = s.brake_force
            wp[L.BUMP_K] = s.mass / 4 * BUMP_OMEGA**2
    return car_p.astype(np.float32)[index], wheel_p.astype(np.float32)[index]


DIFF_CODE = {DiffType.OPEN: 0, DiffType.LOCKED: 1, DiffType.LSD: 2}  # powertrain.DIFF_*


def pack_sim_params(specs: Sequence[CarSpec]) -> tuple[np.ndarray, np.ndarray]:
    """The sim model's static buffers sim_p (M, SIM_P) and simw_p (M, 4, SIMW_P) of sim specs."""
    specs, index = distinct(specs)
    sim_p = np.zeros((len(specs), L.SIM_P), np.float64)
    simw_p = np.zeros((len(specs), 4, L.SIMW_P), np.float64)
    for i, s in enumerate(specs):
        p = sim_p[i]
        n = len(s.engine_rpm)
        p[L.CURVE_N] = n
        p[L.CURVE_SPEED:L.CURVE_SPEED + n] = np.array(s.engine_rpm) * RPM
        p[L.CURVE_TORQUE:L.CURVE_TORQUE + n] = s.engine_torque
        for col, rpm in ((L.IDLE, s.idle_rpm), (L.REDLINE, s.redline_rpm), (L.LAUNCH, s.launch_rpm),
                         (L.SHIFT_UP, s.shift_up_rpm), (L.SHIFT_DOWN, s.shift_down_rpm)):
            p[col] = rpm * RPM
        p[L.ENGINE_INERTIA] = s.engine_inertia
        p[L.ENGINE_BRAKE] = s.engine_brake_torque
        p[L.CLUTCH_MAX] = s.clutch_torque
        p[L.N_GEARS] = len(s.gear_ratios)
        p[L.GEAR_RATIOS:L.GEAR_RATIOS + len(s.gear_ratios)] = s.gear_ratios
        p[L.REVERSE] = s.reverse_ratio
        p[L.FINAL_DRIVE] = s.final_drive
        p[L.SHIFT_TIME] = s.shift_time
        p[L.EFFICIENCY] = s.drivetrain_efficiency
        front, rear = s.drive.powered[0], s.drive.powered[2]
        for col, name, driven in ((L.DIFF_FRONT, "front", front), (L.DIFF_REAR, "rear", rear),
                                  (L.DIFF_CENTRE, "centre", front and rear)):
            bias = getattr(s, f"diff_{name}_bias")
            if driven:  # an undriven axle has no differential to lock
                p[col:col + 3] = (DIFF_CODE[getattr(s, f"diff_{name}")], getattr(s, f"diff_{name}_preload"),
                                  (bias - 1) / (bias + 1))
        p[L.ANTI_ROLL:L.ANTI_ROLL + 2] = (s.anti_roll_front, s.anti_roll_rear)
        p[L.DRAG] = 0.5 * AIR_DENSITY * s.drag_area
        p[L.DOWNFORCE] = 0.5 * AIR_DENSITY * s.downforce_area
        p[L.DOWNFORCE_FRONT] = s.downforce_front
        p[L.ABS] = float(s.abs)
        p[L.CONTACT_SAMPLES] = s.contact_samples
        p[L.LOAD_SENSITIVITY] = s.tire_load_sensitivity
        split = s.centre_split if (front and rear) else (1.0 if front else 0.0)
        loads = axle_loads(s)
        for w in range(4):
            axle = "front" if w < 2 else "rear"
            wp = simw_p[i, w]
            wp[L.WHEEL_INERTIA] = s.axle("wheel_inertia", axle)
            bias = s.brake_bias_front if w < 2 else 1.0 - s.brake_bias_front
            wp[L.BRAKE_TORQUE] = 2.0 * bias * s.brake_force * s.axle("tire_radius", axle)
            wp[L.HANDBRAKE_TORQUE] = s.handbrake_torque if w >= 2 else 0.0
            wp[L.NOMINAL_LOAD] = loads[w // 2]
            wp[L.DRIVE_SHARE] = 0.5 * (split if w < 2 else 1.0 - split)
    return sim_p.astype(np.float32)[index], simw_p.astype(np.float32)[index]
