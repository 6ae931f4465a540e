"""The three-rotor controller after a motor is lost (control/reduced_attitude.py) and the detector that engages it
(control/motor_failure.MotorOffDetector): the linear model, the allocation, and a rigid body flown on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.motor_failure import MotorOffDetector
from autopilot.control.reduced_attitude import (
    ACCEL_PER_TORQUE,
    INERTIA_RATIO,
    SIGNS,
    ReducedAttitudeController,
    thrust_direction_body,
)
from autopilot.core.frames import quaternion_from_euler


@pytest.mark.parametrize("r", [0.0, 2.0, 5.0, 10.0, 20.0, -20.0, 35.0])
def test_the_linear_closed_loop_is_stable_with_finite_gains_at_every_spin_rate(r):
    # About the spinning equilibrium (Mueller and D'Andrea's states p, q, n_x, n_y), the torque delivered as asked.
    a = np.array(ReducedAttitudeController().linear_model(r))
    assert np.all(np.isfinite(a))
    assert np.linalg.eigvals(a).real.max() < -2.0  # -12.5 at r = 0, -2.7 at 35 rad/s (2000 deg/s)


def test_the_linear_model_is_the_law_itself():
    # A(x) against torques() for small states: the same numbers (the model is of this controller, not another).
    c = ReducedAttitudeController()
    r = 6.0
    a = np.array(c.linear_model(r))
    x = np.array([0.01, -0.02, 0.03, 0.015])  # p, q, nx, ny
    roll, pitch = c.torques(x[2], x[3], x[0], x[1], r)
    pdot = ACCEL_PER_TORQUE * roll - INERTIA_RATIO * x[1] * r
    qdot = ACCEL_PER_TORQUE * pitch + INERTIA_RATIO * x[0] * r
    assert (pdot, qdot) == pytest.approx(tuple(a[:2] @ x), rel=1e-9)
    assert tuple(a[2:] @ x) == pytest.approx((x[1] + r * x[3], -x[0] - r * x[2]))


@pytest.mark.parametrize("failed", range(4))
def test_the_failed_motor_gets_nothing_its_opposite_pushes_one_way_only_and_only_once_spinning(failed):
    c = ReducedAttitudeController()
    c.engage(failed)
    o = (failed + 2) % 4
    so = SIGNS[o]
    for p, q in ((0.05, 0.03), (-0.05, -0.03), (0.04, -0.05), (-0.04, 0.05)):
        t = c.update(0.0, 0.0, p, q, 0.0, 0.5)  # not spinning: what the opposite starts nothing can stop
        assert t[failed] == 0.0 and t[o] == 0.0
        t = c.update(0.0, 0.0, p, q, 9.0, 0.5)  # spinning: the coupling turns it, the opposite pushes its way
        along = 2.0 * (c.torque[0] * so[0] + c.torque[1] * so[1])
        assert t[failed] == 0.0 and t[o] == pytest.approx(max(0.0, min(1.0, along)))
    assert [c.opposite_share(r) for r in (0.0, 3.9, 6.0, -8.0, 20.0)] == pytest.approx([0.0, 0.0, 0.5, 1.0, 1.0])


@pytest.mark.parametrize("r", [0.0, -9.0])
def test_the_torque_asked_is_the_torque_delivered_when_it_fits(r):
    c = ReducedAttitudeController()
    c.engage(1)  # front-right off
    # At r = 0 a torque the opposite would make is not asked of it: pick one the pair makes (along FL's signs).
    t = c.update(0.0, 0.0, -0.01, -0.01, r, 0.45) if r == 0.0 else c.update(0.01, 0.005, 0.02, -0.01, r, 0.45)
    roll = 0.25 * (t[0] - t[1] - t[2] + t[3])
    pitch = 0.25 * (t[0] + t[1] - t[2] - t[3])
    assert abs(c.torque[0]) + abs(c.torque[1]) > 0.005
    assert (roll, pitch) == pytest.approx(c.torque)
    assert sum(t) == pytest.approx(4 * 0.45)


def test_thrust_direction_body_is_world_up_seen_from_the_body():
    assert thrust_direction_body(*quaternion_from_euler(0.0, 0.0, 1.0), 0.0, 0.0, 1.0) == pytest.approx((0.0, 0.0))
    # Rolled right by 0.1 and asked level: up is towards the body's left (-y), so the law rolls left.
    nx, ny = thrust_direction_body(*quaternion_from_euler(0.1, 0.0, 0.0), 0.0, 0.0, 0.0)
    assert (nx, ny) == pytest.approx((0.0, -math.sin(0.1)))
    assert ReducedAttitudeController().torques(nx, ny, 0.0, 0.0, 0.0)[0] < 0.0


def test_refuses_to_fly_unengaged_and_bad_gains():
    with pytest.raises(RuntimeError):
        ReducedAttitudeController().update(0.0, 0.0, 0.0, 0.0, 0.0, 0.5)
    with pytest.raises(ValueError):
        ReducedAttitudeController(att_gain=0.0)
    with pytest.raises(ValueError):
        ReducedAttitudeController().engage(4)


# --- a rigid body (the paper's airframe figures) flown by the controller ---------------------------------------
M, G, IXX, IZZ, L, TMAX, CM = 1.5, 9.80665, 0.0458929, 0.0977, 0.127279, 6.003, 0.016
POS = ((L, -L), (L, L), (-L, L), (-L, -L))  # the paper's order, body x forward, y right
SPIN = (-1.0, 1.0, -1.0, 1.0)


def _fly(failed: int, detect_s: float, h0_m: float = 2.5) -> tuple[float, float]:
    """Hover, motor ``failed`` off at t = 0, the controller from ``detect_s``: touchdown speed and largest tilt.
    Rotor speeds lag as the model's (12.5 ms up, 25 ms down); no drag (the pessimistic case)."""
    c = ReducedAttitudeController()
    dt, t = 0.001, 0.0
    w_max = math.sqrt(TMAX)  # speeds in sqrt(N): thrust = speed^2
    speed = [math.sqrt(M * G / 4)] * 4
    q = np.array([1.0, 0.0, 0.0, 0.0])
    w, v, z, tilt = np.zeros(3), np.zeros(3), -h0_m, 0.0
    while z < 0.0 and t < 5.0:
        wq, xq, yq, zq = q
        rot = np.array([[1 - 2 * (yq * yq + zq * zq), 2 * (xq * yq - wq * zq), 2 * (xq * zq + wq * yq)],
                        [2 * (xq * yq + wq * zq), 1 - 2 * (xq * xq + zq * zq), 2 * (yq * zq - wq * xq)],
                        [2 * (xq * zq - wq * yq), 2 * (yq * zq + wq * xq), 1 - 2 * (xq * xq + yq * yq)]])
        if t >= detect_s:
            if c.failed < 0:
                c.engage(failed)
            up = rot.T @ np.array([0.0, 0.0, -1.0])
            ref = [math.sqrt(x * TMAX) for x in c.update(up[0], up[1], w[0], w[1], w[2], 0.95)]
        else:
            ref = [math.sqrt(M * G / 4)] * 4
        ref[failed] = 0.0
        for i in range(4):
            tau = 0.0125 if ref[i] > speed[i] else 0.025
            speed[i] += (min(ref[i], w_max) - speed[i]) * (1 - math.exp(-dt / tau))
        th = [s * s for s in speed]
        torque = np.array([-sum(POS[i][1] * th[i] for i in range(4)), sum(POS[i][0] * th[i] for i in range(4)),
                           CM * sum(SPIN[i] * th[i] for i in range(4))])
        inertia = np.array([IXX, IXX, IZZ])
        w = w + (torque - np.cross(w, inertia * w)) / inertia * dt
        acc = rot @ np.array([0.0, 0.0, -sum(th) / M]) + np.array([0.0, 0.0, G])
        v = v + acc * dt
        z += v[2] * dt
        dq = 0.5 * np.array([-xq * w[0] - yq * w[1] - zq * w[2], wq * w[0] + yq * w[2] - zq * w[1],
                             wq * w[1] - xq * w[2] + zq * w[0], wq * w[2] + xq * w[1] - yq * w[0]])
        q = q + dq * dt
        q /= np.linalg.norm(q)
        tilt = max(tilt, math.degrees(math.acos(min(1.0, rot[2, 2]))))
        t += dt
    return float(np.linalg.norm(v)), tilt


@pytest.mark.parametrize("failed", range(4))
def test_caught_at_once_it_comes_down_level_at_what_two_rotors_allow(failed):
    # Two rotors: 12 N against 14.7 N of weight, 1.8 m/s^2 down: sqrt(2 * 1.8 * 2.5) = 3.0 m/s from 2.5 m.
    speed, tilt = _fly(failed, 0.0)
    assert speed < 3.1 and tilt < 2.0


def test_every_millisecond_of_detection_costs_tilt_that_no_rotor_can_take_back():
    # The rotation towards the failed side gained before the detection is one-sided: only the spin's gyroscopic
    # coupling turns it. Measured here: 0 ms 3.0 m/s level; 20 ms 3.5 m/s and 13 deg; 40 ms 4.5 m/s and 26 deg.
    fast, slow = _fly(1, 0.02), _fly(1, 0.04)
    assert fast[0] < slow[0] and fast[1] < slow[1]
    assert slow[1] > 15.0


# --- the detector ---------------------------------------------------------------------------------------------
DT = 0.004


def _detect(missing_of: int, fraction: float, seconds: float = 0.3, in_air: bool = True) -> tuple[int, float]:
    """Hover thrusts commanded (0.6 each); motor ``missing_of`` gives only 1 - fraction of it (no lag): the body
    accelerates as the physics would, at ACCEL_PER_TORQUE per unit of normalised torque. First judged and when."""
    det = MotorOffDetector()
    p = q = 0.0
    cmd = (0.6, 0.6, 0.6, 0.6)
    t = 0.0
    while t < seconds:
        got = [0.6] * 4
        if t > 0.0 and missing_of >= 0:
            got[missing_of] = 0.6 * (1.0 - fraction)
        ax = ACCEL_PER_TORQUE * 0.25 * (got[0] - got[1] - got[2] + got[3])
        ay = ACCEL_PER_TORQUE * 0.25 * (got[0] + got[1] - got[2] - got[3])
        p += ax * DT
        q += ay * DT
        found = det.update(t, p, q, cmd, in_air, 2.0)
        if found >= 0:
            return found, t
        t += DT
    return -1, math.nan


@pytest.mark.parametrize("motor", range(4))
def test_a_motor_off_is_named_within_tens_of_milliseconds(motor):
    found, at = _detect(motor, 1.0)
    assert found == motor and at < 0.05


@pytest.mark.parametrize("fraction", [0.0, 0.25, 0.36])
def test_a_healthy_weak_or_slow_motor_is_not_off(fraction):
    # 75 % thrust (WRONG) misses 25 %, 80 % speed (SLOW) 36 %: the trim detector's, not this one's.
    assert _detect(1, fraction)[0] == -1


def test_not_judged_on_the_ground():
    assert _detect(2, 1.0, in_air=False)[0] == -1
