"""What both chip drivers share: a device at an address on an smbus2-like bus, its transfers retried.

The kernel reports a failed I2C transfer as OSError (EIO, EREMOTEIO for a missing ACK); on a vibrating
frame one glitch in thousands is normal, so a transfer is tried a few times before the error is the
caller's, and every failed try is counted (the drivers' health reports read ``errors``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, TypeVar

T = TypeVar("T")


class SMBusLike(Protocol):
    """The part of smbus2's ``SMBus`` the drivers use (``autopilot.drivers.chip_models.ChipBus`` is another)."""

    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int: ...

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force: bool | None = None) -> None: ...

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int,
                            force: bool | None = None) -> list[int]: ...

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int],
                             force: bool | None = None) -> None: ...

    def close(self) -> None: ...


class I2cDevice:
    def __init__(self, bus: SMBusLike, address: int, attempts: int) -> None:
        if attempts < 1:
            raise ValueError(f"attempts must be at least 1, got {attempts}")
        self.bus = bus
        self.address = address
        self.attempts = attempts
        self.errors = 0  # failed transfers, retries included

    def _retry(self, fn: Callable[..., T], *args: int | Sequence[int]) -> T:
        for attempt in range(self.attempts):
            try:
                return fn(*args)
            except OSError:
                self.errors += 1
                if attempt == self.attempts - 1:
                    raise
        raise AssertionError("not reached: the last attempt returns or raises")  # (attempts >= 1)
