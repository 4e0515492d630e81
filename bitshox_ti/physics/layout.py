"""Column layouts of the fleet's packed struct-of-arrays buffers.

Every buffer is a float32 NumPy array with the car index first; per-wheel buffers are
``(n_cars, 4, columns)`` in wheel order FL, FR, RL, RR. Kernels take these few buffers as
arguments (not one array per quantity): a Taichi launch costs ~10 µs per array argument here.
Vectors are in world coordinates unless marked "body" (car frame: X forward, Y left, Z up,
origin at the centre of mass).
"""

from __future__ import annotations

# -- static per-car parameters: car_p (n_cars, CAR_P) --------------------------------------
MASS = 0  # [kg]
INV_MASS = 1  # [1/kg]
INV_INERTIA = 2  # 3 columns [1/(kg·m²)], principal, body axes
INERTIA = 5  # 3 columns [kg·m²]
BOX_HALF = 8  # 3 columns [m] half length, width, height of the body box
BOX_CENTER = 11  # 3 columns [m] box centre, body
MAX_STEER = 14  # [rad] front road-wheel angle at steer = ±1
CONTACT_K = 15  # [N/m] body-box contact stiffness per corner
CONTACT_C = 16  # [N·s/m] body-box contact damping per corner
CAR_P = 17

# -- static per-wheel parameters: wheel_p (n_cars, 4, WHEEL_P) -----------------------------
MOUNT = 0  # 3 columns [m] strut base, body
AXIS = 3  # 3 columns unit strut direction (base → wheel), body
REST = 6  # [m] L_rest
TRAVEL = 7  # [m] compression at the bump stop
SPRING = 8  # [N/m] s_k
DAMPER = 9  # [N·s/m] s_d
RADIUS = 10  # [m] tire radius
WIDTH = 11  # [m] tire width
FRICTION = 12  # tire μ
POWERED = 13  # 1.0 if the throttle drives this wheel
STEERED = 14  # 1.0 for the front (steered) wheels
THROTTLE_K = 15  # [N] k of spec §4.1
BRAKE_MAX = 16  # [N] brake force at full brake
BUMP_K = 17  # [N/m] bump-stop stiffness
WHEEL_P = 18

# -- dynamic body state: body (n_cars, BODY) ------------------------------------------------
POS = 0  # 3 columns [m] centre of mass
QUAT = 3  # 4 columns orientation, body → world, (x, y, z, w)
VEL = 7  # 3 columns [m/s]
OMEGA = 10  # 3 columns [rad/s] angular velocity
BODY = 13

# -- dynamic wheel state: wheel_s (n_cars, 4, WHEEL_S) --------------------------------------
LENGTH = 0  # [m] spring length of the previous step, L_{t-1} (spec §4.2)
SPIN = 1  # [rad] wheel spin angle, in [0, 2π)
SPIN_RATE = 2  # [rad/s] wheel angular velocity (the classic model rolls without slip)
WHEEL_S = 3

# -- controls: ctrl (n_cars, CTRL) ----------------------------------------------------------
THROTTLE = 0  # [0, 1]
BRAKE = 1  # [0, 1]
STEER = 2  # [-1, 1], +1 = full left
HANDBRAKE = 3  # [0, 1] (sim model)
GEAR = 4  # gear request (sim model): 0 automatic, −1 reverse, 1..n that gear
CTRL = 5

# -- car flags: flags (n_cars,) int32 bits --------------------------------------------------
OFF_TERRAIN = 1
ROLLED = 2
PLACED = 4  # just placed: the first step takes L_{t−1} = L_t (no damper kick from placing)
DIVERGED = 8  # its state became non-finite or absurd; frozen at the last good state
PARKED = 16  # waiting (e.g. for its start): not simulated until placed again
SIM = 32  # a sim-model car (static): the classic kernel skips it, the sim kernel steps it
ASIDE = 64  # parked out of the way (a start wave waiting for its slot): out of car-to-car contact
FROZEN = OFF_TERRAIN | DIVERGED | PARKED

# Bounds past which a car counts as diverged.
MAX_SPEED = 150.0  # [m/s] (540 km/h: no preset gets near it)
MAX_SPIN = 100.0  # [rad/s] body angular speed

# -- per-wheel outputs of the last step: wheel_o (n_cars, 4, WHEEL_O) -----------------------
CONTACT = 0  # 1.0 if the ray hit the ground
COMPRESSION = 1  # [m] C
F_SUSPENSION = 2  # 3 columns [N], applied at the strut base
F_LATERAL = 5  # 3 columns [N], at the wheel centre
F_THROTTLE = 8  # 3 columns [N], at the wheel centre
F_BRAKE = 11  # 3 columns [N], at the wheel centre
CENTER = 14  # 3 columns [m] wheel centre (the spring's end)
CONTACT_POINT = 17  # 3 columns [m]
NORMAL = 20  # 3 columns ground normal at the contact
SURFACE = 23  # surface id at the contact (−1 in the air)
STEER_ANGLE = 24  # [rad] road-wheel angle
FORWARD = 25  # 3 columns rolling direction p in the contact plane (spec §4.1)
GRIP = 28  # [N] μ·|F_suspension|, the tire's grip limit
WHEEL_O = 29

# == car-to-car contact (kernels/contact.py) =================================================
PARTNERS = 8  # cars a car remembers touching (to tell a contact begun from one going on)
EVENTS = 4  # contacts begun per car and launch that are kept with their other car and speed

# -- per-car contact outputs and the broad phase's verdict: contact (n_cars, CAR_CONTACT) ---
C_FORCE = 0  # 3 columns [N] the other cars' force on this car at the last step
C_TORQUE = 3  # 3 columns [N·m] their torque about its centre of mass
C_COUNT = 6  # other cars touching it at the last step
C_NEAR = 7  # 1.0: another car may reach it within this launch, so it steps one step at a time
C_EV_SPEED = 8  # EVENTS columns [m/s] closing speed of the contacts it began this launch
CAR_CONTACT = C_EV_SPEED + EVENTS

# -- per-car contact memory: touch (n_cars, CAR_TOUCH) int32 --------------------------------
T_PARTNER = 0  # PARTNERS columns: the cars in contact with it (touching, or touched and still within HOLD: kernels/broad_phase.py), then −1
T_EV_N = PARTNERS  # contacts it began this launch (all of them; the first EVENTS are kept)
T_EV_OTHER = PARTNERS + 1  # EVENTS columns: the other car of each
T_EV_STEP = PARTNERS + 1 + EVENTS  # EVENTS columns: the step of the launch it began in (0-based)
CAR_TOUCH = PARTNERS + 1 + 2 * EVENTS

# -- the broad phase's boxes: bounds (n_cars, CAR_BOUNDS) -------------------------------------
B_MIN = 0  # 3 columns [m] lower corner of the box the car's body may sweep within the launch
B_MAX = 3  # 3 columns [m] its upper corner
B_MOBILE = 6  # −1: out of contact (diverged), 0: an immovable obstacle (parked, frozen), 1: moving
B_SLACK = 7  # [m] how far its box may move beyond its velocity's sweep (spin, acceleration, rounding)
CAR_BOUNDS = 8
# The window boxes: window (n_cars, CAR_WINDOW), B_MIN ... B_SLACK over the window, then what each
# launch's check needs of the car as the window began (so that it reads this row and the body's):
W_OFFSET = 8  # 3 columns [m] the body box's centre from the centre of mass, world frame
W_EXTENT = 11  # 3 columns [m] the box's half extents along the world axes
W_QUAT = 14  # 4 columns the car's orientation (x, y, z, w)
W_REACH = 18  # [m] the farthest any point of its box is from its centre of mass
CAR_WINDOW = 20

# == the sim model (spec.CarModel.SIM) =======================================================
# Its buffers hold the sim cars only, one row per sim car in fleet order: row k is car
# sim_idx[k] (int32 (n_sim,)). Speeds in rad/s (the spec's rpm converted when packed).

# -- static per-car: sim_p (n_sim, SIM_P) ---------------------------------------------------
CURVE_N = 0  # number of torque-curve points
CURVE_SPEED = 1  # 16 columns [rad/s] engine speeds of the torque curve
CURVE_TORQUE = 17  # 16 columns [N·m] full-throttle torque
IDLE = 33  # [rad/s]
REDLINE = 34  # [rad/s] rev limiter
LAUNCH = 35  # [rad/s] clutch fully closed from here
SHIFT_UP = 36  # [rad/s]
SHIFT_DOWN = 37  # [rad/s]
ENGINE_INERTIA = 38  # [kg·m²]
ENGINE_BRAKE = 39  # [N·m] closed-throttle drag at the redline
CLUTCH_MAX = 40  # [N·m] clutch capacity
N_GEARS = 41  # forward gears
GEAR_RATIOS = 42  # 8 columns, forward gears
REVERSE = 50  # reverse ratio (positive)
FINAL_DRIVE = 51
SHIFT_TIME = 52  # [s]
EFFICIENCY = 53  # drivetrain efficiency
DIFF_FRONT = 54  # 3 columns: type (powertrain.DIFF_*), preload [N·m], (bias − 1)/(bias + 1)
DIFF_REAR = 57  # 3 columns, as DIFF_FRONT
DIFF_CENTRE = 60  # 3 columns, as DIFF_FRONT (AWD only)
ANTI_ROLL = 63  # 2 columns [N/m] front, rear
DRAG = 65  # [kg/m] ½·ρ·C_d·A
DOWNFORCE = 66  # [kg/m] ½·ρ·C_L·A
DOWNFORCE_FRONT = 67  # front axle's share
ABS = 68  # 1.0 with anti-lock brakes
CONTACT_SAMPLES = 69  # tire shape contact: 0 the single ray, n the circle on n sections
LOAD_SENSITIVITY = 70  # ε
SIM_P = 71

# -- static per-wheel: simw_p (n_sim, 4, SIMW_P) ---------------------------------------------
WHEEL_INERTIA = 0  # [kg·m²]
BRAKE_TORQUE = 1  # [N·m] at full brake: 2 × the axle's brake bias × brake_force × tire radius
HANDBRAKE_TORQUE = 2  # [N·m] at full handbrake (rear wheels)
NOMINAL_LOAD = 3  # [N] F_z0: the static load on level ground
DRIVE_SHARE = 4  # k_w: the wheel's share of the driveline torque (and weight of its speed)
SIMW_P = 5

# -- dynamic per-car: sim_s (n_sim, SIM_S) ---------------------------------------------------
ENGINE_SPEED = 0  # [rad/s]
GEAR_NOW = 1  # engaged gear: −1 reverse, 0 neutral (also while shifting), 1..n
GEAR_NEXT = 2  # the gear a shift in progress engages
SHIFT_LEFT = 3  # [s] of the shift in progress
SIM_S = 4

# -- per-car outputs of the last step: sim_o (n_sim, SIM_O) ----------------------------------
RPM = 0  # [rpm] engine speed
GEAR_O = 1  # engaged gear, as GEAR_NOW
CLUTCH = 2  # engagement in [0, 1]
ENGINE_TORQUE = 3  # [N·m]
SIM_O = 4

# -- per-wheel outputs of the last step: simw_o (n_sim, 4, SIMW_O) ---------------------------
SLIP_RATIO = 0  # κ
SLIP_ANGLE = 1  # [rad] α
F_LONG = 2  # [N] tire force along p (drive > 0, braking < 0)
F_LAT = 3  # [N] tire force along z (left > 0)
DRIVE_TORQUE = 4  # [N·m] from the driveline
RESIST_TORQUE = 5  # [N·m] brakes, handbrake and rolling resistance applied (signed, against the spin)
V_X = 6  # [m/s] wheel centre velocity along p (predicted for the step's end without tire forces)
V_Y = 7  # [m/s] and along z
SECANT = 8  # [N] the tire curve's secant F(s)/s at the step's start slip
J_EFF = 9  # [kg·m²] the wheel's inertia plus the tire's implicit term, Δt·r²·S/V
SIMW_O = 10

# -- tire table: tire_tab (n_surfaces, TIRE_T), from surfaces.MAGIC_FORMULA ------------------
MF_B = 0
MF_C = 1
MF_D = 2
MF_E = 3
MF_PEAK = 4  # the slip at the curve's peak
ROLLING = 5  # c_rr
TIRE_T = 6
