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
