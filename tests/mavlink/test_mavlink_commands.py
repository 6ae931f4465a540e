"""COMMAND_LONG / COMMAND_INT through the core in bytes: exactly one COMMAND_ACK per command, the
commander's answer in MAV_RESULT's words, and the refusal's reason as a STATUSTEXT."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode, ManualControl, TrajectorySetpoint
from autopilot.mavlink import identity
from tests.mavlink.helpers import of_type

M = mavlink
NAN = math.nan


def long(command: int, *params: float, system: int = 1):
    p = list(params) + [0.0] * (7 - len(params))
    return M.MAVLink_command_long_message(system, 1, command, 0, *p)


def ack_of(msgs, command: int):
    acks = of_type(msgs, "COMMAND_ACK")
    assert len(acks) == 1, f"expected exactly one COMMAND_ACK, got {acks}"
    assert acks[0].command == command
    assert (acks[0].target_system, acks[0].target_component) == (255, 190)
    return acks[0]


def texts(msgs) -> str:
    return " | ".join(t.text for t in of_type(msgs, "STATUSTEXT"))


def set_mode(mode: FlightMode):
    px4 = identity.TO_PX4[mode]
    return long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.main, px4.sub)


def test_an_unknown_command_is_unsupported_at_once(rig):
    answer = rig.send(long(M.MAV_CMD_DO_FLIGHTTERMINATION, 1.0))
    assert ack_of(answer, M.MAV_CMD_DO_FLIGHTTERMINATION).result == M.MAV_RESULT_UNSUPPORTED
    assert rig.sil.vehicle.commander.armed is False


def test_a_command_for_another_system_gets_no_answer(rig):
    rig.ready()
    assert of_type(rig.send(long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, system=3)), "COMMAND_ACK") == []
    assert not rig.sil.vehicle.commander.armed


def test_arming_before_the_estimator_is_ready_is_temporarily_rejected_with_the_reason(rig):
    answer = rig.send(long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    assert ack_of(answer, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Arming denied: Preflight Fail" in texts(answer)
    assert of_type(answer, "STATUSTEXT")[0].severity == M.MAV_SEVERITY_CRITICAL


def test_arm_and_disarm(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    answer = rig.send(long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    assert ack_of(answer, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED and c.armed
    assert "Armed" in texts(answer + rig.step())
    answer = rig.send(long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))
    assert ack_of(answer, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED and not c.armed
    bad = rig.send(long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.5))
    assert ack_of(bad, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_DENIED and "param1" in texts(bad)


def test_force_arming_skips_the_checks_with_pxs_magic_number(rig):
    rig.step()
    answer = rig.send(long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0))
    assert ack_of(answer, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
    assert rig.sil.vehicle.commander.armed


def test_disarming_in_flight_is_denied_unless_forced(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.arm().ok and c.takeoff(2.0).ok
    assert rig.sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=15)
    answer = rig.send(long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))
    assert ack_of(answer, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_DENIED
    assert "in flight" in texts(answer) and c.armed


@pytest.mark.parametrize("mode", [FlightMode.ALTITUDE, FlightMode.POSITION, FlightMode.LAND, FlightMode.HOLD,
                                  FlightMode.OFFBOARD, FlightMode.STABILIZED])
def test_set_mode_with_pxs_custom_mode(rig, mode):
    rig.ready()
    rig.sil.vehicle.set_manual(ManualControl(rig.sil.now_s, 0.0, 0.0, 0.0, 0.0))  # sticks for STABILIZED
    offboard = rig.sil.vehicle.commander.modes[FlightMode.OFFBOARD]
    offboard.set_setpoint(TrajectorySetpoint(rig.sil.now_s, vz_m_s=0.0), rig.sil.now_s)  # a setpoint for OFFBOARD
    answer = rig.send(set_mode(mode))
    assert ack_of(answer, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED
    assert rig.sil.vehicle.commander.mode.name is mode
    hb = of_type(rig.run(1.0), "HEARTBEAT")[-1]
    assert identity.from_px4(*identity.custom_mode_parts(hb.custom_mode)) is mode


def test_set_mode_refusals(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    answer = rig.send(set_mode(FlightMode.MISSION))  # nothing uploaded
    assert ack_of(answer, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_DENIED and "no mission" in texts(answer)
    answer = rig.send(set_mode(FlightMode.ACRO))  # no sticks yet: may pass once they come
    assert ack_of(answer, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    answer = rig.send(long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 9))  # AUTO.PRECLAND
    assert ack_of(answer, M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_UNSUPPORTED
    assert c.mode.name is FlightMode.HOLD


def test_set_mode_from_base_mode_flags_alone(rig):
    rig.ready()
    flags = M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED  # PX4: position control
    assert ack_of(rig.send(long(M.MAV_CMD_DO_SET_MODE, flags)), M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED
    assert rig.sil.vehicle.commander.mode.name is FlightMode.POSITION


def test_takeoff_to_an_amsl_altitude_then_land(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    # As PX4 (and QGroundControl's order): take-off is accepted before arming; arming starts the climb.
    answer = rig.send(long(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, rig.sil.origin[2] + 3.0))
    assert ack_of(answer, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
    assert c.mode.name is FlightMode.TAKEOFF and not c.armed
    rig.sil.run_for(1.0)
    assert rig.sil.truth.on_ground  # nothing moves until armed
    assert c.arm().ok
    assert rig.sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=15)
    rig.sil.run_for(3.0)
    assert -rig.sil.truth.z_m == pytest.approx(3.0, abs=0.25)
    answer = rig.send(long(M.MAV_CMD_NAV_LAND))
    assert ack_of(answer, M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED and c.mode.name is FlightMode.LAND
    assert rig.sil.run_until(lambda: c.landed, timeout_s=15)


def test_takeoff_by_command_int_in_a_relative_frame(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.arm().ok
    cmd = M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_TAKEOFF, 0, 0,
                                        NAN, NAN, NAN, NAN, 0, 0, 3.5)
    assert ack_of(rig.send(cmd), M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
    assert c.modes[FlightMode.TAKEOFF].altitude_m == pytest.approx(3.5)


def test_takeoff_without_an_altitude_climbs_to_mis_takeoff_alt(rig):
    rig.ready()
    c = rig.sil.vehicle.commander
    assert c.arm().ok
    answer = rig.send(long(M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7))
    assert ack_of(answer, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
    assert math.isnan(c.modes[FlightMode.TAKEOFF].altitude_m)  # the mode then uses MIS_TAKEOFF_ALT


def test_a_retried_command_is_answered_each_time(rig):
    rig.ready()
    for confirmation in range(3):
        msg = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_LAND, confirmation, 0, 0, 0, 0, 0, 0, 0)
        assert ack_of(rig.send(msg), M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
