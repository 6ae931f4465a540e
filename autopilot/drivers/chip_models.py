"""Register-level models of the MPU-6050 and the PCA9685 behind the smbus2 interface the drivers use.

``ChipBus`` stands in for ``smbus2.SMBus(n)``: ``read_byte_data``, ``write_byte_data``,
``read_i2c_block_data``, ``write_i2c_block_data`` and ``close``, with smbus2's 32-byte block limit. Each
call is one I2C transfer: a register pointer, then bytes. An address with no chip behind it, a reserved
register and an injected fault raise ``OSError`` with ``EREMOTEIO`` (the Pi's i2c-bcm2835 reports a NACK
so) or ``EIO``, as the kernel does. Every transfer is logged for the tests.

The models keep what catches a wrong driver (InvenSense RM-MPU-6000A; NXP PCA9685 data sheet rev. 4):

MPU-6050: power-on and reset values (every register 0, PWR_MGMT_1 0x40: asleep, WHO_AM_I 0x68);
DEVICE_RESET reads back set, and writes are ignored, for the next few transfers, then it clears itself;
while SLEEP is set the data registers do not update; block reads auto-increment; the outputs are the
physical inputs (chip axes: x, y, z as printed on the package) scaled by the FS_SEL / AFS_SEL in force,
rounded and clipped to int16, big-endian, and temperature as (T - 36.53) * 340. Sampling: without a ``clock``
every read of the data registers finds a fresh sample; with one (the test's time, seconds) the data registers
refresh at SMPLRT_DIV's rate times ``rate_scale`` (below 1: a chip that samples too slowly), so a read between
two sample instants finds the old one again. Each refresh sets INT_STATUS.DATA_RDY_INT (0x3A bit 0) if
INT_ENABLE.DATA_RDY_EN (0x38 bit 0) is set, and reading INT_STATUS clears it (INT_PIN_CFG.INT_RD_CLEAR 0, the
reset value).

PCA9685: power-on values (MODE1 0x11: asleep, all-call; MODE2 0x04: totem pole; every LEDn full off;
PRE_SCALE 0x1E); PRE_SCALE writes are ignored unless SLEEP is set and values below 3 read 3; without
MODE1.AI every byte of a block goes to the same register, with it the pointer increments and rolls over
past 0x45 and past 0xFE to 0x00; 0x46..0xF9 are reserved and not acknowledged; ALL_LED_* write every
channel and read 0; sleeping with a channel active sets RESTART and halts the outputs until RESTART is
written 1 awake (or a PWM register is rewritten); EXTCLK sticks until power-off.

Only tests and benchmarks use this module: the flight stack never imports it.
"""

from __future__ import annotations

import errno
import math
import random
from collections.abc import Callable, Sequence
from typing import NamedTuple, Protocol

from autopilot.core.frames import GRAVITY_M_S2

BLOCK_MAX = 32  # smbus2 / SMBus block transfers carry at most 32 bytes


class Transfer(NamedTuple):
    op: str  # "read" or "write"
    address: int
    register: int
    data: tuple[int, ...]


def nack() -> OSError:
    return OSError(errno.EREMOTEIO, "Remote I/O error")


class Chip(Protocol):
    """A chip model on a ``ChipBus``: its address, and one transfer's bytes read or written at a register."""

    address: int

    def read(self, register: int, length: int) -> list[int]: ...

    def write(self, register: int, data: list[int]) -> None: ...


class ChipBus:
    """An I2C bus with chip models on it, speaking smbus2's ``SMBus`` methods."""

    def __init__(self, *chips: Chip) -> None:
        self.chips = {c.address: c for c in chips}
        self.log: list[Transfer] = []
        self.closed = False
        self._faults: dict[int, list[int]] = {}

    def fail(self, address: int, count: int = 1, err: int = errno.EREMOTEIO) -> None:
        """Make the next ``count`` transfers to ``address`` fail with OSError(err)."""
        self._faults.setdefault(address, []).extend([err] * count)

    def transfers(self, address: int | None = None, op: str | None = None) -> list[Transfer]:
        return [t for t in self.log if (address is None or t.address == address) and (op is None or t.op == op)]

    def _chip(self, address: int) -> Chip:
        if self.closed:
            raise OSError(errno.EBADF, "Bad file descriptor")
        faults = self._faults.get(address)
        if faults:
            err = faults.pop(0)
            raise OSError(err, "Input/output error" if err == errno.EIO else "Remote I/O error")
        chip = self.chips.get(address)
        if chip is None:
            raise nack()
        return chip

    # --- the smbus2 interface ---
    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int:
        return self.read_i2c_block_data(i2c_addr, register, 1)[0]

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force: bool | None = None) -> None:
        self.write_i2c_block_data(i2c_addr, register, [value])

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force: bool | None = None) -> list[int]:
        if not 1 <= length <= BLOCK_MAX:
            raise ValueError(f"Desired block length over {BLOCK_MAX} bytes")
        chip = self._chip(i2c_addr)
        data = chip.read(register & 0xFF, length)
        self.log.append(Transfer("read", i2c_addr, register, tuple(data)))
        return data

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int],
                             force: bool | None = None) -> None:
        data = [int(b) for b in data]
        if len(data) > BLOCK_MAX:
            raise ValueError(f"Data length cannot exceed {BLOCK_MAX} bytes")
        if any(not 0 <= b <= 0xFF for b in data):
            raise ValueError("bytes must be 0..255")
        chip = self._chip(i2c_addr)
        chip.write(register & 0xFF, data)
        self.log.append(Transfer("write", i2c_addr, register, tuple(data)))

    def close(self) -> None:
        self.closed = True

    def __enter__(self) -> ChipBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- MPU-6050 -------------------------------------------------------------------------------------------

GYRO_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)  # by FS_SEL
ACCEL_LSB_PER_G = (16384.0, 8192.0, 4096.0, 2048.0)  # by AFS_SEL
_MPU_READ_ONLY = set(range(0x3A, 0x61)) | {0x72, 0x73, 0x75}
INT_ENABLE, INT_STATUS, DATA_RDY = 0x38, 0x3A, 0x01


def _int16(value: float) -> int:
    n = round(value)
    return -32768 if n < -32768 else (32767 if n > 32767 else n)


class Mpu6050Model:
    """An MPU-6050 whose physical inputs (chip axes, SI) the test sets; see the module docstring."""

    def __init__(self, address: int = 0x68, who_am_i: int = 0x68, reset_transfers: int = 2, seed: int = 0,
                 clock: Callable[[], float] | None = None) -> None:
        self.address = address
        self.clock = clock  # None: a fresh sample at every read of the data registers
        self._rate_scale = 1.0
        self.who_am_i = who_am_i
        self.reset_transfers = reset_transfers
        # What the chip senses, in its own axes: at rest, flat, the reaction to gravity points up (+z).
        self.specific_force_m_s2 = (0.0, 0.0, GRAVITY_M_S2)
        self.rate_rad_s = (0.0, 0.0, 0.0)
        self.gyro_bias_rad_s = (0.0, 0.0, 0.0)
        self.gyro_noise_rad_s = 0.0  # white noise sigma per sample
        self.accel_noise_m_s2 = 0.0
        self.temperature_c = 25.0
        # When set: the seven output counts (accel x y z, temperature, gyro x y z) instead of the physics.
        self.raw_counts: tuple[int, ...] | None = None
        self._rng = random.Random(seed)
        self.regs = bytearray(0x80)
        self.power_on()

    def power_on(self) -> None:
        self.regs[:] = bytes(0x80)
        self.regs[0x6B] = 0x40
        self.regs[0x75] = self.who_am_i
        self._resetting = 0
        self.samples = 0  # how many times the data registers were refreshed
        self._first_sample_s: float | None = None  # with a clock: the first refresh after power-on
        self._last_index = 0  # ...and the grid index of the last

    @property
    def rate_scale(self) -> float:
        """With a clock: the chip's real sample rate over SMPLRT_DIV's (a slow chip: below 1)."""
        return self._rate_scale

    @rate_scale.setter
    def rate_scale(self, scale: float) -> None:
        if self._first_sample_s is not None:  # the new rate's grid starts at the last sample
            self._first_sample_s += self._last_index / (self.sample_rate_hz * self._rate_scale)
            self._last_index = 0
        self._rate_scale = scale

    # --- what the registers say ---
    @property
    def sleeping(self) -> bool:
        return bool(self.regs[0x6B] & 0x40)

    @property
    def clock_source(self) -> int:
        return self.regs[0x6B] & 0x07

    @property
    def dlpf_cfg(self) -> int:
        return self.regs[0x1A] & 0x07

    @property
    def gyro_fs_sel(self) -> int:
        return (self.regs[0x1B] >> 3) & 0x03

    @property
    def accel_fs_sel(self) -> int:
        return (self.regs[0x1C] >> 3) & 0x03

    @property
    def sample_rate_hz(self) -> float:
        """Gyroscope output rate / (1 + SMPLRT_DIV); the output rate is 8 kHz with the DLPF off (0 or 7)."""
        gyro_out = 8000.0 if self.dlpf_cfg in (0, 7) else 1000.0
        return gyro_out / (1 + self.regs[0x19])

    # --- the bus side ---
    def read(self, register: int, length: int) -> list[int]:
        self._transfer()
        if not self.sleeping and not self._resetting:
            if self.clock is not None:
                self._sample_on_time(self.clock())
            elif register + length > 0x3B and register <= 0x48:
                self._sample()
        out = []
        for i in range(length):
            r = (register + i) & 0x7F
            value = self.regs[r]
            if r == 0x6B and self._resetting:
                value |= 0x80
            out.append(value)
        if register <= INT_STATUS < register + length:
            self.regs[INT_STATUS] = 0  # read, so cleared
        return out

    def write(self, register: int, data: list[int]) -> None:
        resetting = self._resetting
        self._transfer()
        if resetting:
            return  # busy resetting: nothing sticks
        for i, value in enumerate(data):
            r = (register + i) & 0x7F
            if r in _MPU_READ_ONLY:
                continue
            if r == 0x6B and value & 0x80:
                self.power_on()
                self._resetting = self.reset_transfers
                return
            self.regs[r] = value

    def _transfer(self) -> None:
        if self._resetting:
            self._resetting -= 1

    def _sample_on_time(self, now_s: float) -> None:
        # The samples fall on the chip's own grid from its first one after waking, however late the reads.
        if self._first_sample_s is None:
            self._first_sample_s, self._last_index = now_s, 0
            self._sample()
            return
        index = math.floor((now_s - self._first_sample_s) * self.sample_rate_hz * self.rate_scale + 1e-9)
        if index > self._last_index:
            self._last_index = index
            self._sample()

    def _sample(self) -> None:
        self.samples += 1
        if self.regs[INT_ENABLE] & DATA_RDY:
            self.regs[INT_STATUS] |= DATA_RDY
        if self.raw_counts is not None:
            self._store(self.raw_counts)
            return
        ka = ACCEL_LSB_PER_G[self.accel_fs_sel] / GRAVITY_M_S2
        kg = GYRO_LSB_PER_DPS[self.gyro_fs_sel] * 180.0 / math.pi
        g = self._rng.gauss
        an, gn = self.accel_noise_m_s2, self.gyro_noise_rad_s
        counts = [_int16((f + (g(0.0, an) if an else 0.0)) * ka) for f in self.specific_force_m_s2]
        counts.append(_int16((self.temperature_c - 36.53) * 340.0))
        counts += [_int16((w + b + (g(0.0, gn) if gn else 0.0)) * kg)
                   for w, b in zip(self.rate_rad_s, self.gyro_bias_rad_s, strict=True)]
        self._store(counts)

    def _store(self, counts: Sequence[int]) -> None:
        for i, c in enumerate(counts):
            c &= 0xFFFF
            self.regs[0x3B + 2 * i] = c >> 8
            self.regs[0x3C + 2 * i] = c & 0xFF


# --- PCA9685 ---------------------------------------------------------------------------------------------

MODE1, MODE2, LED0, ALL_LED, PRE_SCALE = 0x00, 0x01, 0x06, 0xFA, 0xFE
RESTART, EXTCLK, AI, SLEEP = 0x80, 0x40, 0x20, 0x10
FULL = 0x10  # bit 4 of LEDn_ON_H / LEDn_OFF_H


class Pca9685Model:
    """A PCA9685 whose outputs the test reads as pulse widths; see the module docstring."""

    def __init__(self, address: int = 0x40, osc_hz: float = 25e6) -> None:
        self.address = address
        self.osc_hz = osc_hz
        self.regs = bytearray(0x100)
        self.power_on()

    def power_on(self) -> None:
        self.regs[:] = bytes(0x100)
        self.regs[MODE1] = SLEEP | 0x01  # asleep, responds to the all-call address
        self.regs[MODE2] = 0x04  # OUTDRV: totem pole
        for ch in range(16):
            self.regs[LED0 + 4 * ch + 3] = FULL
        self.regs[PRE_SCALE] = 0x1E
        self.halted = False

    # --- what the outputs do ---
    @property
    def sleeping(self) -> bool:
        return bool(self.regs[MODE1] & SLEEP)

    @property
    def prescale(self) -> int:
        return self.regs[PRE_SCALE]

    @property
    def frequency_hz(self) -> float:
        return self.osc_hz / (4096 * (self.prescale + 1))

    def counts(self, channel: int) -> tuple[int, int, bool, bool]:
        """(ON count, OFF count, full on, full off) of one channel."""
        on_l, on_h, off_l, off_h = self.regs[LED0 + 4 * channel: LED0 + 4 * channel + 4]
        return on_l | (on_h & 0x0F) << 8, off_l | (off_h & 0x0F) << 8, bool(on_h & FULL), bool(off_h & FULL)

    def active(self, channel: int) -> bool:
        return not self.counts(channel)[3]

    def pulse_us(self, channel: int) -> float:
        """The high time of each period on the pin, us; 0 when no pulses come out."""
        if self.sleeping or self.halted:
            return 0.0
        on, off, full_on, full_off = self.counts(channel)
        tick_us = 1e6 * (self.prescale + 1) / self.osc_hz
        if full_off:
            return 0.0
        if full_on:
            return 4096 * tick_us
        return ((off - on) % 4096) * tick_us

    # --- the bus side ---
    @staticmethod
    def _valid(register: int) -> bool:
        return register <= 0x45 or register >= ALL_LED

    def _next(self, register: int) -> int:
        if not self.regs[MODE1] & AI:
            return register
        if register == 0x45 or register == PRE_SCALE:
            return 0x00
        return register + 1

    def read(self, register: int, length: int) -> list[int]:
        out = []
        r = register
        for _ in range(length):
            if not self._valid(r):
                raise nack()
            out.append(0 if ALL_LED <= r < PRE_SCALE else self.regs[r])
            r = self._next(r)
        return out

    def write(self, register: int, data: list[int]) -> None:
        r = register
        touched_pwm = False
        for value in data:
            if not self._valid(r):
                raise nack()
            if r == MODE1:
                self._write_mode1(value)
            elif r == PRE_SCALE:
                if self.sleeping:
                    self.regs[r] = max(3, value)
            elif ALL_LED <= r < PRE_SCALE:
                for ch in range(16):
                    self._write_led(LED0 + 4 * ch + (r - ALL_LED), value)
                touched_pwm = True
            elif r >= LED0 and r <= 0x45:
                self._write_led(r, value)
                touched_pwm = True
            else:
                self.regs[r] = value
            r = self._next(r)
        if touched_pwm and not self.sleeping:
            self.halted = False  # OCH = 0: a PWM register written, then STOP, clears RESTART
            self.regs[MODE1] &= ~RESTART & 0xFF

    def _write_led(self, r: int, value: int) -> None:
        if (r - LED0) % 4 in (1, 3):
            value &= 0x1F  # bits 7:5 of the _H registers are reserved, read 0
        self.regs[r] = value

    def _write_mode1(self, value: int) -> None:
        old = self.regs[MODE1]
        restart = old & RESTART
        going_to_sleep = value & SLEEP and not old & SLEEP
        if going_to_sleep and any(self.active(ch) for ch in range(16)):
            restart = RESTART
            self.halted = True
        if value & RESTART and not value & SLEEP and old & RESTART:
            restart = 0
            self.halted = False
        self.regs[MODE1] = (value & ~RESTART & 0xFF) | restart | (old & EXTCLK)
