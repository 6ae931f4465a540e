"""The magnetometer calibration over MAVLink on lockstep SIL with the datasheet magnetometer (the origin's real
field, 0.1 gauss sigma of hard iron, 3 % soft iron): PREFLIGHT_CALIBRATION param2 = 1, PX4's "[cal]" prompts, the
ground station turning the vehicle onto each side and round the vertical (MAV_CMD_USER_1), the hard iron found,
the declination set from the origin, and the heading the estimator then holds."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.geomag import declination_deg
from autopilot.core.handling import SIDE_NAMES
from autopilot.core.topics import T_ATTITUDE
from autopilot.sim.sensors import ORIGIN_DECLINATION_DEG
from tests.mavlink.helpers import make_rig, of_type

M = mavlink
CAL = M.MAV_CMD_PREFLIGHT_CALIBRATION
USER_1 = M.MAV_CMD_USER_1
MAG = (0, 1, 0, 0, 0, 0, 0)


def command(cmd: int, *params: float):
    return M.MAVLink_command_long_message(1, 1, cmd, 0, *params)


def ack(msgs, cmd: int = CAL) -> int:
    acks = [a for a in of_type(msgs, "COMMAND_ACK") if a.command == cmd]
    assert len(acks) == 1, acks
    return acks[0].result


def cal_lines(msgs) -> list[str]:
    return [t.text for t in of_type(msgs, "STATUSTEXT") if t.text.startswith("[cal] ")]


def heading_error_deg(rig, seconds: float) -> float:
    sil = rig.sil
    errs = []
    for _ in range(round(seconds * sil.loop_hz)):
        rig.step()
        d = sil.bus.latest(T_ATTITUDE).yaw_rad - sil.truth.yaw_rad
        errs.append(math.degrees((d + math.pi) % (2 * math.pi) - math.pi))
    return abs(sum(errs) / len(errs))


@pytest.fixture
def rig():
    r = make_rig(sensors="datasheet")
    r.ready()
    return r


def test_mag_calibration_over_mavlink_finds_the_hard_iron_and_sets_the_declination(rig):
    sil = rig.sil
    heading_before = heading_error_deg(rig, 2.0)
    sent = rig.send(command(CAL, *MAG))
    assert ack(sent) == M.MAV_RESULT_ACCEPTED
    spins = 0
    new = sent  # what the vehicle said since the person last looked
    for _ in range(round(150 * sil.loop_hz)):
        for line in cal_lines(new):
            if line.startswith("[cal] pending: "):
                side = line[len("[cal] pending: "):].split()[0]
                answer = rig.send(command(USER_1, 2, SIDE_NAMES.index(side), 0, 1.5, 0, 0, 0))
            elif line.startswith("[cal] Continue rotation for "):  # (the line before it is two chunks long)
                answer = rig.send(command(USER_1, 4, 1, 0, 4.0, 0, 0, 0))  # one full turn in 4 s
                spins += 1
            else:
                continue
            assert ack(answer, USER_1) == M.MAV_RESULT_ACCEPTED
            sent += answer
        if any(t.startswith(("[cal] calibration done", "[cal] calibration failed")) for t in cal_lines(new)):
            break
        new = rig.step()
        sent += new
    lines = cal_lines(sent)
    assert lines[0] == "[cal] calibration started: 2 mag" and lines[-1] == "[cal] calibration done: mag", lines[-5:]
    for side in SIDE_NAMES:
        assert f"[cal] Continue rotation for {side} 4.0 s" in lines
        assert f"[cal] {side} side done, rotate to a different side" in lines
    assert spins == 6

    hard = sil.suite.mag.hard_iron_ga
    found = tuple(sil.params[f"CAL_MAG0_{a}OFF"] for a in "XYZ")
    assert max(abs(h) for h in hard) > 0.05
    assert found == pytest.approx(hard, abs=0.003)  # within 3 mG of the airframe's hard iron
    assert sil.params["ATT_MAG_DECL"] == pytest.approx(declination_deg(*sil.origin[:2]))
    assert sil.params["ATT_MAG_DECL"] == pytest.approx(ORIGIN_DECLINATION_DEG, abs=0.5)  # the table vs the model

    assert ack(rig.send(command(USER_1, 0, 0, 0, 1.0, 0, 0, 0)), USER_1) == M.MAV_RESULT_ACCEPTED
    assert sil.run_until(lambda: not sil.handling.held and sil.vehicle.commander.prearm_check().ok, 15.0)
    rig.run(3.0)  # the attitude forms again after the calibration
    heading_after = heading_error_deg(rig, 3.0)
    # Uncalibrated accelerometer still (its tilt error shows in the heading through the inclination).
    assert heading_before > 6.0 and heading_after < 0.4 * heading_before, (heading_before, heading_after)


def test_mag_calibration_is_refused_while_armed(rig):
    assert rig.sil.vehicle.commander.arm().ok
    sent = rig.send(command(CAL, *MAG))
    assert ack(sent) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert cal_lines(sent + rig.run(0.5)) == []
