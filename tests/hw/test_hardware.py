"""The Vehicle's sensor source and motor sink on hardware (autopilot.drivers.hardware), on the chip models,
and the flight stack flown on them in lockstep: gyro calibration, pre-arm without position, arming, I2C
trouble as SYS_STATUS shows it."""

from __future__ import annotations

import errno
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from autopilot.core.messages import FlightMode, ManualControl, MotorOutputs
from autopilot.core.params import Params
from autopilot.core.topics import T_ANNOUNCEMENT
from autopilot.drivers.chip_models import ChipBus, Mpu6050Model, Pca9685Model
from autopilot.drivers.hardware import HardwareSensors, PcaMotors
from autopilot.drivers.mpu6050 import Mpu6050
from autopilot.drivers.pca9685 import Pca9685
from autopilot.mavlink.health import ACCEL, GYRO, PREARM, SensorWatch, sensor_bits
from autopilot.mavlink.state import VehicleState
from autopilot.vehicle import Vehicle

REPO = Path(__file__).resolve().parents[2]
MPU, PCA = 0x68, 0x40


def no_sleep(_s: float) -> None:
    pass


def pca_rig(chip: Pca9685Model | None = None, **motor_kwargs):
    chip = chip or Pca9685Model(PCA)
    bus = ChipBus(chip)
    pca = Pca9685(bus, PCA, 400, sleep=no_sleep)
    return chip, bus, PcaMotors(pca, **motor_kwargs)


def pulses(chip: Pca9685Model, channels=(0, 1, 2, 3)) -> list[float]:
    return [round(chip.pulse_us(c), 1) for c in channels]


# --- PcaMotors --------------------------------------------------------------------------------------------------


def test_motors_are_stopped_on_construction_even_if_the_chip_was_running():
    chip = Pca9685Model(PCA)
    bus = ChipBus(chip)
    bus.write_byte_data(PCA, 0x00, 0x20)
    bus.write_i2c_block_data(PCA, 0x06, [0, 0, 0xFF, 0x05] * 4)  # all four motors pulsing
    with PcaMotors(Pca9685(bus, PCA, 400, sleep=no_sleep)) as motors:
        assert pulses(chip) == [900.0] * 4
        assert motors.pulses_us == (900.0,) * 4


def test_disarmed_motors_get_the_disarm_pulse_whatever_the_command():
    chip, _bus, motors = pca_rig()
    motors.write(MotorOutputs(0.0, 1.0, 1.0, 1.0, 1.0))
    assert pulses(chip) == [900.0] * 4


def test_armed_commands_map_to_px4_channels_linearly():
    chip, _bus, motors = pca_rig(armed=lambda: True)
    motors.write(MotorOutputs(0.0, m_fl=0.0, m_fr=0.5, m_rr=1.0, m_rl=0.25))
    # Channel = PX4 quad-X index: 0 front-right, 1 rear-left, 2 front-left, 3 rear-right.
    assert pulses(chip) == pytest.approx([1500.0, 1250.0, 1000.0, 2000.0], abs=0.3)


def test_channel_mapping_by_parameter():
    chip, _bus, motors = pca_rig(channels=(5, 9, 2, 14), armed=lambda: True)
    motors.write(MotorOutputs(0.0, m_fl=0.1, m_fr=0.2, m_rr=0.3, m_rl=0.4))
    assert pulses(chip, (5, 9, 2, 14)) == pytest.approx([1200.0, 1400.0, 1100.0, 1300.0], abs=0.3)
    assert pulses(chip, (0, 1, 3)) == [0.0, 0.0, 0.0]  # the rest stay full off


def test_out_of_range_commands_are_clamped():
    chip, _bus, motors = pca_rig(armed=lambda: True, min_us=1100, max_us=1900)
    motors.write(MotorOutputs(0.0, m_fl=math.nan, m_fr=-0.5, m_rr=math.inf, m_rl=1.7))
    assert pulses(chip) == pytest.approx([1100.0, 1900.0, 1100.0, 1900.0], abs=0.3)


def test_disarming_returns_to_the_disarm_pulse():
    armed = [True]
    chip, _bus, motors = pca_rig(armed=lambda: armed[0])
    motors.write(MotorOutputs(0.0, 0.6, 0.6, 0.6, 0.6))
    assert min(pulses(chip)) > 1500
    armed[0] = False
    motors.write(MotorOutputs(0.0, 0.6, 0.6, 0.6, 0.6))
    assert pulses(chip) == [900.0] * 4


def test_an_exception_in_a_with_block_stops_the_motors():
    chip = Pca9685Model(PCA)
    pca = Pca9685(ChipBus(chip), PCA, 400, sleep=no_sleep)
    with pytest.raises(RuntimeError), PcaMotors(pca, armed=lambda: True) as motors:
        motors.write(MotorOutputs(0.0, 0.8, 0.8, 0.8, 0.8))
        assert min(pulses(chip)) > 1700
        raise RuntimeError("a bug in the loop")
    assert pulses(chip) == [900.0] * 4


def test_disarm_pulse_zero_means_no_pulses():
    chip, _bus, motors = pca_rig(disarm_us=0)
    assert pulses(chip) == [0.0] * 4 and chip.counts(0)[3]


def test_motors_stop_at_interpreter_exit():
    # An atexit handler registered before PcaMotors runs after PcaMotors' own (LIFO): it sees the result.
    script = textwrap.dedent("""
        import atexit
        from autopilot.drivers.chip_models import ChipBus, Pca9685Model
        from autopilot.drivers.hardware import PcaMotors
        from autopilot.drivers.pca9685 import Pca9685
        from autopilot.core.messages import MotorOutputs
        chip = Pca9685Model()
        atexit.register(lambda: print("at exit", [chip.pulse_us(c) for c in range(4)]))
        motors = PcaMotors(Pca9685(ChipBus(chip), sleep=lambda s: None), armed=lambda: True)
        motors.write(MotorOutputs(0.0, 1.0, 1.0, 1.0, 1.0))
        print("running", [round(chip.pulse_us(c)) for c in range(4)])
    """)
    r = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "running [2000, 2000, 2000, 2000]" in r.stdout
    assert "at exit [900.0, 900.0, 900.0, 900.0]" in r.stdout


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"channels": (0, 1, 1, 3)}, "four different"),
    ({"channels": (0, 1, 2, 16)}, "four different"),
    ({"disarm_us": 1100}, "PWM_MAIN_DISARM"),
    ({"min_us": 2000, "max_us": 1000}, "PWM_MAIN_MIN"),
])
def test_bad_motor_configuration_refused(kwargs, match):
    pca = Pca9685(ChipBus(Pca9685Model(PCA)), PCA, 400, sleep=no_sleep)
    with pytest.raises(ValueError, match=match):
        PcaMotors(pca, **kwargs)


def test_a_failed_motor_update_is_counted_and_the_next_one_gets_through():
    chip, bus, motors = pca_rig(armed=lambda: True)
    bus.fail(PCA, 3)
    motors.write(MotorOutputs(0.0, 0.5, 0.5, 0.5, 0.5))  # no exception into the loop
    assert motors.errors == 1 and pulses(chip) == [900.0] * 4
    motors.write(MotorOutputs(0.0, 0.5, 0.5, 0.5, 0.5))
    assert pulses(chip) == pytest.approx([1500.0] * 4, abs=0.3)


# --- HardwareSensors ----------------------------------------------------------------------------------------------


def mpu_rig(chip: Mpu6050Model | None = None, recover_reads: int = 100):
    chip = chip or Mpu6050Model(MPU)
    bus = ChipBus(chip)
    return chip, bus, Mpu6050(bus, MPU, 250, sleep=no_sleep, recover_reads=recover_reads)


def test_imu_is_read_at_its_rate_group():
    _chip, bus, mpu = mpu_rig()
    sensors = HardwareSensors(mpu, loop_hz=250, imu_hz=125)
    n = len(bus.log)
    got = [sensors.read(i * 0.004) for i in range(6)]
    assert [r.imu is not None for r in got] == [True, False, True, False, True, False]
    assert all(r.mag is None and r.baro is None and r.position is None for r in got)
    assert len(bus.log) - n == 3
    assert got[2].imu.timestamp_s == 0.008


def test_imu_rate_must_divide_the_loop_rate():
    _chip, _bus, mpu = mpu_rig()
    with pytest.raises(ValueError, match="whole number"):
        HardwareSensors(mpu, loop_hz=250, imu_hz=100)


def test_unhealthy_samples_are_withheld_on_the_ground_and_used_in_flight():
    _chip, bus, mpu = mpu_rig(recover_reads=3)
    said = []
    flying = [False]
    sensors = HardwareSensors(mpu, 250, 250, in_flight=lambda: flying[0], say=said.append)
    bus.fail(MPU, 3)
    assert sensors.read(0.0).imu is None
    assert sensors.read(0.004).imu is None and sensors.withheld == 1  # good, but the bus just failed
    flying[0] = True
    assert sensors.read(0.008).imu is not None
    assert sensors.read(0.012).imu is not None and sensors.healthy
    assert said == ["IMU: I2C errors (3), samples missing", "IMU: recovered"]


# --- the flight stack on the chip models, lockstep ---------------------------------------------------------------


class Lockstep:
    """Vehicle + HardwareSensors + PcaMotors on the chip models, stepped on a simulated clock."""

    def __init__(self, params: Params | None = None) -> None:
        self.p = params or Params()
        self.t = 0.0
        # The chip samples on the rig's clock (at twice the read rate), as a real one on its own oscillator.
        self.mpu_chip, self.pca_chip = Mpu6050Model(MPU, seed=3, clock=lambda: self.t), Pca9685Model(PCA)
        self.mpu_chip.gyro_bias_rad_s = (0.02, -0.01, 0.005)  # chip axes
        self.mpu_chip.gyro_noise_rad_s = 0.002
        self.mpu_chip.accel_noise_m_s2 = 0.05
        self.bus = ChipBus(self.mpu_chip, self.pca_chip)
        self.motors = PcaMotors(Pca9685(self.bus, PCA, self.p["PWM_MAIN_RATE"], sleep=no_sleep))
        self.mpu = Mpu6050(self.bus, MPU, self.p["IMU_RATE_HZ"], sleep=no_sleep)
        self.sensors = HardwareSensors(self.mpu, self.p["LOOP_HZ"], self.p["IMU_RATE_HZ"])
        self.vehicle = Vehicle(self.p, self.sensors, self.motors)
        self.c = c = self.vehicle.commander
        self.motors.armed = self.sensors.in_flight = lambda: c.armed
        self.sensors.say = c.say
        self.watch = SensorWatch(self.vehicle.bus)
        self.said: list[str] = []  # every announcement, as the console would print them
        self.vehicle.bus.subscribe(T_ANNOUNCEMENT, lambda a: self.said.append(a.text))
        self.throttle: float | None = None  # sticks sent every tick when set

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * self.p["LOOP_HZ"])):
            self.watch.tick(self.t)  # the loop's time, as the MAVLink server gives it each round
            if self.throttle is not None:
                self.vehicle.set_manual(ManualControl(self.t, 0.0, 0.0, 0.0, self.throttle))
            self.vehicle.step(self.t)
            self.t += 1.0 / self.p["LOOP_HZ"]

    def bits(self):
        return sensor_bits(VehicleState(self.vehicle.bus), self.p, self.watch, self.t)


def test_gyro_calibration_runs_on_hardware_samples():
    rig = Lockstep()
    assert not rig.vehicle.gyro_cal.done
    rig.run(1.5)
    cal = rig.vehicle.gyro_cal
    assert cal.done and cal.restarts == 0
    # The chip's bias (0.02, -0.01, 0.005) seen in FRD, to a fraction of a count (0.0011 rad/s at FS_SEL 3).
    assert cal.bias == pytest.approx((0.02, 0.01, -0.005), abs=5e-4)


def test_gyro_calibration_refuses_a_moving_vehicle():
    rig = Lockstep()
    rig.mpu_chip.gyro_noise_rad_s = 0.3  # being carried about
    rig.run(2.0)
    assert not rig.vehicle.gyro_cal.done and rig.vehicle.gyro_cal.restarts > 0
    assert "moving" in rig.c.prearm_check().reason or "moved" in rig.c.prearm_check().reason


def test_without_position_only_the_stick_modes_can_arm():
    rig = Lockstep()
    rig.run(1.5)
    check = rig.c.prearm_check()
    assert not check.ok and "no valid position estimate" in check.reason  # HOLD, the start mode
    assert "no valid position estimate" in rig.c.set_mode(FlightMode.POSITION).reason
    assert not rig.c.set_mode(FlightMode.ALTITUDE).ok  # no barometer: no altitude either
    assert "stick" in rig.c.set_mode(FlightMode.STABILIZED).reason  # needs MANUAL_CONTROL
    rig.throttle = 0.0
    rig.run(0.1)
    assert rig.c.set_mode(FlightMode.STABILIZED).ok
    assert rig.c.prearm_check().ok
    bits = rig.bits()
    assert bits.health & GYRO and bits.health & ACCEL and bits.health & PREARM


def test_arming_drives_the_esc_pulses_and_disarming_stops_them():
    rig = Lockstep()
    rig.throttle = 0.0
    rig.run(1.5)
    assert rig.c.set_mode(FlightMode.STABILIZED).ok and rig.c.arm().ok
    rig.run(0.1)
    idle = pulses(rig.pca_chip)
    assert min(idle) >= 999.5  # armed: at least PWM_MAIN_MIN, above the 900 us disarm pulse
    rig.throttle = 0.6
    rig.run(0.2)
    assert min(pulses(rig.pca_chip)) > max(idle) + 100
    assert rig.c.disarm().ok
    rig.run(0.02)
    assert pulses(rig.pca_chip) == [900.0] * 4


def test_an_i2c_error_burst_shows_in_sys_status_and_the_prearm_check():
    rig = Lockstep()
    rig.throttle = 0.0
    rig.run(1.5)
    assert rig.c.set_mode(FlightMode.STABILIZED).ok and rig.c.prearm_check().ok
    rig.bus.fail(MPU, 3 * 40, errno.EREMOTEIO)  # 40 samples lost in a row: 0.16 s
    rig.run(0.16)
    assert not rig.bits().health & GYRO and not rig.bits().health & PREARM
    assert "IMU" in rig.c.prearm_check().reason
    rig.run(0.2)  # good reads again, but not yet 100 in a row: withheld on the ground
    assert not rig.c.prearm_check().ok and rig.sensors.withheld > 0
    rig.run(0.3)
    assert rig.mpu.healthy and rig.c.prearm_check().ok and rig.bits().health & GYRO
    said = [m for m in rig.said if m.startswith("IMU")]
    assert said == ["IMU: I2C errors (3), samples missing", "IMU: recovered"]  # said once, at the first miss


def test_a_chip_sampling_too_slowly_fails_the_prearm_check_instead_of_repeating_samples():
    rig = Lockstep()
    rig.throttle = 0.0
    rig.run(1.5)
    assert rig.c.set_mode(FlightMode.STABILIZED).ok and rig.c.prearm_check().ok
    assert rig.mpu.stale == 0  # at the nominal rate every read at 250 Hz finds a new sample
    rig.mpu_chip.rate_scale = 0.04  # 20 Hz: the data registers hold each sample for 12 or 13 reads
    rig.run(0.5)
    check = rig.c.prearm_check()
    assert not check.ok and "IMU rate 20 Hz, expected 250 Hz" in check.reason, check.reason
    assert rig.mpu.stale > 100 and rig.mpu.healthy  # the bus is fine: the samples are old, not missing
    rig.mpu_chip.rate_scale = 1.0
    rig.run(0.5)
    assert rig.c.prearm_check().ok
