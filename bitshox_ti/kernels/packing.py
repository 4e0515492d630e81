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
from ..physics.powertrain import DIFF_LOCKED, DIFF_LSD, DIFF_OPEN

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


def _pack(specs: Sequence[CarSpec], car_columns, car_width: int, wheel_columns, wheel_width: int):
    """A per-car buffer (N, car_width) and a per-wheel buffer (N, 4, wheel_width) filled column by
    column from the tables, in float64 and stored as float32; cars that share a spec share its rows."""
    specs, index = distinct(specs)
    car = np.zeros((len(specs), car_width), np.float64)
    wheel = np.zeros((len(specs), 4, wheel_width), np.float64)
    for i, s in enumerate(specs):
        for col, value in car_columns:
            _put(car[i], col, value(s))
        for w in range(4):
            for col, value in wheel_columns:
                _put(wheel[i, w], col, value(s, w))
    return car.astype(np.float32)[index], wheel.astype(np.float32)[index]


def pack_params(specs: Sequence[CarSpec]) -> tuple[np.ndarray, np.ndarray]:
    """The static buffers car_p (N, CAR_P) and wheel_p (N, 4, WHEEL_P) of a list of specs, column by
    column as CAR_COLUMNS and WHEEL_COLUMNS say."""
    return _pack(specs, CAR_COLUMNS, L.CAR_P, WHEEL_COLUMNS, L.WHEEL_P)


DIFF_CODE = {DiffType.OPEN: DIFF_OPEN, DiffType.LOCKED: DIFF_LOCKED, DiffType.LSD: DIFF_LSD}


def _driven(s: CarSpec, axle: str) -> bool:
    front, rear = s.drive.powered[0], s.drive.powered[2]
    return {"front": front, "rear": rear, "centre": front and rear}[axle]


def _diff(axle: str):
    """A differential's three columns: type (powertrain.DIFF_*), preload [N·m], (bias − 1)/(bias + 1);
    zeros on an undriven axle, which has no differential to lock."""
    def value(s: CarSpec):
        if not _driven(s, axle):
            return (0.0, 0.0, 0.0)
        bias = getattr(s, f"diff_{axle}_bias")
        return DIFF_CODE[getattr(s, f"diff_{axle}")], getattr(s, f"diff_{axle}_preload"), (bias - 1) / (bias + 1)
    return value


def _front_split(s: CarSpec) -> float:
    """The front axle's share of the driveline torque."""
    front, rear = s.drive.powered[0], s.drive.powered[2]
    return s.centre_split if (front and rear) else (1.0 if front else 0.0)


# Each column (or first of several) of sim_p and what it holds for a sim spec s; speeds in rad/s.
SIM_COLUMNS = (
    (L.CURVE_N, lambda s: len(s.engine_rpm)),
    (L.CURVE_SPEED, lambda s: np.array(s.engine_rpm) * RPM),
    (L.CURVE_TORQUE, lambda s: s.engine_torque),
    (L.IDLE, lambda s: s.idle_rpm * RPM),
    (L.REDLINE, lambda s: s.redline_rpm * RPM),
    (L.LAUNCH, lambda s: s.launch_rpm * RPM),
    (L.SHIFT_UP, lambda s: s.shift_up_rpm * RPM),
    (L.SHIFT_DOWN, lambda s: s.shift_down_rpm * RPM),
    (L.ENGINE_INERTIA, lambda s: s.engine_inertia),
    (L.ENGINE_BRAKE, lambda s: s.engine_brake_torque),
    (L.CLUTCH_MAX, lambda s: s.clutch_torque),
    (L.N_GEARS, lambda s: len(s.gear_ratios)),
    (L.GEAR_RATIOS, lambda s: s.gear_ratios),
    (L.REVERSE, lambda s: s.reverse_ratio),
    (L.FINAL_DRIVE, lambda s: s.final_drive),
    (L.SHIFT_TIME, lambda s: s.shift_time),
    (L.EFFICIENCY, lambda s: s.drivetrain_efficiency),
    (L.DIFF_FRONT, _diff("front")),
    (L.DIFF_REAR, _diff("rear")),
    (L.DIFF_CENTRE, _diff("centre")),
    (L.ANTI_ROLL, lambda s: (s.anti_roll_front, s.anti_roll_rear)),
    (L.DRAG, lambda s: 0.5 * AIR_DENSITY * s.drag_area),
    (L.DOWNFORCE, lambda s: 0.5 * AIR_DENSITY * s.downforce_area),
    (L.DOWNFORCE_FRONT, lambda s: s.downforce_front),
    (L.ABS, lambda s: float(s.abs)),
    (L.CONTACT_SAMPLES, lambda s: s.contact_samples),
    (L.LOAD_SENSITIVITY, lambda s: s.tire_load_sensitivity),
)

# Each column of simw_p and what it holds for wheel w (FL, FR, RL, RR) of a sim spec s.
SIM_WHEEL_COLUMNS = (
    (L.WHEEL_INERTIA, lambda s, w: s.axle("wheel_inertia", _axle(w))),
    (L.BRAKE_TORQUE, lambda s, w: 2.0 * (s.brake_bias_front if w < 2 else 1.0 - s.brake_bias_front)
     * s.brake_force * s.axle("tire_radius", _axle(w))),
    (L.HANDBRAKE_TORQUE, lambda s, w: s.handbrake_torque if w >= 2 else 0.0),
    (L.NOMINAL_LOAD, lambda s, w: axle_loads(s)[w // 2]),
    (L.DRIVE_SHARE, lambda s, w: 0.5 * (_front_split(s) if w < 2 else 1.0 - _front_split(s))),
)


def pack_sim_params(specs: Sequence[CarSpec]) -> tuple[np.ndarray, np.ndarray]:
    """The sim model's static buffers sim_p (M, SIM_P) and simw_p (M, 4, SIMW_P) of sim specs, column
    by column as SIM_COLUMNS and SIM_WHEEL_COLUMNS say."""
    return _pack(specs, SIM_COLUMNS, L.SIM_P, SIM_WHEEL_COLUMNS, L.SIMW_P)
