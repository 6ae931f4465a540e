"""The Vehicle's sensor source and motor sink on the Pi: the MPU-6050 in, the PCA9685 out.

``HardwareSensors.read`` gives the IMU only (a bare MPU-6050 has no magnetometer, barometer or position),
so the commander's entry rules refuse the position and altitude modes by themselves; STABILIZED and ACRO
fly on MANUAL_CONTROL sticks. The MAVLink server's ``SensorWatch`` judges a sensor by whether samples
arrive, so that is how a sick bus shows: a missing sample is ``imu=None``, and while the driver is
unhealthy (an error burst, until ``recover_reads`` good reads in a row) its samples are withheld as long
as the vehicle is disarmed. A flaky bus then fails the pre-arm check ("IMU no samples") and SYS_STATUS,
instead of arming on it; in flight every good sample is used, because an attitude filter starved of
good data is worse than one fed by a bus that glitched.

``PcaMotors.write`` turns the paper-ordered ``MotorOutputs`` into PX4 quad-X outputs
(``autopilot.core.motor_order``, the one place that knows both orders), each on its PCA9685 channel
(PCA_CH_MOT1..4), as pulses PWM_MAIN_MIN..PWM_MAIN_MAX, linear in the 0..1 command (clamped; NaN is 0).
While disarmed, on ``stop()``, on leaving a ``with`` block, at interpreter exit and when built, every
motor gets PWM_MAIN_DISARM. The arming state comes from ``armed()``, wired to the commander; the motor
commands alone cannot tell "disarmed" from "armed at zero thrust".
"""

from __future__ import annotations

import atexit
from collections.abc import Callable
from typing import TYPE_CHECKING

from autopilot.core.clock import RateGroup
from autopilot.core.motor_order import to_px4_quad_x
from autopilot.core.topics import Readings

if TYPE_CHECKING:
    from autopilot.core.messages import MotorOutputs
    from autopilot.drivers.mpu6050 import Mpu6050
    from autopilot.drivers.pca9685 import Pca9685

NOTHING = Readings(None, None, None, None)


class HardwareSensors:
    def __init__(self, mpu: Mpu6050, loop_hz: float, imu_hz: float, in_flight: Callable[[], bool] = lambda: False,
                 say: Callable[[str], None] | None = None) -> None:
        self.mpu = mpu
        self.group = RateGroup(loop_hz, imu_hz)  # refuses an IMU rate that does not divide the loop's
        self.in_flight = in_flight
        self.say = say
        self.withheld = 0  # good samples not passed on while unhealthy and disarmed
        self._tick = 0
        self._was_healthy = True

    @property
    def healthy(self) -> bool:
        return self.mpu.healthy

    def read(self, now_s: float) -> Readings:
        tick = self._tick
        self._tick = tick + 1
        if not self.group.due(tick):
            return NOTHING
        mpu = self.mpu
        imu = mpu.read(now_s)
        if mpu.healthy != self._was_healthy:
            self._was_healthy = mpu.healthy
            if self.say is not None:
                self.say("IMU: recovered" if mpu.healthy else f"IMU: I2C errors ({mpu.errors}), samples missing")
        if imu is not None and not mpu.healthy and not self.in_flight():
            self.withheld += 1
            return NOTHING
        return Readings(imu, None, None, None)


class PcaMotors:
    def __init__(self, pca: Pca9685, channels: tuple[int, ...] = (0, 1, 2, 3), min_us: float = 1000.0,
                 max_us: float = 2000.0, disarm_us: float = 900.0, armed: Callable[[], bool] = lambda: False) -> None:
        """``channels[i]`` is the PCA9685 channel of PX4 quad-X motor i (0 front-right, 1 rear-left,
        2 front-left, 3 rear-right)."""
        if len(channels) != 4 or len(set(channels)) != 4 or not all(0 <= c <= 15 for c in channels):
            raise ValueError(f"PCA_CH_MOT1..4 must be four different PCA9685 channels 0..15, got {tuple(channels)}")
        if not 0 < min_us < max_us:
            raise ValueError(f"PWM_MAIN_MIN {min_us:g} us must be below PWM_MAIN_MAX {max_us:g} us")
        if not (disarm_us == 0 or 0 < disarm_us <= min_us):
            raise ValueError(f"PWM_MAIN_DISARM {disarm_us:g} us must be at most PWM_MAIN_MIN {min_us:g} us (or 0)")
        pca.counts(max_us)  # refuses a pulse longer than the PWM period
        self.pca = pca
        self.channels = tuple(channels)
        self.min_us, self.max_us, self.disarm_us = float(min_us), float(max_us), float(disarm_us)
        self.armed = armed
        self.errors = 0  # updates that did not reach the chip
        self.pulses_us: tuple[float, ...] = (self.disarm_us,) * 4  # last commanded, PX4 order
        self._stop_pulses = {ch: self.disarm_us for ch in self.channels}
        self._closed = False
        atexit.register(self.stop)
        self.stop()

    def write(self, motors: MotorOutputs) -> None:
        if self.armed():
            span = self.max_us - self.min_us
            pulses = []
            for u in to_px4_quad_x(motors):
                u = 0.0 if not u > 0.0 else (1.0 if u > 1.0 else u)  # NaN -> 0
                pulses.append(self.min_us + u * span)
        else:
            pulses = [self.disarm_us] * 4
        self.pulses_us = tuple(pulses)
        try:
            self.pca.set_pulses(dict(zip(self.channels, pulses, strict=True)))
        except OSError:
            self.errors += 1  # the next tick writes again: the failed channels are marked unknown

    def stop(self) -> bool:
        """Every motor to the disarmed pulse, rewritten even if the chip should hold it; True if it got there."""
        if self._closed:
            return False
        self.pulses_us = (self.disarm_us,) * 4
        try:
            self.pca.set_pulses(self._stop_pulses, force=True)
        except OSError:
            self.errors += 1
            return False
        return True

    def close(self) -> bool:
        ok = self.stop()
        self._closed = True
        atexit.unregister(self.stop)
        return ok

    def __enter__(self) -> PcaMotors:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

