"""``mavgcs calibrate accel --turn``, ``mavgcs calibrate level`` and ``mavgcs calibrate mag --turn`` over UDP
against ``autopilot sil`` with the datasheet sensors: the CLI prints PX4's "[cal]" lines, plays the person who
turns the vehicle (MAV_CMD_USER_1 on each "[cal] pending:", a full turn on each "[cal] Continue rotation"), and
the vehicle stores PX4's CAL_ACC0_*, SENS_BOARD_X/Y_OFF and CAL_MAG0_*."""

from __future__ import annotations

SIDES = ("back", "front", "left", "right", "up", "down")


def test_accel_six_sides_level_and_mag_from_the_command_line(start_sil):
    # 6 times real time (it was 4): the CLI's turns and prompts are the vehicle's simulated time, its waits wall
    # time, with minutes to spare; the SIL needs about a tenth of a core per simulated second.
    sil = start_sil("6", "mocap", "--sensors", "datasheet")
    standby = 3  # MAV_STATE_STANDBY: the start-up gyro calibration is over (CALIBRATING before)
    sil.monitor.wait_until(lambda: getattr(sil.monitor.latest("HEARTBEAT"), "system_status", None) == standby,
                           30.0, "the vehicle ready")
    done = sil.mavgcs("calibrate", "accel", "--turn", "--wait", "120", timeout_s=150.0)
    assert done.returncode == 0, f"{done.stdout}\n{done.stderr}\n{sil.log()}"
    out = done.stdout.splitlines()
    assert out[0] == "[cal] calibration started: 2 accel"
    assert out[-2] == "[cal] calibration done: accel" and out[-1] == "accel calibration done"
    for side in SIDES:
        assert f"[cal] {side} side done, rotate to a different side" in out
    zoff = sil.main_json("params", "get", "CAL_ACC0_ZOFF")
    assert abs(zoff["value"]) > 0.1  # the datasheet chip's z offset (seed 0: ~80 mg, 0.78 m/s^2)

    done = sil.mavgcs("calibrate", "level", "--wait", "30", timeout_s=60.0)
    assert done.returncode == 0, f"{done.stdout}\n{done.stderr}"
    assert done.stdout.splitlines()[0] == "[cal] calibration started: 2 level"
    x = sil.main_json("params", "get", "SENS_BOARD_X_OFF")["value"]
    y = sil.main_json("params", "get", "SENS_BOARD_Y_OFF")["value"]
    assert 0.01 < max(abs(x), abs(y)) < 3.0

    done = sil.mavgcs("calibrate", "mag", "--turn", "--wait", "150", timeout_s=180.0)
    assert done.returncode == 0, f"{done.stdout}\n{done.stderr}"
    out = done.stdout.splitlines()
    assert out[0] == "[cal] calibration started: 2 mag" and out[-2] == "[cal] calibration done: mag"
    assert sum(line.startswith("[cal] Continue rotation for ") for line in out) == 6
    assert abs(sil.main_json("params", "get", "CAL_MAG0_ZOFF")["value"]) > 0.01  # seed 0's hard iron: -0.1 gauss

    # A second start while one runs is refused in PX4's words, with the CLI's exit code for a refusal.
    # (Without --turn nobody turns the vehicle: the six sides wait for a person, up to PX4's 90 s.)
    first = sil.mavgcs("calibrate", "accel", "--wait", "0.5", timeout_s=30.0)
    assert first.returncode == 3, first.stderr  # not done within 0.5 s: the CLI gives up, the vehicle carries on
    busy = sil.mavgcs("calibrate", "level", timeout_s=30.0)
    assert busy.returncode == 1 and "TEMPORARILY_REJECTED" in busy.stderr, busy.stderr
    assert "command denied during calibration: 241" in busy.stderr
