"""GnssHeading: the heading error the GNSS velocity sees, from synthetic flights with a known heading error."""

from __future__ import annotations

import math
import random

import pytest

from autopilot.estimation.gnss_heading import GnssHeading

IMU_DT = 0.004
FIX_DT = 0.1


def fly(h: GnssHeading, heading_error_deg: float, duration_s: float, accel, delay_s: float = 0.15, seed: int = 1,
        vel_sigma: float = 0.1, acc_sigma: float = 0.3, q=None) -> None:
    """accel(t) -> (an, ae) true NED acceleration; the IMU reports it turned by the heading error, the GNSS its
    velocity (noisy, stamped with the time it describes, arriving ``delay_s`` later)."""
    rng = random.Random(seed)
    e = math.radians(heading_error_deg)
    c, s = math.cos(e), math.sin(e)
    t, vn, ve = 0.0, 0.0, 0.0
    pending = []
    next_fix = 0.0
    while t < duration_s:
        t += IMU_DT
        an, ae = accel(t)
        vn += an * IMU_DT
        ve += ae * IMU_DT
        mn, me = an + rng.gauss(0, acc_sigma), ae + rng.gauss(0, acc_sigma)
        if q is None:
            h.imu(t, c * mn - s * me, s * mn + c * me, IMU_DT)
        else:
            # The same through the body frame: a level airframe whose estimated yaw is off by e reads the force
            # turned back by its true yaw; imu_body turns it with the estimate.
            yaw_true = 0.3
            yaw_est = yaw_true + e
            cb, sb = math.cos(yaw_true), math.sin(yaw_true)
            fx, fy = cb * mn + sb * me, -sb * mn + cb * me
            qe = (math.cos(yaw_est / 2), 0.0, 0.0, math.sin(yaw_est / 2))
            h.imu_body(t, fx, fy, -9.81, qe, IMU_DT)
        if t >= next_fix:
            pending.append((t + delay_s, t, vn + rng.gauss(0, vel_sigma), ve + rng.gauss(0, vel_sigma)))
            next_fix += FIX_DT
        while pending and pending[0][0] <= t:
            _, tv, fvn, fve = pending.pop(0)
            h.fix(tv, fvn, fve)


def turns(t: float) -> tuple[float, float]:
    """Accelerations of 2 m/s^2 changing direction every 2.5 s (a mission's corners and stops)."""
    k = int(t / 2.5)
    angle = 1.3 * k
    return 2.0 * math.cos(angle), 2.0 * math.sin(angle)


@pytest.mark.parametrize("error_deg", [-60.0, -15.0, 20.0, 90.0])
def test_the_heading_error_is_found_from_accelerations(error_deg):
    h = GnssHeading()
    fly(h, error_deg, 20.0, turns)
    e = h.error()
    assert e is not None and math.degrees(e) == pytest.approx(error_deg, abs=3.0)


def test_through_the_body_frame_and_the_attitude_quaternion():
    h = GnssHeading()
    fly(h, 25.0, 20.0, turns, q=True)
    assert math.degrees(h.error()) == pytest.approx(25.0, abs=3.0)


def test_a_right_heading_reads_about_zero():
    h = GnssHeading()
    fly(h, 0.0, 20.0, turns)
    assert abs(math.degrees(h.error())) < 3.0


def test_a_hover_says_nothing_whatever_the_heading():
    """Without accelerations the heading is not observable: noise alone never makes an answer."""
    for seed in range(5):
        h = GnssHeading()
        fly(h, 45.0, 60.0, lambda t: (0.0, 0.0), seed=seed)
        assert h.error() is None


def test_a_straight_leg_at_constant_speed_says_nothing():
    h = GnssHeading()
    # Accelerate for 2 s, then cruise for a minute: the early acceleration alone is too little (and is forgotten).
    fly(h, 45.0, 62.0, lambda t: (2.0, 0.0) if t < 2.0 else (0.0, 0.0))
    assert h.error() is None


def test_reset_forgets_what_was_summed():
    h = GnssHeading()
    fly(h, 30.0, 20.0, turns)
    assert h.error() is not None
    h.reset()
    assert h.error() is None
