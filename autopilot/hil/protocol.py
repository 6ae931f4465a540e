"""PX4's simulator MAVLink API in our messages: the one place units and frames change at the HIL edge.

Pure functions, no sockets: each ``encode_*`` builds a pymavlink message from our NamedTuples (SI units,
local NED, body FRD) and each ``decode_*`` does the reverse. What the wire carries, as PX4's
``simulator_mavlink`` reads it and the MAVLink spec (common.xml) defines it:

- HIL_SENSOR (simulator -> autopilot, every step): accelerometer specific force m/s^2 and gyro rad/s in
  body FRD, magnetic field in gauss (body FRD), ``abs_pressure`` in hPa, ``pressure_alt`` in m,
  ``temperature`` in deg C; ``fields_updated`` (HIL_SENSOR_UPDATED_FLAGS) says which fields are new this
  step, so the mag and baro ride along only when they sampled. ``time_usec`` is the simulation clock: the
  autopilot's clock follows it (PX4 sets its clock from it). One temperature field serves every sensor
  (PX4 reads it with the baro): the baro's when a baro sample rides along, else the IMU's.
- HIL_GPS: latitude/longitude in 1e7 degrees, altitude in mm above mean sea level, velocity in cm/s NED,
  course over ground in centidegrees, ``eph``/``epv`` the one-sigma accuracy in cm (PX4 reads them so:
  ``eph * 1e-2`` metres; the spec's text calls them HDOP x 100). ``time_usec`` is when the fix was valid
  (a delayed receiver's fix is older than the step it arrives with).
- ODOMETRY (``estimator_type`` MAV_ESTIMATOR_TYPE_MOCAP, ``frame_id`` MAV_FRAME_LOCAL_NED): a motion-capture
  position in the simulator's local NED frame, metres as float32, its one-sigma in ``pose_covariance``
  (variances at the x, y, z diagonal entries 0, 6 and 11, as PX4 reads them), attitude and velocity unknown
  (NaN). It carries our ``mocap`` profile (PX4's ``simulator_mavlink`` files it as motion capture), since
  HIL_GPS would round it to a centimetre (1e-7 degree), which alone moved the HIL square flight up to 7 cm
  off the SIL one. The local frames agree because our simulator's vehicle starts parked at its origin, the
  point the autopilot's frame starts at (its first HIL_STATE_QUATERNION). VISION_POSITION_ESTIMATE, which
  other simulators send, is read the same way.
- HIL_STATE_QUATERNION (ground truth): attitude quaternion body->NED (w, x, y, z), body rates rad/s,
  position as HIL_GPS, velocity cm/s NED, airspeeds cm/s, acceleration in mG (the spec's unit; PX4's
  simulators fill it with mm/s^2, a factor g apart; nothing here flies on it).
- HIL_ACTUATOR_CONTROLS (autopilot -> simulator, one per HIL_SENSOR): ``controls[0..3]`` the motors 0..1
  in PX4's quad-X order (``autopilot.core.motor_order``), ``mode`` with MAV_MODE_FLAG_SAFETY_ARMED when armed,
  ``flags`` HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP, ``time_usec`` the HIL_SENSOR time it answers.

Timestamps: a HIL_GPS or HIL_STATE_QUATERNION ``time_usec`` far from the step being flown (a simulator
stamping UNIX time, as the spec allows) is not a simulation time; the decoders then take the step's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core import units
from autopilot.core.frames import GRAVITY_M_S2, GeoOrigin, euler_from_quaternion, isa_altitude_m
from autopilot.core.messages import NAN, BaroSample, ImuSample, MagSample, MotorOutputs, PositionFix, VehicleTruth
from autopilot.core.motor_order import from_px4_quad_x, to_px4_quad_x

M = mavlink
G_M_S2 = GRAVITY_M_S2  # one g: the spec's mG unit
PA_PER_HPA = 100.0
UINT8_MAX = 255
UINT16_MAX = 65535
N_CONTROLS = 16

# HIL_SENSOR_UPDATED_FLAGS
ACCEL_BITS = M.HIL_SENSOR_UPDATED_XACC | M.HIL_SENSOR_UPDATED_YACC | M.HIL_SENSOR_UPDATED_ZACC
GYRO_BITS = M.HIL_SENSOR_UPDATED_XGYRO | M.HIL_SENSOR_UPDATED_YGYRO | M.HIL_SENSOR_UPDATED_ZGYRO
MAG_BITS = M.HIL_SENSOR_UPDATED_XMAG | M.HIL_SENSOR_UPDATED_YMAG | M.HIL_SENSOR_UPDATED_ZMAG
BARO_BITS = M.HIL_SENSOR_UPDATED_ABS_PRESSURE | M.HIL_SENSOR_UPDATED_PRESSURE_ALT
TEMPERATURE_BIT = M.HIL_SENSOR_UPDATED_TEMPERATURE
IMU_BITS = ACCEL_BITS | GYRO_BITS

ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP = M.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
FIX_3D = M.GPS_FIX_TYPE_3D_FIX
MOCAP = M.MAV_ESTIMATOR_TYPE_MOCAP
LOCAL_NED = M.MAV_FRAME_LOCAL_NED
UNKNOWN_ACC_M = 1.0  # accuracy assumed when a HIL_GPS says eph/epv unknown
UNKNOWN_MOCAP_ACC_M = 0.05  # and when a motion-capture position gives no covariance
PLAUSIBLE_AGE_S = 10.0  # a time_usec further from the step than this is not simulation time


def usec(t_s: float) -> int:
    """Seconds -> integer microseconds (the wire's time_usec)."""
    return max(0, round(t_s * 1e6))


def _uint16(value: float) -> int:
    """A non-negative reading for a uint16 field whose UINT16_MAX means "unknown": clamped below it."""
    return min(UINT16_MAX - 1, max(0, round(value)))


def _finite_or(value: float, default: float) -> float:
    return value if math.isfinite(value) else default


def _sim_time(time_usec: int, step_s: float) -> float:
    t = time_usec * 1e-6
    return t if step_s - PLAUSIBLE_AGE_S <= t <= step_s + PLAUSIBLE_AGE_S else step_s


# --- HIL_SENSOR ---------------------------------------------------------------------------------------


def encode_sensor(time_s: float, imu: ImuSample | None, mag: MagSample | None = None,
                  baro: BaroSample | None = None, sensor_id: int = 0) -> mavlink.MAVLink_hil_sensor_message:
    """One HIL_SENSOR: the samples of this step, ``fields_updated`` naming which are new."""
    bits = 0
    ax = ay = az = gx = gy = gz = mx = my = mz = p_hpa = alt = temp = 0.0
    if imu is not None:
        bits |= IMU_BITS
        ax, ay, az, gx, gy, gz = imu.accel_x, imu.accel_y, imu.accel_z, imu.gyro_x, imu.gyro_y, imu.gyro_z
        temp = imu.temperature_c
    if mag is not None:
        bits |= MAG_BITS
        mx, my, mz = mag.x_ga, mag.y_ga, mag.z_ga
    if baro is not None:
        bits |= BARO_BITS
        p_hpa, alt = baro.pressure_pa / PA_PER_HPA, baro.alt_m
        if math.isfinite(baro.temperature_c):
            temp = baro.temperature_c
    if math.isfinite(temp) and (imu is not None or baro is not None):
        bits |= TEMPERATURE_BIT
    else:
        temp = 0.0
    return M.MAVLink_hil_sensor_message(usec(time_s), ax, ay, az, gx, gy, gz, mx, my, mz, p_hpa, 0.0, alt, temp,
                                        bits, sensor_id)


def decode_sensor(msg: mavlink.MAVLink_hil_sensor_message, time_s: float
                  ) -> tuple[ImuSample | None, MagSample | None, BaroSample | None]:
    """The samples a HIL_SENSOR carries, each only if all its ``fields_updated`` bits are set; stamped
    ``time_s`` (the vehicle's clock for this step). Non-finite values drop that sample. The baro altitude is
    the ISA altitude of ``abs_pressure``, as PX4 computes it (``pressure_alt`` is not read)."""
    bits = msg.fields_updated
    temp = msg.temperature if bits & TEMPERATURE_BIT and math.isfinite(msg.temperature) else NAN
    imu = mag = baro = None
    if bits & IMU_BITS == IMU_BITS:
        values = (msg.xgyro, msg.ygyro, msg.zgyro, msg.xacc, msg.yacc, msg.zacc)
        if all(math.isfinite(v) for v in values):
            imu = ImuSample(time_s, *values, temp)
    if bits & MAG_BITS == MAG_BITS and all(math.isfinite(v) for v in (msg.xmag, msg.ymag, msg.zmag)):
        mag = MagSample(time_s, msg.xmag, msg.ymag, msg.zmag)
    if bits & M.HIL_SENSOR_UPDATED_ABS_PRESSURE and math.isfinite(msg.abs_pressure) and msg.abs_pressure > 0.0:
        p_pa = msg.abs_pressure * PA_PER_HPA
        baro = BaroSample(time_s, p_pa, isa_altitude_m(p_pa), temp)
    return imu, mag, baro


# --- HIL_GPS --------------------------------------------------------------------------------------------


def encode_gps(fix: PositionFix, origin: GeoOrigin, gps_id: int = 0) -> mavlink.MAVLink_hil_gps_message:
    """A GNSS fix as HIL_GPS (3D fix); ``vel``/``cog`` UINT16_MAX ("unknown") when it has no velocity."""
    lat, lon, alt_mm = origin.to_global_int(fix.x_m, fix.y_m, fix.z_m)
    vn, ve, vd = fix.vx_m_s, fix.vy_m_s, fix.vz_m_s
    if math.isfinite(vn + ve + vd):
        speed = math.hypot(vn, ve)
        vel, cog = _uint16(speed * 100.0), units.heading_cdeg(math.atan2(ve, vn))
        vn_cm, ve_cm, vd_cm = units.cm_s(vn), units.cm_s(ve), units.cm_s(vd)
    else:
        vel = cog = UINT16_MAX
        vn_cm = ve_cm = vd_cm = 0
    sats = min(max(fix.num_sats, 0), UINT8_MAX - 1)
    return M.MAVLink_hil_gps_message(
        usec(fix.timestamp_s), FIX_3D, lat, lon, alt_mm, _uint16(fix.h_acc_m * 100.0), _uint16(fix.v_acc_m * 100.0),
        vel, vn_cm, ve_cm, vd_cm, cog, sats, gps_id, 0)


def decode_gps(msg: mavlink.MAVLink_hil_gps_message, origin: GeoOrigin, step_s: float) -> PositionFix | None:
    """A HIL_GPS as a local NED fix, or None without a 3D fix. ``step_s``: the step it arrived with.
    ``satellites_visible`` UINT8_MAX ("unknown") reads as 0."""
    if msg.fix_type < FIX_3D:
        return None
    x, y, z = origin.to_local_int(msg.lat, msg.lon, msg.alt)
    if msg.vel == UINT16_MAX:
        vx = vy = vz = NAN
    else:
        vx, vy, vz = msg.vn * 0.01, msg.ve * 0.01, msg.vd * 0.01
    h_acc = UNKNOWN_ACC_M if msg.eph == UINT16_MAX else max(msg.eph * 0.01, 0.001)
    v_acc = UNKNOWN_ACC_M if msg.epv == UINT16_MAX else max(msg.epv * 0.01, 0.001)
    sats = 0 if msg.satellites_visible == UINT8_MAX else msg.satellites_visible
    return PositionFix(_sim_time(msg.time_usec, step_s), x, y, z, vx, vy, vz, h_acc, v_acc, sats)


def gps_origin(msg: mavlink.MAVLink_message) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m) of a HIL_GPS or HIL_STATE_QUATERNION: where a local frame can start."""
    return msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3


# --- ODOMETRY (motion capture) -------------------------------------------------------------------------------

_NAN21 = [NAN] * 21


def encode_mocap(fix: PositionFix) -> mavlink.MAVLink_odometry_message:
    """A motion-capture fix (local NED, no attitude, no velocity) as ODOMETRY."""
    pose = list(_NAN21)
    pose[0] = pose[6] = fix.h_acc_m * fix.h_acc_m
    pose[11] = fix.v_acc_m * fix.v_acc_m
    return M.MAVLink_odometry_message(
        usec(fix.timestamp_s), LOCAL_NED, M.MAV_FRAME_BODY_FRD, fix.x_m, fix.y_m, fix.z_m, [NAN, NAN, NAN, NAN],
        NAN, NAN, NAN, NAN, NAN, NAN, pose, _NAN21, 0, MOCAP, 0)


def _sigmas(cov: Sequence[float], ix: int, iy: int, iz: int) -> tuple[float, float]:
    var_h = max(cov[ix], cov[iy]) if math.isfinite(cov[ix] + cov[iy]) else NAN
    h = math.sqrt(var_h) if var_h > 0.0 else UNKNOWN_MOCAP_ACC_M
    v = math.sqrt(cov[iz]) if math.isfinite(cov[iz]) and cov[iz] > 0.0 else UNKNOWN_MOCAP_ACC_M
    return max(h, 0.001), max(v, 0.001)


def decode_mocap(msg: mavlink.MAVLink_message, step_s: float) -> PositionFix | None:
    """ODOMETRY in MAV_FRAME_LOCAL_NED, or VISION_POSITION_ESTIMATE, as a motion-capture fix (no satellites);
    None for another frame or a position that is not finite. Velocity only from ODOMETRY with its twist in
    MAV_FRAME_LOCAL_NED."""
    if msg.get_type() == "VISION_POSITION_ESTIMATE":
        t_us, cov, v = msg.usec, msg.covariance, (NAN, NAN, NAN)
    else:
        if msg.frame_id != LOCAL_NED:
            return None
        t_us, cov = msg.time_usec, msg.pose_covariance
        v = (msg.vx, msg.vy, msg.vz) if msg.child_frame_id == LOCAL_NED else (NAN, NAN, NAN)
        if not math.isfinite(v[0] + v[1] + v[2]):
            v = (NAN, NAN, NAN)
    if not math.isfinite(msg.x + msg.y + msg.z):
        return None
    h, vert = _sigmas(cov, 0, 6, 11)
    return PositionFix(_sim_time(t_us, step_s), msg.x, msg.y, msg.z, *v, h, vert, 0)


# --- HIL_STATE_QUATERNION -----------------------------------------------------------------------------------


def encode_state(truth: VehicleTruth, origin: GeoOrigin, wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
                 ) -> mavlink.MAVLink_hil_state_quaternion_message:
    """The simulator's ground truth as HIL_STATE_QUATERNION."""
    lat, lon, alt_mm = origin.to_global_int(truth.x_m, truth.y_m, truth.z_m)
    wn, we, wd = wind_ned_m_s
    airspeed = _uint16(math.sqrt((truth.vx_m_s - wn) ** 2 + (truth.vy_m_s - we) ** 2 + (truth.vz_m_s - wd) ** 2)
                       * 100.0)
    mg = 1000.0 / G_M_S2
    return M.MAVLink_hil_state_quaternion_message(
        usec(truth.timestamp_s), [truth.qw, truth.qx, truth.qy, truth.qz], truth.p_rad_s, truth.q_rad_s,
        truth.r_rad_s, lat, lon, alt_mm, units.cm_s(truth.vx_m_s), units.cm_s(truth.vy_m_s),
        units.cm_s(truth.vz_m_s), airspeed, airspeed, _int16(truth.ax_m_s2 * mg), _int16(truth.ay_m_s2 * mg),
        _int16(truth.az_m_s2 * mg))


def _int16(value: float) -> int:
    return max(-32768, min(32767, round(value))) if math.isfinite(value) else 0


def decode_state(msg: mavlink.MAVLink_hil_state_quaternion_message, origin: GeoOrigin, step_s: float
                 ) -> VehicleTruth | None:
    """HIL_STATE_QUATERNION as a VehicleTruth in the local frame; None for a quaternion that is not one.

    ``on_ground`` is not on the wire: False."""
    w, x, y, z = msg.attitude_quaternion
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not 0.5 < norm < 1.5:  # NaN fails too
        return None
    q = (w / norm, x / norm, y / norm, z / norm)
    roll, pitch, yaw = euler_from_quaternion(q)
    n, e, d = origin.to_local_int(msg.lat, msg.lon, msg.alt)
    a = G_M_S2 / 1000.0
    return VehicleTruth(_sim_time(msg.time_usec, step_s), n, e, d, msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01,
                        *q, roll, pitch, yaw, _finite_or(msg.rollspeed, 0.0), _finite_or(msg.pitchspeed, 0.0),
                        _finite_or(msg.yawspeed, 0.0), msg.xacc * a, msg.yacc * a, msg.zacc * a, False)


# --- HIL_ACTUATOR_CONTROLS ----------------------------------------------------------------------------------


def encode_heartbeat(armed: bool) -> mavlink.MAVLink_heartbeat_message:
    """The autopilot's HEARTBEAT on the simulator link, as PX4's simulator_mavlink sends one from the moment it
    connects: third-party simulators (RotorPy's PX4 bridge) wait for it before their first step."""
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    status = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, 0, status, 3)


def encode_actuators(time_s: float, motors: MotorOutputs, armed: bool, lockstep: bool = True
                     ) -> mavlink.MAVLink_hil_actuator_controls_message:
    """Our motor commands as PX4 sends them to a simulator: quad-X order, 0..1, the rest of the 16 zero."""
    controls = [0.0] * N_CONTROLS
    controls[0:4] = to_px4_quad_x(motors)
    mode = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (ARMED if armed else 0)
    return M.MAVLink_hil_actuator_controls_message(usec(time_s), controls, mode, LOCKSTEP if lockstep else 0)


def decode_actuators(msg: mavlink.MAVLink_hil_actuator_controls_message, time_s: float) -> tuple[MotorOutputs, bool]:
    """(motor commands clamped to 0..1, NaN as 0, in our order; armed). Disarmed means the motors stop,
    whatever the controls say."""
    armed = bool(msg.mode & ARMED)
    if not armed:
        return MotorOutputs(time_s, 0.0, 0.0, 0.0, 0.0), False
    clamped = [min(1.0, max(0.0, u)) if math.isfinite(u) else 0.0 for u in msg.controls[:4]]
    return from_px4_quad_x(clamped, time_s), True
