"""The accelerometer six-side and level-horizon calibrations over MAVLink, on lockstep SIL with the datasheet
MPU-6050 (zero-g offsets up to +-50 mg on x and y, +-80 mg on z): PREFLIGHT_CALIBRATION param5 = 1 and 2 answered
as PX4's commander answers them, PX4's "[cal]" prompts, and the ground station playing the person who turns the
vehicle through MAV_CMD_USER_1 (the simulator's hands), as a person would on reading each prompt.

The residual bias is measured against the sensor model's own truth: per axis, the mean calibrated reading of the two
opposite sides (+g and -g) held exactly, which is the zero-g offset the flight stack is left with."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.frames import GRAVITY_M_S2
from autopilot.core.handling import SIDE_NAMES
from autopilot.core.topics import T_ATTITUDE
from tests.mavlink.helpers import make_rig, of_type

M = mavlink
CAL = M.MAV_CMD_PREFLIGHT_CALIBRATION
USER_1 = M.MAV_CMD_USER_1
G = GRAVITY_M_S2
MG = 1e-3 * G
ACCEL = (0, 0, 0, 0, 1, 0, 0)
LEVEL = (0, 0, 0, 0, 2, 0, 0)
CANCEL = (0,) * 7
CAL_NAMES = [f"CAL_ACC0_{a}{k}" for k in ("OFF", "SCALE") for a in "XYZ"]


def command(cmd: int, *params: float):
    return M.MAVLink_command_long_message(1, 1, cmd, 0, *params)


def ack(msgs, cmd: int = CAL) -> int:
    acks = [a for a in of_type(msgs, "COMMAND_ACK") if a.command == cmd]
    assert len(acks) == 1, f"expected one COMMAND_ACK for {cmd}, got {acks}"
    return acks[0].result


def texts(msgs) -> list[str]:
    return [t.text for t in of_type(msgs, "STATUSTEXT")]


def cal_lines(msgs) -> list[str]:
    return [t for t in texts(msgs) if t.startswith("[cal] ")]


@pytest.fixture
def rig():
    r = make_rig(sensors="datasheet")
    # The attitude from the accelerometer and gyro alone, so the tilt checks see the accelerometer's calibration:
    # the datasheet magnetometer is uncalibrated (its hard iron tilts a MARG estimate by tenths of a degree), and
    # the acceleration compensation feeds the position filter's resting noise back in (+-0.6 deg at rest).
    r.sil.params.set_many({"ATT_USE_MAG": 0, "ATT_ACC_COMP": 0})
    r.ready()
    return r


class Person:
    """The ground station's operator: reads the "[cal]" lines and turns the vehicle onto the first pending side
    (MAV_CMD_USER_1 param1 2), and back on its legs at the end (param1 0)."""

    def __init__(self, rig) -> None:
        self.rig = rig
        self.sent: list = []
        self.placements = 0

    def read(self, msgs, prefix: str = "\0") -> bool:
        """Act on what the vehicle said; True once a line starts with ``prefix``."""
        self.sent += msgs
        seen = False
        for line in cal_lines(msgs):
            if line.startswith("[cal] pending: "):
                side = line[len("[cal] pending: "):].split()[0]
                answer = self.rig.send(command(USER_1, 2, SIDE_NAMES.index(side), 0, 1.5, 0, 0, 0))
                assert ack(answer, USER_1) == M.MAV_RESULT_ACCEPTED
                self.placements += 1
                seen = self.read(answer, prefix) or seen
            seen = seen or line.startswith(prefix)
        return seen

    def run_until(self, prefix: str, timeout_s: float) -> list:
        rig = self.rig
        for _ in range(round(timeout_s * rig.sil.loop_hz)):
            if self.read(rig.step(), prefix):
                return self.sent
        raise AssertionError(f"no {prefix!r} in {timeout_s} s; said: {cal_lines(self.sent)[-8:]}")

    def put_down(self) -> None:
        assert ack(self.rig.send(command(USER_1, 0, 0, 0, 1.0, 0, 0, 0)), USER_1) == M.MAV_RESULT_ACCEPTED
        self.rig.run(2.0)
        assert not self.rig.sil.handling.held


def residual_bias_mg(rig) -> tuple[float, float, float]:
    """Per axis: the mean of the calibrated readings on its two sides, held exactly (the model's own numbers)."""
    imu, p, t = rig.sil.suite.imu, rig.sil.params, rig.sil.now_s
    out = []
    for i, a in enumerate("XYZ"):
        f = [0.0, 0.0, 0.0]
        f[i] = G
        plus = imu.accel_reading_at_rest(*f, t)[i]
        f[i] = -G
        minus = imu.accel_reading_at_rest(*f, t)[i]
        off, scale = p[f"CAL_ACC0_{a}OFF"], p[f"CAL_ACC0_{a}SCALE"]
        out.append(0.5 * ((plus - off) * scale + (minus - off) * scale) / MG)
    return tuple(out)


def tilt_error_deg(rig, seconds: float) -> float:
    """Mean |estimated - true| roll and pitch (the larger) over ``seconds`` of lockstep flight or rest."""
    sil = rig.sil
    errs_r, errs_p = [], []
    for _ in range(round(seconds * sil.loop_hz)):
        rig.step()
        att, truth = sil.bus.latest(T_ATTITUDE), sil.truth
        errs_r.append(att.roll_rad - truth.roll_rad)
        errs_p.append(att.pitch_rad - truth.pitch_rad)
    return math.degrees(max(abs(sum(errs_r) / len(errs_r)), abs(sum(errs_p) / len(errs_p))))


def test_six_sides_over_mavlink_leave_under_2_mg_and_the_flight_stack_uses_them(rig):
    sil = rig.sil
    before = residual_bias_mg(rig)
    assert max(abs(b) for b in before) > 20.0  # the datasheet's offsets, uncalibrated (seed 0: z ~80 mg)
    tilt_before = tilt_error_deg(rig, 2.0)

    sent = rig.send(command(CAL, *ACCEL))
    assert ack(sent) == M.MAV_RESULT_ACCEPTED
    kinds = [m.get_type() for m in sent if m.get_type() in ("COMMAND_ACK", "STATUSTEXT")]
    assert kinds[:2] == ["COMMAND_ACK", "STATUSTEXT"]  # the ACK first, then the "[cal]" lines, as PX4
    person = Person(rig)
    person.read(sent)
    sent = person.run_until("[cal] calibration done: accel", 120.0)
    lines = cal_lines(sent)

    assert lines[0] == "[cal] calibration started: 2 accel"
    assert lines[1] == "[cal] pending: back front left right up down"
    assert lines[2] == "[cal] hold vehicle still on a pending side"
    assert lines[-1] == "[cal] calibration done: accel"
    for side in SIDE_NAMES:  # each side once, in PX4's words and order
        detected = lines.index(f"[cal] {side} orientation detected")
        measuring = lines.index(f"[cal] Hold still, measuring {side} side")
        result = next(i for i, t in enumerate(lines) if t.startswith(f"[cal] {side} side result: ["))
        done = lines.index(f"[cal] {side} side done, rotate to a different side")
        assert detected < measuring < result < done
    progress = [int(t[len("[cal] progress <"):-1]) for t in lines if t.startswith("[cal] progress <")]
    assert progress == [17, 34, 51, 68, 85, 100]
    assert person.placements == 6
    assert not any(t.startswith("[cal] calibration failed") for t in lines)
    assert all(m.severity == M.MAV_SEVERITY_INFO for m in of_type(sent, "STATUSTEXT") if m.text.startswith("[cal]"))
    # Meanwhile CALIBRATING, and not armable.
    assert M.MAV_STATE_CALIBRATING in [h.system_status for h in of_type(sent, "HEARTBEAT")]

    # Stored as PX4's parameters, announced to the ground station, and left under 2 mg per axis.
    stored = {p.param_id: p.param_value for p in of_type(sent, "PARAM_VALUE")}
    assert set(CAL_NAMES) <= set(stored)
    after = residual_bias_mg(rig)
    assert max(abs(b) for b in after) < 2.0, after
    person.put_down()
    assert sil.run_until(lambda: sil.vehicle.commander.prearm_check().ok, timeout_s=10.0)
    # The estimators read the calibrated accelerometer: the attitude at rest is much closer to the truth.
    tilt_after = tilt_error_deg(rig, 2.0)
    assert tilt_before > 1.0 and tilt_after < 0.6 * tilt_before, (tilt_before, tilt_after)


def test_level_horizon_over_mavlink_sets_the_board_offsets_and_levels_the_estimate(rig):
    sil = rig.sil
    # Six sides first (the level horizon measures the tilt of the calibrated accelerometer), then level.
    sent = rig.send(command(CAL, *ACCEL))
    assert ack(sent) == M.MAV_RESULT_ACCEPTED
    person = Person(rig)
    person.read(sent)
    person.run_until("[cal] calibration done: accel", 120.0)
    person.put_down()
    tilt_before = tilt_error_deg(rig, 2.0)
    sent = rig.send(command(CAL, *LEVEL))
    assert ack(sent) == M.MAV_RESULT_ACCEPTED
    sent += Person(rig).run_until("[cal] calibration done: level", 10.0)
    lines = cal_lines(sent)
    assert lines[0] == "[cal] calibration started: 2 level" and lines[-1] == "[cal] calibration done: level"
    progress = [int(t[len("[cal] progress <"):-1]) for t in lines if t.startswith("[cal] progress <")]
    assert progress == sorted(progress) and progress[0] == 0 and progress[-1] == 100
    x_off, y_off = sil.params["SENS_BOARD_X_OFF"], sil.params["SENS_BOARD_Y_OFF"]
    assert 0.05 < max(abs(x_off), abs(y_off)) < 3.0  # the cross-axis tilt the six sides leave, in degrees
    assert sil.run_until(lambda: sil.vehicle.commander.prearm_check().ok, timeout_s=10.0)
    tilt_after = tilt_error_deg(rig, 2.0)
    assert tilt_after < 0.1 and tilt_after < tilt_before, (tilt_before, tilt_after)


def test_level_horizon_refuses_a_vehicle_that_is_not_level(rig):
    sil = rig.sil
    assert ack(rig.send(command(USER_1, 1, 20.0, 0, 0.5, 0, 0, 0)), USER_1) == M.MAV_RESULT_ACCEPTED
    rig.run(1.5)
    sent = rig.send(command(CAL, *LEVEL))
    assert ack(sent) == M.MAV_RESULT_ACCEPTED
    sent += rig.run(5.0)
    assert "[cal] calibration failed: vehicle not level" in cal_lines(sent)
    assert (sil.params["SENS_BOARD_X_OFF"], sil.params["SENS_BOARD_Y_OFF"]) == (0.0, 0.0)


def test_cancel_mid_way_keeps_the_old_calibration(rig):
    sil = rig.sil
    before = {n: sil.params[n] for n in CAL_NAMES}
    sent = rig.send(command(CAL, *ACCEL))
    assert ack(sent) == M.MAV_RESULT_ACCEPTED
    person = Person(rig)
    person.read(sent)
    person.run_until("[cal] back side done", 30.0)
    sent = rig.send(command(CAL, *CANCEL))
    assert ack(sent) == M.MAV_RESULT_ACCEPTED
    sent += rig.run(0.5)
    assert "[cal] calibration cancelled" in cal_lines(sent)
    assert [m.severity for m in of_type(sent, "STATUSTEXT") if m.text == "[cal] calibration cancelled"] == [
        M.MAV_SEVERITY_CRITICAL]
    assert {n: sil.params[n] for n in CAL_NAMES} == before
    sent = rig.run(3.0)
    assert cal_lines(sent) == []  # it is over: no more prompts
    person.put_down()
    assert sil.run_until(lambda: sil.vehicle.commander.prearm_check().ok, timeout_s=10.0)


def test_refusals_armed_busy_and_the_hands_while_armed(rig):
    sil = rig.sil
    c = sil.vehicle.commander
    assert c.arm().ok
    sent = rig.send(command(CAL, *ACCEL))
    assert ack(sent) == M.MAV_RESULT_TEMPORARILY_REJECTED  # PX4's answer while armed
    assert "Calibration denied: vehicle is armed" in texts(sent)
    sent = rig.send(command(CAL, *LEVEL))
    assert ack(sent) == M.MAV_RESULT_TEMPORARILY_REJECTED
    sent = rig.send(command(USER_1, 2, 0, 0, 1.0, 0, 0, 0))
    assert ack(sent, USER_1) == M.MAV_RESULT_TEMPORARILY_REJECTED and not sil.handling.held
    assert cal_lines(sent + rig.run(1.0)) == []
    assert c.disarm().ok

    assert ack(rig.send(command(CAL, *ACCEL))) == M.MAV_RESULT_ACCEPTED
    sent = rig.send(command(CAL, *ACCEL))
    assert ack(sent) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert f"command denied during calibration: {CAL}" in texts(sent)
    assert ack(rig.send(command(CAL, 1, 0, 0, 0, 0, 0, 0))) == M.MAV_RESULT_TEMPORARILY_REJECTED  # gyro too
    assert not c.arm().ok  # pre-arm: "accel calibrating"
    assert "accel calibrating" in c.prearm_check().reason
    # A forced arm ends it, as PX4's commander would not let a calibration run armed.
    assert c.arm(force=True).ok
    sent = rig.run(0.2)
    assert "[cal] calibration failed: vehicle armed" in cal_lines(sent)
    assert all(sil.params[n] == (1.0 if "SCALE" in n else 0.0) for n in CAL_NAMES)


@pytest.mark.parametrize("params, why", [
    ((7, 0, 0, 0, 0, 0, 0), "param1 must be"),
    ((4, math.nan, 0, 0, 0, 0, 0), "spin: turns"),
    ((2, 6, 0, 0, 0, 0, 0), "side must be 0..5"),
    ((2, 1.5, 0, 0, 0, 0, 0), "side must be 0..5"),
    ((1, math.inf, 0, 0, 0, 0, 0), "must be numbers"),
    ((3, 2, 0, 0, 0, 0, 0), "auto must be 0 or 1"),
])
def test_bad_handling_commands_are_denied_and_change_nothing(rig, params, why):
    sent = rig.send(command(USER_1, *params))
    assert ack(sent, USER_1) == M.MAV_RESULT_DENIED
    assert any(why in t for t in texts(sent))
    assert not rig.sil.handling.held and not rig.sil.handling.auto


def test_without_a_simulated_world_the_hands_are_unsupported():
    r = make_rig()
    r.server.handling.handler = None  # as on the Pi: no simulated world behind the server
    sent = r.send(command(USER_1, 2, 0, 0, 1.0, 0, 0, 0))
    assert ack(sent, USER_1) == M.MAV_RESULT_UNSUPPORTED


def test_a_ground_station_that_turns_it_takes_over_from_the_unattended_hands(rig):
    """``autopilot sil`` follows the prompts unattended by default; a ground station placing the vehicle itself
    (``mavgcs calibrate --turn``) is the person then, and the hands stop following, or two would turn it."""
    hands = rig.sil.handling
    assert ack(rig.send(command(USER_1, 3, 1, 0, 0, 0, 0, 0)), USER_1) == M.MAV_RESULT_ACCEPTED
    assert hands.auto
    assert ack(rig.send(command(CAL, *ACCEL))) == M.MAV_RESULT_ACCEPTED
    assert ack(rig.send(command(USER_1, 2, SIDE_NAMES.index("up"), 0, 1.0, 0, 0, 0)), USER_1) == M.MAV_RESULT_ACCEPTED
    assert not hands.auto
    said = rig.run(15.0)  # "up" measured; then nobody turns it to the next side
    assert "[cal] up side done, rotate to a different side" in cal_lines(said)
    assert not any(line.endswith("orientation detected") and "up" not in line for line in cal_lines(said))
    assert ack(rig.send(command(CAL, *CANCEL))) == M.MAV_RESULT_ACCEPTED
