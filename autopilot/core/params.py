"""The parameter table, and the store that validates, persists and announces changes.

One table, as PX4's module.yaml and ArduPilot's @Param docs: name (at most 16 characters, the MAVLink
limit), type, default, range, unit, one-line doc. Names are PX4's where the meaning *and the unit* are
PX4's, so QGroundControl's tuning pages show them correctly; that is why rate limits and tilt limits
are in degrees here. ``vehicle.py`` converts to SI in one place when it hands gains to controllers.

The store persists in QGroundControl's ``.params`` text format (one file format for state and for
import/export), written atomically: a temp file, fsync, rename.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

INT32 = "INT32"
REAL32 = "REAL32"
# MAV_PARAM_TYPE values, used by the .params format and the MAVLink edge.
MAV_PARAM_TYPE = {INT32: 6, REAL32: 9}

# A parameter's value: an int for INT32, a float for REAL32. Spelled as the union, not float (which mypy lets an int
# pass as): compiled (tools/build_compiled.py), a value typed float is converted on the way (500 -> 500.0), and an
# INT32 would read back a float there but an int in pure Python.
Value = int | float


class Param(NamedTuple):
    name: str
    type: str  # INT32 or REAL32
    default: Value
    min: Value
    max: Value
    unit: str
    doc: str


def _p(name: str, typ: str, default: Value, lo: Value, hi: Value, unit: str, doc: str) -> Param:
    return Param(name, typ, default, lo, hi, unit, doc)


R, I = REAL32, INT32
N_OUTPUTS = 8  # PWM outputs MAIN 1..8, as PX4's SITL: 1..4 the motors, 5..8 spare (PWM_MAIN_FUNCn)

TABLE: tuple[Param, ...] = (
    # --- loop -------------------------------------------------------------------------------------
    _p("LOOP_HZ", I, 250, 50, 1000, "Hz", "Main loop rate: sensors, estimator, attitude and rate control, mixer"),
    _p("POS_LOOP_HZ", I, 50, 10, 250, "Hz", "Position controller rate; must divide LOOP_HZ"),
    # --- estimation -------------------------------------------------------------------------------
    # The range is what flies (python -m tools.experiments --seeds 0:8 --robustness): at 0.3 the square fails on every
    # seed and position hold is 1.9 m; at 1 no experiment finishes. At 0.1 everything flies, worse (hold 0.9 m).
    _p("ATT_BETA", R, 0.015, 0.0, 0.1, "rad/s", "Madgwick filter gain: weight of accel/mag correction against gyro"),
    _p("ATT_BETA_INIT", R, 2.0, 0.0, 10.0, "rad/s", "Madgwick gain for the first ATT_INIT_TIME seconds"),
    _p("ATT_INIT_TIME", R, 0.5, 0.0, 10.0, "s", "Time the initial attitude is formed from the accelerometer"),
    _p("ATT_USE_MAG", I, 1, 0, 1, "", "1: MARG Madgwick (magnetometer for heading); 0: IMU-only variant"),
    _p("ATT_ACC_COMP", I, 1, 0, 1, "",
       "Remove the vehicle's acceleration (position estimate; GNSS: the fixes' velocity slope) before Madgwick"),
    _p("ATT_W_GYRO_BIAS", R, 0.25, 0.0, 5.0, "rad/s",
       "In-flight gyro-bias learning: natural frequency of its PI loop on the raw accel and mag (0: off)"),
    _p("ATT_BIAS_MAX", R, 0.2, 0.0, 1.0, "rad/s", "Largest gyro bias learned in flight, per axis"),
    _p("ATT_MAG_DECL", R, 0.0, -180.0, 180.0, "deg", "Magnetic declination, east positive (PX4 EKF2_MAG_DECL)"),
    # The second attitude estimators (plug-ins mahony and vqf; autopilot/core/slots.py).
    _p("ATT_MAHONY_KP", R, 0.2, 0.0, 10.0, "rad/s",
       "Mahony filter: accelerometer correction gain, 1/time constant (as PX4's ATT_W_ACC)"),
    _p("ATT_MAHONY_KI", R, 0.1, 0.0, 5.0, "1/s",
       "Mahony filter: gyro-bias integral gain on its correction (as PX4's ATT_W_GYRO_BIAS; 0: no integral)"),
    _p("ATT_MAHONY_KMAG", R, 0.1, 0.0, 10.0, "rad/s",
       "Mahony filter: heading correction gain per rad of magnetometer heading error (as PX4's ATT_W_MAG)"),
    _p("ATT_VQF_TAU_ACC", R, 3.0, 0.05, 30.0, "s", "VQF filter: accelerometer (inclination) correction time constant"),
    _p("ATT_VQF_TAU_MAG", R, 9.0, 0.05, 60.0, "s", "VQF filter: magnetometer (heading) correction time constant"),
    _p("ATT_VQF_BIAS", I, 0, 0, 1, "",
       "VQF filter: 1 its own gyro-bias estimation (rest and motion); 0 off, the vehicle's observer does it"),
    _p("CAL_GYRO_TIME", R, 1.0, 0.0, 10.0, "s", "Gyro-bias calibration at start-up (vehicle must be still)"),
    _p("CAL_GYRO_MAXDEV", R, 0.05, 0.001, 1.0, "rad/s", "Gyro spread above which start-up calibration refuses"),
    # Gyro scale (the MPU-6050's sensitivity is +-3 %): corrected = (raw - bias) * scale, per axis, measured during the
    # magnetometer calibration's turns (the integrated gyro against the calibrated compass's angle). PX4 had these
    # names until v1.9, always 1; it has no calibration that sets them.
    *(_p(f"CAL_GYRO0_{a}SCALE", R, 1.0, 0.8, 1.2, "", f"Gyro {a.lower()} scale (the magnetometer calibration's turns)")
      for a in "XYZ"),
    # Accelerometer calibration (PX4's): corrected = (raw - offset) * scale, per axis, before anything else reads it.
    *(_p(f"CAL_ACC0_{a}OFF", R, 0.0, -20.0, 20.0, "m/s^2", f"Accelerometer {a.lower()} offset (six-side calibration)")
      for a in "XYZ"),
    *(_p(f"CAL_ACC0_{a}SCALE", R, 1.0, 0.5, 1.5, "", f"Accelerometer {a.lower()} scale (six-side calibration)")
      for a in "XYZ"),
    # The accelerometer's alignment with the gyro (ours; PX4 keeps no accel cross-axis terms): corrected = K c, c the
    # six-side corrected sample, K = I + these off the diagonal (MXY: row x, column y). The magnetometer calibration
    # measures them: on each side its turn's axis, integrated by the gyro, is the vertical the still accelerometer
    # reads, so the accel's cross-axis terms and misalignment relative to the gyro show (estimation/mag_cal.py).
    *(_p(f"CAL_ACC0_M{r}{c}", R, 0.0, -0.1, 0.1, "", f"Accel alignment term {r.lower()}{c.lower()} (mag calibration)")
      for r, c in ("XY", "XZ", "YX", "YZ", "ZX", "ZY")),
    # The gyro's symmetric cross-axis terms (ours; PX4 has none): corrected = K g, g bias- and scale-corrected, K = I +
    # these off the diagonal; measured by the magnetometer calibration's turns against the calibrated compass.
    *(_p(f"CAL_GYRO0_M{r}{c}", R, 0.0, -0.1, 0.1, "", f"Gyro cross-axis term {r.lower()}{c.lower()} (mag calibration)")
      for r, c in ("XY", "XZ", "YX", "YZ", "ZX", "ZY")),
    # Magnetometer calibration (PX4's): corrected = W (raw - offset), W symmetric (scales on, ODIAG off the diagonal).
    *(_p(f"CAL_MAG0_{a}OFF", R, 0.0, -2.0, 2.0, "gauss", f"Magnetometer {a.lower()} offset (hard iron)")
      for a in "XYZ"),
    *(_p(f"CAL_MAG0_{a}SCALE", R, 1.0, 0.5, 1.5, "", f"Magnetometer {a.lower()} scale (soft iron)") for a in "XYZ"),
    *(_p(f"CAL_MAG0_{a}ODIAG", R, 0.0, -0.5, 0.5, "", f"Magnetometer off-diagonal {pair} (soft iron)")
      for a, pair in zip("XYZ", ("xy", "xz", "yz"), strict=True)),
    _p("CAL_BARO0_OFF", R, 0.0, -5000.0, 5000.0, "Pa", "Barometer pressure offset (baro calibration against GNSS)"),
    _p("SENS_BOARD_X_OFF", R, 0.0, -45.0, 45.0, "deg", "Board roll offset on the airframe (level horizon calibration)"),
    _p("SENS_BOARD_Y_OFF", R, 0.0, -45.0, 45.0, "deg", "Board pitch offset on the airframe (level calibration)"),
    _p("EST_ACC_NOISE", R, 0.35, 0.01, 10.0, "m/s^2/rtHz", "Accelerometer noise density fed to the position filter"),
    _p("EST_ACC_BIAS_NS", R, 0.01, 0.0, 1.0, "m/s^3/rtHz", "Accelerometer bias random walk in the position filter"),
    _p("EST_POS_NOISE", R, 0.0, 0.0, 100.0, "m", "Position-fix noise; 0: use the fix's own accuracy"),
    _p("EST_BARO_NOISE", R, 0.5, 0.01, 100.0, "m", "Barometric altitude noise"),
    _p("EST_POS_DELAY", R, 0.0, 0.0, 1.0, "s", "Extra delay of position fixes beyond their timestamps"),
    _p("EST_USE_BARO", I, 1, 0, 1, "", "Fuse the barometer into the altitude estimate"),
    _p("EST_GNSS_HB_NS", R, 0.13, 0.0, 10.0, "m/rts",
       "GNSS height bias random walk when the baro is the height reference (PX4's gps_hgt_bias_nsd)"),
    _p("EST_EV_HB_NS", R, 0.005, 0.0, 10.0, "m/rts",
       "Vision (mocap) height bias random walk when the baro is the height reference"),
    _p("EKF2_GPS_P_GATE", R, 5.0, 1.0, 10.0, "SD",
       "Gate of a position fix (GNSS or vision) and of the baro: innovation in sigmas of its variance"),
    _p("EKF2_GPS_V_GATE", R, 5.0, 1.0, 10.0, "SD", "Gate of a fix's velocity: innovation in sigmas of its variance"),
    # PX4's EKF2 resets onto the GNSS after its fixes have been refused for reset_timeout_max (7 s, not a parameter);
    # our filter has no heading state, so its dead reckoning errs faster than EKF2's and it resets sooner.
    _p("EST_FIX_RESET_S", R, 1.0, 0.2, 10.0, "s",
       "Position fixes refused this long: position and velocity reset onto them (dead reckoning meanwhile)"),
    _p("EST_FIX_RESET_M", R, 20.0, 1.0, 1000.0, "m",
       "Largest horizontal disagreement a reset accepts; a fix further off is declared failed, not flown to"),
    # 15, not 10: the GNSS velocity's own heading errs by 2-3 deg (at 10 one reset fired on 8 deg of true error, a
    # calibrated compass holding it), and the calibrated compass's worst in a 260 s mission is 8 deg.
    _p("EST_GNSS_YAW_RST", R, 15.0, 0.0, 90.0, "deg",
       "Heading reset when the GNSS velocity finds the heading this far off in flight (0: never; PX4's EKF-GSF)"),
    # --- rate control (PX4 names and units) ---------------------------------------------------------
    _p("MC_ROLLRATE_P", R, 0.15, 0.0, 2.0, "", "Roll rate P: torque per rad/s of error"),
    _p("MC_ROLLRATE_I", R, 0.2, 0.0, 5.0, "", "Roll rate I"),
    _p("MC_ROLLRATE_D", R, 0.003, 0.0, 0.2, "", "Roll rate D (on measurement)"),
    _p("MC_RR_INT_LIM", R, 0.3, 0.0, 1.0, "", "Roll rate integrator limit (torque)"),
    _p("MC_PITCHRATE_P", R, 0.15, 0.0, 2.0, "", "Pitch rate P: torque per rad/s of error"),
    _p("MC_PITCHRATE_I", R, 0.2, 0.0, 5.0, "", "Pitch rate I"),
    _p("MC_PITCHRATE_D", R, 0.003, 0.0, 0.2, "", "Pitch rate D (on measurement)"),
    _p("MC_PR_INT_LIM", R, 0.3, 0.0, 1.0, "", "Pitch rate integrator limit (torque)"),
    _p("MC_YAWRATE_P", R, 0.6, 0.0, 5.0, "", "Yaw rate P: torque per rad/s of error"),
    _p("MC_YAWRATE_I", R, 0.3, 0.0, 5.0, "", "Yaw rate I"),
    _p("MC_YAWRATE_D", R, 0.0, 0.0, 0.5, "", "Yaw rate D (on measurement)"),
    _p("MC_YR_INT_LIM", R, 0.3, 0.0, 1.0, "", "Yaw rate integrator limit (torque)"),
    _p("IMU_DGYRO_CUTOFF", R, 30.0, 1.0, 200.0, "Hz", "Low-pass cutoff of the rate controllers' D term"),
    _p("MC_ROLLRATE_MAX", R, 220.0, 0.0, 1800.0, "deg/s", "Largest roll rate the angle loop may ask"),
    _p("MC_PITCHRATE_MAX", R, 220.0, 0.0, 1800.0, "deg/s", "Largest pitch rate the angle loop may ask"),
    _p("MC_YAWRATE_MAX", R, 200.0, 0.0, 1800.0, "deg/s", "Largest yaw rate the heading loop may ask"),
    _p("MC_ACRO_R_MAX", R, 360.0, 0.0, 1800.0, "deg/s", "Acro: roll rate at full stick"),
    _p("MC_ACRO_P_MAX", R, 360.0, 0.0, 1800.0, "deg/s", "Acro: pitch rate at full stick"),
    _p("MC_ACRO_Y_MAX", R, 180.0, 0.0, 1800.0, "deg/s", "Acro: yaw rate at full stick"),
    # --- attitude control -----------------------------------------------------------------------------
    _p("MC_ROLL_P", R, 6.5, 0.0, 20.0, "1/s", "Roll angle P: rate setpoint per rad of error"),
    _p("MC_PITCH_P", R, 6.5, 0.0, 20.0, "1/s", "Pitch angle P: rate setpoint per rad of error"),
    _p("MC_YAW_WEIGHT", R, 0.4, 0.0, 1.0, "", "Heading error's weight while roll/pitch errors are large (yaw last)"),
    _p("MC_YAW_P", R, 2.8, 0.0, 10.0, "1/s", "Heading P: yaw rate setpoint per rad of error"),
    _p("MPC_MAN_TILT_MAX", R, 35.0, 0.0, 90.0, "deg", "Stabilized/altitude modes: tilt at full stick"),
    _p("MPC_MAN_Y_MAX", R, 150.0, 0.0, 400.0, "deg/s", "Manual modes: yaw rate at full stick"),
    # --- position control: the paper's PIDs on position -------------------------------------------
    # PX4's MPC_XY_P: horizontal speed asked per metre of position error. Our loop turns position error straight into
    # tilt (the paper's PID) with POS_XY_D as its velocity gain, so the tilt per metre is MPC_XY_P * POS_XY_D: the
    # same loop as PX4's position-then-velocity cascade, and the paper's 0.25 rad/m at the defaults (to 1e-7:
    # 0.25 / 0.45 in the 7 digits a float32 carries, so a ground station's round trip of the table changes nothing).
    _p("MPC_XY_P", R, 0.5555556, 0.0, 2.0, "1/s",
       "Horizontal position P: speed asked per metre of error (tilt per metre: MPC_XY_P * POS_XY_D)"),
    _p("POS_XY_I", R, 0.05, 0.0, 5.0, "rad/(m s)", "Horizontal position I"),
    _p("POS_XY_D", R, 0.45, 0.0, 5.0, "rad/(m/s)", "Horizontal velocity gain: tilt per m/s of speed error"),
    _p("POS_XY_I_LIM", R, 0.1, 0.0, 1.0, "rad", "Horizontal position integrator limit (tilt)"),
    _p("POS_Z_P", R, 0.25, 0.0, 5.0, "1/m", "Altitude P: thrust fraction per metre of error"),
    _p("POS_Z_I", R, 0.08, 0.0, 5.0, "1/(m s)", "Altitude I"),
    _p("POS_Z_D", R, 0.25, 0.0, 5.0, "1/(m/s)", "Altitude D (on vertical velocity)"),
    _p("POS_Z_I_LIM", R, 0.2, 0.0, 1.0, "", "Altitude integrator limit (thrust fraction)"),
    _p("MPC_THR_HOVER", R, 0.6, 0.1, 0.8, "", "Hover thrust fraction: feed-forward of the altitude PID"),
    _p("MPC_THR_MIN", R, 0.08, 0.0, 0.5, "", "Lowest collective thrust in controlled flight"),
    _p("MPC_THR_MAX", R, 0.95, 0.5, 1.0, "", "Highest collective thrust"),
    _p("MPC_TILTMAX_AIR", R, 30.0, 1.0, 80.0, "deg", "Largest tilt the position controller commands"),
    _p("MPC_THR_XY_MARG", R, 0.3, 0.0, 0.5, "", "Thrust kept for horizontal control when vertical takes MPC_THR_MAX"),
    _p("MPC_YAWRAUTO_ACC", R, 60.0, 5.0, 1800.0, "deg/s^2", "Yaw deceleration a heading step is planned to stop with"),
    _p("MPC_YAWRAUTO_MAX", R, 45.0, 5.0, 360.0, "deg/s",
       "Quaternion attitude loop (plug-in quat): the heading setpoint's largest rate of change, as PX4's auto modes"),
    _p("MPC_ACC_HOR", R, 1.0, 0.2, 15.0, "m/s^2", "Deceleration the trajectory plans for before a stop or a turn"),
    # PX4's default; the paper's experiments fly their square at 2 m/s and say so (tools/scenarios/square.txt, paper.py)
    _p("MPC_XY_CRUISE", R, 5.0, 0.1, 20.0, "m/s", "Mission and goto cruise speed (velocity feed-forward)"),
    _p("MPC_XY_VEL_MAX", R, 12.0, 0.5, 20.0, "m/s",
       "Horizontal speed limit in every mode: caps the cruise, the sticks and offboard velocities"),
    _p("MPC_Z_VEL_MAX_UP", R, 3.0, 0.1, 8.0, "m/s", "Climb rate at full stick, and the climb limit"),
    _p("MPC_Z_VEL_MAX_DN", R, 1.5, 0.1, 4.0, "m/s", "Descent rate at zero stick, and the descent limit"),
    _p("MPC_HOLD_DZ", R, 0.1, 0.0, 1.0, "", "Stick deadzone around centre for altitude/position hold"),
    _p("MPC_VEL_MANUAL", R, 5.0, 0.5, 20.0, "m/s", "Position mode: horizontal speed at full stick"),
    _p("MPC_TKO_SPEED", R, 1.5, 0.1, 5.0, "m/s", "Take-off climb speed"),
    _p("MPC_ACC_UP_MAX", R, 4.0, 0.5, 15.0, "m/s^2", "Vertical acceleration of take-off and return climbs"),
    _p("MPC_ACC_DOWN_MAX", R, 3.0, 0.5, 15.0, "m/s^2", "Vertical acceleration of their descents"),
    _p("MPC_LAND_SPEED", R, 0.7, 0.1, 3.0, "m/s", "Landing descent speed"),
    # --- mixer ------------------------------------------------------------------------------------
    _p("THR_MDL_FAC", R, 1.0, 0.0, 1.0, "", "Thrust model: 0 thrust linear in command, 1 quadratic (rotor speed)"),
    # --- navigation: the paper's trajectory algorithm -------------------------------------------
    _p("NAV_ACC_RAD", R, 0.3, 0.05, 10.0, "m", "Acceptance radius: a trajectory point is passed inside it"),
    _p("TRJ_STEP_M", R, 0.5, 0.05, 10.0, "m", "Interval the segment to the next waypoint is split at"),
    _p("MIS_TAKEOFF_ALT", R, 2.5, 0.5, 100.0, "m", "Take-off altitude above home"),
    _p("RTL_RETURN_ALT", R, 5.0, 0.0, 100.0, "m", "Return-to-launch altitude above home"),
    _p("RTL_LAND_DELAY", R, 0.0, 0.0, 300.0, "s", "Hover time over home before landing"),
    # --- follow target (PX4's FlightTaskAutoFollowTarget parameters, its defaults and ranges) -----------
    _p("FLW_TGT_HT", R, 8.0, 8.0, 100.0, "m", "Follow target: height above home (FLW_TGT_ALT_M 2: above the target)"),
    _p("FLW_TGT_DST", R, 8.0, 1.0, 100.0, "m", "Follow target: horizontal distance kept from the target"),
    _p("FLW_TGT_FA", R, 180.0, -180.0, 180.0, "deg",
       "Follow target: angle from the target's course, clockwise: 0 in front, 90 right, 180 behind"),
    _p("FLW_TGT_RS", R, 0.1, 0.0, 1.0, "", "Follow target: smoothing of the target estimate, 0 responsive .. 1 smooth"),
    _p("FLW_TGT_ALT_M", I, 0, 0, 2, "",
       "Follow target altitude: 0 constant (FLW_TGT_HT above home), 1 terrain (flown as 0: no terrain data), "
       "2 3D (FLW_TGT_HT above the target)"),
    _p("FLW_TGT_MAX_VEL", R, 5.0, 0.0, 20.0, "m/s", "Follow target: largest speed around the target (angle changes)"),
    # --- orbit (PX4's FlightTaskOrbit parameters, its defaults and ranges) ------------------------------
    _p("MC_ORBIT_RAD_MAX", R, 1000.0, 1.0, 10000.0, "m", "Orbit: largest radius (a larger one is flown at this)"),
    _p("MC_ORBIT_YAW_MOD", I, 0, 0, 4, "",
       "Orbit heading when DO_ORBIT leaves it to the vehicle: 0 front to the centre, 1 hold the initial heading, "
       "2 uncontrolled, 3 front tangent to the circle, 4 yaw stick (flown as 1: hold)"),
    # --- hardware drivers (MPU-6050, PCA9685) ------------------------------------------------
    # Read when `autopilot run` starts (a driver is configured once, as PX4's are at boot).
    _p("IMU_RATE_HZ", I, 250, 50, 1000, "Hz", "MPU-6050 sample rate and the loop's IMU read rate; LOOP_HZ / whole n"),
    _p("IMU_MPU_DLPF", I, -1, -1, 6, "",
       "MPU-6050 DLPF_CFG 0..6 (gyro 256/188/98/42/20/10/5 Hz); -1: widest at most IMU_RATE_HZ / 4"),
    _p("IMU_GYRO_FS", I, 3, 0, 3, "", "MPU-6050 gyro range FS_SEL: 0 250, 1 500, 2 1000, 3 2000 deg/s"),
    _p("IMU_ACCEL_FS", I, 3, 0, 3, "", "MPU-6050 accel range AFS_SEL: 0 2, 1 4, 2 8, 3 16 g"),
    _p("SENS_BOARD_ROT", I, 0, 0, 15, "",
       "IMU board rotation, PX4 numbering: 0 none, 1..7 yaw 45..315, 8 roll 180, 9..15 roll 180 + yaw 45..315"),
    _p("PWM_MAIN_RATE", I, 400, 50, 490, "Hz", "ESC PWM frequency (PCA9685 PRE_SCALE)"),
    _p("PWM_MAIN_MIN", I, 1000, 800, 1400, "us", "ESC pulse at zero motor command while armed"),
    _p("PWM_MAIN_MAX", I, 2000, 1600, 2200, "us", "ESC pulse at full motor command"),
    _p("PWM_MAIN_DISARM", I, 900, 0, 2200, "us", "ESC pulse while disarmed and on every stop; 0: no pulses"),
    _p("PCA_CH_MOT1", I, 0, 0, 15, "", "PCA9685 channel of motor 1 (PX4 quad-X: front-right)"),
    _p("PCA_CH_MOT2", I, 1, 0, 15, "", "PCA9685 channel of motor 2 (rear-left)"),
    _p("PCA_CH_MOT3", I, 2, 0, 15, "", "PCA9685 channel of motor 3 (front-left)"),
    _p("PCA_CH_MOT4", I, 3, 0, 15, "", "PCA9685 channel of motor 4 (rear-right)"),
    # --- HIL: the simulator link and the sensors derived from its state -----------------------
    _p("SENS_EN_GPSSIM", I, 0, 0, 1, "", "HIL: 1 derives GPS from the simulator's ground truth, with noise; 0 HIL_GPS"),
    _p("SENS_EN_BAROSIM", I, 0, 0, 1, "", "HIL: 1 derives the baro from the ground truth; 0 HIL_SENSOR's"),
    _p("SENS_EN_MAGSIM", I, 0, 0, 1, "", "HIL: 1 derives the magnetometer from the ground truth; 0 HIL_SENSOR's"),
    # --- flight logs --------------------------------------------------------------------------
    _p("SDLOG_MODE", I, 0, -1, 2, "",
       "Flight log: -1 off, 0 from arming to disarming, 1 from boot until disarming, 2 from boot to shutdown"),
    _p("SDLOG_DIRS_MAX", I, 0, 0, 1000, "", "Log directories (days) kept; the oldest go first; 0 keeps all"),
    # --- commander ------------------------------------------------------------------------------------
    _p("LNDMC_Z_VEL_MAX", R, 0.25, 0.05, 2.0, "m/s", "Landed: vertical speed below this..."),
    _p("LNDMC_TRIG_TIME", R, 1.0, 0.1, 10.0, "s", "...with low thrust, for this long"),
    _p("COM_DISARM_LAND", R, 2.0, 0.0, 20.0, "s", "Disarm this long after landing; 0 never"),
    _p("COM_DISARM_PRFLT", R, 10.0, 0.0, 60.0, "s", "Disarm if armed on the ground without taking off this long"),
    _p("COM_OF_LOSS_T", R, 1.0, 0.0, 60.0, "s",
       "Offboard setpoints older than this are lost: OFFBOARD is refused, or left by the failsafe"),
    _p("COM_OBL_RC_ACT", I, 0, 0, 5, "",
       "Offboard loss: 0 Position, 1 Altitude, 2 Stabilized (these need sticks), 3 Return, 4 Land, 5 Hold"),
    _p("COM_DL_LOSS_T", R, 10.0, 5.0, 300.0, "s", "Ground station silent this long (no HEARTBEAT): data link lost"),
    _p("NAV_DLL_ACT", I, 0, 0, 3, "", "Data link loss while armed: 0 Disabled, 1 Hold, 2 Return, 3 Land"),
    _p("LNDMC_ROT_MAX", R, 20.0, 5.0, 360.0, "deg/s", "Landed: rotating slower than this too (a spinning quad flies)"),
    _p("FD_FAIL_R", R, 60.0, 0.0, 180.0, "deg", "Attitude failure: roll beyond this (0 off) for FD_FAIL_R_TTRI..."),
    _p("FD_FAIL_P", R, 60.0, 0.0, 180.0, "deg", "...or pitch beyond this (0 off) for FD_FAIL_P_TTRI: motors cut"),
    _p("FD_FAIL_R_TTRI", R, 0.3, 0.02, 5.0, "s", "Roll beyond FD_FAIL_R this long is an attitude failure"),
    _p("FD_FAIL_P_TTRI", R, 0.3, 0.02, 5.0, "s", "Pitch beyond FD_FAIL_P this long is an attitude failure"),
    _p("FD_ACT_EN", I, 1, 0, 2, "",
       "Motor failure detection: 0 off; 1 a motor off (no thrust: the angular acceleration its loss leaves, as PX4's "
       "ESC check finds a motor drawing no current); 2 also a motor weak or stuck (the rate loop's roll/pitch trim "
       "beyond FD_MOT_TRIM for FD_MOT_TTRI: a CG 2 cm off needs 0.11-0.15 of trim and trips it, so only for an "
       "airframe trimmed within ~1 cm)"),
    _p("FD_MOT_TRIM", R, 0.12, 0.05, 0.3, "",
       "Motor failure: the roll/pitch torque (mixer units) the rate integrals hold beyond this (healthy: < 0.09)..."),
    _p("FD_MOT_TTRI", R, 0.3, 0.02, 5.0, "s", "...for this long, in the air, is a failed motor"),
    _p("FD_MOT_TILT", R, 15.0, 5.0, 45.0, "deg", "Tilt limit of the descent after a motor failure"),
    _p("COM_ACT_FAIL_ACT", I, 2, 0, 4, "",
       "Motor failure in the air: 0 Warning only, 1 Hold, 2 Land, 3 Return, 4 Terminate (motors cut); yaw is "
       "given up in every case (PX4's default is 0)"),
    _p("COM_POSCTL_NAVL", I, 0, 0, 1, "",
       "Position lost in a stick mode: 0 Altitude mode while the sticks are live, else Land; 1 Land"),
    _p("COM_LOW_BAT_ACT", I, 0, 0, 3, "",
       "Battery failsafe: 0 Warning only, 1 and 3 Return at critical and Land at emergency, 2 Land at critical"),
    _p("BAT_LOW_THR", R, 0.15, 0.12, 0.5, "", "Battery charge (0..1) below which it is low: a warning"),
    _p("BAT_CRIT_THR", R, 0.07, 0.05, 0.25, "", "Battery charge below which it is critical (COM_LOW_BAT_ACT)"),
    _p("BAT_EMERGEN_THR", R, 0.05, 0.03, 0.1, "", "Battery charge below which it is an emergency (COM_LOW_BAT_ACT)"),
    # --- geofence (PX4's GF_*) ------------------------------------------------------------------------
    _p("GF_ACTION", I, 2, 0, 5, "",
       "Geofence breach: 0 None, 1 Warning, 2 Hold, 3 Return, 4 Terminate (motors cut), 5 Land"),
    _p("GF_SOURCE", I, 0, 0, 1, "",
       "Geofence position: 0 the position estimate, 1 the GNSS receiver's own fixes (none fresh: not checked)"),
    _p("GF_MAX_HOR_DIST", R, 0.0, 0.0, 10000.0, "m", "Geofence: horizontal distance from home allowed; 0 off"),
    _p("GF_MAX_VER_DIST", R, 0.0, 0.0, 10000.0, "m", "Geofence: height above home allowed; 0 off"),
    _p("GF_CONT_H_MARGIN", R, 0.0, 0.0, 10000.0, "m",
       "Contingency geofence: this far inside the fence and GF_MAX_HOR_DIST, GF_CONT_ACTION acts; 0 off"),
    _p("GF_CONT_ACTION", I, 2, 0, 5, "",
       "Contingency geofence entered: 0 None, 1 Warning, 2 Hold, 3 Return, 5 Land (4 Terminate not offered)"),
    _p("COM_FAIL_ACT_T", R, 5.0, 0.0, 25.0, "s",
       "Geofence Return or Land: hold this long first (a pilot may take over); 0 act at once"),
    # --- failure injection ----------------------------------------------------------------------------
    _p("SYS_FAILURE_EN", I, 0, 0, 1, "", "Failure injection (MAV_CMD_INJECT_FAILURE, SIL only): 0 disabled, 1 enabled"),
    # --- MAVLink identity ------------------------------------------------------------------------------
    _p("MAV_SYS_ID", I, 1, 1, 250, "",
       "MAVLink system id, read at start (a change applies at the next start); SIL --instance N: N+1 unless set"),
    # --- PX4 parameters its integration tests and ground stations set: PX4's names, defaults, ranges, units ------
    _p("EKF2_HGT_REF", I, 0, 0, 3, "",
       "Height reference the estimate converges to: 0 baro, 1 GNSS, 3 vision (2 range refused: none fitted)"),
    _p("SENS_BAR_AUTOCAL", I, 1, 0, 1, "",
       "Accepted as PX4's; no effect: the height filter itself learns the baro's offset (see EKF2_HGT_REF)"),
    _p("COM_RCL_EXCEPT", I, 0, 0, 31, "",
       "Stick-loss exceptions (bits: 0 Mission, 1 Hold and the other automatic modes, 2 Offboard; 3 External, "
       "4 Altitude cruise have no mode here): there a lost stick input is announced and the mode flies on"),
    _p("NAV_RCL_ACT", I, 2, 0, 3, "",
       "Stick input lost (after it was there this flight) in a mode that flies on without sticks (Position, "
       "Altitude, automatic): 0 Disabled, 1 Hold, 2 Return, 3 Land (PX4's 5 Terminate, 6 Lockdown not offered)"),
    _p("RTL_TYPE", I, 0, 0, 6, "",
       "Return to: 0, 3 and 6 the closest of home and rally points (6: reach by battery is not estimated), "
       "1 and 5 the closest rally point (else home), 2 and 4 home (no mission landing or mission path here)"),
    _p("RTL_APPR_FORCE", I, 0, 0, 1, "",
       "Return: 1 would land only through a rally point's approach; refused here (no approaches), 0 as PX4's default"),
    _p("MC_AIRMODE", I, 0, 0, 2, "",
       "Mixer air-mode: 0 off, 1 roll/pitch, 2 roll/pitch/yaw (thrust raised to keep control)"),
    _p("CA_FAILURE_MODE", I, 0, 0, 1, "",
       "Motor failure handling: 0 ignore, 1 remove the first failed motor from the allocation"),
    _p("SIM_GPS_USED", I, 10, 0, 50, "", "Simulated GNSS: satellites used"),
    *(_p(f"PWM_MAIN_FUNC{i}", I, 100 + i, 0, 2070, "",
         f"Output {i}'s function (PX4 output function: 0 off, 101..112 Motor 1..12, 201.. servos); quad-X: {100 + i}")
      for i in range(1, 5)),
    # The spare outputs: reported in ACTUATOR_OUTPUT_STATUS as PX4 reports them; 301..306 follow DO_SET_ACTUATOR.
    *(_p(f"PWM_MAIN_FUNC{i}", I, 0, 0, 2070, "",
         f"Output {i}'s function: 0 off, 101..104 Motor 1..4, 301..306 Peripheral via Actuator Set 1..6 "
         "(DO_SET_ACTUATOR)") for i in range(5, N_OUTPUTS + 1)),
)



class Rule(NamedTuple):
    """A condition on several parameters together: a set of values breaking one would leave a controller or a
    driver inconsistent, so a change that breaks it is refused and a file that breaks it is not loaded."""

    names: tuple[str, ...]
    holds: Callable[[Mapping[str, float]], bool]
    says: str  # the rule, in the words a refusal gives


# PX4's output functions (src/lib/mixer_module/output_functions.yaml), the values PWM_MAIN_FUNCn may take.
OUTPUT_FUNCTIONS = frozenset(
    [0, 1, 2, *range(101, 113), *range(201, 216), *range(301, 307), *range(400, 413), 420, 421, 422, 430, 440,
     450, 451, 452, 453, 2000, 2032, 2064, 2070])


def _whole_multiple(a: float, b: float) -> bool:
    return b > 0 and a >= b and a % b == 0


# The rules' checks are module-level functions, not lambdas: the gym environment pickles the flight stack (Params
# holds its rules), and a function pickles by its name, in pure Python and compiled alike; a lambda compiled by
# mypyc is an object pickle cannot copy, and a closure would tie the copy to the original.
def _thrust_order(v: Mapping[str, float]) -> bool:
    return v["MPC_THR_MIN"] <= v["MPC_THR_HOVER"] <= v["MPC_THR_MAX"]


def _battery_order(v: Mapping[str, float]) -> bool:
    return v["BAT_EMERGEN_THR"] < v["BAT_CRIT_THR"] < v["BAT_LOW_THR"]


def _contingency_not_terminate(v: Mapping[str, float]) -> bool:
    return v["GF_CONT_ACTION"] != 4


def _no_forced_approach(v: Mapping[str, float]) -> bool:
    return v["RTL_APPR_FORCE"] == 0


def _no_rangefinder_height(v: Mapping[str, float]) -> bool:
    return v["EKF2_HGT_REF"] != 2


def _loop_per_position_loop(v: Mapping[str, float]) -> bool:
    return _whole_multiple(v["LOOP_HZ"], v["POS_LOOP_HZ"])


def _loop_per_imu_sample(v: Mapping[str, float]) -> bool:
    return _whole_multiple(v["LOOP_HZ"], v["IMU_RATE_HZ"])


def _disarmed_pulse_at_most_min(v: Mapping[str, float]) -> bool:
    return v["PWM_MAIN_DISARM"] <= v["PWM_MAIN_MIN"]


def _motor_channels_differ(v: Mapping[str, float]) -> bool:
    return len({v[f"PCA_CH_MOT{i}"] for i in range(1, 5)}) == 4


def _is_output_function(name: str, v: Mapping[str, float]) -> bool:
    return v[name] in OUTPUT_FUNCTIONS


RULES: tuple[Rule, ...] = (
    Rule(("MPC_THR_MIN", "MPC_THR_HOVER", "MPC_THR_MAX"), _thrust_order,
         "needs MPC_THR_MIN <= MPC_THR_HOVER <= MPC_THR_MAX"),
    Rule(("BAT_EMERGEN_THR", "BAT_CRIT_THR", "BAT_LOW_THR"), _battery_order,
         "needs BAT_EMERGEN_THR < BAT_CRIT_THR < BAT_LOW_THR"),
    Rule(("GF_CONT_ACTION",), _contingency_not_terminate,
         "needs GF_CONT_ACTION 0, 1, 2, 3 or 5: the contingency geofence does not terminate (GF_ACTION may)"),
    Rule(("RTL_APPR_FORCE",), _no_forced_approach,
         "needs RTL_APPR_FORCE 0: this vehicle flies no landing approaches, a forced one could never be flown"),
    Rule(("EKF2_HGT_REF",), _no_rangefinder_height,
         "needs EKF2_HGT_REF 0 (baro), 1 (GNSS) or 3 (vision): this vehicle has no rangefinder"),
    Rule(("LOOP_HZ", "POS_LOOP_HZ"), _loop_per_position_loop,
         "needs LOOP_HZ to be POS_LOOP_HZ times a whole number"),
    Rule(("LOOP_HZ", "IMU_RATE_HZ"), _loop_per_imu_sample,
         "needs LOOP_HZ to be IMU_RATE_HZ times a whole number"),
    Rule(("PWM_MAIN_DISARM", "PWM_MAIN_MIN"), _disarmed_pulse_at_most_min,
         "needs PWM_MAIN_DISARM at most PWM_MAIN_MIN (0: no pulses)"),
    Rule(("PCA_CH_MOT1", "PCA_CH_MOT2", "PCA_CH_MOT3", "PCA_CH_MOT4"), _motor_channels_differ,
         "needs PCA_CH_MOT1..4 on four different channels"),
    # functools.partial of a module-level function pickles (by the function's name and the bound argument).
    *(Rule((f"PWM_MAIN_FUNC{i}",), partial(_is_output_function, f"PWM_MAIN_FUNC{i}"),
           f"needs PWM_MAIN_FUNC{i} to be one of PX4's output functions (0, 1, 2, 101..112, 201..215, ...)")
      for i in range(1, N_OUTPUTS + 1)),
)

BY_NAME: dict[str, Param] = {p.name: p for p in TABLE}
assert len(BY_NAME) == len(TABLE), "duplicate parameter name"
assert all(len(p.name) <= 16 for p in TABLE), "MAVLink parameter names are at most 16 characters"


class ParamError(ValueError):
    """A refused parameter change or a bad parameter file; nothing was changed."""


Listener = Callable[[str, float], None]


@mypyc_attr(serializable=True)
class Params:
    """The live parameter values. ``set`` validates; listeners hear every change; ``path`` persists."""

    def __init__(self, path: str | os.PathLike[str] | None = None, table: Iterable[Param] = TABLE,
                 rules: Iterable[Rule] = RULES) -> None:
        """``path``: the state file, read at boot and written on every change. A bad value in it (unreadable line,
        out of range, breaking a rule) is skipped with a line in ``warnings``: the vehicle boots, on the default."""
        self.table: tuple[Param, ...] = tuple(table)
        self.rules: tuple[Rule, ...] = tuple(rules)
        self._spec = {p.name: p for p in self.table}
        self._values: dict[str, Value] = {p.name: p.default for p in self.table}
        self._listeners: list[Listener] = []
        self.path = Path(path) if path is not None else None
        # What a state file at boot had wrong; each such value stays at its default (the vehicle always boots).
        self.warnings: list[str] = []
        if self.path is not None and self.path.exists():
            self._boot_from(self.path)

    # --- reading ---
    def __getitem__(self, name: str) -> Value:
        return self._values[name]

    def get(self, name: str) -> Value:
        return self._values[name]

    def spec(self, name: str) -> Param:
        try:
            return self._spec[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def names(self) -> list[str]:
        return [p.name for p in self.table]

    def index(self, name: str) -> int:
        return self.names().index(name)

    def items(self) -> list[tuple[str, Value]]:
        return [(p.name, self._values[p.name]) for p in self.table]

    # --- changing ---
    def validate(self, name: str, value: object) -> Value:
        """The value as it would be stored, or ParamError saying why not. ``value`` is whatever an edge was given
        (a number, a scenario's text, a ground station's None): anything float() does not take is refused, not a
        TypeError (compiled, a narrower argument type would raise one before this runs)."""
        p = self.spec(name)
        given: Any = value  # (float() takes what it takes; it says so with TypeError or ValueError)
        try:
            number = float(given)
        except (TypeError, ValueError):
            raise ParamError(f"{name}: {value!r} is not a number") from None
        if not math.isfinite(number):
            raise ParamError(f"{name}: {number} is not finite")
        stored: Value = number
        if p.type == INT32:
            if number != int(number):
                raise ParamError(f"{name}: {number} is not a whole number")
            stored = int(number)
        if not p.min <= stored <= p.max:
            raise ParamError(f"{name}: {stored:g} is outside {p.min:g}..{p.max:g} {p.unit}".rstrip())
        return stored

    def broken_rule(self, values: Mapping[str, float], changed: Iterable[str] | None = None) -> Rule | None:
        """The first rule that ``values`` (a whole set) break among those naming a ``changed`` parameter (None:
        every rule); None when they hold. Rules on parameters this store does not have are skipped."""
        changed = None if changed is None else set(changed)
        for rule in self.rules:
            if changed is not None and changed.isdisjoint(rule.names):
                continue
            if all(n in values for n in rule.names) and not rule.holds(values):
                return rule
        return None

    def set(self, name: str, value: object) -> Value:  # (text too: a scenario's line, validate parses it)
        value = self.validate(name, value)
        self.set_many({name: value})
        return value

    def set_many(self, values: Mapping[str, object]) -> None:
        """All or nothing: every value is validated before any is applied or saved."""
        checked = {name: self.validate(name, v) for name, v in values.items()}
        changed = {n: v for n, v in checked.items() if self._values[n] != v}
        if not changed:
            return
        merged = {**self._values, **changed}
        rule = self.broken_rule(merged, changed)
        if rule is not None:
            now = ", ".join(f"{n} {merged[n]:g}" for n in rule.names)
            raise ParamError(f"{', '.join(changed)}: refused, the set {rule.says} (would be {now})")
        if self.path is not None:
            # Persist first: if the disk refuses, memory (and so the controllers) keep the old values.
            self._write(self.path, {**self._values, **changed})
        self._values.update(changed)
        for name, value in changed.items():
            for listener in list(self._listeners):
                listener(name, value)

    def subscribe(self, listener: Listener) -> None:
        self._listeners.append(listener)

    # --- files ---
    def save(self, path: str | os.PathLike[str], sysid: int | None = None, compid: int = 1) -> None:
        self._write(Path(path), self._values, sysid, compid)

    def _write(self, path: Path, values: dict[str, Value], sysid: int | None = None, compid: int = 1) -> None:
        # QGC's Vehicle-Id column is the vehicle's own system id (a swarm's files say whose they are).
        sysid = int(values.get("MAV_SYS_ID", 1)) if sysid is None else sysid
        lines = ["# Onboard parameters", "#", "# Vehicle-Id Component-Id Name Value Type"]
        for p in self.table:
            value = values[p.name]
            text = str(int(value)) if p.type == INT32 else repr(float(value))
            lines.append(f"{sysid}\t{compid}\t{p.name}\t{text}\t{MAV_PARAM_TYPE[p.type]}")
        atomic_write_text(Path(path), "\n".join(lines) + "\n")

    def load(self, path: str | os.PathLike[str]) -> None:
        """Import a QGroundControl .params file: every line checked first, then all applied at once."""
        self.set_many(self._parse_file(Path(path)))

    def _boot_from(self, path: Path) -> None:
        """Each good value of the file in turn; a value the rules refuse, given those before it, is left out."""
        try:
            lines = self._parse_lines(path, self.warnings)
        except (OSError, UnicodeDecodeError) as e:
            self.warnings.append(f"{path}: cannot read it ({e}); every parameter at its default")
            return
        for lineno, (name, value) in lines.items():
            candidate = {**self._values, name: value}
            rule = self.broken_rule(candidate, (name,))
            if rule is not None:
                self.warnings.append(f"{path}:{lineno}: {name} {value:g} not loaded: the set {rule.says}; "
                                     f"{name} stays {self._values[name]:g}")
                continue
            self._values[name] = value

    def _parse_file(self, path: Path) -> dict[str, Value]:
        """Strict: the first bad line raises ParamError naming it."""
        return dict(self._parse_lines(path, None).values())

    def _parse_lines(self, path: Path, problems: list[str] | None) -> dict[int, tuple[str, Value]]:
        """line number -> (name, value) of every good line. With ``problems`` (boot), a bad line is reported there
        and skipped; without, it raises."""
        values: dict[int, tuple[str, Value]] = {}
        for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            fields = line.split("\t") if "\t" in line else line.split()
            try:
                if len(fields) != 5:
                    raise ParamError("expected 5 fields (sysid compid name value type)")
                name, value = fields[2], fields[3]
                if name not in self._spec:
                    continue  # a parameter of another firmware: not ours to set
                values[lineno] = (name, self.validate(name, value))
            except ParamError as e:
                if problems is None:
                    raise ParamError(f"{path}:{lineno}: {e}") from None
                problems.append(f"{path}:{lineno}: {e}; not loaded")
        return values


def atomic_write_text(path: Path, text: str) -> None:
    """Write so that a reader sees the old file or the new one, never half of either."""
    atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """``atomic_write_text`` for bytes (Parquet, PNG): temp file, fsync, rename, fsync of the directory."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
