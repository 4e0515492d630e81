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


def _axle(w: int) -> str:
    return "front" if w < 2 else "rear"


def _contact_k(s: CarSpec) -> float:
    """[N/m] body-box contact stiffness per corner: a quarter of the car at CONTACT_OMEGA."""
    return s.mass * CONTACT_OMEGA**2 / 4


# Each column (or first of several) of car_p and what it holds for a spec s.
CAR_COLUMNS = (
    (L.MASS, lambda s: s.mass),
    (L.INV_MASS, lambda s: 1.0 / s.mass),
    (L.INERTIA, lambda s: np.array(s.principal_inertia)),
    (L.INV_INERTIA, lambda s: 1.0 / np.array(s.principal_inertia)),
    (L.BOX_HALF, lambda s: (s.body_length / 2, s.body_width / 2, s.body_height / 2)),
    (L.BOX_CENTER, lambda s: (-s.com_offset, 0.0, s.body_height / 2 - s.com_height)),
    (L.MAX_STEER, lambda s: math.radians(s.max_steer_deg)),
    (L.CONTACT_K, _contact_k),
    (L.CONTACT_C, lambda s: 2 * CONTACT_ZETA * math.sqrt(_contact_k(s) * s.mass / 4)),
)

# Each column of wheel_p and what it holds for wheel w (FL, FR, RL, RR) of a spec s.
WHEEL_COLUMNS = (
    (L.MOUNT, lambda s, w: (WHEEL_X[w] * s.wheelbase / 2 - s.com_offset,
                            WHEEL_Y[w] * s.axle("track", _axle(w)) / 2, s.mount_height - s.com_height)),
    (L.AXIS, lambda s, w: (0.0, WHEEL_Y[w] * math.sin(math.radians(s.axle("strut_angle_deg", _axle(w)))),
                           -math.cos(math.radians(s.axle("strut_angle_deg", _axle(w)))))),
    (L.REST, lambda s, w: s.axle("rest_length", _axle(w))),
    (L.TRAVEL, lambda s, w: s.axle("travel", _axle(w))),
    (L.SPRING, lambda s, w: s.axle("spring", _axle(w))),
    (L.DAMPER, lambda s, w: s.axle("damper", _axle(w))),
    (L.RADIUS, lambda s, w: s.axle("tire_radius", _axle(w))),
    (L.WIDTH, lambda s, w: s.axle("tire_width", _axle(w))),
    (L.FRICTION, lambda s, w: s.axle("friction", _axle(w))),
    (L.POWERED, lambda s, w: float(s.drive.powered[w])),
    (L.STEERED, lambda s, w: 1.0 if w < 2 else 0.0),
    (L.THROTTLE_K, lambda s, w: s.throttle_force or 0.0),  # None for sim cars (the engine drives them)
    (L.BRAKE_MAX, lambda s, w: s.brake_force),
    (L.BUMP_K, lambda s, w: s.mass / 4 * BUMP_OMEGA**2),
)


def _put(row: np.ndarray, col: int, value) -> None:
    value = np.asarray(value, np.float64)
    row[col:col + value.size] = value.ravel()


def pack_params(specs: Sequence[CarSpec]) -> tuple[np.ndarray, np.ndarray]:
    """The static buffers car_p (N, CAR_P) and wheel_p (N, 4, WHEEL_P) of a list of specs, column by
    column as CAR_COLUMNS and WHEEL_COLUMNS say (float64, stored as float32)."""
    specs, index = distinct(specs)
    car_p = np.zeros((len(specs), L.CAR_P), np.float64)
    wheel_p = np.zeros((len(specs), 4, L.WHEEL_P), np.float64)
    for i, s in enumerate(specs):
        for col, value in CAR_COLUMNS:
            _put(car_p[i], col, value(s))
        for w in range(4):
            for col, value in WHEEL_COLUMNS:
                _put(wheel_p[i, w], col, value(s, w))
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
