"""The MPU-6050 driver, byte for byte against the register model (autopilot.drivers.chip_models)."""

from __future__ import annotations

import errno
import math
import struct

import pytest

from autopilot.drivers.chip_models import ChipBus, Mpu6050Model, Transfer
from autopilot.drivers.mpu6050 import Mpu6050, Mpu6050Error, board_rotation, chip_to_body, dlpf_for_rate, sample_divider

G = 9.80665
DEG = math.pi / 180.0
ADDR = 0x68


def no_sleep(_s: float) -> None:
    pass


def rig(**driver_kwargs) -> tuple[Mpu6050Model, ChipBus, Mpu6050]:
    chip = Mpu6050Model(ADDR)
    bus = ChipBus(chip)
    return chip, bus, Mpu6050(bus, ADDR, sleep=no_sleep, **driver_kwargs)


# --- start-up -----------------------------------------------------------------------------------------------


def test_init_sequence_byte_for_byte():
    chip, bus, mpu = rig(rate_hz=250, gyro_fs_sel=3, accel_fs_sel=3)
    assert bus.log[0] == Transfer("read", ADDR, 0x75, (0x68,))  # WHO_AM_I before anything is written
    writes = [(t.register, t.data) for t in bus.transfers(ADDR, "write")]
    assert writes == [
        (0x6B, (0x80,)),  # DEVICE_RESET
        (0x6B, (0x01,)),  # awake, clock: PLL with the X gyro
        (0x19, (1,)),  # SMPLRT_DIV: 1 kHz / (1 + 1) = 500 Hz, two samples a read at 250 Hz
        (0x1A, (3,)),  # DLPF_CFG 3: 42 Hz gyro bandwidth
        (0x1B, (3 << 3,)),  # FS_SEL 3: +-2000 deg/s
        (0x1C, (3 << 3,)),  # AFS_SEL 3: +-16 g
        (0x38, (0x01,)),  # INT_ENABLE: DATA_RDY_EN, so INT_STATUS says when a sample is new
    ]
    # It waited for the reset to finish: the reset bit was seen set, then clear, before the next write.
    polls = [t.data[0] for t in bus.log[2:] if t.op == "read" and t.register == 0x6B]
    assert polls[0] & 0x80 and not polls[-1] & 0x80
    first_config = next(i for i, t in enumerate(bus.log) if t.op == "write" and t.data == (0x01,))
    assert all(t.op == "read" for t in bus.log[2:first_config])


def test_registers_after_init():
    chip, _bus, mpu = rig(rate_hz=500, gyro_fs_sel=1, accel_fs_sel=2)
    assert not chip.sleeping
    assert chip.regs[0x6B] == 0x01 and chip.clock_source == 1
    assert chip.gyro_fs_sel == 1 and chip.accel_fs_sel == 2
    assert chip.regs[0x1B] == 0x08 and chip.regs[0x1C] == 0x10
    assert chip.sample_rate_hz == mpu.sample_rate_hz == 1000.0  # two samples a read, the most the DLPF allows
    assert mpu.read_rate_hz == 500.0
    assert (mpu.gyro_range_dps, mpu.accel_range_g) == (500, 8)


@pytest.mark.parametrize(
    ("rate_hz", "dlpf", "div", "sample_hz"),
    [
        (100, 4, 4, 200.0),  # the paper's rate: 20 Hz DLPF, sampled at twice the read rate
        (250, 3, 1, 500.0),  # the default: 42 Hz, the SIL sensor model's
        (500, 2, 0, 1000.0),
        (1000, 1, 0, 1000.0),  # 1 kHz is the most with the DLPF on: one sample a read
        (300, 3, 0, 1000.0),  # twice 300 does not divide 1 kHz: the next faster rate, never slower
        (50, 5, 9, 100.0),
    ],
)
def test_dlpf_and_sample_divider_from_the_imu_rate(rate_hz, dlpf, div, sample_hz):
    chip, _bus, mpu = rig(rate_hz=rate_hz)
    assert (chip.regs[0x1A], chip.regs[0x19]) == (dlpf, div)
    assert mpu.sample_rate_hz == pytest.approx(sample_hz)
    assert chip.sample_rate_hz == pytest.approx(sample_hz)
    assert chip.sample_rate_hz >= min(2 * rate_hz, 1000.0)


def test_dlpf_off_means_an_8_khz_gyro_output_rate():
    chip, _bus, mpu = rig(rate_hz=1000, dlpf_cfg=0)
    assert (chip.regs[0x1A], chip.regs[0x19]) == (0, 3)  # 8 kHz / (1 + 3)
    assert chip.sample_rate_hz == mpu.sample_rate_hz == 2000.0


def test_forced_dlpf_is_kept():
    chip, _bus, _mpu = rig(rate_hz=250, dlpf_cfg=6)
    assert chip.regs[0x1A] == 6 and chip.regs[0x19] == 1


def test_rate_and_dlpf_helpers():
    assert [dlpf_for_rate(r) for r in (20, 100, 250, 500, 1000, 2000)] == [6, 4, 3, 2, 1, 0]
    with pytest.raises(ValueError, match="outside"):
        sample_divider(2000, 3)  # 1 kHz is the most with the DLPF on


def test_who_am_i_mismatch_is_a_clear_error_and_touches_nothing():
    chip = Mpu6050Model(ADDR, who_am_i=0x70)  # an MPU-6500
    bus = ChipBus(chip)
    with pytest.raises(Mpu6050Error, match=r"WHO_AM_I reads 0x70, expected 0x68"):
        Mpu6050(bus, ADDR, sleep=no_sleep)
    assert bus.transfers(op="write") == []


def test_no_chip_at_the_address_is_the_kernels_remote_io_error():
    bus = ChipBus(Mpu6050Model(0x69))
    with pytest.raises(OSError) as e:
        Mpu6050(bus, ADDR, sleep=no_sleep)
    assert e.value.errno == errno.EREMOTEIO


def test_slow_reset_is_waited_for():
    chip = Mpu6050Model(ADDR, reset_transfers=6)
    Mpu6050(ChipBus(chip), ADDR, sleep=no_sleep)
    assert not chip.sleeping and chip.regs[0x1A] == 3


def test_reset_that_never_clears_is_an_error():
    chip = Mpu6050Model(ADDR, reset_transfers=1000)
    with pytest.raises(Mpu6050Error, match="DEVICE_RESET did not clear"):
        Mpu6050(ChipBus(chip), ADDR, sleep=no_sleep)


def test_init_retries_a_glitch():
    chip = Mpu6050Model(ADDR)
    bus = ChipBus(chip)
    bus.fail(ADDR, 2, errno.EIO)
    mpu = Mpu6050(bus, ADDR, sleep=no_sleep)
    assert mpu.errors == 2 and not chip.sleeping


# --- samples ------------------------------------------------------------------------------------------------


def test_one_15_byte_burst_per_sample_status_first():
    _chip, bus, mpu = rig()
    n = len(bus.log)
    mpu.read(1.0)
    assert bus.log[n:] == [Transfer("read", ADDR, 0x3A, bus.log[-1].data)]  # INT_STATUS, then the data
    assert len(bus.log[-1].data) == 15 and bus.log[-1].data[0] & 0x01  # DATA_RDY_INT: a new sample


def test_burst_parsing_byte_for_byte_with_negative_values():
    chip, bus, mpu = rig(gyro_fs_sel=3, accel_fs_sel=3)
    counts = (-2048, 1024, 32767, -340, -16, 164, -32768)
    chip.raw_counts = counts
    s = mpu.read(12.5)
    assert bus.log[-1].data == tuple(struct.pack(">B7h", 0x01, *counts))  # big-endian, high byte first
    assert s.timestamp_s == 12.5
    # Chip x forward, y left, z up -> FRD (x, -y, -z); AFS_SEL 3: 2048 LSB/g; FS_SEL 3: 16.4 LSB/(deg/s).
    assert s.accel_x == pytest.approx(-G)
    assert s.accel_y == pytest.approx(-0.5 * G)
    assert s.accel_z == pytest.approx(-32767 / 2048 * G)
    assert s.temperature_c == pytest.approx(-340 / 340 + 36.53)
    assert s.gyro_x == pytest.approx(-16 / 16.4 * DEG)
    assert s.gyro_y == pytest.approx(-10.0 * DEG)
    assert s.gyro_z == pytest.approx(32768 / 16.4 * DEG)
    assert mpu.clipped == 1  # accel z and gyro z sit at the ends of their ranges


@pytest.mark.parametrize("fs", [0, 1, 2, 3])
def test_scaling_at_every_full_scale(fs):
    chip, _bus, mpu = rig(gyro_fs_sel=fs, accel_fs_sel=fs)
    assert chip.regs[0x1B] == fs << 3 and chip.regs[0x1C] == fs << 3
    chip.rate_rad_s = (0.5, -0.25, 1.0)  # within +-250 deg/s
    chip.specific_force_m_s2 = (2.0, -3.0, 9.0)  # within +-2 g
    s = mpu.read(0.0)
    gyro_lsb = (131.0, 65.5, 32.8, 16.4)[fs] / DEG  # counts per rad/s
    accel_lsb = (16384.0, 8192.0, 4096.0, 2048.0)[fs] / G
    for got, want in zip((s.gyro_x, s.gyro_y, s.gyro_z), (0.5, 0.25, -1.0), strict=True):
        assert got == pytest.approx(want, abs=0.51 / gyro_lsb)
    for got, want in zip((s.accel_x, s.accel_y, s.accel_z), (2.0, 3.0, -9.0), strict=True):
        assert got == pytest.approx(want, abs=0.51 / accel_lsb)


def test_out_of_range_input_clips_at_the_full_scale():
    chip, _bus, mpu = rig(gyro_fs_sel=0)
    chip.rate_rad_s = (10.0, 0.0, 0.0)  # 573 deg/s on a +-250 deg/s range
    s = mpu.read(0.0)
    assert s.gyro_x == pytest.approx(32767 / 131.0 * DEG)
    assert mpu.clipped == 1


def test_level_and_still_reads_minus_g_on_z():
    chip, _bus, mpu = rig()
    s = mpu.read(0.0)
    assert (s.accel_x, s.accel_y) == (0.0, 0.0)
    assert s.accel_z == pytest.approx(-G, abs=G / 2048)
    assert (s.gyro_x, s.gyro_y, s.gyro_z) == (0.0, 0.0, 0.0)


def test_nose_up_reads_positive_accel_x():
    # Pitched up by 10 degrees the reaction to gravity leans back: +x in FRD, as the flight stack expects.
    chip, _bus, mpu = rig()
    theta = 10 * DEG
    chip.specific_force_m_s2 = (G * math.sin(theta), 0.0, G * math.cos(theta))
    s = mpu.read(0.0)
    assert s.accel_x == pytest.approx(G * math.sin(theta), abs=0.01)
    assert s.accel_z == pytest.approx(-G * math.cos(theta), abs=0.01)


def test_temperature():
    chip, _bus, mpu = rig()
    chip.temperature_c = 41.2
    assert mpu.read(0.0).temperature_c == pytest.approx(41.2, abs=0.5 / 340)


# --- mounting -----------------------------------------------------------------------------------------------


def test_board_rotations_are_proper_rotations():
    for rot in range(16):
        m = board_rotation(rot)
        for i in range(3):
            for j in range(3):
                dot = sum(m[k][i] * m[k][j] for k in range(3))
                assert dot == pytest.approx(1.0 if i == j else 0.0, abs=1e-12)
        det = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
               + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
        assert det == pytest.approx(1.0)
    with pytest.raises(ValueError):
        board_rotation(16)


def test_reference_mounting_is_flu_to_frd():
    assert chip_to_body(0) == ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))


def test_board_yawed_90_degrees_right():
    # SENS_BOARD_ROT 2: the board's x arrow points to the vehicle's right.
    chip, _bus, mpu = rig(rotation=2)
    chip.specific_force_m_s2 = (3.0, 0.0, G)  # along the chip's x
    s = mpu.read(0.0)
    assert (s.accel_x, s.accel_y) == (pytest.approx(0.0, abs=1e-12), pytest.approx(3.0, abs=0.01))
    assert s.accel_z == pytest.approx(-G, abs=0.01)


def test_board_yawed_45_degrees():
    chip, _bus, mpu = rig(rotation=1)
    chip.specific_force_m_s2 = (4.0, 0.0, G)
    s = mpu.read(0.0)
    assert s.accel_x == pytest.approx(4.0 / math.sqrt(2), abs=0.01)
    assert s.accel_y == pytest.approx(4.0 / math.sqrt(2), abs=0.01)


def test_board_upside_down_reads_level_when_level():
    # SENS_BOARD_ROT 8 (roll 180): the chip's z points down, so level it reads -1 g on its own z.
    chip, _bus, mpu = rig(rotation=8)
    chip.specific_force_m_s2 = (0.0, 0.0, -G)
    chip.rate_rad_s = (0.1, 0.2, 0.3)
    s = mpu.read(0.0)
    assert s.accel_z == pytest.approx(-G, abs=0.01)
    # Flipped about x, the chip's axes are FRD already: x forward, y right, z down.
    assert (s.gyro_x, s.gyro_y, s.gyro_z) == (pytest.approx(0.1, abs=2e-3), pytest.approx(0.2, abs=2e-3),
                                              pytest.approx(0.3, abs=2e-3))


# --- new samples only ---------------------------------------------------------------------------------------


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def timed_rig(rate_hz: float = 250.0) -> tuple[Mpu6050Model, Clock, Mpu6050]:
    clock = Clock()
    chip = Mpu6050Model(ADDR, clock=clock)
    return chip, clock, Mpu6050(ChipBus(chip), ADDR, rate_hz, sleep=no_sleep)


def test_a_read_before_the_next_sample_delivers_nothing_and_stays_healthy():
    chip, clock, mpu = timed_rig()  # the chip samples at 500 Hz
    clock.t = 1.0
    assert mpu.read(1.0) is not None
    clock.t = 1.001  # half a sample period later: the registers hold the sample already delivered
    assert mpu.read(1.001) is None
    assert (mpu.stale, mpu.reads, mpu.missed, mpu.healthy) == (1, 1, 0, True)
    clock.t = 1.0021
    assert mpu.read(1.0021) is not None and mpu.reads == 2


def test_reads_at_the_loop_rate_with_jitter_always_find_a_new_sample():
    # The loop reads every 4 ms, each read up to 1 ms late; the chip samples every 2 ms, its oscillator 1 % slow.
    chip, clock, mpu = timed_rig()
    chip.rate_scale = 0.99
    jitter = [0.0, 0.001, 0.0003, 0.0, 0.0008, 0.0001]
    for k in range(1000):
        clock.t = 10.0 + 0.004 * k + jitter[k % len(jitter)]
        assert mpu.read(clock.t) is not None, k
    assert mpu.stale == 0 and mpu.reads == 1000


def test_a_chip_sampling_slowly_delivers_only_its_new_samples():
    chip, clock, mpu = timed_rig()
    chip.rate_scale = 0.05  # 25 Hz instead of 500 (a wrong divider, a failing oscillator)
    got = 0
    for k in range(250):  # one second of reads at 250 Hz
        clock.t = 5.0 + 0.004 * k
        got += mpu.read(clock.t) is not None
    assert got == 25 and mpu.stale == 225 and mpu.healthy


# --- I2C errors ---------------------------------------------------------------------------------------------


def test_a_glitch_is_retried_within_the_sample():
    _chip, bus, mpu = rig(attempts=3)
    bus.fail(ADDR, 2, errno.EREMOTEIO)
    assert mpu.read(1.0) is not None
    assert (mpu.errors, mpu.missed, mpu.healthy) == (2, 0, True)


def test_error_burst_reports_missing_then_unhealthy_until_n_good_reads():
    _chip, bus, mpu = rig(attempts=3, recover_reads=5)
    bus.fail(ADDR, 3, errno.EIO)
    assert mpu.read(1.0) is None
    assert (mpu.errors, mpu.missed, mpu.healthy) == (3, 1, False)
    for i in range(4):
        assert mpu.read(1.1 + i) is not None  # good samples are still delivered...
        assert not mpu.healthy  # ...but health comes back only after 5 in a row
    bus.fail(ADDR, 3)
    assert mpu.read(2.0) is None  # another burst restarts the count
    for _ in range(4):
        mpu.read(3.0)
    assert not mpu.healthy
    mpu.read(4.0)
    assert mpu.healthy and mpu.missed == 2


# --- the model is strict enough to catch a wrong driver -------------------------------------------------------


def test_model_sleeps_after_reset_until_woken():
    chip = Mpu6050Model(ADDR)
    bus = ChipBus(chip)
    chip.rate_rad_s = (1.0, 0.0, 0.0)
    bus.write_byte_data(ADDR, 0x6B, 0x80)
    while bus.read_byte_data(ADDR, 0x6B) & 0x80:
        pass
    assert bus.read_byte_data(ADDR, 0x6B) == 0x40  # the reset bit cleared itself; SLEEP is set
    assert bus.read_i2c_block_data(ADDR, 0x3B, 14) == [0] * 14  # a driver that forgets to wake reads zeros
    bus.write_byte_data(ADDR, 0x6B, 0x01)
    assert bus.read_i2c_block_data(ADDR, 0x3B, 14) != [0] * 14


def test_model_ignores_writes_while_resetting():
    chip = Mpu6050Model(ADDR, reset_transfers=3)
    bus = ChipBus(chip)
    bus.write_byte_data(ADDR, 0x6B, 0x80)
    bus.write_byte_data(ADDR, 0x1B, 0x18)  # too early: lost
    assert bus.read_byte_data(ADDR, 0x1B) == 0
