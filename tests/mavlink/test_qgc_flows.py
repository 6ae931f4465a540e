"""QGroundControl's own ways of commanding a PX4 vehicle, byte for byte as its PX4 firmware plugin sends them
(src/FirmwarePlugin/PX4/PX4FirmwarePlugin.cc, src/Vehicle/Vehicle.cc): mode changes by the SET_MODE message
with the heartbeat's base_mode (armed bit included), take-off before arming, "start mission" as a mode change
then an arm, pause as a DO_REPOSITION with every coordinate NaN, change altitude, and its connect questions."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from autopilot.mavlink import identity
from tests.mavlink.helpers import of_type
from tests.mavlink.test_mavlink_commands import ack_of
from tests.mavlink.test_mavlink_mission import mission_rig, origin_of, square_items, upload

M = mavlink
NAN = math.nan
CUSTOM, ARMED = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, M.MAV_MODE_FLAG_SAFETY_ARMED


def heartbeat_of(rig):
    return of_type(rig.run(1.1), "HEARTBEAT")[-1]


def qgc_set_mode(rig, mode: FlightMode):
    """PX4FirmwarePlugin::setFlightMode: the vehicle's current base_mode with the custom bit, the PX4 number."""
    hb = heartbeat_of(rig)
    return rig.send(M.MAVLink_set_mode_message(1, hb.base_mode | CUSTOM, identity.TO_PX4[mode].custom_mode))


def qgc_arm(rig):
    return rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))


def amsl_now(rig) -> float:
    return of_type(rig.run(0.3), "GLOBAL_POSITION_INT")[-1].alt / 1000.0


def ready_rig():
    rig = mission_rig()
    rig.ready()
    return rig


def test_takeoff_before_arming_then_arm_as_qgc_does():
    rig = ready_rig()
    target_amsl = amsl_now(rig) + 3.0  # guidedModeTakeoff: the current AMSL altitude plus the slider's
    answer = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, -1, 0, 0, NAN, NAN, NAN,
                                                     target_amsl))
    assert ack_of(answer, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
    assert ack_of(qgc_arm(rig), M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
    c = rig.sil.vehicle.commander
    assert rig.sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=20)
    rig.sil.run_for(3)
    assert -rig.sil.truth.z_m == pytest.approx(3.0, abs=0.3)


def test_mode_change_by_set_mode_ignores_the_armed_bit_qgc_copies_from_the_heartbeat():
    rig = ready_rig()
    c = rig.sil.vehicle.commander
    assert c.arm().ok and c.takeoff(2.0).ok
    assert rig.sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=20)
    assert heartbeat_of(rig).base_mode & ARMED
    qgc_set_mode(rig, FlightMode.POSITION)
    hb = heartbeat_of(rig)
    assert identity.from_px4((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF) is FlightMode.POSITION
    assert c.armed and hb.base_mode & ARMED
    # And from the ground, disarmed: QGC's base_mode then has no armed bit, and SET_MODE must not arm.
    rig2 = ready_rig()
    qgc_set_mode(rig2, FlightMode.ALTITUDE)
    assert rig2.sil.vehicle.commander.mode.name is FlightMode.ALTITUDE and not rig2.sil.vehicle.commander.armed


def test_start_mission_is_a_mode_change_then_an_arm_and_it_flies():
    """PX4FirmwarePlugin::startMission: SET_MODE AUTO.MISSION on the ground, then arm; MISSION_START is never
    sent. The vehicle takes off and flies the uploaded square."""
    rig = ready_rig()
    ack = upload(rig, square_items(origin_of(rig)))
    assert ack.type == M.MAV_MISSION_ACCEPTED
    qgc_set_mode(rig, FlightMode.MISSION)
    c = rig.sil.vehicle.commander
    assert c.mode.name is FlightMode.MISSION
    assert ack_of(qgc_arm(rig), M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
    msgs = []
    for _ in range(60):
        msgs += rig.run(1.0)
        if c.landed and not c.armed:
            break
    reached = sorted({m.seq for m in of_type(msgs, "MISSION_ITEM_REACHED")})
    assert reached[-1] == len(square_items(origin_of(rig))) - 1 and not c.armed
    assert max(-m.z for m in of_type(msgs, "LOCAL_POSITION_NED")) > 2.0


def test_pause_is_a_reposition_with_every_coordinate_nan_and_holds_where_it_is():
    """GuidedActionsController's Pause: DO_REPOSITION p2 = CHANGE_MODE, p4..p7 NaN -> HOLD here; then QGC's
    change-altitude sends a second one with only p7 (AMSL)."""
    rig = ready_rig()
    assert upload(rig, square_items(origin_of(rig))).type == M.MAV_MISSION_ACCEPTED
    c = rig.sil.vehicle.commander
    assert c.arm().ok and c.set_mode(FlightMode.MISSION).ok
    rig.sil.run_for(10.0)  # past the take-off, on the square's first leg
    answer = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_REPOSITION, 0, -1,
                                                     M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN, NAN, NAN, NAN))
    assert ack_of(answer, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_ACCEPTED
    assert c.mode.name is FlightMode.HOLD
    rig.sil.run_for(5.0)  # braking (from up to 5 m/s, PX4's cruise)
    here = rig.sil.truth
    rig.sil.run_for(4.0)
    there = rig.sil.truth
    assert math.hypot(there.x_m - here.x_m, there.y_m - here.y_m) < 0.15  # it stays put
    up = amsl_now(rig) + 1.5
    answer = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_REPOSITION, 0, -1,
                                                     M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN, NAN, NAN, up))
    assert ack_of(answer, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_ACCEPTED
    rig.sil.run_for(6.0)
    t = rig.sil.truth
    assert math.hypot(t.x_m - there.x_m, t.y_m - there.y_m) < 0.2 and amsl_now(rig) == pytest.approx(up, abs=0.25)


def test_connect_questions_each_get_one_immediate_answer():
    """The initial-connect requests and the probes QGroundControl sends after them: each gets its ACK in the
    same tick (QGC retries an unanswered REQUEST_MESSAGE three times, ~9 s)."""
    rig = ready_rig()
    expected = {
        M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: (M.MAV_RESULT_ACCEPTED, "AUTOPILOT_VERSION"),
        300: (M.MAV_RESULT_ACCEPTED, "PROTOCOL_VERSION"),
        397: (M.MAV_RESULT_ACCEPTED, "COMPONENT_METADATA"),  # general.json's URI and CRC (component_metadata.py)
        395: (M.MAV_RESULT_DENIED, None),  # COMPONENT_INFORMATION, the deprecated fallback
        M.MAVLINK_MSG_ID_AVAILABLE_MODES: (M.MAV_RESULT_ACCEPTED, "AVAILABLE_MODES"),
        M.MAVLINK_MSG_ID_CAMERA_INFORMATION: (M.MAV_RESULT_DENIED, None),
        280: (M.MAV_RESULT_DENIED, None),  # GIMBAL_MANAGER_INFORMATION
    }
    for msg_id, (result, reply) in expected.items():
        p2 = 1 if msg_id == M.MAVLINK_MSG_ID_AVAILABLE_MODES else 0
        answer = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, p2,
                                                         0, 0, 0, 0, 0))
        assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == result, msg_id
        if reply:
            assert of_type(answer, reply), reply
    answer = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_CAMERA_INFORMATION, 0, 1,
                                                     0, 0, 0, 0, 0, 0))
    assert ack_of(answer, M.MAV_CMD_REQUEST_CAMERA_INFORMATION).result == M.MAV_RESULT_UNSUPPORTED
    v = of_type(rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0,
                                                        0)), "AUTOPILOT_VERSION")[0]
    # QGC's PX4 plugin warns below PX4 1.4.1 and nags about "latest stable" for an OFFICIAL build.
    assert v.flight_sw_version >> 8 >= (1 << 16 | 4 << 8 | 1)
    assert v.flight_sw_version & 0xFF != M.FIRMWARE_VERSION_TYPE_OFFICIAL


def test_set_home_here_from_the_map_and_rtl_returns_there():
    """Vehicle::doSetHome: DO_SET_HOME p1 0, p5/p6 lat/lon, p7 AMSL; arming keeps it; RTL lands on it."""
    rig = ready_rig()
    origin = origin_of(rig)
    ground_amsl = amsl_now(rig)
    lat, lon, _ = origin.to_global(3.0, -2.0, 0.0)
    answer = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, NAN, lat, lon,
                                                     ground_amsl))
    assert ack_of(answer, M.MAV_CMD_DO_SET_HOME).result == M.MAV_RESULT_ACCEPTED
    home = of_type(rig.run(2.5), "HOME_POSITION")[-1]
    # COMMAND_LONG carries lat/lon as float32: ~0.5 m of resolution here (COMMAND_INT would be exact).
    assert (home.latitude, home.longitude) == pytest.approx((round(lat * 1e7), round(lon * 1e7)), abs=50)
    c = rig.sil.vehicle.commander
    assert c.arm().ok and c.takeoff(2.5).ok
    assert rig.sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=20)
    assert c.home[:2] == pytest.approx((3.0, -2.0), abs=0.5)  # arming did not move it
    assert c.set_mode(FlightMode.RTL).ok
    assert rig.sil.run_until(lambda: not c.armed, timeout_s=60)
    t = rig.sil.truth
    assert math.hypot(t.x_m - c.home[0], t.y_m - c.home[1]) < 0.3


@pytest.mark.parametrize("params, result", [
    ((0, 0, 0, NAN, 91.0, 0.0, 500.0), M.MAV_RESULT_DENIED),  # not a latitude
    ((0, 0, 0, NAN, NAN, NAN, NAN), M.MAV_RESULT_DENIED),
])
def test_a_bad_home_is_refused_and_home_is_unchanged(params, result):
    rig = ready_rig()
    c = rig.sil.vehicle.commander
    before = c.home
    answer = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_HOME, 0, *params))
    assert ack_of(answer, M.MAV_CMD_DO_SET_HOME).result == result
    assert c.home == before and of_type(answer, "STATUSTEXT")
