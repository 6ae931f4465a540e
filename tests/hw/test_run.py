"""``autopilot run`` on the chip models: the wall-clock loop, its MAVLink link, its error contract (one line on
stderr, exit code 1, motors stopped)."""

from __future__ import annotations

import argparse
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from autopilot.cli import run as hw_run
from autopilot.core.clock import SimClock, WallClock
from autopilot.core.messages import FlightMode, ManualControl
from autopilot.core.params import ParamError, Params
from autopilot.core.topics import T_LOOP_TIMING
from autopilot.drivers.chip_models import ChipBus, Mpu6050Model, Pca9685Model
from autopilot.runtime.assemble import assemble

MPU, PCA = 0x68, 0x40
REPO = Path(__file__).resolve().parents[2]


def no_sleep(_s: float) -> None:
    pass


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="autopilot")
    hw_run.register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(["run", *argv])


def running_pca() -> Pca9685Model:
    """A PCA9685 a crashed run left awake with all four motors at 1500 us (400 Hz)."""
    chip = Pca9685Model(PCA)
    bus = ChipBus(chip)
    bus.write_byte_data(PCA, 0x00, 0x10)
    bus.write_byte_data(PCA, 0xFE, 14)
    bus.write_byte_data(PCA, 0x00, 0x20)
    bus.write_i2c_block_data(PCA, 0x06, [0, 0, 0xC4, 0x09] * 4)
    assert [round(chip.pulse_us(c)) for c in range(4)] == [1500] * 4
    return chip


def pulses(chip: Pca9685Model) -> list[float]:
    return [round(chip.pulse_us(c), 1) for c in range(4)]


def one_line(stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


class Pilot:
    """Flies the run from inside its loop (a service, called every tick): sticks, STABILIZED, arm when
    ready, throttle up, disarm, done."""

    def __init__(self, run, chip: Pca9685Model) -> None:
        self.run, self.chip, self.c = run, chip, run.vehicle.commander
        self.stage, self.since_s, self.throttle = "waiting", 0.0, 0.0
        self.ready_s = self.armed_pulses = self.disarmed_pulses = None

    def __call__(self, now_s: float) -> None:
        self.run.vehicle.set_manual(ManualControl(now_s, 0.0, 0.0, 0.0, self.throttle))
        c = self.c
        if self.stage == "waiting":
            if c.mode.name is not FlightMode.STABILIZED:
                c.set_mode(FlightMode.STABILIZED)
            elif c.prearm_check().ok and c.arm().ok:
                self.ready_s, self.stage, self.since_s, self.throttle = now_s, "armed", now_s, 0.5
        elif self.stage == "armed" and now_s - self.since_s > 0.2:
            self.armed_pulses = pulses(self.chip)
            assert c.disarm().ok
            self.stage, self.since_s = "disarmed", now_s
        elif self.stage == "disarmed" and now_s - self.since_s > 0.05:
            self.disarmed_pulses = pulses(self.chip)
            self.stage = "done"


def test_wall_clock_loop_calibrates_arms_drives_the_escs_and_disarms():
    params = Params()
    params.set("CAL_GYRO_TIME", 0.5)
    mpu_chip, pca_chip = Mpu6050Model(MPU, seed=5), Pca9685Model(PCA)
    mpu_chip.gyro_bias_rad_s, mpu_chip.gyro_noise_rad_s = (-0.03, 0.01, 0.02), 0.002
    run = hw_run.HardwareRun(params, ChipBus(mpu_chip, pca_chip), sleep=no_sleep)
    assert isinstance(run.clock, WallClock)
    pilot = Pilot(run, pca_chip)
    run.services.append(pilot)
    try:
        run.run(duration_s=15.0, stop=lambda: pilot.stage == "done")  # a few seconds at most; never hangs
    finally:
        run.close()
    assert pilot.stage == "done", (pilot.stage, run.vehicle.commander.prearm_check())
    assert run.vehicle.gyro_cal.done
    assert run.vehicle.gyro_cal.bias == pytest.approx((-0.03, -0.01, -0.02), abs=2e-3)  # chip -> FRD
    assert min(pilot.armed_pulses) > 1100  # armed, throttle up: well above the 900 us disarm pulse
    assert pilot.disarmed_pulses == [900.0] * 4
    assert pulses(pca_chip) == [900.0] * 4
    stats = run.scheduler.stats
    assert stats.ticks > 0 and run.mpu.reads == stats.ticks  # IMU_RATE_HZ = LOOP_HZ: one sample a tick
    timing = run.vehicle.bus.latest(T_LOOP_TIMING)  # for the flight log, as Sil publishes it
    assert timing.compute_s > 0 and timing.interval_s > 0 and timing.overruns <= stats.ticks


def test_cmd_run_for_a_duration_then_stops(tmp_path, capsys):
    bus = ChipBus(Mpu6050Model(MPU), pca := running_pca())
    code = hw_run.cmd_run(parse("--no-mavlink", "--duration", "0.3", "--state-dir", str(tmp_path)),
                          open_bus=lambda n: bus, sleep=no_sleep)
    out = capsys.readouterr()
    assert code == 0, out.err
    assert out.err == ""
    assert "MPU-6050 0x68: 250 Hz (sampling at 500 Hz), DLPF_CFG 3" in out.out
    last = out.out.splitlines()[-1]
    assert last.startswith("stopped: ") and "ticks at 250 Hz" in last and "900/900/900/900 us" in last
    assert pulses(pca) == [900.0] * 4
    assert bus.closed


def test_cmd_run_speaks_mavlink_as_a_px4_quadrotor(tmp_path, capsys):
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    try:
        port = gcs.port.getsockname()[1]
        bus = ChipBus(Mpu6050Model(MPU), Pca9685Model(PCA))
        code = hw_run.cmd_run(parse("--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "2", "--quiet",
                                    "--state-dir", str(tmp_path)), open_bus=lambda n: bus, sleep=no_sleep)
        assert code == 0, capsys.readouterr().err
        got = {}
        while (m := gcs.recv_match(blocking=True, timeout=0.5)) is not None:  # what queued meanwhile
            got[m.get_type()] = m  # the latest of each
    finally:
        gcs.close()
    hb = got["HEARTBEAT"]
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    gyro = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert got["SYS_STATUS"].onboard_control_sensors_present & gyro  # the MPU-6050 as SensorWatch sees it
    assert "ATTITUDE" in got


def test_wrong_who_am_i_is_one_line_and_the_motors_are_stopped(tmp_path, capsys):
    pca = running_pca()
    bus = ChipBus(Mpu6050Model(MPU, who_am_i=0x71), pca)
    code = hw_run.cmd_run(parse("--no-mavlink", "--state-dir", str(tmp_path)), open_bus=lambda n: bus, sleep=no_sleep)
    assert code == 1
    line = one_line(capsys.readouterr().err)
    assert line.startswith("autopilot run: ") and "WHO_AM_I reads 0x71, expected 0x68" in line
    assert pulses(pca) == [900.0] * 4
    assert bus.closed


def test_missing_mpu_is_one_line_and_the_motors_are_stopped(tmp_path, capsys):
    pca = running_pca()
    bus = ChipBus(pca)
    code = hw_run.cmd_run(parse("--no-mavlink", "--state-dir", str(tmp_path)), open_bus=lambda n: bus, sleep=no_sleep)
    assert code == 1
    assert "MPU-6050 at 0x68: nothing answers" in one_line(capsys.readouterr().err)
    assert pulses(pca) == [900.0] * 4


def test_missing_pca_is_one_line(tmp_path, capsys):
    bus = ChipBus(Mpu6050Model(MPU))
    code = hw_run.cmd_run(parse("--no-mavlink", "--pca-address", "0x41", "--state-dir", str(tmp_path)),
                          open_bus=lambda n: bus, sleep=no_sleep)
    assert code == 1
    assert "PCA9685 at 0x41: nothing answers" in one_line(capsys.readouterr().err)


def test_no_i2c_device_file_is_one_line(tmp_path, capsys):
    # The real smbus2 on a bus number no machine has: the kernel's "no such file" for /dev/i2c-57.
    code = hw_run.cmd_run(parse("--no-mavlink", "--bus", "57", "--state-dir", str(tmp_path)))
    assert code == 1
    line = one_line(capsys.readouterr().err)
    assert "cannot open I2C bus 57 (/dev/i2c-57)" in line and "raspi-config" in line


def test_imu_rate_that_does_not_divide_the_loop_is_refused_and_a_state_file_with_it_flies_the_default(
        tmp_path, capsys):
    state = tmp_path / "params.params"
    with pytest.raises(ParamError, match="LOOP_HZ to be IMU_RATE_HZ times a whole number"):
        Params(state).set("IMU_RATE_HZ", 100)  # 250 / 100 is not whole
    state.write_text("1\t1\tIMU_RATE_HZ\t100\t6\n")  # written by hand: the vehicle still boots
    bus = ChipBus(Mpu6050Model(MPU), running_pca())
    code = hw_run.cmd_run(parse("--no-mavlink", "--state-dir", str(tmp_path), "--duration", "0.05"),
                          open_bus=lambda n: bus, sleep=no_sleep)
    out, err = capsys.readouterr()
    assert code == 0, err
    assert f"{state}:1: IMU_RATE_HZ 100 not loaded: the set needs LOOP_HZ to be IMU_RATE_HZ times" in out
    assert "MPU-6050 0x68: 250 Hz" in out


def test_a_link_is_required(tmp_path, capsys):
    code = hw_run.cmd_run(parse("--state-dir", str(tmp_path)), open_bus=lambda n: pytest.fail("bus opened"))
    assert code == 2
    assert "--mavlink" in one_line(capsys.readouterr().err)


@pytest.mark.parametrize("argv", [["--mpu-address", "0x99"], ["--duration", "-1"], ["--mavlink", "nonsense"]])
def test_bad_arguments_are_usage_errors(argv, capsys):
    with pytest.raises(SystemExit) as e:
        parse(*argv)
    assert e.value.code == 2
    assert "error:" in capsys.readouterr().err


SIGTERM_SCRIPT = """
import sys
from autopilot.cli import run as hw_run
from autopilot.drivers.chip_models import ChipBus, Mpu6050Model, Pca9685Model
import argparse
parser = argparse.ArgumentParser()
hw_run.register(parser.add_subparsers(dest="command"))
pca = Pca9685Model()
args = parser.parse_args(["run", "--no-mavlink", "--state-dir", sys.argv[1]])
code = hw_run.cmd_run(args, open_bus=lambda n: ChipBus(Mpu6050Model(), pca), sleep=lambda s: None)
print("exit", code, [pca.pulse_us(c) for c in range(4)], flush=True)
"""


def test_sigterm_stops_the_loop_and_the_motors(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", SIGTERM_SCRIPT, str(tmp_path)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        lines = []
        while not any(line.startswith("IMU only") for line in lines):  # the loop is about to start
            ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
            assert ready and proc.poll() is None, (lines, proc.stderr.read() if proc.poll() is not None else "")
            lines.append(proc.stdout.readline())
        time.sleep(0.3)  # a few dozen ticks
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert err == ""
    assert "stopped: " in out
    assert "exit 0 [900.0, 900.0, 900.0, 900.0]" in out


def test_overruns_are_counted_announced_and_printed(capsys):
    # Simulated time paces the loop and times the ticks: one tick "takes" 6 ms, whatever this machine does.
    clock = SimClock()
    run = hw_run.HardwareRun(Params(), ChipBus(Mpu6050Model(MPU), Pca9685Model(PCA)), clock=clock,
                             sleep=no_sleep, timer=clock.now)
    said = []
    assemble(run, say=said.append, report_every_s=5.0)
    run.services.append(lambda now_s: clock.advance(0.006) if 2.0 <= now_s < 2.004 else None)
    try:
        run.run(duration_s=5.5)  # simulated time: as fast as the CPU allows
    finally:
        run.close()
    assert run.scheduler.stats.overruns == 1
    assert any("Loop: 1 overruns in 5 s, longest tick" in line for line in said), said  # -> STATUSTEXT too
    status = [line for line in said if "HOLD" in line]
    assert status and "overruns 1" in status[-1] and "IMU ok (0 I2C errors)" in status[-1]
