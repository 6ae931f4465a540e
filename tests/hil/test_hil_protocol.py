"""autopilot.hil.protocol against the MAVLink definitions: every message goes through real bytes (pymavlink packs it, a
separate parser reads it back), units are checked against the units common.xml declares, and our messages
come back as they went (to the wire's resolution)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.frames import GeoOrigin, isa_altitude_m, isa_pressure_pa
from autopilot.core.messages import BaroSample, ImuSample, MagSample, MotorOutputs, PositionFix, VehicleTruth
from autopilot.hil import protocol as hp

M = mavlink
ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
F32 = 1e-6  # relative: a float32 field


def wire(msg):
    """The message as a receiver decodes it from the bytes pymavlink sends."""
    out = M.MAVLink(None, srcSystem=1, srcComponent=200)
    parser = M.MAVLink(None)
    (back,) = parser.parse_buffer(msg.pack(out))
    assert back.get_type() == msg.get_type()
    return back


def test_the_units_we_convert_to_are_the_ones_the_mavlink_definitions_declare():
    units = {m.msgname: m.fieldunits_by_name for m in (M.MAVLink_hil_sensor_message, M.MAVLink_hil_gps_message,
                                                       M.MAVLink_hil_state_quaternion_message,
                                                       M.MAVLink_hil_actuator_controls_message)}
    assert {units["HIL_SENSOR"][f] for f in ("xacc", "yacc", "zacc")} == {"m/s/s"}
    assert {units["HIL_SENSOR"][f] for f in ("xgyro", "ygyro", "zgyro")} == {"rad/s"}
    assert {units["HIL_SENSOR"][f] for f in ("xmag", "ymag", "zmag")} == {"gauss"}
    assert units["HIL_SENSOR"]["abs_pressure"] == "hPa" and units["HIL_SENSOR"]["temperature"] == "degC"
    assert (units["HIL_GPS"]["lat"], units["HIL_GPS"]["alt"], units["HIL_GPS"]["vn"], units["HIL_GPS"]["cog"]) == \
        ("degE7", "mm", "cm/s", "cdeg")
    s = units["HIL_STATE_QUATERNION"]
    assert (s["alt"], s["vx"], s["true_airspeed"], s["xacc"], s["rollspeed"]) == ("mm", "cm/s", "cm/s", "mG", "rad/s")
    assert units["HIL_ACTUATOR_CONTROLS"]["time_usec"] == "us"


def test_hil_sensor_carries_si_imu_gauss_and_hpa_with_the_updated_bits():
    imu = ImuSample(1.0, 0.01, -0.02, 0.03, 0.1, -0.2, -9.81, 31.0)
    mag = MagSample(1.0, 0.21, 0.01, 0.43)
    baro = BaroSample(1.0, isa_pressure_pa(490.0), 490.0, 11.8)
    m = wire(hp.encode_sensor(1.004, imu, mag, baro))
    assert m.time_usec == 1_004_000 and m.id == 0
    assert m.abs_pressure == pytest.approx(isa_pressure_pa(490.0) / 100.0, rel=F32)  # hPa (mbar)
    assert m.pressure_alt == pytest.approx(490.0, rel=F32)
    assert (m.xmag, m.zmag) == pytest.approx((0.21, 0.43), rel=F32)
    assert (m.xacc, m.zacc, m.ygyro) == pytest.approx((0.1, -9.81, -0.02), rel=F32)
    assert m.temperature == pytest.approx(11.8, rel=F32)  # the baro's temperature when it rides along (PX4's)
    bits = M.enums["HIL_SENSOR_UPDATED_FLAGS"]
    expected = sum(k for k, e in bits.items() if e.name in (
        "HIL_SENSOR_UPDATED_XACC", "HIL_SENSOR_UPDATED_YACC", "HIL_SENSOR_UPDATED_ZACC", "HIL_SENSOR_UPDATED_XGYRO",
        "HIL_SENSOR_UPDATED_YGYRO", "HIL_SENSOR_UPDATED_ZGYRO", "HIL_SENSOR_UPDATED_XMAG", "HIL_SENSOR_UPDATED_YMAG",
        "HIL_SENSOR_UPDATED_ZMAG", "HIL_SENSOR_UPDATED_ABS_PRESSURE", "HIL_SENSOR_UPDATED_PRESSURE_ALT",
        "HIL_SENSOR_UPDATED_TEMPERATURE"))
    assert m.fields_updated == expected == 0x1BFF  # everything but the differential pressure
    got_imu, got_mag, got_baro = hp.decode_sensor(m, 1.004)
    assert got_imu[1:7] == pytest.approx(imu[1:7], rel=F32) and got_imu.timestamp_s == 1.004
    assert got_mag[1:] == pytest.approx(mag[1:], rel=F32)
    assert got_baro.pressure_pa == pytest.approx(baro.pressure_pa, rel=F32)
    assert got_baro.alt_m == pytest.approx(isa_altitude_m(got_baro.pressure_pa), abs=1e-9)  # as PX4: from pressure
    assert got_baro.alt_m == pytest.approx(490.0, abs=0.01)


def test_an_imu_only_step_flags_only_the_imu_and_the_decoder_reads_only_flagged_fields():
    imu = ImuSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -9.81, 25.0)
    m = wire(hp.encode_sensor(0.004, imu))
    assert m.fields_updated == hp.IMU_BITS | hp.TEMPERATURE_BIT
    assert hp.decode_sensor(m, 0.004)[1:] == (None, None)
    # Values in unflagged fields are not samples: a simulator may leave old readings there.
    stale = M.MAVLink_hil_sensor_message(4000, 0, 0, -9.8, 0, 0, 0, 0.2, 0.0, 0.4, 1013.0, 0, 0, 20.0,
                                         hp.IMU_BITS | M.HIL_SENSOR_UPDATED_XMAG, 0)
    got_imu, got_mag, got_baro = hp.decode_sensor(wire(stale), 0.004)
    assert got_imu is not None and got_mag is None and got_baro is None  # one mag axis flagged is not a sample
    assert math.isnan(got_imu.temperature_c)  # no temperature bit


def test_non_finite_sensor_values_drop_the_sample_instead_of_reaching_the_filter():
    m = M.MAVLink_hil_sensor_message(4000, math.nan, 0, -9.8, 0, 0, 0, 0, 0, 0, -5.0, 0, 0, 0,
                                     hp.IMU_BITS | hp.BARO_BITS, 0)
    assert hp.decode_sensor(wire(m), 0.004) == (None, None, None)  # NaN accel, negative pressure


def test_hil_gps_round_trip_in_degE7_mm_and_cm_per_s():
    fix = PositionFix(3.85, 12.34, -5.67, -2.5, 1.5, -0.5, 0.25, 0.61, 1.52, 14)
    m = wire(hp.encode_gps(fix, ORIGIN))
    lat, lon, alt = ORIGIN.to_global(12.34, -5.67, -2.5)
    assert (m.lat, m.lon, m.alt) == (round(lat * 1e7), round(lon * 1e7), round(alt * 1000))
    assert m.alt == 490_500  # mm above mean sea level, positive up
    assert (m.vn, m.ve, m.vd, m.vel) == (150, -50, 25, 158)  # cm/s
    assert m.cog == round(math.degrees(math.atan2(-0.5, 1.5)) % 360 * 100)  # centidegrees 0..35999
    assert (m.eph, m.epv, m.fix_type, m.satellites_visible) == (61, 152, M.GPS_FIX_TYPE_3D_FIX, 14)  # eph in cm
    assert m.time_usec == 3_850_000  # when the fix was valid
    back = hp.decode_gps(m, ORIGIN, step_s=4.0)
    assert back.timestamp_s == pytest.approx(3.85)
    assert (back.x_m, back.y_m) == pytest.approx((12.34, -5.67), abs=0.012)  # 1e-7 degree is ~1 cm
    assert back.z_m == pytest.approx(-2.5, abs=0.001)
    assert (back.vx_m_s, back.vy_m_s, back.vz_m_s) == pytest.approx((1.5, -0.5, 0.25))
    assert (back.h_acc_m, back.v_acc_m, back.num_sats) == (pytest.approx(0.61), pytest.approx(1.52), 14)


def test_hil_gps_without_a_3d_fix_is_no_fix_and_unknowns_read_as_unknown():
    fix = PositionFix(1.0, 0.0, 0.0, 0.0)  # no velocity
    m = wire(hp.encode_gps(fix, ORIGIN))
    assert (m.vel, m.cog) == (hp.UINT16_MAX, hp.UINT16_MAX)
    back = hp.decode_gps(m, ORIGIN, 1.0)
    assert math.isnan(back.vx_m_s)
    m.fix_type = M.GPS_FIX_TYPE_2D_FIX
    assert hp.decode_gps(m, ORIGIN, 1.0) is None
    unknown = M.MAVLink_hil_gps_message(0, 3, m.lat, m.lon, m.alt, hp.UINT16_MAX, hp.UINT16_MAX, 0, 0, 0, 0, 0,
                                        hp.UINT8_MAX, 0, 0)
    back = hp.decode_gps(wire(unknown), ORIGIN, 1.0)
    assert (back.h_acc_m, back.num_sats) == (hp.UNKNOWN_ACC_M, 0)


def test_a_unix_epoch_timestamp_is_not_taken_for_simulation_time():
    m = hp.encode_gps(PositionFix(0.0, 1.0, 2.0, 0.0), ORIGIN)
    m.time_usec = 1_700_000_000_000_000  # the spec allows UNIX time; it says nothing about this step
    assert hp.decode_gps(wire(m), ORIGIN, step_s=12.5).timestamp_s == 12.5


def test_motion_capture_travels_as_odometry_in_local_ned_at_float_resolution():
    fix = PositionFix(2.008, 1.23456, -0.98765, -2.5012, h_acc_m=0.02, v_acc_m=0.03)
    m = wire(hp.encode_mocap(fix))
    assert (m.frame_id, m.estimator_type) == (M.MAV_FRAME_LOCAL_NED, M.MAV_ESTIMATOR_TYPE_MOCAP)
    assert m.pose_covariance[0] == pytest.approx(0.0004) and m.pose_covariance[11] == pytest.approx(0.0009)
    assert math.isnan(m.q[0]) and math.isnan(m.vx)  # attitude and velocity unknown
    back = hp.decode_mocap(m, step_s=2.012)
    assert (back.x_m, back.y_m, back.z_m) == pytest.approx((1.23456, -0.98765, -2.5012), abs=1e-6)
    assert (back.timestamp_s, back.h_acc_m, back.v_acc_m, back.num_sats) == (2.008, pytest.approx(0.02),
                                                                              pytest.approx(0.03), 0)
    assert math.isnan(back.vx_m_s)
    m.frame_id = M.MAV_FRAME_LOCAL_ENU
    assert hp.decode_mocap(m, 2.012) is None  # another frame is not read as NED


def test_hil_state_quaternion_round_trip():
    q = (math.cos(0.3), 0.0, 0.0, math.sin(0.3))  # yaw 0.6 rad
    truth = VehicleTruth(7.5, 1.5, -2.25, -3.0, 1.2, -0.4, 0.3, *q, 0.0, 0.0, 0.6, 0.01, -0.02, 0.5,
                         0.2, -0.1, -9.80665, False)
    m = wire(hp.encode_state(truth, ORIGIN, wind_ned_m_s=(1.2, 0.0, 0.0)))
    assert m.attitude_quaternion == pytest.approx(list(q), rel=F32)
    assert (m.vx, m.vy, m.vz) == (120, -40, 30)  # cm/s
    assert m.zacc == -1000  # mG: one g of specific force
    assert m.true_airspeed == 50  # cm/s through the air: the wind moves with the vehicle north
    assert m.alt == 491_000
    back = hp.decode_state(m, ORIGIN, step_s=7.5)
    assert (back.x_m, back.y_m, back.z_m) == pytest.approx((1.5, -2.25, -3.0), abs=0.012)
    assert back.yaw_rad == pytest.approx(0.6, abs=1e-6) and back.r_rad_s == pytest.approx(0.5)
    assert back.az_m_s2 == pytest.approx(-9.80665, abs=0.01)
    m.attitude_quaternion = [0.0, 0.0, 0.0, 0.0]
    assert hp.decode_state(m, ORIGIN, 7.5) is None


def test_actuator_controls_are_px4_quad_x_order_armed_flag_and_lockstep():
    motors = MotorOutputs(2.0, 0.11, 0.22, 0.33, 0.44)  # FL, FR, RR, RL
    m = wire(hp.encode_actuators(2.0, motors, armed=True))
    # PX4 quad-X outputs: 0 front-right, 1 rear-left, 2 front-left, 3 rear-right.
    assert m.controls[:4] == pytest.approx([0.22, 0.44, 0.11, 0.33], rel=F32) and m.controls[4:] == [0.0] * 12
    assert m.mode & M.MAV_MODE_FLAG_SAFETY_ARMED and m.mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert m.flags == M.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP and m.time_usec == 2_000_000
    back, armed = hp.decode_actuators(m, 2.0)
    assert armed and back[1:] == pytest.approx(motors[1:], rel=F32)
    disarmed = wire(hp.encode_actuators(2.0, motors, armed=False))
    assert not disarmed.mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hp.decode_actuators(disarmed, 2.0) == (MotorOutputs(2.0, 0.0, 0.0, 0.0, 0.0), False)  # disarmed: off


def test_actuator_values_outside_0_1_or_nan_are_clamped_at_the_edge():
    m = M.MAVLink_hil_actuator_controls_message(0, [1.7, math.nan, -0.3, 0.5] + [0.0] * 12,
                                                M.MAV_MODE_FLAG_SAFETY_ARMED, 0)
    back, _ = hp.decode_actuators(wire(m), 0.0)
    assert (back.m_fr, back.m_rl, back.m_fl, back.m_rr) == (1.0, 0.0, 0.0, 0.5)
