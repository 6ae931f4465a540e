"""The motor failure detector (autopilot/control/motor_failure.py) and the mixer's yaw given up after one."""

from __future__ import annotations

import math

import pytest

from autopilot.control.mixer import Mixer
from autopilot.control.motor_failure import MotorFailureDetector
from autopilot.core.messages import TorqueSetpoint

DT = 0.004


def run(det: MotorFailureDetector, roll_i: float, pitch_i: float, seconds: float, in_air=True, height=2.0, t0=0.0):
    """Feed a constant trim for ``seconds``; the first motor judged failed and when (or -1, NaN)."""
    t = t0
    while t < t0 + seconds:
        failed = det.update(t, roll_i, pitch_i, in_air, height)
        if failed >= 0:
            return failed, t - t0
        t += DT
    return -1, math.nan


def test_a_healthy_trim_is_never_a_failure():
    # 0.084 is the most healthy flights hold (the paper's square, MAVSDK's velocity example): below 0.12.
    assert run(MotorFailureDetector(0.12, 0.3), 0.06, -0.06, 30.0) == (-1, pytest.approx(math.nan, nan_ok=True))


@pytest.mark.parametrize("roll_i, pitch_i, motor", [
    (0.15, 0.15, 0),  # more asked of front-left (roll right-side-down needs the left, nose-up the front)
    (-0.15, 0.15, 1),  # front-right
    (-0.15, -0.15, 2),  # rear-right
    (0.15, -0.15, 3),  # rear-left
])
def test_a_sustained_trim_names_the_motor_it_asks_more_of_after_the_trigger_time(roll_i, pitch_i, motor):
    failed, after_s = run(MotorFailureDetector(0.12, 0.3), roll_i, pitch_i, 5.0)
    assert failed == motor
    assert after_s == pytest.approx(0.3, abs=DT)


def test_a_trim_that_comes_and_goes_is_not_a_failure():
    det = MotorFailureDetector(0.12, 0.3)
    t = 0.0
    for _ in range(20):  # 0.2 s of a large trim (a manoeuvre), then 0.2 s of none
        assert run(det, 0.2, 0.0, 0.2, t0=t)[0] == -1
        t += 0.2
        assert run(det, 0.0, 0.0, 0.2, t0=t)[0] == -1
        t += 0.2


@pytest.mark.parametrize("in_air, height", [(False, 2.0), (True, 0.3), (True, math.nan)])
def test_not_judged_on_or_near_the_ground_nor_without_a_height(in_air, height):
    assert run(MotorFailureDetector(0.12, 0.3), 0.2, 0.2, 5.0, in_air, height)[0] == -1


def test_judged_once_until_reset():
    det = MotorFailureDetector(0.12, 0.3)
    assert run(det, 0.2, 0.2, 1.0)[0] == 0
    assert run(det, -0.2, 0.2, 1.0, t0=1.0)[0] == -1  # already failed: not judged again
    assert det.failed == 0
    det.reset()
    assert det.failed == -1
    assert run(det, -0.2, 0.2, 1.0, t0=2.0)[0] == 1


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError):
        MotorFailureDetector(0.0, 0.3)
    with pytest.raises(ValueError):
        MotorFailureDetector(0.12, -1.0)


def test_yaw_given_up_leaves_thrust_roll_and_pitch_as_they_were():
    healthy, failed = Mixer(), Mixer()
    failed.yaw_enabled = False
    sp = TorqueSetpoint(0.0, 0.05, -0.03, 0.2, 0.6)
    with_yaw, _ = healthy.mix(sp)
    without, sat = failed.mix(sp)
    no_yaw, _ = healthy.mix(sp._replace(yaw=0.0))
    assert without == no_yaw
    assert without != with_yaw
    assert not (sat.yaw_pos or sat.yaw_neg)  # not asked, so not cut: the yaw PID is not told to wind
