"""GPS_RAW_INT, HIGHRES_IMU, BATTERY_STATUS (and SYS_STATUS's battery), TIMESYNC, and the GCS link-loss
failsafe: the server's bytes while lockstep SIL flies, and once end to end over UDP loopback."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from autopilot.core.topics import T_BATTERY
from autopilot.mavlink import identity
from autopilot.mavlink.server import MavlinkServer
from autopilot.mavlink.services import sensor_telemetry as st
from autopilot.runtime.sil import Sil
from tests.mavlink import helpers
from tests.mavlink.helpers import Rig, of_type

M = mavlink
WALL_TIMEOUT_S = 20.0


def publish_battery(rig: Rig) -> None:
    """The pack's state on the bus now, as the loop publishes it every tick."""
    rig.sil.bus.publish(T_BATTERY, rig.sil.battery.state())


def make_rig(battery: bool = True, **sil_kwargs) -> Rig:
    return helpers.make_rig(battery=battery, **sil_kwargs)


def command(cmd: int, *params: float):
    p = [*params, *[0.0] * (7 - len(params))]
    return M.MAVLink_command_long_message(1, 1, cmd, 0, *p)


def next_with_snapshot(rig: Rig, name: str, sim_s: float = 2.0):
    """Step until ``name`` comes out; return it with the tap's samples as they were when it was built (the
    server polls before the vehicle reads its sensors, so afterwards the tap already holds newer ones)."""
    tap = rig.server.sensor_telemetry.tap
    for _ in range(round(sim_s * rig.sil.loop_hz)):
        snapshot = (tap.imu, tap.mag, tap.baro, tap.gnss, rig.sil.vehicle.gyro_cal.bias)
        found = of_type(rig.step(), name)
        if found:
            return found[-1], snapshot
    raise AssertionError(f"no {name} within {sim_s} s")


def ack_of(msgs, cmd: int):
    acks = [m for m in of_type(msgs, "COMMAND_ACK") if m.command == cmd]
    assert len(acks) == 1
    return acks[0]


# --- GPS_RAW_INT -----------------------------------------------------------------------------------


def test_gps_raw_int_at_1_hz_from_the_receivers_fix():
    rig = make_rig(position_profile="gps")
    msgs = rig.run(10.0)
    gps = of_type(msgs, "GPS_RAW_INT")
    assert len(gps) in (9, 10)  # 1 Hz; the first turn may come before the first fix
    g, (_, _, _, fix, _) = next_with_snapshot(rig, "GPS_RAW_INT")
    assert g.time_usec == round(fix.timestamp_s * 1e6)
    assert g.fix_type == M.GPS_FIX_TYPE_3D_FIX and g.satellites_visible == fix.num_sats >= 4
    assert (g.lat, g.lon, g.alt) == rig.server.origin.to_global_int(fix.x_m, fix.y_m, fix.z_m)
    assert (g.h_acc, g.v_acc) == (round(fix.h_acc_m * 1000), round(fix.v_acc_m * 1000))
    assert (g.eph, g.epv) == (round(fix.h_acc_m * 100), round(fix.v_acc_m * 100))
    # The receiver's error is metres, not more: compare with where JSBSim has the vehicle.
    t = rig.sil.truth
    tlat, tlon, talt = rig.server.origin.to_global_int(t.x_m, t.y_m, t.z_m)
    assert abs(g.lat - tlat) < 60 and abs(g.lon - tlon) < 90 and abs(g.alt - talt) < 8000  # ~6 m, 8 m
    assert g.vel < 100  # standing still: well under 1 m/s


class NoPosition:
    """The same sensors with the position receiver gone quiet."""

    def __init__(self, source) -> None:
        self.source = source

    def read(self, now_s: float):
        return self.source.read(now_s)._replace(position=None)


def test_a_silent_receiver_reports_no_fix():
    rig = make_rig(position_profile="gps")
    rig.run(2.0)
    assert rig.server.sensor_telemetry.gps_raw_int(rig.sil.now_s).fix_type == M.GPS_FIX_TYPE_3D_FIX
    rig.sil.vehicle.source = NoPosition(rig.sil.vehicle.source)
    rig.run(1.5)  # the receiver says nothing for longer than GPS_TIMEOUT_S
    g = rig.server.sensor_telemetry.gps_raw_int(rig.sil.now_s)
    assert (g.fix_type, g.satellites_visible) == (M.GPS_FIX_TYPE_NO_FIX, 0)


def test_no_gps_raw_int_with_motion_capture_as_px4_on_vision():
    rig = make_rig(position_profile="mocap")
    msgs = rig.run(5.0)
    assert of_type(msgs, "GLOBAL_POSITION_INT") and not of_type(msgs, "GPS_RAW_INT")
    ack = ack_of(rig.send(command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_RAW_INT)),
                 M.MAV_CMD_REQUEST_MESSAGE)
    assert ack.result != M.MAV_RESULT_ACCEPTED


# --- HIGHRES_IMU -----------------------------------------------------------------------------------


def test_highres_imu_on_request_bias_corrected_with_every_field_flagged():
    rig = make_rig()
    rig.ready()  # gyro calibrated: a bias to subtract
    assert not of_type(rig.run(2.0), "HIGHRES_IMU")  # not on a GCS link by default (PX4 Normal mode)
    msgs = rig.send(command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, 4_000))
    assert ack_of(msgs, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    msgs = rig.run(1.0)
    imus = of_type(msgs, "HIGHRES_IMU")
    assert len(imus) in (250, 251)  # every tick, as fast as the IMU
    h, (raw, mag, baro, _, bias) = next_with_snapshot(rig, "HIGHRES_IMU")
    assert h.time_usec == round(raw.timestamp_s * 1e6)
    assert (h.xacc, h.yacc, h.zacc) == pytest.approx((raw.accel_x, raw.accel_y, raw.accel_z), rel=1e-6)
    assert (h.xgyro, h.ygyro, h.zgyro) == pytest.approx(
        (raw.gyro_x - bias[0], raw.gyro_y - bias[1], raw.gyro_z - bias[2]), rel=1e-5, abs=1e-7)
    assert any(abs(b) > 1e-5 for b in bias)  # so the subtraction is seen
    assert h.zacc == pytest.approx(-9.81, abs=0.3)  # at rest, level: the reaction to gravity
    assert h.abs_pressure == pytest.approx(baro.pressure_pa / 100.0, rel=1e-6)
    assert h.pressure_alt == pytest.approx(baro.alt_m, abs=0.01)
    assert (h.xmag, h.ymag, h.zmag) == pytest.approx((mag.x_ga, mag.y_ga, mag.z_ga), rel=1e-6)
    assert math.isnan(h.diff_pressure)
    flags = [m.fields_updated for m in imus]
    assert all(f & st.ACCEL_BITS == st.ACCEL_BITS and f & st.GYRO_BITS == st.GYRO_BITS for f in flags)
    # Mag (100 Hz) and baro (50 Hz) come slower: flagged only in the messages after a new sample.
    assert sum(1 for f in flags if f & st.MAG_BITS == st.MAG_BITS) == pytest.approx(100, abs=2)
    assert sum(1 for f in flags if f & st.ABS_PRESSURE_BIT) == pytest.approx(50, abs=2)


# --- battery ---------------------------------------------------------------------------------------


def test_battery_status_at_half_a_hz_and_sys_status_agree_with_the_pack():
    rig = make_rig()
    msgs = rig.run(10.0)
    bats = of_type(msgs, "BATTERY_STATUS")
    assert len(bats) == 5
    b, s = bats[-1], of_type(msgs, "SYS_STATUS")[-1]
    pack = rig.sil.battery.state()
    assert b.voltages[0] == pytest.approx(pack.voltage_v * 1000, abs=2) and b.voltages[0] > 16000  # full 4S
    assert list(b.voltages[1:]) == [65535] * 9  # no per-cell measurement: the pack in cell 0
    assert b.current_battery == round(pack.current_a * 100) == 50  # disarmed: the idle draw
    assert b.battery_remaining == 100 and b.charge_state == M.MAV_BATTERY_CHARGE_STATE_OK
    assert (b.type, b.battery_function) == (M.MAV_BATTERY_TYPE_LIPO, M.MAV_BATTERY_FUNCTION_ALL)
    assert s.voltage_battery == pytest.approx(b.voltages[0], abs=2) and s.current_battery == b.current_battery
    assert s.battery_remaining == 100


def test_battery_drains_and_sags_in_flight():
    rig = make_rig()
    rig.ready()
    c = rig.sil.vehicle.commander
    before = rig.sil.battery.state()
    assert c.arm().ok and c.takeoff(2.0).ok
    msgs = rig.run(8.0)
    b = of_type(msgs, "BATTERY_STATUS")[-1]
    assert b.current_battery > 1000  # more than 10 A hovering
    assert b.voltages[0] < before.voltage_v * 1000 - 200  # sag under load
    assert b.current_consumed > 20 and 0 < b.time_remaining < 3600


def test_low_charge_states_follow_px4s_thresholds():
    rig = make_rig()
    battery = rig.sil.battery
    for charge, state in [(0.5, M.MAV_BATTERY_CHARGE_STATE_OK), (0.12, M.MAV_BATTERY_CHARGE_STATE_LOW),
                          (0.06, M.MAV_BATTERY_CHARGE_STATE_CRITICAL), (0.02, M.MAV_BATTERY_CHARGE_STATE_EMERGENCY)]:
        battery.consumed_mah = (1.0 - charge) * battery.capacity_mah
        publish_battery(rig)
        msg = rig.server.sensor_telemetry.battery_status(rig.sil.now_s)
        assert msg.charge_state == state and msg.battery_remaining == round(100 * charge)


def test_without_a_battery_no_battery_status_and_sys_status_says_unknown():
    rig = make_rig(battery=False)
    msgs = rig.run(3.0)
    assert not of_type(msgs, "BATTERY_STATUS")
    s = of_type(msgs, "SYS_STATUS")[-1]
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (65535, -1, -1)
    assert not s.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_BATTERY


def test_sys_status_battery_bit_healthy_until_the_critical_level():
    rig = make_rig()
    battery, bit = rig.sil.battery, M.MAV_SYS_STATUS_SENSOR_BATTERY
    for charge, healthy in [(1.0, True), (0.1, True), (0.06, False)]:
        battery.consumed_mah = (1.0 - charge) * battery.capacity_mah
        publish_battery(rig)
        s = rig.server.telemetry.sys_status(rig.sil.now_s)
        assert s.onboard_control_sensors_present & bit and s.onboard_control_sensors_enabled & bit
        assert bool(s.onboard_control_sensors_health & bit) is healthy, charge


# --- TIMESYNC --------------------------------------------------------------------------------------


def test_timesync_request_is_answered_with_our_time_and_the_echo():
    rig = make_rig()
    rig.run(1.5)
    now_ns = round(rig.sil.now_s * 1e9)
    msgs = rig.send(M.MAVLink_timesync_message(0, 123_456_789_012))
    (ts,) = of_type(msgs, "TIMESYNC")
    assert ts.tc1 == now_ns and ts.ts1 == 123_456_789_012
    assert not of_type(rig.send(M.MAVLink_timesync_message(5, 77)), "TIMESYNC")  # an answer: not for us


# --- GCS link loss over UDP -------------------------------------------------------------------------


def test_gcs_silence_over_udp_triggers_rtl_when_nav_dll_act_says_so():
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = gcs.port.getsockname()[1]
    sil = Sil(seed=0)
    server = MavlinkServer(sil.bus, sil.commands, sil.params, sil.origin, urls=[f"udpout:127.0.0.1:{port}"],
                           raise_errors=True)
    sil.services.append(server.poll)
    seen: list = []
    deadline = time.monotonic() + WALL_TIMEOUT_S

    def step(seconds: float, gcs_alive: bool) -> None:
        for _ in range(round(seconds * sil.loop_hz)):
            sil.step()
            if gcs_alive and sil.ticks % sil.loop_hz == 0:
                gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            while (m := gcs.recv_match(blocking=False)) is not None:
                seen.append(m)
            assert time.monotonic() < deadline, "wall-clock timeout"

    try:
        step(1.0, gcs_alive=False)  # the vehicle's first packets teach the GCS socket where to send
        assert seen, "no traffic from the vehicle"
        sil.params.set_many({"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 5.0})
        c = sil.vehicle.commander
        step(3.0, gcs_alive=True)
        assert not math.isnan(server.heartbeat.gcs_last_seen_s)
        assert c.prearm_check().ok
        assert c.arm().ok and c.takeoff(3.0).ok
        step(8.0, gcs_alive=True)
        assert c.mode.name is FlightMode.HOLD  # climbed, and the link is alive: no failsafe
        assert c.goto(15.0, 0.0, -3.0).ok  # away from home, so the return takes a while
        heard = server.heartbeat.gcs_last_seen_s
        seen.clear()
        step(4.5, gcs_alive=False)
        assert c.mode.name is FlightMode.HOLD  # silent, but not yet COM_DL_LOSS_T
        step(1.0, gcs_alive=False)
        assert c.mode.name is FlightMode.RTL and sil.now_s - heard > 5.0
        texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
        assert "Failsafe: data link lost, RTL" in texts
        before = len(seen)
        step(1.0, gcs_alive=False)  # the next heartbeat tells the ground station (should it listen again)
        hb = next(m for m in seen[before:] if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1)
        assert identity.custom_mode_parts(hb.custom_mode) == identity.TO_PX4[FlightMode.RTL]
    finally:
        server.close()
        gcs.close()


# --- setpoints: ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED ---------------------------------------------------


def test_setpoint_streams_say_what_the_cascade_flies_and_nothing_while_disarmed():
    rig = make_rig()
    rig.ready()
    msgs = rig.run(2.0)
    assert not of_type(msgs, "ATTITUDE_TARGET") and not of_type(msgs, "POSITION_TARGET_LOCAL_NED")
    c = rig.sil.vehicle.commander
    assert c.arm().ok and c.takeoff(2.0).ok
    rig.sil.run_until(lambda: c.mode.name.value == "HOLD", timeout_s=20)
    assert c.goto(1.0, -1.0, -2.0).ok
    rig.take()  # what the climb sent
    msgs = rig.run(4.0)
    targets = of_type(msgs, "POSITION_TARGET_LOCAL_NED")
    attitudes = of_type(msgs, "ATTITUDE_TARGET")
    assert 5 <= len(targets) <= 7 and 7 <= len(attitudes) <= 9  # 1.5 Hz and 2 Hz, PX4's rates
    t = targets[-1]
    assert (t.x, t.y, t.z) == pytest.approx((1.0, -1.0, -2.0), abs=1e-5) and t.coordinate_frame == M.MAV_FRAME_LOCAL_NED
    assert not t.type_mask & (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
    a, sp = attitudes[-1], rig.sil.vehicle.attitude_sp
    w, x, y, z = a.q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    assert not a.type_mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
    assert abs(roll - sp.roll_rad) < 0.05 and abs(pitch - sp.pitch_rad) < 0.05  # sampled a few ticks apart
    assert 0.4 < a.thrust < 0.8  # about the hover thrust


def test_quaternion_from_euler_is_the_inverse_of_the_attitude_messages_euler():
    from autopilot.mavlink.services.setpoint_telemetry import quaternion_from_euler

    for roll, pitch, yaw in [(0.3, -0.2, 1.0), (-0.5, 0.4, -2.5), (0.0, 0.0, math.pi / 2)]:
        w, x, y, z = quaternion_from_euler(roll, pitch, yaw)
        assert w * w + x * x + y * y + z * z == pytest.approx(1.0)
        assert math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)) == pytest.approx(roll)
        assert math.asin(2 * (w * y - z * x)) == pytest.approx(pitch)
        assert math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)) == pytest.approx(yaw)


def test_odometry_on_request_pose_in_ned_velocity_in_body_frd():
    """ODOMETRY as PX4 sends it to companions (MAVROS): pose in LOCAL_NED, velocity in the body frame."""
    rig = make_rig()
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.arm().ok and c.takeoff(2.0).ok
    rig.sil.run_until(lambda: c.mode.name.value == "HOLD", timeout_s=20)
    assert not of_type(rig.run(1.0), "ODOMETRY")  # not streamed unless asked
    ack = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                  M.MAVLINK_MSG_ID_ODOMETRY, 20_000, 0, 0, 0, 0, 0))
    assert of_type(ack, "COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED
    assert c.goto(3.0, 0.0, -2.0).ok  # flying north: body x forward, whatever the heading
    rig.take()
    msgs = of_type(rig.run(1.5), "ODOMETRY")
    assert 70 <= len(msgs) <= 80  # 50 Hz
    o, lp, a = msgs[-1], rig.sil.vehicle.local_position, rig.sil.vehicle.attitude
    assert (o.frame_id, o.child_frame_id) == (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD)
    assert o.x == pytest.approx(lp.x_m, abs=0.05) and o.z == pytest.approx(lp.z_m, abs=0.05)
    speed_ned = math.hypot(lp.vx_m_s, lp.vy_m_s)
    assert speed_ned > 0.3 and math.hypot(o.vx, o.vy) == pytest.approx(speed_ned, abs=0.15)  # rotation keeps length
    yaw = a.yaw_rad
    body_x = math.cos(yaw) * lp.vx_m_s + math.sin(yaw) * lp.vy_m_s
    assert o.vx == pytest.approx(body_x, abs=0.15) and math.isnan(o.pose_covariance[0])
