"""Heartbeat, telemetry streams and STATUSTEXT, from the server's bytes while lockstep SIL flies.

Rates are counted over simulated time, so they are exact and independent of the machine's speed.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode, ManualControl, MotorOutputs
from autopilot.core.topics import T_MOTORS
from autopilot.mavlink import health, identity
from tests.mavlink.helpers import UNIX_TIME_S, make_rig, of_type

M = mavlink


def last(msgs, name):
    found = of_type(msgs, name)
    assert found, f"no {name} among {sorted({m.get_type() for m in msgs})}"
    return found[-1]


# --- heartbeat -------------------------------------------------------------------------------------


def test_heartbeat_is_a_px4_quadrotor_in_the_mode_flown(rig):
    first = last(rig.step(), "HEARTBEAT")  # the very first tick already announces the vehicle
    assert (first.type, first.autopilot, first.mavlink_version) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 3)
    assert first.system_status == M.MAV_STATE_CALIBRATING  # start-up gyro calibration
    assert first.custom_mode == identity.TO_PX4[FlightMode.HOLD].custom_mode == 4 << 16 | 3 << 24
    assert first.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not first.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    rig.ready()
    hb = last(rig.run(1.0), "HEARTBEAT")
    assert hb.system_status == M.MAV_STATE_STANDBY


def test_heartbeat_goes_out_at_1_hz(rig):
    msgs = rig.run(10.0)
    assert len(of_type(msgs, "HEARTBEAT")) == 10


@pytest.mark.parametrize("mode", list(FlightMode))
def test_heartbeat_reports_whatever_mode_the_commander_flies(rig, mode):
    c = rig.sil.vehicle.commander
    rig.run(0.9)
    # As a failsafe or a finished auto mode would move it: inside a tick, which ends by publishing the status (set
    # from outside between ticks, the change is on the bus at the end of the next tick).
    c.mode = c.modes[mode]
    hb = last(rig.run(1.1), "HEARTBEAT")
    assert identity.custom_mode_parts(hb.custom_mode) == identity.TO_PX4[mode]
    assert hb.base_mode == identity.base_mode(mode, armed=False)


def test_heartbeat_follows_real_transitions_and_arming(rig):
    rig.ready()
    v = rig.sil.vehicle
    c = v.commander
    v.set_manual(ManualControl(rig.sil.now_s, 0.0, 0.0, 0.0, 0.0))
    assert c.set_mode(FlightMode.STABILIZED).ok
    hb = last(rig.run(1.0), "HEARTBEAT")
    assert identity.custom_mode_parts(hb.custom_mode) == (7, 0)
    assert c.set_mode(FlightMode.HOLD).ok and c.arm().ok
    hb = last(rig.run(1.0), "HEARTBEAT")
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE


def test_heartbeat_reports_the_mode_flown_not_the_one_requested(rig):
    """TAKEOFF was the last request; once the climb is done the commander flies HOLD, and so says the wire."""
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.arm().ok and c.takeoff(1.5).ok
    hb = last(rig.run(1.0), "HEARTBEAT")
    assert identity.custom_mode_parts(hb.custom_mode) == (4, 2)  # AUTO.TAKEOFF
    assert rig.sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=15)
    hb = last(rig.run(1.0), "HEARTBEAT")
    assert identity.custom_mode_parts(hb.custom_mode) == (4, 3)  # AUTO.LOITER


def test_ground_station_heartbeats_are_noted_others_are_not(rig):
    hb = rig.server.heartbeat
    rig.step()
    assert not hb.gcs_seen_within(rig.sil.now_s, 5.0)
    companion = rig.gcs.encode(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0, 3))
    rig.transport.inbox.append((0, companion))
    rig.step()
    assert math.isnan(hb.gcs_last_seen_s) and len(hb.peers) == 1
    rig.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    t = rig.sil.now_s - rig.sil.dt_s  # the tick that read it
    assert hb.gcs_last_seen_s == pytest.approx(t)
    assert hb.gcs_seen_within(t + 2.0, 3.0) and not hb.gcs_seen_within(t + 4.0, 3.0)


# --- telemetry rates -------------------------------------------------------------------------------------


EXPECTED_HZ = {
    "ATTITUDE": 15, "ATTITUDE_QUATERNION": 15, "GLOBAL_POSITION_INT": 5, "VFR_HUD": 4, "LOCAL_POSITION_NED": 1,
    "SYS_STATUS": 1, "EXTENDED_SYS_STATE": 1, "SERVO_OUTPUT_RAW": 1, "SYSTEM_TIME": 1, "HOME_POSITION": 0.5,
}


def test_streams_go_out_at_px4_like_default_rates():
    rig = make_rig()
    rig.ready()
    msgs = rig.run(20.0)
    for name, hz in EXPECTED_HZ.items():
        assert abs(len(of_type(msgs, name)) - 20 * hz) <= 1, name


def test_a_stream_rate_can_be_changed_stopped_and_restored(rig):
    rig.ready()
    tel = rig.server.telemetry
    att = M.MAVLINK_MSG_ID_ATTITUDE
    assert tel.interval_us(att) == round(1e6 / 15)
    assert tel.set_interval_us(att, 20_000)  # 50 Hz
    assert len(of_type(rig.run(10.0), "ATTITUDE")) in (500, 501)
    assert tel.interval_us(att) == 20_000
    assert tel.set_interval_us(att, -1)
    assert of_type(rig.run(2.0), "ATTITUDE") == [] and tel.interval_us(att) == -1
    assert tel.set_interval_us(att, 0)  # default again
    assert len(of_type(rig.run(10.0), "ATTITUDE")) in (150, 151)
    assert not tel.set_interval_us(M.MAVLINK_MSG_ID_BATTERY_STATUS, 1000) and tel.interval_us(9999) == 0


def test_one_message_on_request(rig):
    rig.ready()
    tel = rig.server.telemetry
    assert tel.send_now(M.MAVLINK_MSG_ID_SYS_STATUS)
    assert [m.get_type() for m in rig.gcs.decode(rig.server.endpoint.drain())] == ["SYS_STATUS"]
    assert not tel.send_now(M.MAVLINK_MSG_ID_BATTERY_STATUS)


def test_nothing_is_invented_before_the_estimators_have_it(rig):
    msgs = rig.step()  # t = 0: no attitude, no position yet
    names = {m.get_type() for m in msgs}
    assert "HEARTBEAT" in names and "SYS_STATUS" in names
    assert not names & {"ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "VFR_HUD"}


# --- telemetry content -------------------------------------------------------------------------------------


def test_attitude_and_position_are_the_estimate_in_mavlink_units(rig):
    rig.ready()
    v = rig.sil.vehicle
    msgs = rig.run(1.0)
    att, q = last(msgs, "ATTITUDE"), last(msgs, "ATTITUDE_QUATERNION")
    a = v.attitude
    assert att.time_boot_ms == pytest.approx(a.timestamp_s * 1000, abs=1000 / 15 + 1)
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((a.roll_rad, a.pitch_rad, a.yaw_rad), abs=0.01)
    assert math.hypot(q.q1, q.q2, q.q3, q.q4) == pytest.approx(1.0, abs=1e-5)
    g, lp = last(msgs, "GLOBAL_POSITION_INT"), v.local_position
    lat, lon, alt = rig.server.origin.to_global_int(lp.x_m, lp.y_m, lp.z_m)
    assert abs(g.lat - lat) < 20 and abs(g.lon - lon) < 20 and abs(g.alt - alt) < 50  # within ~2 cm / 5 cm
    assert abs(g.relative_alt) < 50  # on the ground, at home
    hud = last(msgs, "VFR_HUD")
    assert hud.alt == pytest.approx(rig.sil.origin[2], abs=0.1) and hud.throttle == 0


def test_sys_status_reports_each_sensor_and_the_prearm_check(rig):
    rig.step(50)  # 0.2 s: every sensor has spoken, the gyro calibration (1 s) is still running
    assert rig.server.telemetry.send_now(M.MAVLINK_MSG_ID_SYS_STATUS)
    s = last(rig.gcs.decode(rig.server.endpoint.drain()), "SYS_STATUS")
    sensors = health.GYRO | health.ACCEL | health.MAG | health.BARO | health.VISION
    assert s.onboard_control_sensors_present & sensors == sensors
    assert not s.onboard_control_sensors_present & health.GPS  # motion capture, not GPS
    assert not s.onboard_control_sensors_health & health.GYRO  # not calibrated yet
    assert s.onboard_control_sensors_enabled & health.PREARM
    assert not s.onboard_control_sensors_health & health.PREARM
    rig.ready()
    s = last(rig.run(1.0), "SYS_STATUS")
    ready = sensors | health.AHRS | health.PREARM
    assert s.onboard_control_sensors_health & ready == ready
    assert not s.onboard_control_sensors_enabled & health.MOTORS  # disarmed
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (65535, -1, -1)  # no battery model yet


def test_with_gps_the_gps_bit_is_reported():
    rig = make_rig(position_profile="gps")
    rig.ready()
    s = last(rig.run(1.0), "SYS_STATUS")
    assert s.onboard_control_sensors_present & health.GPS and s.onboard_control_sensors_health & health.GPS
    assert not s.onboard_control_sensors_present & health.VISION


def test_a_disabled_magnetometer_is_present_but_not_enabled(rig):
    rig.sil.params.set("ATT_USE_MAG", 0)
    s = last(rig.run(1.5), "SYS_STATUS")
    assert s.onboard_control_sensors_present & health.MAG and not s.onboard_control_sensors_enabled & health.MAG


def test_servo_outputs_are_in_pxs_wire_order(rig):
    rig.ready()
    v = rig.sil.vehicle
    assert v.commander.arm().ok
    v.bus.publish(T_MOTORS, MotorOutputs(0.0, m_fl=0.1, m_fr=0.2, m_rr=0.3, m_rl=0.4))  # as if the mixer had said so
    s = rig.server.telemetry.servo_output_raw(rig.sil.now_s)
    assert (s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw) == (1200, 1400, 1100, 1300)  # FR, RL, FL, RR
    assert v.commander.disarm().ok
    s = rig.server.telemetry.servo_output_raw(rig.sil.now_s)
    assert (s.servo1_raw, s.servo4_raw) == (900, 900)


def test_landed_state_home_and_system_time_through_a_takeoff(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    msgs = rig.run(2.0)
    assert last(msgs, "EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND
    home_before = last(msgs, "HOME_POSITION")  # disarmed: where home would be set
    t = last(msgs, "SYSTEM_TIME")
    assert t.time_unix_usec == round(UNIX_TIME_S * 1e6)
    assert t.time_boot_ms == pytest.approx(rig.sil.now_s * 1000, abs=1001)
    assert c.arm().ok and c.takeoff(2.0).ok
    msgs = rig.step()
    home = last(msgs, "HOME_POSITION")  # sent at once when the commander fixes home
    assert (home.x, home.y, home.z) == pytest.approx(c.home, abs=1e-6)
    lat, lon, alt = rig.server.origin.to_global_int(*c.home)
    assert (home.latitude, home.longitude, home.altitude) == (lat, lon, alt)
    assert abs(home.latitude - home_before.latitude) < 20
    assert rig.sil.run_until(lambda: not c.landed, timeout_s=5)
    assert last(rig.run(1.0), "EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_TAKEOFF
    assert rig.sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=15)
    msgs = rig.run(1.0)
    assert last(msgs, "EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_IN_AIR
    g, hud = last(msgs, "GLOBAL_POSITION_INT"), last(msgs, "VFR_HUD")
    assert g.relative_alt == pytest.approx(2000, abs=300)
    assert 20 < hud.throttle < 90 and hud.alt == pytest.approx(rig.sil.origin[2] + 2.0, abs=0.3)
    servo = last(msgs, "SERVO_OUTPUT_RAW")
    assert all(1300 < getattr(servo, f"servo{i}_raw") < 2000 for i in range(1, 5))


# --- STATUSTEXT -----------------------------------------------------------------------------------------


def test_commander_announcements_become_statustext_and_are_echoed(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.arm().ok
    texts = of_type(rig.step(), "STATUSTEXT")
    assert [(t.text, t.severity) for t in texts] == [("Armed", M.MAV_SEVERITY_INFO)]
    assert not c.messages  # drained
    assert rig.echoed[-1][1] == "Armed"
    c.say("Failsafe: position lost, landing")
    assert last(rig.step(), "STATUSTEXT").severity == M.MAV_SEVERITY_CRITICAL


@pytest.mark.parametrize("length", [51, 100, 137])
def test_long_texts_go_out_in_chunks(rig, length):
    text = "".join(chr(ord("a") + i % 26) for i in range(length))
    rig.sil.vehicle.commander.say(text)
    chunks = of_type(rig.step(), "STATUSTEXT")
    assert len({c.id for c in chunks}) == 1 and chunks[0].id != 0
    assert [c.chunk_seq for c in chunks] == list(range(len(chunks)))
    assert "".join(c.text for c in chunks) == text
    assert len(chunks[-1].text) < 50  # the last chunk ends in a NUL (an empty chunk after exactly 100)
