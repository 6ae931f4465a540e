"""MPU-6050 gyro and accelerometer over I2C (smbus2): configure once, then one 14-byte burst per sample.

Registers (InvenSense RM-MPU-6000A): WHO_AM_I 0x75 must read 0x68; PWR_MGMT_1 0x6B resets the chip
(DEVICE_RESET, which clears itself) and wakes it with the PLL on the X gyro as clock (the data sheet's
advice over the internal 8 MHz oscillator); SMPLRT_DIV 0x19, CONFIG 0x1A (DLPF_CFG), GYRO_CONFIG 0x1B
(FS_SEL), ACCEL_CONFIG 0x1C (AFS_SEL), INT_ENABLE 0x38 (DATA_RDY_EN); every written value is read back. A
sample is one 15-byte transfer from INT_STATUS 0x3A: the status, then ACCEL_XOUT_H 0x3B onwards (accel x, y, z,
temperature, gyro x, y, z, each a big-endian int16), so the seven values come from the same sample and the status
says whether that sample is new. Reading INT_STATUS clears DATA_RDY_INT; a read that finds it clear found the
sample it already delivered, and delivers nothing (``stale`` counts them): a chip that samples too slowly then
shows as missing samples, which the vehicle's IMU rate check judges, instead of repeats taken for new ones.

Sample rate = gyro output rate / (1 + SMPLRT_DIV), the gyro output rate being 1 kHz with the DLPF on
(DLPF_CFG 1..6) and 8 kHz with it off (0). The chip samples at least twice as fast as it is read where the
divider allows (``OVERSAMPLE``; the DLPF is chosen from the read rate): its oscillator and the Pi's clock drift
apart, and a read that the loop's jitter brings early would find no new sample at equal rates.

Axes. The chip's own axes are those printed on the package and on breakout boards such as the GY-521
(x and y arrows, z out of the component side). The reference mounting is flat, component side up, the
x arrow pointing forward: the chip's axes are then x forward, y left, z up, and body FRD is
(x, -y, -z). Any other mounting is that reference rotated by SENS_BOARD_ROT (PX4's numbering, the
board's rotation relative to the vehicle, v_body = R v_board): yaw in 45 degree steps, optionally after
a roll of 180 (upside down). The accelerometer measures specific force: flat and still the chip reads
+1 g on z, which is (0, 0, -9.81) in FRD, as ``ImuSample`` expects.

Errors. A failed transfer (OSError, EIO or EREMOTEIO from the kernel) is retried up to ``attempts`` times
in all; if every attempt fails the sample is missing (``read`` returns None) and the driver is unhealthy
until ``recover_reads`` reads in a row succeed. The driver reads no clock: the caller stamps the sample.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable

from autopilot.core.frames import GRAVITY_M_S2
from autopilot.core.messages import ImuSample
from autopilot.drivers.i2c import I2cDevice, SMBusLike

WHO_AM_I, WHO_AM_I_VALUE = 0x75, 0x68
PWR_MGMT_1, SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG = 0x6B, 0x19, 0x1A, 0x1B, 0x1C
INT_ENABLE, INT_STATUS, DATA_RDY = 0x38, 0x3A, 0x01  # DATA_RDY_EN / DATA_RDY_INT, bit 0 of each
DEVICE_RESET = 0x80
CLKSEL_PLL_XGYRO = 0x01

GYRO_RANGE_DPS = (250, 500, 1000, 2000)  # by FS_SEL
GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)
ACCEL_RANGE_G = (2, 4, 8, 16)  # by AFS_SEL
ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)
DLPF_GYRO_HZ = (256, 188, 98, 42, 20, 10, 5)  # gyro -3 dB bandwidth by DLPF_CFG 0..6

RESET_WAIT_S = 0.1  # the data sheet's wait after DEVICE_RESET
RESET_POLLS = 10
WAKE_WAIT_S = 0.03  # gyro start-up time (PS-MPU-6000A: 30 ms)
OVERSAMPLE = 2  # chip samples per read, at least, where the divider allows

_BURST = struct.Struct(">B7h")  # INT_STATUS, then the seven int16


class Mpu6050Error(RuntimeError):
    """The chip is not what it should be, or will not take its configuration."""


def dlpf_for_rate(rate_hz: float) -> int:
    """The DLPF_CFG with the widest gyro bandwidth at most a quarter of the sample rate (250 Hz: 42 Hz,
    the bandwidth the SIL's sensor model and so the tuned gains assume)."""
    for cfg, bw in enumerate(DLPF_GYRO_HZ):
        if bw <= rate_hz / 4.0:
            return cfg
    return len(DLPF_GYRO_HZ) - 1


def sample_divider(rate_hz: float, dlpf_cfg: int) -> int:
    """SMPLRT_DIV for at least ``OVERSAMPLE`` samples per read at ``rate_hz`` reads per second (or the fastest
    the DLPF allows, at least one a read)."""
    gyro_out_hz = 8000.0 if dlpf_cfg in (0, 7) else 1000.0
    if not 0 < rate_hz <= gyro_out_hz:
        raise ValueError(f"MPU-6050 sample rate {rate_hz:g} Hz is outside (0, {gyro_out_hz:g}] "
                         f"with DLPF_CFG {dlpf_cfg}")
    return min(255, max(0, math.floor(gyro_out_hz / (OVERSAMPLE * rate_hz) + 1e-9) - 1))


def board_rotation(rotation: int) -> tuple[tuple[float, float, float], ...]:
    """PX4's SENS_BOARD_ROT 0..15 as a matrix: yaw (rotation % 8) * 45 degrees after a roll of 180 for 8..15."""
    if not 0 <= rotation <= 15:
        raise ValueError(f"board rotation {rotation} is not supported (0..15: yaw steps, with roll 180 from 8)")
    yaw = math.radians(45.0 * (rotation % 8))
    c, s = round(math.cos(yaw), 15), round(math.sin(yaw), 15)  # exact 0 and 1 at the right angles
    flip = -1.0 if rotation >= 8 else 1.0  # Rx(180) = diag(1, -1, -1)
    return ((c, -s * flip, 0.0), (s, c * flip, 0.0), (0.0, 0.0, flip))


def chip_to_body(rotation: int = 0) -> tuple[tuple[float, ...], ...]:
    """The matrix taking the chip's (x, y, z) to body FRD: the reference mounting (FLU -> FRD), then the
    board rotation."""
    r = board_rotation(rotation)
    ref = (1.0, -1.0, -1.0)  # columns of diag(1, -1, -1)
    return tuple(tuple(r[i][j] * ref[j] for j in range(3)) for i in range(3))


class Mpu6050(I2cDevice):
    def __init__(self, bus: SMBusLike, address: int = 0x68, rate_hz: float = 250.0, dlpf_cfg: int = -1,
                 gyro_fs_sel: int = 3, accel_fs_sel: int = 3, rotation: int = 0, attempts: int = 3,
                 recover_reads: int = 100,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if gyro_fs_sel not in range(4) or accel_fs_sel not in range(4):
            raise ValueError(f"FS_SEL and AFS_SEL are 0..3, got {gyro_fs_sel} and {accel_fs_sel}")
        if not -1 <= dlpf_cfg <= 6:
            raise ValueError(f"DLPF_CFG is 0..6 (or -1: from the rate), got {dlpf_cfg}")
        if recover_reads < 1:
            raise ValueError("recover_reads must be at least 1")
        super().__init__(bus, address, attempts)
        self.recover_reads = recover_reads
        self._sleep = sleep
        self.dlpf_cfg = dlpf_for_rate(rate_hz) if dlpf_cfg < 0 else dlpf_cfg
        self.read_rate_hz = float(rate_hz)  # reads a second the caller makes
        self.divider = sample_divider(rate_hz, self.dlpf_cfg)
        self.sample_rate_hz = (8000.0 if self.dlpf_cfg == 0 else 1000.0) / (1 + self.divider)
        self.gyro_fs_sel, self.accel_fs_sel = gyro_fs_sel, accel_fs_sel
        self.gyro_range_dps, self.accel_range_g = GYRO_RANGE_DPS[gyro_fs_sel], ACCEL_RANGE_G[accel_fs_sel]
        self.rotation = rotation
        m = chip_to_body(rotation)
        kg = math.radians(1.0) / GYRO_LSB_PER_DPS[gyro_fs_sel]  # rad/s per count
        ka = GRAVITY_M_S2 / ACCEL_LSB_PER_G[accel_fs_sel]  # m/s^2 per count
        # The scale folded into the rotation: a sample costs nine multiply-adds per sensor.
        self._mg = tuple(v * kg for row in m for v in row)
        self._ma = tuple(v * ka for row in m for v in row)

        self.healthy = True
        self.reads = 0  # samples delivered
        self.missed = 0  # samples reported missing (every attempt failed)
        self.stale = 0  # reads that found no new sample (DATA_RDY_INT clear): nothing delivered
        self.clipped = 0  # samples with an axis at the end of its range
        self._good_in_row = 0
        self._configure()

    # --- start-up ---
    def _configure(self) -> None:
        who = self._read_byte(WHO_AM_I)
        if who != WHO_AM_I_VALUE:
            raise Mpu6050Error(f"MPU-6050 at 0x{self.address:02x}: WHO_AM_I reads 0x{who:02x}, expected 0x68 "
                               f"(another chip at this address, or an MPU-6500/9250, which this driver does not know)")
        self._write_byte(PWR_MGMT_1, DEVICE_RESET)
        self._sleep(RESET_WAIT_S)
        for _ in range(RESET_POLLS):
            try:
                if not self._read_byte(PWR_MGMT_1) & DEVICE_RESET:
                    break
            except OSError:
                pass  # the chip may not answer while it resets
            self._sleep(RESET_WAIT_S / 10)
        else:
            raise Mpu6050Error(f"MPU-6050 at 0x{self.address:02x}: DEVICE_RESET did not clear")
        # Reset leaves it asleep: waking with the PLL clock is the first write that must stick.
        config = ((PWR_MGMT_1, CLKSEL_PLL_XGYRO), (SMPLRT_DIV, self.divider), (CONFIG, self.dlpf_cfg),
                  (GYRO_CONFIG, self.gyro_fs_sel << 3), (ACCEL_CONFIG, self.accel_fs_sel << 3),
                  (INT_ENABLE, DATA_RDY))
        for register, value in config:
            self._write_byte(register, value)
        self._sleep(WAKE_WAIT_S)
        for register, value in config:
            got = self._read_byte(register)
            if got != value:
                raise Mpu6050Error(f"MPU-6050 at 0x{self.address:02x}: register 0x{register:02x} reads 0x{got:02x} "
                                   f"after writing 0x{value:02x}")

    def _read_byte(self, register: int) -> int:
        return self._retry(self.bus.read_byte_data, self.address, register)

    def _write_byte(self, register: int, value: int) -> None:
        self._retry(self.bus.write_byte_data, self.address, register, value)

    # --- the hot path ---
    def read(self, timestamp_s: float) -> ImuSample | None:
        """One sample stamped ``timestamp_s`` (the caller's clock), in body FRD, SI; None if the bus failed or
        the chip has no new sample."""
        raw = None
        for _ in range(self.attempts):
            try:
                raw = self.bus.read_i2c_block_data(self.address, INT_STATUS, 15)
                break
            except OSError:
                self.errors += 1
        if raw is None:
            self.missed += 1
            self.healthy = False
            self._good_in_row = 0
            return None
        if not self.healthy:
            self._good_in_row += 1
            if self._good_in_row >= self.recover_reads:
                self.healthy = True
        status, ax, ay, az, t, gx, gy, gz = _BURST.unpack(bytes(raw))
        if not status & DATA_RDY:
            self.stale += 1
            return None
        self.reads += 1
        if max(ax, ay, az, gx, gy, gz) == 32767 or min(ax, ay, az, gx, gy, gz) == -32768:
            self.clipped += 1
        a, g = self._ma, self._mg
        return ImuSample(
            timestamp_s,
            g[0] * gx + g[1] * gy + g[2] * gz,
            g[3] * gx + g[4] * gy + g[5] * gz,
            g[6] * gx + g[7] * gy + g[8] * gz,
            a[0] * ax + a[1] * ay + a[2] * az,
            a[3] * ax + a[4] * ay + a[5] * az,
            a[6] * ax + a[7] * ay + a[8] * az,
            t / 340.0 + 36.53,
        )
