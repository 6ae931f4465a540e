"""External setpoints: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT, SET_ATTITUDE_TARGET and MANUAL_CONTROL,
first through the core in bytes (what each type_mask and frame turns into, what is refused and said),
then flown over UDP loopback with pymavlink as the companion computer, in lockstep SIL: offboard velocity
moves the vehicle and the offboard-loss failsafe takes over when the stream stops, an attitude target
rolls it, and MANUAL_CONTROL sticks fly it in POSITION mode.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.frames import quaternion_from_euler
from autopilot.core.messages import AttitudeSetpoint, FlightMode, RateSetpoint, TrajectorySetpoint
from autopilot.mavlink import identity
from tests.mavlink.helpers import of_type
from tests.mavlink.test_mavlink_commands import ack_of, set_mode
from tests.mavlink.test_mavlink_commands2 import fly
from tests.mavlink.test_mavlink_udp_gcs import Station

M = mavlink
NAN = math.nan
DEG = math.pi / 180.0

IGNORE_ACCEL = M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
IGNORE_POS = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_Z_IGNORE
IGNORE_VEL = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
YAW, YAW_RATE = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE, M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
POSITION_ONLY = IGNORE_VEL | IGNORE_ACCEL | YAW_RATE  # MAVSDK's set_position_ned
VELOCITY_ONLY = IGNORE_POS | IGNORE_ACCEL | YAW  # MAVSDK's set_velocity_ned with a yaw rate

ROLL_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
PITCH_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
BODY_YAW_RATE = M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
THROTTLE, ATTITUDE = M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE, M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


def local(mask, frame=M.MAV_FRAME_LOCAL_NED, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0,
          a=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0, system=1):
    return M.MAVLink_set_position_target_local_ned_message(0, system, 1, frame, mask, x, y, z, vx, vy, vz, *a,
                                                           yaw, yaw_rate)


def global_int(mask, frame, lat=0, lon=0, alt=0.0, vx=0.0, vy=0.0, vz=0.0, yaw=0.0, yaw_rate=0.0):
    return M.MAVLink_set_position_target_global_int_message(0, 1, 1, frame, mask, lat, lon, alt, vx, vy, vz,
                                                            0.0, 0.0, 0.0, yaw, yaw_rate)


def attitude(mask, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust=0.5):
    return M.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), *rates, thrust)


def texts(msgs) -> str:
    return "".join(t.text for t in of_type(msgs, "STATUSTEXT"))


def offboard(rig):
    return rig.sil.vehicle.commander.modes[FlightMode.OFFBOARD]


def sent_at(rig) -> float:
    return rig.sil.now_s - rig.sil.dt_s  # the tick that read it


# --- SET_POSITION_TARGET_LOCAL_NED ---------------------------------------------------------------------------


def test_a_position_setpoint_in_local_ned(rig):
    rig.ready()
    answer = rig.send(local(POSITION_ONLY, x=1.0, y=2.0, z=-3.0, yaw=0.5, vx=9.0))  # vx ignored by the mask
    sp = offboard(rig).setpoint
    assert isinstance(sp, TrajectorySetpoint)
    assert (sp.x_m, sp.y_m, sp.z_m, sp.yaw_rad) == (1.0, 2.0, -3.0, 0.5)
    assert all(math.isnan(v) for v in (sp.vx_m_s, sp.vy_m_s, sp.vz_m_s, sp.yawspeed_rad_s))
    assert offboard(rig).setpoint_time_s == pytest.approx(sent_at(rig))
    assert of_type(answer, "COMMAND_ACK") == [] and of_type(answer, "STATUSTEXT") == []  # setpoints have no answer
    assert rig.sil.vehicle.commander.mode.name is FlightMode.HOLD  # taken, not flown: not in OFFBOARD


def test_a_velocity_setpoint_and_acceleration_beside_it_ignored(rig):
    rig.ready()
    rig.send(local(IGNORE_POS | YAW, vx=1.0, vy=-0.5, vz=0.2, yaw_rate=0.1, a=(5.0, 5.0, 5.0)))
    sp = offboard(rig).setpoint
    assert (sp.vx_m_s, sp.vy_m_s, sp.vz_m_s, sp.yawspeed_rad_s) == pytest.approx((1.0, -0.5, 0.2, 0.1))
    assert all(math.isnan(v) for v in (sp.x_m, sp.y_m, sp.z_m, sp.yaw_rad))
    assert rig.server.setpoints.refused == 0


def test_body_ned_velocity_turns_with_the_heading(rig):
    rig.ready()
    yaw = rig.sil.vehicle.attitude.yaw_rad
    rig.send(local(VELOCITY_ONLY, frame=M.MAV_FRAME_BODY_NED, vx=1.0, vy=0.0, vz=-0.5, yaw_rate=0.0))
    sp = offboard(rig).setpoint
    assert (sp.vx_m_s, sp.vy_m_s, sp.vz_m_s) == pytest.approx((math.cos(yaw), math.sin(yaw), -0.5), abs=0.02)


@pytest.mark.parametrize(("msg", "words"), [
    (local(IGNORE_POS | IGNORE_VEL, a=(1.0, 0.0, 0.0)), "acceleration setpoints not supported"),
    (local(IGNORE_POS | IGNORE_VEL | M.POSITION_TARGET_TYPEMASK_FORCE_SET, a=(1.0, 0.0, 0.0)), "force"),
    (local(IGNORE_POS | IGNORE_VEL | IGNORE_ACCEL), "no position or velocity"),
    (local(IGNORE_VEL | IGNORE_ACCEL | M.POSITION_TARGET_TYPEMASK_Y_IGNORE), "together"),
    (local(IGNORE_VEL | IGNORE_ACCEL | M.POSITION_TARGET_TYPEMASK_Z_IGNORE), "give z or vz"),
    (local(POSITION_ONLY, x=NAN), "not finite"),
    (local(POSITION_ONLY, frame=M.MAV_FRAME_LOCAL_OFFSET_NED), "frame"),
    (local(POSITION_ONLY, frame=M.MAV_FRAME_BODY_NED), "velocities only"),
])
def test_setpoints_we_cannot_fly_are_refused_and_said(rig, msg, words):
    rig.ready()
    before = TrajectorySetpoint(0.0, 0.0, 0.0, -1.0)
    offboard(rig).set_setpoint(before, 0.0)
    answer = rig.send(msg)
    assert words in texts(answer) and of_type(answer, "STATUSTEXT")[0].severity == M.MAV_SEVERITY_WARNING
    assert offboard(rig).setpoint is before and rig.server.setpoints.refused == 1


def test_a_stream_of_bad_setpoints_is_said_once_a_second(rig):
    rig.ready()
    bad = local(IGNORE_POS | IGNORE_VEL | IGNORE_ACCEL)
    said = [texts(rig.send(bad)) for _ in range(100)]  # 0.4 s at 250 Hz
    assert sum(1 for s in said if s) == 1 and rig.server.setpoints.refused == 100
    rig.run(1.0)
    assert texts(rig.send(bad))


def test_a_setpoint_for_another_system_is_ignored(rig):
    rig.ready()
    rig.send(local(POSITION_ONLY, system=2))
    assert offboard(rig).setpoint is None


def test_offboard_is_entered_only_once_setpoints_stream(rig):
    rig.ready()
    answer = rig.send(set_mode(FlightMode.OFFBOARD))
    assert ack_of(answer, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "stream them first" in texts(answer)
    lp = rig.sil.vehicle.local_position
    rig.send(local(POSITION_ONLY, x=lp.x_m, y=lp.y_m, z=lp.z_m))
    assert ack_of(rig.send(set_mode(FlightMode.OFFBOARD)), M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED
    assert rig.sil.vehicle.commander.mode.name is FlightMode.OFFBOARD


# --- SET_POSITION_TARGET_GLOBAL_INT --------------------------------------------------------------------------


def test_global_setpoints_in_amsl_and_relative_altitude(rig):
    rig.ready()
    origin = rig.server.origin
    lat, lon, _ = origin.to_global_int(5.0, -4.0, 0.0)
    rig.send(global_int(IGNORE_VEL | IGNORE_ACCEL | YAW_RATE, M.MAV_FRAME_GLOBAL_INT, lat, lon,
                        alt=origin.alt_m + 3.0, yaw=1.0))
    sp = offboard(rig).setpoint
    assert (sp.x_m, sp.y_m, sp.z_m, sp.yaw_rad) == pytest.approx((5.0, -4.0, -3.0, 1.0), abs=0.01)
    answer = rig.send(global_int(IGNORE_VEL | IGNORE_ACCEL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat, lon, 2.0))
    assert "no home yet" in texts(answer)  # relative to what? Home is fixed when arming
    c = rig.sil.vehicle.commander
    assert c.arm().ok
    rig.send(global_int(IGNORE_VEL | IGNORE_ACCEL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat, lon, 2.0))
    sp = offboard(rig).setpoint
    assert (sp.x_m, sp.y_m, sp.z_m) == pytest.approx((5.0, -4.0, c.home[2] - 2.0), abs=0.01)
    rig.send(global_int(IGNORE_POS | IGNORE_ACCEL | YAW, M.MAV_FRAME_GLOBAL_INT, vx=0.5, vy=0.0, vz=0.0))
    sp = offboard(rig).setpoint
    assert math.isnan(sp.x_m) and (sp.vx_m_s, sp.vz_m_s) == (0.5, 0.0)
    rig.run(1.0)  # refusals are said at most once a second
    answer = rig.send(global_int(IGNORE_VEL | IGNORE_ACCEL, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, lat, lon, 2.0))
    assert "frame" in texts(answer)


# --- SET_ATTITUDE_TARGET -------------------------------------------------------------------------------------


def test_an_attitude_target_becomes_roll_pitch_and_yaw(rig):
    rig.ready()
    q = quaternion_from_euler(10 * DEG, -5 * DEG, 30 * DEG)
    rig.send(attitude(ROLL_RATE | PITCH_RATE, q, rates=(0.0, 0.0, 0.2), thrust=0.55))
    sp = offboard(rig).setpoint
    assert isinstance(sp, AttitudeSetpoint)
    assert (sp.roll_rad, sp.pitch_rad, sp.yaw_rad) == pytest.approx((10 * DEG, -5 * DEG, 30 * DEG), abs=1e-6)  # float32
    assert (sp.yaw_rate_rad_s, sp.thrust) == pytest.approx((0.2, 0.55))
    rig.send(attitude(ROLL_RATE | PITCH_RATE | BODY_YAW_RATE | THROTTLE, [1.2 * v for v in q]))  # normalised
    sp = offboard(rig).setpoint
    assert sp.roll_rad == pytest.approx(10 * DEG, abs=1e-6) and sp.yaw_rate_rad_s == 0.0
    assert math.isnan(sp.thrust)  # throttle ignored: the offboard mode holds the altitude


def test_body_rates_with_the_attitude_ignored(rig):
    rig.ready()
    rig.send(attitude(ATTITUDE | BODY_YAW_RATE, rates=(0.1, -0.2, 9.0), thrust=0.6))
    sp = offboard(rig).setpoint
    assert isinstance(sp, RateSetpoint)
    assert (sp.roll_rad_s, sp.pitch_rad_s, sp.yaw_rad_s, sp.thrust) == pytest.approx((0.1, -0.2, 0.0, 0.6))


@pytest.mark.parametrize(("msg", "words"), [
    (attitude(0, thrust=1.5), "outside 0..1"),
    (attitude(0, thrust=NAN), "not finite"),
    (attitude(THROTTLE, q=(0.0, 0.0, 0.0, 0.0)), "norm"),
    (attitude(ATTITUDE | ROLL_RATE), "neither an attitude nor"),
    (attitude(32), "thrust_body"),  # ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET
])
def test_attitude_targets_we_cannot_fly_are_refused(rig, msg, words):
    rig.ready()
    answer = rig.send(msg)
    assert words in texts(answer) and offboard(rig).setpoint is None


def test_rate_setpoints_in_offboard_clear_the_stabilize_flag_as_px4(rig):
    rig.ready()
    rig.send(attitude(ATTITUDE, rates=(0.0, 0.0, 0.0), thrust=0.0))
    assert ack_of(rig.send(set_mode(FlightMode.OFFBOARD)), M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED
    hb = rig.server.heartbeat.message()
    assert identity.custom_mode_parts(hb.custom_mode) == identity.TO_PX4[FlightMode.OFFBOARD]
    assert not hb.base_mode & M.MAV_MODE_FLAG_STABILIZE_ENABLED


# --- MANUAL_CONTROL -------------------------------------------------------------------------------------------


def test_manual_control_axes_as_px4_reads_them(rig):
    rig.ready()
    v = rig.sil.vehicle
    rig.send(M.MAVLink_manual_control_message(1, 500, -250, 800, 1000, 0))
    m = v.manual
    assert (m.pitch, m.roll, m.throttle, m.yaw) == (0.5, -0.25, 0.8, 1.0)  # x pitch forward, y roll right
    assert m.timestamp_s == pytest.approx(sent_at(rig))
    rig.send(M.MAVLink_manual_control_message(0, 32767, 32767, 32767, 32767, 0))  # every axis invalid; broadcast
    m = v.manual
    assert (m.pitch, m.roll, m.throttle, m.yaw) == (0.0, 0.0, 0.5, 0.0)
    rig.send(M.MAVLink_manual_control_message(1, 2000, -2000, -300, 0, 0))  # out of range: clamped
    m = v.manual
    assert (m.pitch, m.roll, m.throttle) == (1.0, -1.0, 0.0)
    rig.send(M.MAVLink_manual_control_message(7, 0, 0, 500, 0, 0))  # another system's sticks
    assert v.manual is m


def test_sticks_over_mavlink_are_what_the_stick_modes_need(rig):
    rig.ready()
    answer = rig.send(set_mode(FlightMode.STABILIZED))
    assert ack_of(answer, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_TEMPORARILY_REJECTED  # no sticks yet
    rig.send(M.MAVLink_manual_control_message(1, 0, 0, 0, 0, 0))
    assert ack_of(rig.send(set_mode(FlightMode.STABILIZED)), M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED


# --- flown over UDP, lockstep SIL --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def station():
    """A vehicle hovering 2.5 m above home, armed and taken off over the wire."""
    s = Station()
    sil, c = s.sil, s.sil.vehicle.commander
    s.pump(lambda msgs: c.prearm_check().ok, sim_s=10)
    s.gcs.arducopter_arm()
    s.pump(lambda msgs: c.armed, sim_s=1)
    s.gcs.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, *[NAN] * 6, sil.origin[2] + 2.5)
    assert fly(s, 20.0, until=lambda: c.mode.name is FlightMode.HOLD)
    fly(s, 2.0)
    yield s
    s.close()


class Streamer:
    """Sends ``message()`` from the ground station every ``every`` ticks (20 Hz) while stepping."""

    def __init__(self, station, message, every: int = 12) -> None:
        self.station, self.message, self.every = station, message, every
        self.last_s = math.nan

    def fly(self, seconds: float, until=None) -> bool:
        s = self.station
        for i in range(round(seconds * s.sil.loop_hz)):
            if until is not None and until():
                return True
            if i % self.every == 0:
                s.gcs.mav.send(self.message())
                self.last_s = s.sil.now_s
            s.sil.step()
            s.drain()
        return until is None or until()


def _mean_velocity(station, seconds: float, stream: Streamer) -> tuple[float, float, float]:
    sil, n = station.sil, 0
    total = [0.0, 0.0, 0.0]
    for _ in range(round(seconds / 0.1)):
        stream.fly(0.1)
        t = sil.truth
        total = [total[0] + t.vx_m_s, total[1] + t.vy_m_s, total[2] + t.vz_m_s]
        n += 1
    return total[0] / n, total[1] / n, total[2] / n


def test_udp_offboard_velocity_moves_the_vehicle_and_losing_the_stream_falls_back(station):
    sil, c = station.sil, station.sil.vehicle.commander
    station.drain()
    station.gcs.set_mode("OFFBOARD")  # nothing streamed yet: refused, as PX4
    ack = station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "COMMAND_ACK"), None), 1.0)
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    velocity = Streamer(station, lambda: station.gcs.mav.set_position_target_local_ned_encode(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY, 0, 0, 0, 1.0, -0.5, 0.0, 0, 0, 0, 0, 0.0))
    velocity.fly(0.5)
    station.gcs.set_mode("OFFBOARD")
    assert velocity.fly(1.0, until=lambda: c.mode.name is FlightMode.OFFBOARD)
    velocity.fly(3.0)  # speeding up
    vn, ve, vd = _mean_velocity(station, 2.0, velocity)
    assert (vn, ve) == pytest.approx((1.0, -0.5), abs=0.1) and abs(vd) < 0.1
    stopped_s = velocity.last_s
    assert fly(station, 3.0, until=lambda: c.mode.name is not FlightMode.OFFBOARD)
    assert c.mode.name is FlightMode.HOLD
    assert 1.0 < sil.now_s - stopped_s <= 1.0 + 2 * sil.dt_s  # COM_OF_LOSS_T after the last setpoint
    caught = sil.vehicle.local_position
    fly(station, 1.5)
    hb = [m for m in station.seen if m.get_type() == "HEARTBEAT"][-1]
    assert identity.custom_mode_parts(hb.custom_mode) == identity.TO_PX4[FlightMode.HOLD]
    said = "".join(m.text for m in station.seen[-2000:] if m.get_type() == "STATUSTEXT")
    assert "Failsafe: offboard setpoints lost, HOLD" in said
    fly(station, 4.0)  # held where the failsafe caught it
    t = sil.truth
    assert math.dist((t.x_m, t.y_m, t.z_m), (caught.x_m, caught.y_m, caught.z_m)) < 0.5
    assert math.hypot(t.vx_m_s, t.vy_m_s) < 0.2


def test_udp_set_attitude_target_rolls_the_vehicle(station):
    sil, c = station.sil, station.sil.vehicle.commander
    yaw = sil.vehicle.attitude.yaw_rad
    q = list(quaternion_from_euler(8 * DEG, 0.0, yaw))
    roll = Streamer(station, lambda: station.gcs.mav.set_attitude_target_encode(
        0, 1, 1, ROLL_RATE | PITCH_RATE | THROTTLE, q, 0.0, 0.0, 0.0, 0.0))  # thrust ignored: hold altitude
    roll.fly(0.5)
    station.gcs.set_mode("OFFBOARD")
    assert roll.fly(1.0, until=lambda: c.mode.name is FlightMode.OFFBOARD)
    z0 = sil.truth.z_m
    roll.fly(2.0)
    station.drain()
    roll.fly(0.5)
    att = [m for m in station.seen[-300:] if m.get_type() == "ATTITUDE"][-1]
    assert att.roll == pytest.approx(8 * DEG, abs=0.5 * DEG)  # what the vehicle says
    assert sil.truth.roll_rad == pytest.approx(8 * DEG, abs=0.5 * DEG)  # and what it does
    assert sil.truth.vy_m_s > 0.5  # leaning right, it accelerates to the east-ish right
    assert abs(sil.truth.z_m - z0) < 0.3
    station.gcs.set_mode("LOITER")  # back to HOLD before the stream ends
    roll.fly(0.5, until=lambda: c.mode.name is FlightMode.HOLD)
    assert c.mode.name is FlightMode.HOLD
    fly(station, 6.0)


def test_udp_manual_control_moves_the_vehicle_in_position_mode(station):
    sil, c = station.sil, station.sil.vehicle.commander
    forward = [600]
    sticks = Streamer(station, lambda: station.gcs.mav.manual_control_encode(1, forward[0], 0, 500, 0, 0))
    assert fly(station, 15.0, until=lambda: math.hypot(sil.truth.vx_m_s, sil.truth.vy_m_s) < 0.05)
    sticks.fly(0.2)
    station.gcs.set_mode("POSCTL")
    assert sticks.fly(1.0, until=lambda: c.mode.name is FlightMode.POSITION)
    start = sil.truth
    yaw, z0 = start.yaw_rad, start.z_m
    sticks.fly(4.0)
    t = sil.truth
    ahead = (t.x_m - start.x_m) * math.cos(yaw) + (t.y_m - start.y_m) * math.sin(yaw)
    aside = -(t.x_m - start.x_m) * math.sin(yaw) + (t.y_m - start.y_m) * math.cos(yaw)
    # Stick forward (x > 0) flies forward, at up to 2.8 m/s. Not quite straight: POSITION mode frees the
    # heading while the sticks translate, and it wanders (0.1 rad in these 4 s, 7% of the way aside).
    assert ahead > 4.0 and abs(aside) < 0.15 * ahead
    assert abs(t.z_m - z0) < 0.3  # throttle centred: height held
    forward[0] = 0
    sticks.fly(4.0)  # released: brakes and holds
    assert math.hypot(sil.truth.vx_m_s, sil.truth.vy_m_s) < 0.2 and c.mode.name is FlightMode.POSITION
