"""The tilt monitor (estimation/gyro_bias.TiltMonitor): the attitude flown on against the motion the position fixes
show, on synthetic flights whose acceleration never stops (the case the raw-accelerometer observer cannot judge)."""

from __future__ import annotations

import math

import pytest

from autopilot.core.frames import ned_to_body, qmul, quaternion_from_euler
from autopilot.estimation import gyro_bias as gb
from autopilot.estimation.gyro_bias import TiltMonitor

G = 9.80665
DT = 0.004


def rotvec_q(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    a = math.sqrt(rx * rx + ry * ry + rz * rz)
    if a == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), rx * s, ry * s, rz * s)


TILTED_YAWED = quaternion_from_euler(0.05, -0.1, 0.6)


def accel(t: float, amp: float) -> tuple[float, float, float]:
    """A flight that keeps accelerating, in every horizontal direction in turn (m/s^2, NED)."""
    return (amp * math.sin(1.1 * t), amp * math.cos(0.8 * t), 0.3 * math.sin(1.7 * t))


class Flight:
    """Truth attitude ``q_true``; the estimate is the truth turned by ``err`` (a rotation vector in NED, rad), which
    a gyro bias (body, rad/s, read too much) makes grow and the monitor's rotations correct."""

    def __init__(self, mon: TiltMonitor, amp: float = 4.0, q_true=TILTED_YAWED,
                 err=(0.0, 0.0, 0.0)) -> None:
        self.mon, self.amp, self.q_true, self.err = mon, amp, q_true, list(err)
        self.t, self.v = 0.0, (0.0, 0.0, 0.0)
        self.bias = (0.0, 0.0, 0.0)
        self.rotations: list[tuple[float, float]] = []
        self.max_err_deg = 0.0

    def q_est(self):
        return qmul(rotvec_q(*self.err), self.q_true)

    def run(self, seconds: float, velocity: bool = True) -> None:
        for _ in range(round(seconds / DT)):
            a = accel(self.t, self.amp)
            f = ned_to_body(self.q_true, a[0], a[1], a[2] - G)
            out = self.mon.update(self.q_est(), *f, DT, self.v if velocity else None)
            if out is not None:
                self.rotations.append(out)
                self.err[0] += out[0]
                self.err[1] += out[1]
            # The residual bias turns the estimate away (in NED: R db; R is the truth's, the error being small).
            db = tuple(b - m for b, m in zip(self.bias, self.mon.bias if self.mon.engaged else (0.0, 0.0, 0.0),
                                             strict=True))
            w, x, y, z = self.q_true
            conj = (w, -x, -y, -z)
            rd = ned_to_body(conj, *db)  # R db: the body vector in NED
            self.err[0] += rd[0] * DT
            self.err[1] += rd[1] * DT
            self.v = tuple(v + ai * DT for v, ai in zip(self.v, a, strict=True))
            self.t += DT
            self.max_err_deg = max(self.max_err_deg, math.degrees(math.hypot(self.err[0], self.err[1])))


def test_a_right_attitude_is_never_judged_off_however_it_accelerates():
    mon = TiltMonitor()
    flight = Flight(mon, amp=6.0)
    flight.run(30.0)
    assert not mon.engaged and not flight.rotations
    assert mon.max_error_deg < 0.5  # exact data: only the rotation's change within a sub-window is left
    assert abs(mon.heading_error_rad) < 0.01


def test_a_tilt_error_in_a_sustained_acceleration_is_seen_and_turned_out():
    mon = TiltMonitor()
    flight = Flight(mon, err=(0.12, -0.08, 0.0))  # 8.3 deg, while accelerating at 4 m/s^2 the whole time
    flight.run(4.0)
    assert mon.engaged
    # Part of a tilt about the acceleration's direction is first taken for a heading error (the two look alike
    # along one direction; measured: the first turn leaves 4.7 deg of the 8.3), the rest is turned out after.
    assert mon.detected_deg > gb.FAULT_DEG
    assert math.degrees(math.hypot(*flight.err[:2])) < 6.0
    flight.run(6.0)
    assert math.degrees(math.hypot(*flight.err[:2])) < 4.0  # 2.9 deg measured
    assert max(abs(b) for b in mon.bias) < 0.03  # a constant error is no bias (0.016 measured)
    assert not mon.failed


def test_a_heading_error_alone_is_not_taken_for_a_tilt_error():
    mon = TiltMonitor()
    flight = Flight(mon, err=(0.0, 0.0, 0.6))  # the estimate's heading 34 deg off (an uncalibrated compass)
    flight.run(30.0)
    assert not mon.engaged
    assert mon.heading_error_rad == pytest.approx(-0.6, abs=0.05)  # truth minus estimate
    assert mon.max_error_deg < gb.FAULT_DEG


def test_a_gyro_bias_step_is_learned_in_seconds_and_the_attitude_kept():
    mon = TiltMonitor(bias_max=0.2)
    flight = Flight(mon, amp=3.0, q_true=quaternion_from_euler(0.0, 0.0, 0.5))
    flight.run(5.0)
    assert not mon.engaged
    flight.bias = (0.1, 0.1, 0.0)  # MAV_CMD_INJECT_FAILURE's gyro WRONG, on x and y
    flight.run(3.0)
    assert mon.engaged  # within 3 s of the step
    flight.run(15.0)
    assert mon.bias[0] == pytest.approx(0.1, abs=0.015)
    assert mon.bias[1] == pytest.approx(0.1, abs=0.015)
    assert flight.max_err_deg < 16.0  # 15.8 measured: judged at 8 deg over 1 s windows, held 0.5 s, then fitted
    assert math.hypot(*flight.err[:2]) < math.radians(2.5)  # 1.7 deg measured
    assert not mon.failed


def test_a_bias_beyond_att_bias_max_cannot_be_corrected():
    mon = TiltMonitor(bias_max=0.2)
    flight = Flight(mon, amp=3.0, q_true=quaternion_from_euler(0.0, 0.0, 0.0))
    flight.run(3.0)
    flight.bias = (0.3, 0.0, 0.0)
    flight.run(6.0)
    assert "ATT_BIAS_MAX" in mon.failed
    assert max(abs(b) for b in mon.bias) <= 0.2


def test_nothing_is_judged_without_a_velocity():
    mon = TiltMonitor()
    flight = Flight(mon, err=(0.3, 0.0, 0.0))  # 17 deg off
    flight.run(10.0, velocity=False)
    assert not mon.engaged and not flight.rotations and mon.error_deg == 0.0


def test_idle_says_when_an_update_without_velocity_would_change_nothing():
    """``idle``: no window open, so an update that is not judged (no velocity) is a no-op, which the vehicle skips
    every tick of a GPS flight; a window opened by a judged update makes it not idle, and the next unjudged update
    closes it (the window starts over)."""
    mon = TiltMonitor()
    assert mon.idle
    f = ned_to_body(TILTED_YAWED, 0.0, 0.0, -G)
    assert mon.update(TILTED_YAWED, *f, DT, None) is None and mon.idle
    mon.update(TILTED_YAWED, *f, DT, (0.0, 0.0, 0.0))
    assert not mon.idle
    mon.update(TILTED_YAWED, *f, DT, None)
    assert mon.idle
    mon.update(TILTED_YAWED, *f, DT, (0.0, 0.0, 0.0))
    mon.reset()
    assert mon.idle
