"""The hardware backend: the MPU-6050 and the PCA9685 on the Pi's I2C bus, on a wall-clock scheduler.

One fixed-rate loop at LOOP_HZ on the wall clock (``autopilot.core.clock.Scheduler``): each tick runs the
services (the MAVLink links, the reporter), then ``Vehicle.step``, which reads the IMU every
LOOP_HZ / IMU_RATE_HZ ticks and writes the motors. Overruns are counted, announced (STATUSTEXT) and printed
with the status line every few seconds. The motors are stopped on every way out.
"""

from __future__ import annotations

import errno
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

from autopilot.core.clock import Scheduler, WallClock
from autopilot.core.messages import SEVERITY_WARNING
from autopilot.core.topics import T_STATUS
from autopilot.drivers.hardware import HardwareSensors, PcaMotors
from autopilot.drivers.mpu6050 import Mpu6050
from autopilot.drivers.pca9685 import Pca9685
from autopilot.runtime.assemble import announce
from autopilot.runtime.loop import Loop
from autopilot.runtime.plugins import chosen as chosen_plugins
from autopilot.runtime.plugins import resolve as resolve_plugins
from autopilot.vehicle import Vehicle

if TYPE_CHECKING:
    from autopilot.core.clock import Clock
    from autopilot.core.params import Params
    from autopilot.drivers.i2c import SMBusLike

STATUS_EVERY_S = 5.0


class HardwareError(RuntimeError):
    """A chip that is missing or will not work; the text says which and where."""


class HardwareRun(Loop):
    """The hardware backend on one I2C bus. The PCA9685 comes first, so the motors are at the disarmed pulse
    before anything else can fail."""

    def __init__(self, params: Params, bus: SMBusLike, mpu_address: int = 0x68, pca_address: int = 0x40,
                 clock: Clock | None = None,
                 sleep: Callable[[float], None] = time.sleep, timer: Callable[[], float] = time.perf_counter,
                 plugins: Mapping[str, str] | None = None) -> None:
        """``clock`` paces the loop (default WallClock); ``timer`` measures each tick's compute time; ``plugins``:
        slot -> plug-in name, as ``Sil``'s (resolved before any chip is touched)."""
        p = params
        factories = resolve_plugins(plugins)
        loop_hz, imu_hz = int(p["LOOP_HZ"]), int(p["IMU_RATE_HZ"])  # whole multiples: a rule of the parameters
        try:
            self.pca = Pca9685(bus, pca_address, p["PWM_MAIN_RATE"], sleep=sleep)
        except OSError as e:
            raise HardwareError(f"PCA9685 at 0x{pca_address:02x}: {why(e)}") from e
        channels = tuple(int(p[f"PCA_CH_MOT{i}"]) for i in range(1, 5))
        self.motors = PcaMotors(self.pca, channels, p["PWM_MAIN_MIN"], p["PWM_MAIN_MAX"], p["PWM_MAIN_DISARM"])
        try:
            try:
                self.mpu = Mpu6050(bus, mpu_address, imu_hz, int(p["IMU_MPU_DLPF"]), int(p["IMU_GYRO_FS"]),
                                   int(p["IMU_ACCEL_FS"]), int(p["SENS_BOARD_ROT"]), sleep=sleep)
            except OSError as e:
                raise HardwareError(f"MPU-6050 at 0x{mpu_address:02x}: {why(e)}") from e
            self.sensors = HardwareSensors(self.mpu, loop_hz, imu_hz)
            super().__init__(Vehicle(p, self.sensors, self.motors, plugins=factories), p, timer)
            self.plugins = chosen_plugins(plugins)
            c = self.vehicle.commander
            self.motors.armed = self.sensors.in_flight = lambda: c.armed
            self.sensors.say = lambda text: announce(self, text, SEVERITY_WARNING)
        except BaseException:
            self.motors.close()
            raise
        self.clock = clock if clock is not None else WallClock()
        self.scheduler = Scheduler(self.clock, loop_hz, timer)
        self._overruns_told = 0
        self._told_s = 0.0

    @property
    def now_s(self) -> float:
        return self.clock.now()

    def step(self) -> None:
        self.scheduler.run_tick(lambda tick, now_s: self.tick(now_s))

    def overruns(self, compute_s: float) -> int:
        # The scheduler counts this tick's overrun only once the tick is over.
        return self.scheduler.stats.overruns + (compute_s > self.scheduler.period_s)

    def run(self, duration_s: float | None = None, stop: Callable[[], bool] = lambda: False) -> None:
        """Tick until ``stop()``, ``duration_s`` of clock time or an exception; the motors stop in every case."""
        start_s = self.clock.now()
        try:
            while not stop() and (duration_s is None or self.clock.now() - start_s < duration_s):
                self.step()
        finally:
            self.motors.stop()

    def close(self) -> None:
        self.motors.close()

    def status_line(self, now_s: float) -> str | None:
        """Overruns since the last line are announced to the pilot (STATUSTEXT); the line shows the IMU and load."""
        stats = self.scheduler.stats
        if stats.overruns > self._overruns_told:
            announce(self, f"Loop: {stats.overruns - self._overruns_told} overruns in {now_s - self._told_s:.0f} s, "
                           f"longest tick {stats.max_duration_s * 1e3:.1f} ms", SEVERITY_WARNING)
            self._overruns_told = stats.overruns
        self._told_s = now_s
        status = self.bus.latest(T_STATUS)
        if status is None:
            return None
        ready = "" if status.armed else ("ready to arm" if status.prearm_ok else status.prearm_reason)
        mpu = self.mpu
        return (f"[{now_s:7.1f}s] {status.mode:10} {'ARMED' if status.armed else 'disarmed'}  "
                f"IMU {'ok' if mpu.healthy else 'UNHEALTHY'} ({mpu.errors} I2C errors)  "
                f"load {100 * stats.load:.0f} %  overruns {stats.overruns}  {ready}")

    def summary(self) -> str:
        s, m = self.scheduler.stats, self.mpu
        return (f"{s.ticks} ticks at {self.scheduler.loop_hz:g} Hz, {s.overruns} overruns, tick mean "
                f"{s.mean_duration_s * 1e3:.2f} ms max {s.max_duration_s * 1e3:.2f} ms; IMU {m.reads} samples at "
                f"{m.read_rate_hz:g} Hz, {m.missed} missing, {m.stale} not new, {m.errors} I2C errors; motor pulses "
                f"{'/'.join(f'{u:.0f}' for u in self.motors.pulses_us)} us")


def why(e: OSError) -> str:
    if e.errno in (errno.EREMOTEIO, errno.ENXIO):  # no ACK: the kernel's words for an empty address
        return f"nothing answers ({e.strerror}); check the wiring and the address (i2cdetect -y BUS lists them)"
    return e.strerror or str(e)
