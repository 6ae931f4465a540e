"""Outputs as PX4 describes them, end to end: a pymavlink ground station over UDP loopback routes spare outputs to
"Peripheral via Actuator Set n" (PWM_MAIN_FUNCn), asks for ACTUATOR_OUTPUT_STATUS, and moves them with
DO_SET_ACTUATOR as a COMMAND_INT (x/y scaled 1e7, INT32_MAX: leave as it is), a COMMAND_LONG, and a mission item that
the lockstep SIL flies to
(PX4's test_command_int_set_actuator_single_unset_param and test_mission_set_actuator_scaling).
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink.services.actuators import actuator_pwm_us
from autopilot.mavlink.services.params import int_to_wire
from tests.mavlink.test_mavlink_mission import Station, item_int

M = mavlink
NAN = math.nan
INT32_MAX = 2**31 - 1
DISARMED_US = 900.0  # PWM_MAIN_DISARM's default
ALT_M = 3.0


@pytest.fixture
def station():
    s = Station()
    c = s.sil.vehicle.commander
    assert s.sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    s.sil.step()
    assert s.gcs.wait_heartbeat(timeout=2.0) is not None
    yield s
    s.close()


def _set_int_param(station, name: str, value: int) -> None:
    station.gcs.mav.param_set_send(1, 1, name.encode(), int_to_wire(value), M.MAV_PARAM_TYPE_INT32)
    station.pump(lambda msgs: any(m.get_type() == "PARAM_VALUE" and m.param_id == name for m in msgs), sim_s=1.0)
    assert station.sil.params[name] == value


def _route_and_stream(station) -> None:
    _set_int_param(station, "PWM_MAIN_FUNC5", 305)  # actuator 5
    _set_int_param(station, "PWM_MAIN_FUNC6", 306)  # actuator 6
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 50_000, 0, 0, 0, 0, 0)
    assert _ack(station, M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_ACCEPTED


def _ack(station, command: int) -> int:
    ack = station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "COMMAND_ACK"
                                          and m.command == command), None), sim_s=1.0)
    return ack.result


def _outputs(station, sim_s: float = 0.5) -> list[float]:
    status = station.pump(lambda msgs: next((m for m in reversed(msgs) if m.get_type() == "ACTUATOR_OUTPUT_STATUS"),
                                            None), sim_s=sim_s)
    assert status.active == 8
    return list(status.actuator[:8])


def _set_actuator_int(station, a5: float | None, a6: float | None) -> int:
    x = INT32_MAX if a5 is None else round(a5 * 1e7)
    y = INT32_MAX if a6 is None else round(a6 * 1e7)
    station.gcs.mav.command_int_send(1, 1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_SET_ACTUATOR, 0, 0,
                                     NAN, NAN, NAN, NAN, x, y, 0.0)
    return _ack(station, M.MAV_CMD_DO_SET_ACTUATOR)


def test_command_int_sets_one_actuator_and_leaves_the_unset_one(station):
    _route_and_stream(station)
    out = _outputs(station)
    assert out[4] == out[5] == DISARMED_US  # never set: the disarmed pulse
    assert out[6] == out[7] == 0.0  # off
    assert all(o == DISARMED_US for o in out[:4])  # motors, disarmed

    assert _set_actuator_int(station, 0.5, None) == M.MAV_RESULT_ACCEPTED
    out = _outputs(station)
    assert out[4] == actuator_pwm_us(0.5, 1000.0, 2000.0) == 1750.0
    assert out[5] == DISARMED_US  # INT32_MAX: unchanged, not saturated

    assert _set_actuator_int(station, None, -1.0) == M.MAV_RESULT_ACCEPTED
    out = _outputs(station)
    assert (out[4], out[5]) == (1750.0, 1000.0)


def test_a_value_out_of_range_is_denied_and_changes_nothing(station):
    _route_and_stream(station)
    assert _set_actuator_int(station, 0.25, None) == M.MAV_RESULT_ACCEPTED
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_ACTUATOR, 0, NAN, NAN, NAN, NAN, -0.5, 2.0, 0)
    assert _ack(station, M.MAV_CMD_DO_SET_ACTUATOR) == M.MAV_RESULT_DENIED
    out = _outputs(station)
    assert (out[4], out[5]) == (1625.0, DISARMED_US)  # actuator 5 kept, though its own value was valid
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_ACTUATOR, 0, NAN, NAN, NAN, NAN, -0.5, NAN, 0)
    assert _ack(station, M.MAV_CMD_DO_SET_ACTUATOR) == M.MAV_RESULT_ACCEPTED
    assert _outputs(station)[4] == 1250.0


def test_motor_outputs_carry_the_motor_pulses_when_armed(station):
    _route_and_stream(station)
    station.gcs.arducopter_arm()
    assert _ack(station, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    out = _outputs(station)
    assert all(1000.0 < o <= 2000.0 for o in out[:4]), out  # armed: the motors' commands, not the disarmed 900
    assert out[4] == out[5] == DISARMED_US


def test_a_mission_item_sets_the_actuator_when_the_mission_gets_there(station):
    """MISSION_ITEM_INT x/y scaled 1e7 as COMMAND_INT's, downloaded unchanged, acting only once reached."""
    _route_and_stream(station)
    origin = station.server.origin

    def at(seq, cmd, north, alt=ALT_M):
        lat, lon, _ = origin.to_global(north, 0.0, 0.0)
        return item_int(seq, cmd, round(lat * 1e7), round(lon * 1e7), alt)

    items = [at(0, M.MAV_CMD_NAV_TAKEOFF, 0.0), at(1, M.MAV_CMD_NAV_WAYPOINT, 4.0),
             item_int(2, M.MAV_CMD_DO_SET_ACTUATOR, round(0.5 * 1e7), INT32_MAX, 0.0, NAN, NAN, NAN, NAN,
                      frame=M.MAV_FRAME_MISSION),
             at(3, M.MAV_CMD_NAV_WAYPOINT, 0.0), at(4, M.MAV_CMD_NAV_LAND, 0.0, 0.0)]
    assert station.upload(items).type == M.MAV_MISSION_ACCEPTED
    down = station.download()[2]
    assert (down.command, down.x, down.y) == (M.MAV_CMD_DO_SET_ACTUATOR, 5_000_000, INT32_MAX)

    station.gcs.arducopter_arm()
    assert _ack(station, M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    station.gcs.set_mode("MISSION")
    assert _ack(station, M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED
    # Until the mission gets to item 2 (right after item 1, the waypoint before it), the output stays as it was.
    station.pump(lambda msgs: any(m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 0 for m in msgs), sim_s=30.0)
    assert _outputs(station, 0.2)[4] == DISARMED_US
    station.pump(lambda msgs: any(m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 2 for m in msgs), sim_s=30.0)
    out = _outputs(station)
    assert (out[4], out[5]) == (1750.0, DISARMED_US)
