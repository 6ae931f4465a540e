"""Start-up gyro-bias calibration."""

from __future__ import annotations

import math
import random

import pytest

from autopilot.estimation.gyro_cal import GyroCalibration

BIAS = (0.021, -0.034, 0.008)


def still(rng, noise=0.005):
    return tuple(b + rng.gauss(0.0, noise) for b in BIAS)


def feed(cal, samples, t0=0.0, dt=0.004):
    """Feed samples; return the time of the first True (or None) and the next free time."""
    t = t0
    first = None
    for g in samples:
        t += dt
        if cal.update(t, *g) and first is None:
            first = t
    return first, t


def test_still_vehicle_gives_the_mean_as_bias_after_the_window():
    rng = random.Random(1)
    cal = GyroCalibration(duration_s=1.0, max_dev=0.05)
    first, _ = feed(cal, [still(rng) for _ in range(400)])
    assert first == pytest.approx(1.004, abs=0.005)  # not before the window is full
    assert cal.done and cal.restarts == 0
    # 251 samples of 0.005 noise: the mean is good to ~0.0003 (1 sigma).
    assert cal.bias == pytest.approx(BIAS, abs=0.0015)
    assert max(cal.std) == pytest.approx(0.005, rel=0.2)


def test_bias_stays_fixed_once_known():
    rng = random.Random(2)
    cal = GyroCalibration(duration_s=0.5, max_dev=0.05)
    feed(cal, [still(rng) for _ in range(200)])
    bias = cal.bias
    assert cal.update(10.0, 1.0, 1.0, 1.0) is True
    assert cal.bias == bias


def test_moving_vehicle_is_refused_and_restarted_until_still():
    rng = random.Random(3)
    cal = GyroCalibration(duration_s=1.0, max_dev=0.05)
    # Rocked by hand at 1 Hz, 0.1 rad/s: too gentle for the jump test, caught by the spread (std 0.07).
    moving = [(BIAS[0] + 0.1 * math.sin(2.0 * math.pi * i * 0.004), BIAS[1], BIAS[2]) for i in range(1000)]
    first, t = feed(cal, moving)
    assert first is None and not cal.done
    assert cal.restarts >= 3
    assert "moving" in cal.refusal
    assert cal.bias == (0.0, 0.0, 0.0)  # nothing to subtract yet
    restarts = cal.restarts
    first, _ = feed(cal, [still(rng) for _ in range(400)], t0=t)
    assert first is not None and first - t == pytest.approx(1.0, abs=0.3)
    assert cal.refusal == ""
    # Only the still samples count: the sway left no trace in the bias.
    assert cal.bias == pytest.approx(BIAS, abs=0.0015)
    assert cal.restarts <= restarts + 1


def test_a_bump_restarts_at_once():
    rng = random.Random(4)
    cal = GyroCalibration(duration_s=1.0, max_dev=0.05)
    _, t = feed(cal, [still(rng) for _ in range(100)])
    assert cal.update(t + 0.004, 0.5, 0.0, 0.0) is False
    assert cal.restarts == 1 and "moved" in cal.refusal
    # The window starts again from the next sample: a full second is needed again.
    first, _ = feed(cal, [still(rng) for _ in range(300)], t0=t + 0.004)
    assert first - (t + 0.004) == pytest.approx(1.004, abs=0.005)


def test_spread_is_judged_by_std_not_range():
    # At 1 kHz, noise of sigma 0.03 spans ~0.2 rad/s peak to peak: a range test would never pass.
    rng = random.Random(5)
    cal = GyroCalibration(duration_s=1.0, max_dev=0.05)
    first, _ = feed(cal, [still(rng, noise=0.03) for _ in range(1100)], dt=0.001)
    assert first is not None and cal.restarts == 0
    # ... but noise of 0.07 is more than the limit allows.
    cal = GyroCalibration(duration_s=1.0, max_dev=0.05)
    first, _ = feed(cal, [still(rng, noise=0.07) for _ in range(1100)], dt=0.001)
    assert first is None and cal.restarts >= 1


def test_bad_samples_are_refused_without_effect():
    rng = random.Random(6)
    cal = GyroCalibration(duration_s=0.5, max_dev=0.05)
    samples = [still(rng) for _ in range(200)]
    samples[50] = (math.nan, 0.0, 0.0)
    samples[60] = (0.0, math.inf, 0.0)
    first, _ = feed(cal, samples)
    assert first is not None
    assert cal.refused == 2 and cal.restarts == 0
    assert cal.bias == pytest.approx(BIAS, abs=0.002)


def test_time_going_backwards_restarts_the_window():
    rng = random.Random(7)
    cal = GyroCalibration(duration_s=1.0, max_dev=0.05)
    feed(cal, [still(rng) for _ in range(200)], t0=100.0)
    first, _ = feed(cal, [still(rng) for _ in range(200)], t0=0.0)
    assert first is None  # 0.8 s since the clock restarted: not yet
    first, _ = feed(cal, [still(rng) for _ in range(100)], t0=0.8)
    assert first is not None


def test_reset_forgets_the_result():
    rng = random.Random(8)
    cal = GyroCalibration(duration_s=0.2, max_dev=0.05)
    feed(cal, [still(rng) for _ in range(100)])
    assert cal.done
    cal.reset()
    assert not cal.done and cal.bias == (0.0, 0.0, 0.0)
    assert cal.update(1.0, *BIAS) is False
