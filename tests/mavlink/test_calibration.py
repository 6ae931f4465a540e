"""MAV_CMD_PREFLIGHT_CALIBRATION for the gyro through the core in bytes, on lockstep SIL: PX4's answers and its
"[cal]" STATUSTEXT lines (what QGroundControl and MAVSDK parse), and the vehicle's gyro bias learned anew."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink.services import calibration
from autopilot.sim.sensors import ImuModel
from tests.mavlink.helpers import of_type

M = mavlink
CAL = M.MAV_CMD_PREFLIGHT_CALIBRATION
NAN = math.nan
# MAVSDK's calibrate_gyro(): params 1..5 set, 6 and 7 left out, which it sends as NaN to a PX4.
GYRO = (1.0, 0.0, 0.0, 0.0, 0.0, NAN, NAN)
CANCEL = (0.0,) * 7
# A turn-on bias 8 to 15 mrad/s away from seed 0's on every axis (seed 0 is the rig's IMU).
OTHER_IMU_SEED = 6


def command(*params: float):
    return M.MAVLink_command_long_message(1, 1, CAL, 0, *params)


def ack_of(msgs):
    acks = of_type(msgs, "COMMAND_ACK")
    assert len(acks) == 1, f"expected exactly one COMMAND_ACK, got {acks}"
    assert acks[0].command == CAL and (acks[0].target_system, acks[0].target_component) == (255, 190)
    return acks[0].result


def texts(msgs) -> list[str]:
    return [t.text for t in of_type(msgs, "STATUSTEXT")]


def cal_lines(msgs) -> list[tuple[int, str]]:
    return [(t.severity, t.text) for t in of_type(msgs, "STATUSTEXT") if t.text.startswith("[cal] ")]


def run_until_text(rig, prefix: str, timeout_s: float) -> list:
    """Step until a STATUSTEXT starting with ``prefix`` went out; return every message sent meanwhile."""
    got = []
    for _ in range(round(timeout_s * rig.sil.loop_hz)):
        got += rig.step()
        if any(t.startswith(prefix) for t in texts(got)):
            return got
    raise AssertionError(f"no {prefix!r} within {timeout_s} s; said: {texts(got)}")


class Shaken:
    """The sensor models fed a rocking vehicle: roll and pitch rates of 0.5 rad/s at 3 Hz on top of the truth."""

    def __init__(self, suite) -> None:
        self.suite = suite

    def sample(self, truth):
        w = 0.5 * math.sin(2.0 * math.pi * 3.0 * truth.timestamp_s)
        return self.suite.sample(truth._replace(p_rad_s=truth.p_rad_s + w, q_rad_s=truth.q_rad_s - w))


def test_gyro_calibration_is_accepted_reports_progress_and_learns_the_new_bias(rig):
    rig.ready()
    v = rig.sil.vehicle
    # A new IMU (another turn-on bias): the start-up calibration's bias is now wrong by 8..15 mrad/s per axis.
    rig.sil.suite.imu = imu = ImuModel(rig.sil.suite.imu.config, OTHER_IMU_SEED)
    assert all(abs(a - b) > 5e-3 for a, b in zip(v.gyro_cal.bias, imu.gyro_bias_rad_s, strict=True))
    old_bias = v.gyro_cal.bias
    rig.sil.params.set("CAL_GYRO_TIME", 2.0)  # read when the calibration starts: long enough for a heartbeat

    sent = rig.send(command(*GYRO))
    assert ack_of(sent) == M.MAV_RESULT_ACCEPTED
    assert [m.get_type() for m in sent if m.get_type() in ("COMMAND_ACK", "STATUSTEXT")][:2] == [
        "COMMAND_ACK", "STATUSTEXT"]  # the ACK first, then the "[cal]" lines, as PX4
    # Midway: not armable, the heartbeat says so, and the old bias still corrects the gyro.
    sent += rig.run(1.2)
    assert not v.gyro_cal.done and v.gyro_cal.bias == old_bias
    assert "gyro calibrating" in v.commander.prearm_check().reason
    assert of_type(sent, "HEARTBEAT")[-1].system_status == M.MAV_STATE_CALIBRATING
    sent += run_until_text(rig, calibration.DONE, 3.0)

    lines = cal_lines(sent)
    assert lines[0] == (M.MAV_SEVERITY_INFO, "[cal] calibration started: 2 gyro")
    assert lines[-1] == (M.MAV_SEVERITY_INFO, "[cal] calibration done: gyro")
    progress = [int(text[len("[cal] progress <"):-1]) for _, text in lines[1:-1]]
    assert progress == list(range(0, 101, 10))  # every line between is a progress line, 0 to 100 by tens
    assert all(severity == M.MAV_SEVERITY_INFO for severity, _ in lines)
    assert len(of_type(sent, "COMMAND_ACK")) == 1

    assert v.gyro_cal.done
    assert v.gyro_cal.bias == pytest.approx(imu.gyro_bias_rad_s, abs=5e-4)
    assert v.commander.prearm_check().ok
    assert of_type(rig.run(1.0), "HEARTBEAT")[-1].system_status == M.MAV_STATE_STANDBY


def test_refused_while_armed_and_a_forced_arm_ends_a_running_one(rig):
    rig.ready()
    v, c = rig.sil.vehicle, rig.sil.vehicle.commander
    before = (v.gyro_cal.done, v.gyro_cal.bias)
    assert c.arm().ok
    sent = rig.send(command(*GYRO))
    assert ack_of(sent) == M.MAV_RESULT_TEMPORARILY_REJECTED  # PX4's answer while armed
    assert "Calibration denied: vehicle is armed" in texts(sent)
    sent += rig.run(1.5)
    assert cal_lines(sent) == [] and (v.gyro_cal.done, v.gyro_cal.bias) == before
    assert c.disarm().ok

    # Arming is refused while one runs ("gyro calibrating"); forced, it ends the calibration.
    assert ack_of(rig.send(command(*GYRO))) == M.MAV_RESULT_ACCEPTED
    rig.run(0.3)
    assert not c.arm().ok
    assert c.arm(force=True).ok
    sent = rig.run(0.1)
    assert cal_lines(sent) == [(M.MAV_SEVERITY_CRITICAL, "[cal] calibration failed: vehicle armed")]
    assert (v.gyro_cal.done, v.gyro_cal.bias) == before  # the previous calibration is back


def test_cancel_stops_it_and_keeps_the_previous_calibration(rig):
    rig.ready()
    v = rig.sil.vehicle
    before = (v.gyro_cal.bias, v.gyro_cal.std)
    rig.sil.suite.imu = ImuModel(rig.sil.suite.imu.config, OTHER_IMU_SEED)  # what it would learn differs
    assert ack_of(rig.send(command(*GYRO))) == M.MAV_RESULT_ACCEPTED
    rig.run(0.4)
    sent = rig.send(command(*CANCEL))
    assert ack_of(sent) == M.MAV_RESULT_ACCEPTED
    sent += rig.run(2.0)
    assert cal_lines(sent) == [(M.MAV_SEVERITY_CRITICAL, "[cal] calibration cancelled")]
    assert v.gyro_cal.done and (v.gyro_cal.bias, v.gyro_cal.std) == before
    assert v.commander.prearm_check().ok

    # With nothing running a cancel is accepted without a word, as PX4 does.
    sent = rig.send(command(*CANCEL))
    assert ack_of(sent) == M.MAV_RESULT_ACCEPTED and texts(sent) == []


def test_a_second_start_while_one_runs_is_temporarily_rejected(rig):
    rig.ready()
    assert ack_of(rig.send(command(*GYRO))) == M.MAV_RESULT_ACCEPTED
    rig.run(0.2)
    sent = rig.send(command(*GYRO))
    assert ack_of(sent) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert f"command denied during calibration: {CAL}" in texts(sent)
    sent += run_until_text(rig, calibration.DONE, 3.0)  # the first one goes on to the end
    assert [t for _, t in cal_lines(sent)].count(calibration.STARTED) == 0


def test_a_moving_vehicle_fails_the_calibration_and_keeps_the_previous_one(rig):
    rig.ready()
    v = rig.sil.vehicle
    before = (v.gyro_cal.bias, v.gyro_cal.std)
    still = rig.sil.sensors.suite
    rig.sil.sensors.suite = Shaken(still)
    sent = rig.send(command(*GYRO))
    assert ack_of(sent) == M.MAV_RESULT_ACCEPTED
    sent += run_until_text(rig, "[cal] calibration failed", 30.0)
    lines = cal_lines(sent)
    assert lines[0][1] == calibration.STARTED
    assert (M.MAV_SEVERITY_CRITICAL, calibration.RETRYING) in lines
    assert lines[-1] == (M.MAV_SEVERITY_CRITICAL, "[cal] calibration failed: motion detected")
    assert calibration.DONE not in [t for _, t in lines]
    assert v.gyro_cal.done and (v.gyro_cal.bias, v.gyro_cal.std) == before

    # Held still again, the next one succeeds.
    rig.sil.sensors.suite = still
    assert ack_of(rig.send(command(*GYRO))) == M.MAV_RESULT_ACCEPTED
    assert calibration.DONE in texts(run_until_text(rig, calibration.DONE, 3.0))


@pytest.mark.parametrize("params, name", [
    ((0, 0, 0, 1, 0, 0, 0), "RC"),
    ((0, 0, 0, 0, 4, 0, 0), "Quick accelerometer"),  # six sides (1) and level (2): test_accel_calibration.py
    ((0, 0, 0, 0, 0, 1, 0), "Airspeed"),
    ((0, 0, 0, 0, 0, 0, 1), "ESC"),
    ((3, 0, 0, 0, 0, 0, 0), "Temperature"),
    ((2, 0, 0, 0, 0, 0, 0), "PREFLIGHT_CALIBRATION: no such"),
])
def test_other_sensors_are_unsupported_and_change_nothing(rig, params, name):
    rig.ready()
    v = rig.sil.vehicle
    before = (v.gyro_cal.done, v.gyro_cal.bias, v.gyro_cal.std)
    sent = rig.send(command(*params))
    assert ack_of(sent) == M.MAV_RESULT_UNSUPPORTED
    assert any(t.startswith(name) for t in texts(sent))
    sent += rig.run(1.5)
    assert cal_lines(sent) == [] and not rig.server.calibration.running
    assert (v.gyro_cal.done, v.gyro_cal.bias, v.gyro_cal.std) == before


def test_a_parameter_that_is_no_number_is_denied(rig):
    rig.ready()
    sent = rig.send(command(1.0, 0.0, 0.0, 0.0, math.inf, 0.0, 0.0))
    assert ack_of(sent) == M.MAV_RESULT_DENIED
    assert "param5 must be a number" in " ".join(texts(sent))
    assert cal_lines(sent + rig.run(0.5)) == [] and rig.sil.vehicle.gyro_cal.done
