"""The commander's motor-failure action (COM_ACT_FAIL_ACT) and its RC loss failsafe outside the stick modes
(NAV_RCL_ACT, COM_RCL_EXCEPT), on the commander alone (tests/unit/test_commander.py's rig)."""

from __future__ import annotations

import pytest

from autopilot.core.messages import FlightMode, ManualControl
from tests.unit.test_commander import Rig

M = FlightMode


@pytest.mark.parametrize("action, mode", [(1, M.HOLD), (2, M.LAND), (3, M.RTL)])
def test_a_motor_failure_is_announced_and_com_act_fail_act_follows(action, mode):
    rig = Rig(COM_ACT_FAIL_ACT=action)
    rig.fly_to_hold()
    rig.c.motor_failure(1, 2)
    assert rig.c.mode.name is mode
    assert f"Failsafe: motor 1 weak or 2 stuck, yaw control given up, {mode.value}" in rig.c.messages
    assert rig.c.armed
    assert rig.c.intended is M.HOLD  # a failsafe, not the operator's choice


def test_a_motor_failure_warns_only_with_action_0_and_terminates_with_4():
    rig = Rig(COM_ACT_FAIL_ACT=0)
    rig.fly_to_hold()
    rig.c.motor_failure(3, 4)
    assert rig.c.mode.name is M.HOLD and rig.c.armed
    assert "Failsafe: motor 3 weak or 4 stuck, yaw control given up" in rig.c.messages
    rig = Rig(COM_ACT_FAIL_ACT=4)
    rig.fly_to_hold()
    rig.c.motor_failure(2, 1)
    assert not rig.c.armed
    assert "Failsafe: motor 2 weak or 1 stuck, yaw control given up, terminating: motors cut" in rig.c.messages


def test_a_return_that_cannot_fly_lands():
    rig = Rig(COM_ACT_FAIL_ACT=3)
    rig.fly_to_hold()
    rig.xy_valid = False
    rig.tick()  # the position loss itself lands (failsafe); the motor failure then keeps LAND
    rig.c.motor_failure(1, 2)
    assert rig.c.mode.name is M.LAND


@pytest.mark.parametrize("action", [0, 1, 2, 3])
def test_a_motor_off_lands_whatever_com_act_fail_act_asks_short_of_terminate_and_only_land_may_follow(action):
    rig = Rig(COM_ACT_FAIL_ACT=action)
    rig.fly_to_hold()
    rig.c.motor_off(2)
    assert rig.c.mode.name is M.LAND and rig.c.armed
    assert "Failsafe: motor 2 off, yaw control given up, descending" in rig.c.messages
    for mode in (M.HOLD, M.RTL, M.POSITION):
        result = rig.c.set_mode(mode)
        assert not result.ok and "motor 2 off" in result.reason
    assert rig.c.mode.name is M.LAND
    assert rig.c.set_mode(M.LAND).ok
    rig.xy_valid = False
    rig.c.motor_failure(1, 3)  # a later failsafe (here one that would Hold or Return) keeps the descent too
    rig.tick()
    assert rig.c.mode.name is M.LAND and rig.c.armed


def test_a_motor_off_terminates_with_4_and_a_new_flight_may_fly_every_mode_again():
    rig = Rig(COM_ACT_FAIL_ACT=4)
    rig.fly_to_hold()
    rig.c.motor_off(4)
    assert not rig.c.armed
    assert "Failsafe: motor 4 off, yaw control given up, terminating: motors cut" in rig.c.messages
    rig = Rig()
    rig.fly_to_hold()
    rig.c.motor_off(1)
    assert not rig.c.set_mode(M.HOLD).ok
    assert rig.c.disarm(force=True).ok
    rig.fly_to_hold()  # armed again: the motors are trusted again
    assert rig.c.set_mode(M.LAND).ok and rig.c.set_mode(M.HOLD).ok and rig.c.mode.name is M.HOLD


def _hold_with_sticks(**params) -> Rig:
    rig = Rig(**params)
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.5)
    rig.fly_to_hold()
    rig.run(0.5)
    return rig


@pytest.mark.parametrize("action, mode", [(1, M.HOLD), (2, M.RTL), (3, M.LAND)])
def test_sticks_lost_in_hold_meet_nav_rcl_act(action, mode):
    rig = _hold_with_sticks(NAV_RCL_ACT=action)
    rig.stick_time_fresh = False
    assert rig.run(2.0, until=lambda: any(m.startswith("Failsafe: manual control lost") for m in rig.c.messages))
    assert f"Failsafe: manual control lost, {mode.value}" in rig.c.messages
    assert rig.c.mode.name is mode


def test_com_rcl_except_hold_bit_keeps_hold_and_only_announces():
    rig = _hold_with_sticks(NAV_RCL_ACT=3, COM_RCL_EXCEPT=2)
    rig.stick_time_fresh = False
    assert rig.run(2.0, until=lambda: "Manual control lost, HOLD continues" in rig.c.messages)
    rig.run(1.0)
    assert rig.c.mode.name is M.HOLD
    assert not any(m.startswith("Failsafe") for m in rig.c.messages)
    rig.stick_time_fresh = True
    rig.manual = rig.manual._replace(timestamp_s=rig.t)
    rig.run(0.1)
    assert "Manual control regained" in rig.c.messages


def test_no_sticks_this_flight_no_rc_loss():
    rig = Rig(NAV_RCL_ACT=3)
    rig.fly_to_hold()  # never any stick input: PX4 fails safe on RC loss only once RC was there
    rig.run(3.0)
    assert rig.c.mode.name is M.HOLD
    assert not any("manual control" in m.lower() for m in rig.c.messages)


def test_an_attitude_that_cannot_be_kept_lands_once_a_flight_and_says_why():
    rig = Rig()
    rig.fly_to_hold()
    rig.c.attitude_unreliable("gyro bias beyond ATT_BIAS_MAX (0.25 rad/s)")
    assert rig.c.mode.name is M.LAND and rig.c.armed
    assert "Failsafe: gyro bias beyond ATT_BIAS_MAX (0.25 rad/s), LAND" in rig.c.messages
    assert rig.c.intended is M.HOLD  # a failsafe, not the operator's choice
    assert rig.c.set_mode(M.HOLD).ok  # a pilot may choose another mode afterwards: it does not act again
    rig.c.attitude_unreliable("attitude 9 deg off the position fixes' motion for 5 s")
    assert rig.c.mode.name is M.HOLD
    assert sum(m.startswith("Failsafe: ") for m in rig.c.messages) == 1
