"""The guided and message commands, through the core in bytes: SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL,
REQUEST_MESSAGE (and the old capability and home requests), NAV_RETURN_TO_LAUNCH, DO_REPOSITION,
DO_CHANGE_SPEED, DO_SET_STANDARD_MODE and the SET_MODE message. Each command gets exactly one COMMAND_ACK,
with PX4's result code, and a refusal the state explains says why in a STATUSTEXT.

Then over UDP loopback with pymavlink's mavutil as the ground station, in lockstep SIL: a rate change
measured on the simulated clock, a one-shot AUTOPILOT_VERSION, a reposition flown to within 0.3 m, a
return that lands at home; and the COMMAND_ACK latency with the loop paced to real time (printed).
"""

from __future__ import annotations

import math
import random
import statistics
import threading
import time

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode, TrajectorySetpoint
from autopilot.mavlink import identity
from autopilot.mavlink.services import standard_modes
from autopilot.runtime.sil import Sil
from tests.mavlink.helpers import of_type
from tests.mavlink.test_mavlink_commands import ack_of, long
from tests.mavlink.test_mavlink_udp_gcs import Station

M = mavlink
NAN = math.nan
INT32_MAX = 2**31 - 1


def texts(msgs) -> str:
    """Every STATUSTEXT's words, chunks joined back (a long reason comes in 50-character pieces)."""
    return "".join(t.text for t in of_type(msgs, "STATUSTEXT"))


def command_int(command: int, frame: int, *params: float, x: int = 0, y: int = 0, z: float = 0.0):
    p = list(params) + [0.0] * (4 - len(params))
    return M.MAVLink_command_int_message(1, 1, frame, command, 0, 0, *p, x, y, z)


def flying(rig, altitude_m: float = 2.0):
    """Ready, armed and holding ``altitude_m`` above home."""
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.arm().ok and c.takeoff(altitude_m).ok
    assert rig.sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=15)
    rig.run(1.0)
    return c


# --- SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL ---------------------------------------------------------


def test_set_message_interval_changes_a_stream_measured_on_the_simulated_clock(rig):
    rig.ready()
    att = M.MAVLINK_MSG_ID_ATTITUDE
    answer = rig.send(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 25_000))  # 40 Hz
    assert ack_of(answer, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    assert len(of_type(rig.run(5.0), "ATTITUDE")) in (200, 201)
    assert ack_of(rig.send(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1)), 511).result == M.MAV_RESULT_ACCEPTED
    assert of_type(rig.run(1.0), "ATTITUDE") == []
    assert ack_of(rig.send(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0)), 511).result == M.MAV_RESULT_ACCEPTED
    assert len(of_type(rig.run(2.0), "ATTITUDE")) in (30, 31)  # PX4's 15 Hz default again


@pytest.mark.parametrize(("msg_id", "interval", "result"), [
    (M.MAVLINK_MSG_ID_HEARTBEAT, 100_000, M.MAV_RESULT_FAILED),  # PX4: the heartbeat's rate is not a stream's
    (M.MAVLINK_MSG_ID_ADSB_VEHICLE, 100_000, M.MAV_RESULT_FAILED),  # not a message we stream
    (M.MAVLINK_MSG_ID_ATTITUDE, NAN, M.MAV_RESULT_DENIED),
    (NAN, 100_000, M.MAV_RESULT_DENIED),
])
def test_set_message_interval_refusals(rig, msg_id, interval, result):
    answer = rig.send(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval))
    assert ack_of(answer, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == result
    assert rig.server.telemetry.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) == round(1e6 / 15)


def test_a_stream_can_be_started_for_a_message_sent_only_on_request(rig):
    version = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    assert of_type(rig.run(2.0), "AUTOPILOT_VERSION") == []
    assert ack_of(rig.send(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, version, 500_000)), 511).result == 0
    assert len(of_type(rig.run(2.0), "AUTOPILOT_VERSION")) in (4, 5)


def test_message_interval_is_reported_both_ways(rig):
    att = M.MAVLINK_MSG_ID_ATTITUDE
    answer = rig.send(long(M.MAV_CMD_GET_MESSAGE_INTERVAL, att))
    assert ack_of(answer, M.MAV_CMD_GET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    (mi,) = of_type(answer, "MESSAGE_INTERVAL")
    assert (mi.message_id, mi.interval_us) == (att, 66_667)
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ADSB_VEHICLE))
    assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    (mi,) = of_type(answer, "MESSAGE_INTERVAL")
    assert (mi.message_id, mi.interval_us) == (M.MAVLINK_MSG_ID_ADSB_VEHICLE, 0)  # 0: not available


# --- REQUEST_MESSAGE and the old requests -----------------------------------------------------------------


def test_request_message_sends_one_message_before_its_ack(rig):
    rig.step()
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    names = [m.get_type() for m in answer if m.get_type() in ("AUTOPILOT_VERSION", "COMMAND_ACK")]
    assert names == ["AUTOPILOT_VERSION", "COMMAND_ACK"]
    assert of_type(rig.run(1.0), "AUTOPILOT_VERSION") == []  # a one-shot, not a stream


def test_old_capability_and_home_requests(rig):
    answer = rig.send(long(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1))
    assert ack_of(answer, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES).result == M.MAV_RESULT_ACCEPTED
    assert len(of_type(answer, "AUTOPILOT_VERSION")) == 1
    answer = rig.send(long(M.MAV_CMD_GET_HOME_POSITION))  # t = 0: no position yet, so no home
    assert ack_of(answer, M.MAV_CMD_GET_HOME_POSITION).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    rig.ready()
    answer = rig.send(long(M.MAV_CMD_GET_HOME_POSITION))
    assert ack_of(answer, M.MAV_CMD_GET_HOME_POSITION).result == M.MAV_RESULT_ACCEPTED
    assert len(of_type(answer, "HOME_POSITION")) == 1


def test_request_message_refusals(rig):
    rig.step()
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT))  # nothing yet
    assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert of_type(answer, "GLOBAL_POSITION_INT") == [] and of_type(answer, "STATUSTEXT") == []
    # COMPONENT_INFORMATION (395), which QGC asks only if COMPONENT_METADATA (397, served) fails: not sent.
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, 395))
    assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_DENIED  # PX4's answer to unknown
    assert of_type(answer, "STATUSTEXT") == []  # a probe, not an operator's mistake
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, NAN))
    assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_DENIED


def test_available_modes_by_index_and_all_at_once(rig):
    n = len(FlightMode)
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0))
    assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    modes = of_type(answer, "AVAILABLE_MODES")
    assert [m.mode_index for m in modes] == list(range(1, n + 1)) and {m.number_modes for m in modes} == {n}
    by_custom = {identity.from_px4(*identity.custom_mode_parts(m.custom_mode)): m for m in modes}
    assert set(by_custom) == set(FlightMode)  # each mode once, settable by DO_SET_MODE with that custom mode
    assert by_custom[FlightMode.POSITION].standard_mode == M.MAV_STANDARD_MODE_POSITION_HOLD
    assert by_custom[FlightMode.RTL].standard_mode == M.MAV_STANDARD_MODE_SAFE_RECOVERY
    assert by_custom[FlightMode.POSITION].mode_name == ""  # standard: the ground station names it
    assert by_custom[FlightMode.HOLD].standard_mode == M.MAV_STANDARD_MODE_NON_STANDARD
    assert by_custom[FlightMode.HOLD].mode_name == "Hold"
    assert by_custom[FlightMode.ACRO].properties & M.MAV_MODE_PROPERTY_ADVANCED
    assert not by_custom[FlightMode.MISSION].properties
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 3))
    assert [m.mode_index for m in of_type(answer, "AVAILABLE_MODES")] == [3]
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, n + 1))
    assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_DENIED
    assert of_type(answer, "AVAILABLE_MODES") == []


def test_current_mode_on_change_and_at_half_a_hertz(rig):
    msgs = rig.run(10.0)
    assert 5 <= len(of_type(msgs, "CURRENT_MODE")) <= 7  # the first tick's, then 0.5 Hz
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.set_mode(FlightMode.POSITION).ok
    now = of_type(rig.step(), "CURRENT_MODE")[-1]  # at once, not at the next period
    assert now.standard_mode == M.MAV_STANDARD_MODE_POSITION_HOLD
    assert now.custom_mode == now.intended_custom_mode == identity.TO_PX4[FlightMode.POSITION].custom_mode
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR))
    assert [m.seq for m in of_type(answer, "AVAILABLE_MODES_MONITOR")] == [0]


def test_current_mode_tells_the_intended_mode_while_a_failsafe_overrides_it(rig):
    c = flying(rig)
    offboard = c.modes[FlightMode.OFFBOARD]
    lp = rig.sil.vehicle.local_position
    offboard.set_setpoint(TrajectorySetpoint(rig.sil.now_s, lp.x_m, lp.y_m, lp.z_m), rig.sil.now_s)
    assert c.set_mode(FlightMode.OFFBOARD).ok
    msgs = rig.run(2.0)  # no more setpoints: the offboard-loss failsafe holds
    assert c.mode.name is FlightMode.HOLD
    cm = of_type(msgs, "CURRENT_MODE")[-1]
    assert cm.custom_mode == identity.TO_PX4[FlightMode.HOLD].custom_mode
    assert cm.intended_custom_mode == identity.TO_PX4[FlightMode.OFFBOARD].custom_mode


# --- RTL, reposition, speed ------------------------------------------------------------------------------


def test_return_to_launch_does_nothing_on_the_ground_and_is_flown_in_the_air(rig):
    rig.ready()
    answer = rig.send(long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    assert ack_of(answer, M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED  # as PX4
    assert "landed, nothing to do" in texts(answer)
    c = rig.sil.vehicle.commander
    assert c.mode.name is FlightMode.HOLD and not c.armed
    assert c.arm().ok and c.takeoff(2.0).ok
    assert rig.sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=15)
    answer = rig.send(long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    assert ack_of(answer, M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    assert c.mode.name is FlightMode.RTL


def test_reposition_sets_the_hold_target_from_global_coordinates(rig):
    c = flying(rig)
    origin = rig.server.origin
    lat, lon, _ = origin.to_global(3.0, -2.0, 0.0)
    answer = rig.send(long(M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0.5,
                           lat, lon, origin.alt_m + 4.0))  # AMSL
    assert ack_of(answer, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_ACCEPTED
    hold = c.modes[FlightMode.HOLD]
    # COMMAND_LONG carries lat/lon as float32: 4e-6 degrees, about 0.4 m here (hence COMMAND_INT).
    assert c.mode is hold and hold.target == pytest.approx((3.0, -2.0, -4.0, 0.5), abs=0.5)
    assert hold.target[2:] == pytest.approx((-4.0, 0.5), abs=1e-4)
    lat, lon, _ = origin.to_global_int(3.0, -2.0, 0.0)
    cmd = command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT, -1, 0, 0, NAN, x=lat, y=lon, z=origin.alt_m + 4)
    assert ack_of(rig.send(cmd), M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_ACCEPTED
    assert hold.target == pytest.approx((3.0, -2.0, -4.0, 0.5), abs=0.01)  # 1e-7 degrees: 1 cm
    # COMMAND_INT, relative altitude; INT32_MAX lat/lon and NaN yaw keep the present target.
    cmd = command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 0, 0, NAN,
                      x=INT32_MAX, y=INT32_MAX, z=1.5)
    assert ack_of(rig.send(cmd), M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_ACCEPTED  # in HOLD: no flag needed
    assert hold.target == pytest.approx((3.0, -2.0, c.home[2] - 1.5, 0.5), abs=0.01)


def test_reposition_refusals(rig):
    rig.ready()
    origin = rig.server.origin
    lat, lon, alt = origin.to_global(1.0, 1.0, -2.0)
    flag = M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    answer = rig.send(long(M.MAV_CMD_DO_REPOSITION, -1, flag, 0, NAN, lat, lon, alt))
    assert ack_of(answer, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_DENIED  # on the ground
    assert "in the air" in texts(answer)
    c = flying(rig)
    assert c.set_mode(FlightMode.POSITION).ok
    answer = rig.send(long(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, lat, lon, alt))  # no flag, not in HOLD
    assert ack_of(answer, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_DENIED and "change-mode" in texts(answer)
    answer = rig.send(long(M.MAV_CMD_DO_REPOSITION, -1, flag, 0, NAN, 0.0, 0.0, alt))  # (0, 0): the Atlantic
    assert ack_of(answer, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_DENIED and "km" in texts(answer)
    answer = rig.send(long(M.MAV_CMD_DO_REPOSITION, -1, flag, 0, NAN, 123.0, lon, alt))
    assert ack_of(answer, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_DENIED
    cmd = command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_LOCAL_NED, -1, flag, 0, NAN, x=10_000, y=0, z=-2)
    answer = rig.send(cmd)
    assert ack_of(answer, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_DENIED and "frame" in texts(answer)
    assert c.mode.name is FlightMode.POSITION


def test_change_speed_sets_the_cruise_speed_of_missions_and_returns(rig):
    rig.step()
    p, c = rig.sil.params, rig.sil.vehicle.commander
    answer = rig.send(long(M.MAV_CMD_DO_CHANGE_SPEED, M.SPEED_TYPE_GROUNDSPEED, 3.5, -1))
    assert ack_of(answer, M.MAV_CMD_DO_CHANGE_SPEED).result == M.MAV_RESULT_ACCEPTED
    assert p["MPC_XY_CRUISE"] == 3.5
    assert c.modes[FlightMode.RTL].trajectory.cruise_speed_m_s == 3.5  # a return under way speeds up at once
    assert c.modes[FlightMode.MISSION].runner.trajectory.cruise_speed_m_s == 3.5
    pv = [m for m in answer + rig.step() if m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_XY_CRUISE"]
    assert pv and pv[-1].param_value == 3.5  # the ground station's parameter list follows
    assert ack_of(rig.send(long(M.MAV_CMD_DO_CHANGE_SPEED, 1, -1)), 178).result == M.MAV_RESULT_ACCEPTED
    assert p["MPC_XY_CRUISE"] == 3.5  # -1: no change
    assert ack_of(rig.send(long(M.MAV_CMD_DO_CHANGE_SPEED, 0, -2)), 178).result == M.MAV_RESULT_ACCEPTED
    assert p["MPC_XY_CRUISE"] == p.spec("MPC_XY_CRUISE").default  # -2: the default (airspeed: as ground speed)


@pytest.mark.parametrize(("kind", "speed", "words"), [
    (M.SPEED_TYPE_CLIMB_SPEED, 1.0, "MPC_Z_VEL_MAX_UP"),
    (7, 1.0, "speed type"),
    (M.SPEED_TYPE_GROUNDSPEED, 50.0, "outside"),
    (M.SPEED_TYPE_GROUNDSPEED, 0.0, "outside"),
    (M.SPEED_TYPE_GROUNDSPEED, NAN, "not finite"),
])
def test_change_speed_refusals(rig, kind, speed, words):
    answer = rig.send(long(M.MAV_CMD_DO_CHANGE_SPEED, kind, speed))
    assert ack_of(answer, M.MAV_CMD_DO_CHANGE_SPEED).result == M.MAV_RESULT_DENIED and words in texts(answer)
    assert rig.sil.params["MPC_XY_CRUISE"] == rig.sil.params.spec("MPC_XY_CRUISE").default


# --- standard modes and SET_MODE --------------------------------------------------------------------------


@pytest.mark.parametrize(("standard", "mode"), [
    (M.MAV_STANDARD_MODE_POSITION_HOLD, FlightMode.POSITION),
    (M.MAV_STANDARD_MODE_ALTITUDE_HOLD, FlightMode.ALTITUDE),
    (M.MAV_STANDARD_MODE_LAND, FlightMode.LAND),
    (M.MAV_STANDARD_MODE_TAKEOFF, FlightMode.TAKEOFF),
])
def test_set_standard_mode(rig, standard, mode):
    rig.ready()
    answer = rig.send(long(M.MAV_CMD_DO_SET_STANDARD_MODE, standard))
    assert ack_of(answer, M.MAV_CMD_DO_SET_STANDARD_MODE).result == M.MAV_RESULT_ACCEPTED
    assert rig.sil.vehicle.commander.mode.name is mode
    assert standard_modes.from_standard(standard) is mode


def test_standard_takeoff_climbs_to_mis_takeoff_alt_whatever_was_asked_before(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.takeoff(1.0).ok and c.set_mode(FlightMode.HOLD).ok
    assert ack_of(rig.send(long(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_TAKEOFF)), 262).result == 0
    assert c.mode.name is FlightMode.TAKEOFF and math.isnan(c.modes[FlightMode.TAKEOFF].altitude_m)


def test_standard_safe_recovery_is_the_return(rig):
    c = flying(rig)
    answer = rig.send(long(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_SAFE_RECOVERY))
    assert ack_of(answer, M.MAV_CMD_DO_SET_STANDARD_MODE).result == M.MAV_RESULT_ACCEPTED
    assert c.mode.name is FlightMode.RTL


@pytest.mark.parametrize(("standard", "result"), [
    (M.MAV_STANDARD_MODE_ORBIT, M.MAV_RESULT_TEMPORARILY_REJECTED),  # flown, but in the air only
    (M.MAV_STANDARD_MODE_CRUISE, M.MAV_RESULT_FAILED),
    (M.MAV_STANDARD_MODE_NON_STANDARD, M.MAV_RESULT_FAILED),
    (M.MAV_STANDARD_MODE_MISSION, M.MAV_RESULT_DENIED),  # supported, but nothing uploaded
])
def test_set_standard_mode_refusals(rig, standard, result):
    rig.ready()
    answer = rig.send(long(M.MAV_CMD_DO_SET_STANDARD_MODE, standard))
    assert ack_of(answer, M.MAV_CMD_DO_SET_STANDARD_MODE).result == result and texts(answer)
    assert rig.sil.vehicle.commander.mode.name is FlightMode.HOLD


def test_the_set_mode_message_is_answered_as_do_set_mode(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    answer = rig.send(M.MAVLink_set_mode_message(1, custom, identity.TO_PX4[FlightMode.POSITION].custom_mode))
    assert ack_of(answer, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED
    assert c.mode.name is FlightMode.POSITION
    answer = rig.send(M.MAVLink_set_mode_message(1, custom, identity.Px4Mode(4, 9).custom_mode))  # AUTO.PRECLAND
    assert ack_of(answer, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_UNSUPPORTED
    assert of_type(rig.send(M.MAVLink_set_mode_message(2, custom, 0)), "COMMAND_ACK") == []  # another system's


# --- over UDP, lockstep SIL --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def station():
    s = Station()
    c = s.sil.vehicle.commander
    s.pump(lambda msgs: c.prearm_check().ok, sim_s=10)  # reading, the ground station learns where we are
    yield s
    s.close()


def fly(station, seconds: float, until=None) -> bool:
    """Step up to ``seconds`` simulated, reading the ground station every tick (an unread UDP buffer fills
    and then drops what comes next, acknowledgements included); True once ``until()`` holds."""
    deadline = time.monotonic() + 10.0
    for _ in range(round(seconds * station.sil.loop_hz)):
        if until is not None and until():
            return True
        station.sil.step()
        station.drain()
        assert time.monotonic() < deadline, "wall-clock timeout"
    return until is None or until()


def _ack(station, command: int, sim_s: float = 1.0):
    return station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "COMMAND_ACK"
                                           and m.command == command), None), sim_s)


def test_udp_set_message_interval_changes_attitude_rate_over_simulated_time(station):
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE,
                                      10_000, 0, 0, 0, 0, 0)  # 100 Hz
    assert _ack(station, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    t0 = station.sil.now_s
    got = station.collect("ATTITUDE", 400, sim_s=5.0)
    rate_hz = (len(got) - 1) / ((got[-1].time_boot_ms - got[0].time_boot_ms) / 1000.0)
    assert station.sil.now_s - t0 == pytest.approx(4.0, abs=0.05)  # 400 of them took 4 simulated seconds
    assert rate_hz == pytest.approx(100.0, rel=0.02)
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 0,
                                      0, 0, 0, 0, 0)
    assert _ack(station, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED


def test_udp_request_message_autopilot_version_arrives_once(station):
    station.drain()
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                      0, 0, 0, 0, 0, 0)
    assert _ack(station, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    fly(station, 1.0)
    versions = [m for m in station.seen if m.get_type() == "AUTOPILOT_VERSION"]
    assert len(versions) == 1
    assert versions[0].capabilities & M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT


def test_udp_reposition_flies_to_the_point(station):
    sil, c = station.sil, station.sil.vehicle.commander
    sil.params.set("COM_DISARM_PRFLT", 0.0)
    station.gcs.arducopter_arm()
    assert _ack(station, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, *[NAN] * 6, sil.origin[2] + 3.0)
    assert _ack(station, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
    assert fly(station, 20.0, until=lambda: c.mode.name is FlightMode.HOLD)
    target = (4.0, 3.0, -4.0)
    lat, lon, alt = station.server.origin.to_global_int(*target)
    # As QGroundControl's "go to location": COMMAND_INT, GLOBAL frame (AMSL), change-mode flag.
    station.gcs.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0, -1,
                                     M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN, lat, lon, alt / 1000.0)
    assert _ack(station, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_ACCEPTED
    fly(station, 16.0)  # 0.42 m at 8 s (an overshoot), 0.16 m at 12 s, 0.03 m at 16 s
    t = sil.truth
    error = math.dist((t.x_m, t.y_m, t.z_m), target)
    assert error < 0.3, error


def test_udp_return_to_launch_lands_at_home(station):
    sil, c = station.sil, station.sil.vehicle.commander
    assert not c.landed and c.home is not None
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
    assert _ack(station, M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    assert fly(station, 60.0, until=lambda: not c.armed)  # returned, landed, disarmed
    t = sil.truth
    assert t.on_ground and math.hypot(t.x_m - c.home[0], t.y_m - c.home[1]) < 0.3


# --- COMMAND_ACK latency at real-time pacing ----------------------------------------------------------------


def test_command_ack_latency_at_real_time_pacing(capsys):
    """The loop paced to the wall clock, as for a ground station watching; a ground-station thread sends
    commands and times each COMMAND_ACK. Printed, not asserted (speed is for benchmarks)."""
    from pymavlink import mavutil

    from autopilot.mavlink.server import MavlinkServer

    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = gcs.port.getsockname()[1]
    sil = Sil(seed=0)
    server = MavlinkServer(sil.bus, sil.commands, sil.params, sil.origin, urls=[f"udpout:127.0.0.1:{port}"])
    sil.services.append(server.poll)
    # As assemble() wires it: the link is read while the loop waits, which wakes for its packets.
    sil.idle.append(server.poll)
    sil.wake_fds.append(server.transport.fds)
    commands = {
        "REQUEST_MESSAGE(AUTOPILOT_VERSION)": (M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
        "DO_SET_MODE(HOLD)": (M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3),
        "SET_MESSAGE_INTERVAL(ATTITUDE)": (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0),
    }
    latencies: dict[str, list[float]] = {name: [] for name in commands}
    done = threading.Event()
    pause = random.Random(0)

    def ground_station():
        try:
            assert gcs.wait_heartbeat(timeout=5.0) is not None
            for _ in range(20):
                for name, (command, *params) in commands.items():
                    p = list(params) + [0.0] * (7 - len(params))
                    start = time.perf_counter()
                    gcs.mav.command_long_send(1, 1, command, 0, *p)
                    ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
                    if ack is not None and ack.command == command:
                        latencies[name].append(time.perf_counter() - start)
                    time.sleep(pause.uniform(0.005, 0.015))  # at every phase of the 4 ms loop
        finally:
            done.set()

    thread = threading.Thread(target=ground_station, daemon=True)
    thread.start()
    try:
        sil.run_paced(seconds=20.0, speed=1.0, stop=done.is_set)
    finally:
        thread.join(timeout=5.0)
        server.close()
        gcs.close()
    assert all(len(v) == 20 for v in latencies.values()), {k: len(v) for k, v in latencies.items()}
    with capsys.disabled():
        for name, values in latencies.items():
            median_ms, max_ms = statistics.median(values) * 1e3, max(values) * 1e3
            print(f"\n  COMMAND_ACK latency, real-time pacing, {name}: median {median_ms:.2f} ms, "
                  f"max {max_ms:.2f} ms ({len(values)} commands)", end="")
        print()
