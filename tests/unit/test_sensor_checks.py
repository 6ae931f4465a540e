"""Sensor consistency checks (estimation/sensor_checks.py) on made-up streams: what a real sensor cannot do."""

from __future__ import annotations

import math
import random

from autopilot.estimation import sensor_checks as sc
from autopilot.estimation.sensor_checks import SensorChecks

G = 9.80665


def test_a_reading_repeated_five_times_in_the_air_is_stuck_and_noise_is_not():
    c = SensorChecks()
    rng = random.Random(1)
    for i in range(100):  # 1 s of a noisy 100 Hz fix
        c.fix(i * 0.01, (rng.gauss(0, 0.02), 0.0, -2.5, 0.0, 0.0, 0.0), in_air=True)
    assert c.failed == {}
    t0 = 1.0
    for i in range(60):
        c.fix(t0 + i * 0.01, (0.1, 0.0, -2.5, 0.0, 0.0, 0.0), in_air=True)
        if i + 1 < sc.STUCK_MIN_SAMPLES:
            assert "fix" not in c.failed
    assert c.failed == {"fix": "stuck"}
    assert c.take_new() == [("fix", "stuck")] and c.take_new() == []
    c.reset()
    assert c.failed == {}


def test_on_the_ground_a_repeated_reading_is_no_failure():
    c = SensorChecks()
    for i in range(200):
        c.baro(i * 0.02, 488.0, in_air=False)
    assert c.failed == {}


def test_accelerometer_garbage_is_caught_within_a_window_and_free_fall_is_not():
    c = SensorChecks()
    for i in range(500):  # 2 s at idle thrust, falling: 0 g is honest
        c.imu(i * 0.004, (0.0, 0.0, 0.0), (0.01 * (i % 3), 0.0, 0.0), in_air=True)
    for i in range(5):  # a hard touchdown's spike: a few samples at 5 g
        c.imu(2.0 + i * 0.004, (0.0, 0.0, 0.0), (0.0, 0.0, -5 * G + i), in_air=True)
    assert "accel" not in c.failed
    rng = random.Random(2)
    n = 0
    while "accel" not in c.failed:
        n += 1
        a = tuple(rng.uniform(-4 * G, 4 * G) for _ in range(3))
        c.imu(3.0 + n * 0.004, (rng.random(), 0.0, 0.0), a, in_air=True)
    assert n <= sc.WINDOW and c.failed["accel"].startswith("out of range")


def test_a_nan_accelerometer_is_out_of_range():
    c = SensorChecks()
    for i in range(sc.ACCEL_BAD_MIN):
        c.imu(i * 0.004, (0.0, 0.0, 0.0), (math.nan, 0.0, -G), in_air=False)
    assert "accel" in c.failed


def test_a_compass_off_the_grounds_strength_is_failed():
    c = SensorChecks()
    for i in range(100):
        c.mag(i * 0.01, (0.2, 0.0, 0.45), armed=False, in_air=False)
    assert abs(c.mag_reference - math.hypot(0.2, 0.45)) < 1e-9
    for i in range(50):  # armed, the field as on the ground, rotated: fine
        c.mag(1.0 + i * 0.01, (0.0, 0.2 + 1e-4 * i, 0.45), armed=True, in_air=True)
    assert c.failed == {}
    for i in range(sc.MAG_BAD_MIN):
        c.mag(2.0 + i * 0.01, (1.0, 1.0, 1.0 + 1e-3 * i), armed=True, in_air=True)
    assert c.failed["mag"].startswith("field")


def _feed(monitor: sc.ImuRateMonitor, times) -> list[bool]:
    return [monitor.sample(t) for t in times]


def test_the_imu_rate_is_judged_over_a_whole_window_at_each_new_sample():
    m = sc.ImuRateMonitor(250.0)
    assert m.min_hz == 50.0
    healthy = [i / 250.0 for i in range(250)]  # 1 s at 250 Hz
    assert not any(_feed(m, healthy)) and m.rate_hz == 250.0
    # One sample in ten from t = 1 s: low once fewer than 10 of the last 0.2 s's samples remain, about 0.18 s on.
    slow = [1.0 + 0.04 * i for i in range(25)]
    lows = _feed(m, slow)
    first = lows.index(True)
    assert 0.16 <= slow[first] - 1.0 <= 0.2, slow[first]
    assert all(lows[first:]) and m.rate_hz == 25.0
    # At a fifth (50 Hz: 10 samples a window) it is not low: that rate flies (the threshold's measurement).
    m = sc.ImuRateMonitor(250.0)
    assert not any(_feed(m, [0.02 * i for i in range(100)])) and m.rate_hz == 50.0
    # 42 Hz is.
    m = sc.ImuRateMonitor(250.0)
    assert _feed(m, [0.024 * i for i in range(100)])[-1]


def test_no_judgement_before_a_whole_window_and_a_new_start_after_a_reset():
    m = sc.ImuRateMonitor(250.0)
    assert not any(_feed(m, [0.0, 0.1, 0.19])) and math.isnan(m.rate_hz)  # 0.19 s watched: not yet
    assert m.sample(0.2) and m.rate_hz == 15.0  # (0.0, 0.2]: 0.1, 0.19, 0.2
    m.reset()
    assert not m.low and math.isnan(m.rate_hz)
    assert not m.sample(5.0)
    m.configure(100.0)
    assert m.min_hz == 20.0


def test_an_intermittent_imu_losing_half_its_samples_is_not_slow():
    """MAV_CMD_INJECT_FAILURE's INTERMITTENT (each sample lost with probability 0.5) averages 125 Hz: half the
    nominal rate, which a half-rate threshold would flag in half of its windows; 100 s of it are never under a fifth."""
    rng = random.Random(4)
    m = sc.ImuRateMonitor(250.0)
    times = [i / 250.0 for i in range(25_000) if rng.random() >= 0.5]
    lows = _feed(m, times)
    assert not any(lows)
    rates = []
    m = sc.ImuRateMonitor(250.0)
    for t in times:
        m.sample(t)
        rates.append(m.rate_hz)
    below_half = sum(r < 125.0 for r in rates if r == r) / len(rates)
    assert 0.3 < below_half < 0.6, below_half
