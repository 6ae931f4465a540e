"""PCA9685 16-channel PWM over I2C (smbus2): the ESC pulses.

Registers (NXP PCA9685 data sheet): MODE1 0x00 (RESTART bit 7, AI auto-increment bit 5, SLEEP bit 4,
ALLCALL bit 0), MODE2 0x01 (OUTDRV bit 2: totem pole), LEDn_ON_L/H, LEDn_OFF_L/H at 0x06 + 4n (12-bit
counts; bit 4 of an _H byte is full on / full off), ALL_LED_OFF_H 0xFD, PRE_SCALE 0xFE.

The PWM frequency is set by PRE_SCALE = round(25 MHz / (4096 f)) - 1 (the data sheet's formula), which
the chip takes only while asleep; the frequency actually produced is 25 MHz / (4096 (PRE_SCALE + 1)),
so 490 Hz asked is 508.6 Hz made, and pulse widths are counted in ticks of (PRE_SCALE + 1) / 25 MHz
(0.6 us at 400 Hz). The internal oscillator is only +-4 % accurate; ESC calibration absorbs that.

Start-up, in this order: every channel full off (whatever a previous run left spinning stops first),
sleep, PRE_SCALE (read back), MODE2 totem pole with outputs changing on the I2C STOP (so the channels
of one block write change together), wake with auto-increment and ALLCALL off (so a chip at the
all-call address 0x70 is not shadowed), 500 us for the oscillator, RESTART if the chip asks for it.

``set_pulses`` writes one block transfer per run of adjacent channels (four motors on channels 0..3: one
16-byte write), and skips a run whose counts are all unchanged; a run is retried ``attempts`` times.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

from autopilot.drivers.i2c import I2cDevice, SMBusLike

MODE1, MODE2, LED0_ON_L, ALL_LED_OFF_H, PRE_SCALE = 0x00, 0x01, 0x06, 0xFD, 0xFE
RESTART, AI, SLEEP, ALLCALL = 0x80, 0x20, 0x10, 0x01
OUTDRV = 0x04
FULL = 0x10
OSC_HZ = 25e6
OSC_WAIT_S = 0.0005
CHANNELS = 16
RUN_MAX = 8  # channels per block transfer: 8 x 4 bytes is smbus2's 32-byte limit


class Pca9685Error(RuntimeError):
    """The chip will not take its configuration, or a pulse cannot be made."""


def prescale_for(frequency_hz: float, osc_hz: float = OSC_HZ) -> int:
    if not 24.0 <= frequency_hz <= 1526.0:
        raise ValueError(f"PCA9685 PWM frequency {frequency_hz:g} Hz is outside 24..1526 Hz")
    return max(3, min(255, round(osc_hz / (4096.0 * frequency_hz)) - 1))


class Pca9685(I2cDevice):
    def __init__(self, bus: SMBusLike, address: int = 0x40, frequency_hz: float = 400.0, attempts: int = 3,
                 osc_hz: float = OSC_HZ, sleep: Callable[[float], None] = time.sleep) -> None:
        super().__init__(bus, address, attempts)
        self.prescale = prescale_for(frequency_hz, osc_hz)
        self.frequency_hz = osc_hz / (4096.0 * (self.prescale + 1))
        self.tick_us = 1e6 * (self.prescale + 1) / osc_hz
        self.period_us = 4096 * self.tick_us
        self._sleep = sleep
        self._written: dict[int, tuple[int, int, int, int]] = {}
        self._configure()

    def _configure(self) -> None:
        a, bus = self.address, self.bus
        self._retry(bus.read_byte_data, a, MODE1)  # is anyone there?
        self._retry(bus.write_byte_data, a, ALL_LED_OFF_H, FULL)
        self._retry(bus.write_byte_data, a, MODE1, SLEEP | AI)
        self._retry(bus.write_byte_data, a, PRE_SCALE, self.prescale)
        got = self._retry(bus.read_byte_data, a, PRE_SCALE)
        if got != self.prescale:
            raise Pca9685Error(f"PCA9685 at 0x{a:02x}: PRE_SCALE reads {got} after writing {self.prescale}")
        self._retry(bus.write_byte_data, a, MODE2, OUTDRV)
        self._retry(bus.write_byte_data, a, MODE1, AI)
        self._sleep(OSC_WAIT_S)
        mode1 = self._retry(bus.read_byte_data, a, MODE1)
        if mode1 & RESTART:
            self._retry(bus.write_byte_data, a, MODE1, AI | RESTART)
            mode1 = self._retry(bus.read_byte_data, a, MODE1)
        mode2 = self._retry(bus.read_byte_data, a, MODE2)
        if mode1 != AI or mode2 & 0x1F != OUTDRV:
            raise Pca9685Error(f"PCA9685 at 0x{a:02x}: MODE1/MODE2 read 0x{mode1:02x}/0x{mode2:02x}, "
                               f"expected 0x{AI:02x}/0x{OUTDRV:02x} (EXTCLK set? only a power cycle clears it)")
        self._written = {ch: (0, 0, 0, FULL) for ch in range(CHANNELS)}

    def counts(self, pulse_us: float) -> tuple[int, int, int, int]:
        """LEDn_ON_L, ON_H, OFF_L, OFF_H for a pulse of ``pulse_us`` from the start of each period;
        0 (or less) is no pulse at all (full off)."""
        if not pulse_us > 0.0:
            return (0, 0, 0, FULL)
        n = round(pulse_us / self.tick_us)
        if n >= 4096:
            raise Pca9685Error(f"a {pulse_us:g} us pulse does not fit the {self.frequency_hz:.1f} Hz PWM period "
                               f"({self.period_us:.0f} us): lower PWM_MAIN_RATE")
        return (0, 0, n & 0xFF, n >> 8) if n else (0, 0, 0, FULL)

    def set_pulses(self, pulses_us: Mapping[int, float], force: bool = False) -> None:
        """Set channel -> pulse width (us). A run of unchanged channels is not rewritten unless ``force``.
        Raises OSError when a run of channels failed every attempt (the others are set)."""
        todo = {}
        for ch, us in pulses_us.items():
            if not 0 <= ch < CHANNELS:
                raise ValueError(f"PCA9685 channel {ch} is not 0..15")
            todo[ch] = self.counts(us)
        failed = None
        for run in _runs(sorted(todo)):
            if not force and all(self._written.get(ch) == todo[ch] for ch in run):
                continue
            # The whole run even if only some changed: one transfer costs less than splitting it.
            data = [b for ch in run for b in todo[ch]]
            try:
                self._retry(self.bus.write_i2c_block_data, self.address, LED0_ON_L + 4 * run[0], data)
            except OSError as e:
                failed = e
                for ch in run:
                    self._written.pop(ch, None)  # unknown now: rewritten next time
                continue
            for ch in run:
                self._written[ch] = todo[ch]
        if failed is not None:
            raise failed

    def all_off(self) -> None:
        """Every channel full off at once (one byte): no pulses at all."""
        self._retry(self.bus.write_byte_data, self.address, ALL_LED_OFF_H, FULL)
        self._written = {ch: (0, 0, 0, FULL) for ch in range(CHANNELS)}


def _runs(channels: list[int]) -> list[list[int]]:
    """Sorted channels as runs of adjacent ones, at most RUN_MAX long."""
    runs: list[list[int]] = []
    for ch in channels:
        if runs and ch == runs[-1][-1] + 1 and len(runs[-1]) < RUN_MAX:
            runs[-1].append(ch)
        else:
            runs.append([ch])
    return runs
