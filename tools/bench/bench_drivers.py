"""What the hardware drivers cost per sample, and the loop rate that leaves on a Raspberry Pi 3:
``python -m tools.bench.bench_drivers [--repeats N] [--pi-ratio R]``.

Measured here (median over repeats of a pass of N calls, and the best pass):
- the drivers' own Python work: ``Mpu6050.read`` and ``PcaMotors.write`` on a bus that hands back fixed
  bytes at once (what the Pi spends besides the transfer), and the same through the register models;
- smbus2's share up to the kernel: ``read_i2c_block_data`` on a file descriptor of /dev/null, where the
  I2C ioctl fails at once (ENOTTY): message building, one system call, the exception;
- one flight-stack tick on the chip models: ``Vehicle.step`` with ``HardwareSensors`` and ``PcaMotors``,
  armed in STABILIZED with throttle up, so the whole cascade and the mixer run.

Computed, not measured: the bits on the wire. A 15-byte burst read (INT_STATUS, then the 14 data bytes) is
address + register, repeated start, address + 15 bytes: 18 bytes of 9 bits (8 + ACK) plus START, Sr and STOP,
~165 bit times; the four-motor PCA9685 write is 18 bytes, ~164 bit times. At 400 kHz
(``dtparam=i2c_arm_baudrate=400000``) that is 0.41 and 0.41 ms, at the Pi's default 100 kHz four times as
much. The kernel driver's own time per transfer (interrupts, a context switch) comes on top and is not in the
estimate.

The Pi 3 estimate scales this machine's CPU figures by ``--pi-ratio`` (default 10) and adds the bus time.
The ratio is an assumption, from a cited figure: J. Whitham's C benchmarks (jwhitham.org, "Relative speed
of Raspberry Pi, Pi 2, and desktop PC", 2015) put a Pi 2 10-11x behind a 3.3 GHz Core i3-3220 on one core,
and a Pi 3 is 40-60 % faster than a Pi 2 (Raspberry Pi Foundation; sysbench in Lifehacker's comparison),
so ~7x behind that 2012 core; a current server core is faster again, hence 10 (CPython's interpreter loop
is branchy integer code, as those benchmarks are). Measure on the Pi itself with ``autopilot run`` (it
prints the tick time) before trusting any of it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import struct
import sys
import time

from autopilot.core.messages import FlightMode, ManualControl, MotorOutputs
from autopilot.core.params import Params
from autopilot.drivers.chip_models import ChipBus, Mpu6050Model, Pca9685Model
from autopilot.drivers.hardware import HardwareSensors, PcaMotors
from autopilot.drivers.mpu6050 import Mpu6050
from autopilot.drivers.pca9685 import Pca9685
from autopilot.vehicle import Vehicle

N_CALLS = 2000
PI_RATIO = 10.0
MPU_BURST_BITS = 18 * 9 + 3  # addr+W, register, addr+R, INT_STATUS + 14 data bytes; START, Sr, STOP
PCA_WRITE_BITS = 18 * 9 + 2  # addr+W, register, 16 data bytes; START, STOP


def bus_ms(bits: int, hz: float) -> float:
    return bits / hz * 1e3


class FixedBus:
    """Answers every block read with the same bytes and takes every write: no I/O at all."""

    def __init__(self, burst: list[int]) -> None:
        self.burst = burst

    def read_i2c_block_data(self, addr, register, length, force=None):
        return self.burst

    def write_i2c_block_data(self, addr, register, data, force=None):
        pass


def _no_sleep(_s: float) -> None:
    pass


def _per_call_us(fn, n: int) -> float:
    t0 = time.perf_counter()
    fn(n)
    return (time.perf_counter() - t0) / n * 1e6


def _drivers(free: bool):
    mpu_chip, pca_chip = Mpu6050Model(seed=0), Pca9685Model()
    mpu_chip.gyro_noise_rad_s, mpu_chip.accel_noise_m_s2 = 0.002, 0.05
    bus = ChipBus(mpu_chip, pca_chip)
    mpu = Mpu6050(bus, sleep=_no_sleep)
    motors = PcaMotors(Pca9685(bus, sleep=_no_sleep), armed=lambda: True)
    if free:
        fixed = FixedBus(list(struct.pack(">B7h", 0x01, 12, -40, 2050, -1200, 3, -7, 11)))  # DATA_RDY set
        mpu.bus = fixed
        motors.pca.bus = fixed
    return mpu, motors


def _mpu_pass(free: bool):
    mpu, _motors = _drivers(free)

    def run(n, read=mpu.read):
        for i in range(n):
            read(i * 0.004)
    return run


def _pca_pass(free: bool):
    _mpu, motors = _drivers(free)
    commands = [MotorOutputs(0.0, 0.40 + 0.01 * (i % 7), 0.45, 0.5 - 0.01 * (i % 5), 0.42) for i in range(64)]

    def run(n, write=motors.write):
        for i in range(n):
            write(commands[i & 63])  # every update changes the counts: one 16-byte write each
    return run


def _smbus2_pass():
    from smbus2 import SMBus

    bus = SMBus()
    bus.fd = os.open(os.devnull, os.O_RDWR)
    bus.address, bus._force_last = 0x68, False  # skip the I2C_SLAVE ioctl: measure one transfer's path

    def run(n, read=bus.read_i2c_block_data):
        for _ in range(n):
            try:  # noqa: SIM105 - contextlib.suppress would add a context manager to every timed call
                read(0x68, 0x3A, 15)
            except OSError:
                pass
    return run, bus


def _vehicle_pass():
    """One tick of the flight stack on the chip models, armed in STABILIZED with the throttle up."""
    p = Params()
    mpu_chip, pca_chip = Mpu6050Model(seed=1), Pca9685Model()
    mpu_chip.gyro_noise_rad_s, mpu_chip.accel_noise_m_s2 = 0.002, 0.05
    bus = ChipBus(mpu_chip, pca_chip)
    motors = PcaMotors(Pca9685(bus, sleep=_no_sleep))
    sensors = HardwareSensors(Mpu6050(bus, sleep=_no_sleep), p["LOOP_HZ"], p["IMU_RATE_HZ"])
    vehicle = Vehicle(p, sensors, motors)
    c = vehicle.commander
    motors.armed = sensors.in_flight = lambda: c.armed
    dt = 1.0 / p["LOOP_HZ"]
    t = [0.0]

    def tick(throttle):
        vehicle.set_manual(ManualControl(t[0], 0.0, 0.0, 0.0, throttle))
        vehicle.step(t[0])
        t[0] += dt

    for _ in range(round(1.5 / dt)):
        tick(0.0)
    if not (c.set_mode(FlightMode.STABILIZED).ok and c.arm().ok):
        raise RuntimeError(f"bench vehicle would not arm: {c.prearm_check().reason}")
    for _ in range(25):
        tick(0.5)

    def run(n):
        for _ in range(n):
            tick(0.5)  # the bus log grows: cleared outside the timing
        bus.log.clear()
    return run


def measure(repeats: int = 7, n: int = N_CALLS) -> dict[str, tuple[float, float]]:
    """name -> (median us per call over the passes, best pass)."""
    smbus_run, smbus_bus = _smbus2_pass()
    cands = {
        "mpu_free": _mpu_pass(True), "mpu_model": _mpu_pass(False),
        "pca_free": _pca_pass(True), "pca_model": _pca_pass(False),
        "smbus2": smbus_run, "vehicle": _vehicle_pass(),
    }
    times: dict[str, list[float]] = {k: [] for k in cands}
    try:
        for _ in range(repeats):  # interleaved: a slow spell of the machine hits every candidate alike
            for name, fn in cands.items():
                times[name].append(_per_call_us(fn, n if name != "vehicle" else max(100, n // 4)))
    finally:
        os.close(smbus_bus.fd)
    return {k: (statistics.median(v), min(v)) for k, v in times.items()}


def rows(repeats: int = 7, n: int = N_CALLS, pi_ratio: float = PI_RATIO, loop_hz: float = 250.0) -> list[tuple]:
    """Rows for the benchmark table: (measurement, median, best, unit, note[, digits])."""
    m = measure(repeats, n)
    out = [
        ("Mpu6050.read, bus answers at once (driver work per sample)", *m["mpu_free"], "us/call",
         "status byte, unpack 7 int16, scale and rotate into FRD, ImuSample"),
        ("Mpu6050.read through the register model", *m["mpu_model"], "us/call", "model included"),
        ("PcaMotors.write, 4 motors changing, bus answers at once", *m["pca_free"], "us/call",
         "PX4 order, clamp, counts, one 16-byte block"),
        ("PcaMotors.write through the register model", *m["pca_model"], "us/call", "model included"),
        ("smbus2 read_i2c_block_data(15) up to the kernel", *m["smbus2"], "us/call",
         "ioctl on /dev/null fails at once: Python + one syscall"),
        ("Vehicle.step + drivers on the chip models (STABILIZED, armed)", *m["vehicle"], "us/tick",
         "the whole tick except the wire, models included"),
    ]
    wire_400 = bus_ms(MPU_BURST_BITS, 400e3) + bus_ms(PCA_WRITE_BITS, 400e3)
    wire_100 = bus_ms(MPU_BURST_BITS, 100e3) + bus_ms(PCA_WRITE_BITS, 100e3)
    out += [
        ("I2C wire time per tick at 400 kHz: 15-byte burst + 16-byte write", wire_400, wire_400, "ms",
         f"{MPU_BURST_BITS} + {PCA_WRITE_BITS} bit times, computed", 3),
        ("... at 100 kHz, the Pi's default I2C clock", wire_100, wire_100, "ms", "computed", 3),
    ]
    # The tick on a Pi 3: the CPU part scaled, the model's own cost swapped for the drivers' bus-free cost
    # plus two smbus2 calls, and the wire time added.
    model_cost = (m["mpu_model"][0] - m["mpu_free"][0]) + (m["pca_model"][0] - m["pca_free"][0])
    cpu_us = m["vehicle"][0] - model_cost + 2 * m["smbus2"][0]
    for khz, wire_ms in ((400, wire_400), (100, wire_100)):
        tick_ms = pi_ratio * cpu_us * 1e-3 + wire_ms
        out.append((f"Pi 3 estimate at {khz} kHz: tick = {pi_ratio:g} x {cpu_us:.0f} us CPU + wire",
                    tick_ms, tick_ms, "ms", f"max loop rate {1e3 / tick_ms:.0f} Hz; at {loop_hz:g} Hz the load "
                    f"is {100 * tick_ms * loop_hz / 1e3:.0f} %", 3))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.bench_drivers", description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calls", type=int, default=N_CALLS, help="calls per pass")
    parser.add_argument("--pi-ratio", type=float, default=PI_RATIO, help="how many times slower a Pi 3 core is")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.calls < 1 or not args.pi_ratio > 0:
        parser.error("--repeats, --calls and --pi-ratio must be positive")
    table = rows(args.repeats, args.calls, args.pi_ratio)
    print("| # | measurement | median | best run | unit | note |\n|---|---|--:|--:|---|---|")
    for name, med, best, unit, note, *digits in table:
        d = digits[0] if digits else 2
        print(f"| 6 | {name} | {med:.{d}f} | {best:.{d}f} | {unit} | {note} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
