"""The in-flight gyro-bias observer (estimation/gyro_bias.py): a still vehicle whose gyro gained a bias."""

from __future__ import annotations

import math

import pytest

from autopilot.estimation import gyro_bias as gb
from autopilot.estimation.gyro_bias import GyroBiasObserver
from autopilot.estimation.madgwick import euler_from_quaternion, quaternion_from_euler

G = 9.80665
DT = 0.004


def body(q, v):
    """A world (NED) vector seen from the body, for attitude q (body->NED)."""
    w, x, y, z = q
    r = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return tuple(sum(r[i][j] * v[i] for i in range(3)) for j in range(3))


def fly_still(obs, q, bias, seconds, mag=True, learn=True):
    a = body(q, (0.0, 0.0, -G))
    m = body(q, (0.2, 0.0, 0.45)) if mag else None
    for _ in range(round(seconds / DT)):
        obs.update(*bias, *a, DT, m, learn)


@pytest.mark.parametrize("bias", [(0.1, 0.0, 0.0), (0.0, -0.1, 0.0), (0.0, 0.0, 0.1), (0.1, 0.1, 0.1)])
def test_a_constant_bias_is_learned_on_every_axis_and_the_attitude_stays(bias):
    q = quaternion_from_euler(0.1, -0.05, 0.7)
    obs = GyroBiasObserver(wn=0.25)
    obs.reset(q)
    fly_still(obs, q, bias, 40.0)
    assert obs.bias == pytest.approx(bias, abs=0.005)
    assert [math.degrees(a - b) for a, b in zip(euler_from_quaternion(obs.attitude), (0.1, -0.05, 0.7),
                                                 strict=True)] == pytest.approx([0, 0, 0], abs=1.0)
    # What is taken off the gyro: on x and y the bias beyond the deadband; on z, which the compass taught, all of it.
    d = gb.DEADBAND_RAD_S
    expected = [math.copysign(max(0.0, abs(b) - d), b) for b in bias[:2]] + [bias[2]]
    assert obs.correction == pytest.approx(expected, abs=0.005)


def test_a_heading_bias_under_the_deadband_is_taken_off_once_the_compass_has_taught_it():
    """The warming MPU-6050's z drift, 0.01 rad/s: more than the Madgwick heading correction carries, less than the
    deadband. Taught by the compass for MAG_TRUST_S it is taken off whole; without a compass z keeps the deadband."""
    q = quaternion_from_euler(0.05, 0.02, -1.2)
    bias = (0.0, 0.0, 0.01)
    obs = GyroBiasObserver(wn=0.25)
    obs.reset(q)
    fly_still(obs, q, bias, 4.0)  # learning on a field for 4 - SETTLE_S = 2 s of samples: not yet trusted
    assert obs.correction[2] == 0.0
    fly_still(obs, q, bias, 40.0)
    assert obs.bias[2] == pytest.approx(0.01, abs=0.001)
    assert obs.correction[2] == pytest.approx(0.01, abs=0.001)
    blind = GyroBiasObserver(wn=0.25)
    blind.reset(q)
    blind.bias = (0.0, 0.0, 0.01)  # as if learned; without a compass it stays under the deadband
    fly_still(blind, q, bias, 20.0, mag=False)
    assert blind.correction == (0.0, 0.0, 0.0)


def test_without_the_compass_heading_bias_is_not_observable_and_learning_can_be_stopped():
    q = (1.0, 0.0, 0.0, 0.0)
    obs = GyroBiasObserver(wn=0.25)
    obs.reset(q)
    fly_still(obs, q, (0.0, 0.0, 0.1), 20.0, mag=False)
    assert obs.bias[2] == pytest.approx(0.0, abs=1e-9)
    frozen = GyroBiasObserver(wn=0.25)
    frozen.reset(q)
    fly_still(frozen, q, (0.1, 0.0, 0.0), 20.0, learn=False)
    assert frozen.bias == (0.0, 0.0, 0.0)


def test_a_filter_far_off_is_found_inconsistent_after_the_trust_time_and_a_near_one_is_not():
    q = (1.0, 0.0, 0.0, 0.0)
    obs = GyroBiasObserver(wn=0.25)
    obs.reset(q)
    off = quaternion_from_euler(math.radians(15), 0.0, 0.0)
    near = quaternion_from_euler(math.radians(5), 0.0, 0.0)
    a = body(q, (0.0, 0.0, -G))
    found = []
    for _ in range(round(8.0 / DT)):
        obs.update(0.0, 0.0, 0.0, *a, DT, None, True)
        assert obs.inconsistent(near, DT) == 0.0
    for _ in range(round(1.5 / DT)):
        obs.update(0.0, 0.0, 0.0, *a, DT, None, True)
        found.append(obs.inconsistent(off, DT))
    hits = [i for i, f in enumerate(found) if f]
    assert hits and hits[0] * DT == pytest.approx(gb.REALIGN_S, abs=2 * DT)
    assert found[hits[0]] == pytest.approx(15.0, abs=0.5)


def test_with_the_tilt_not_learned_the_compass_still_teaches_the_heading_bias_and_keeps_the_heading():
    """Out of a position mode (OFFBOARD, ALTITUDE) the caller gives the tilt (``sync(q, keep_heading=True)``, here
    a filter whose heading ran 20 deg off) and passes learn=False: the z drift is still learned from the compass,
    the observer's heading stays its own (on the compass), and the tilt neither corrects nor is learned."""
    q = quaternion_from_euler(0.05, -0.03, 0.4)
    obs = GyroBiasObserver(wn=0.25)
    obs.reset(q)
    fly_still(obs, q, (0.0, 0.0, 0.0), 20.0)  # taught by the compass for longer than MAG_TRUST_S
    off = quaternion_from_euler(0.05, -0.03, 0.4 + math.radians(20.0))
    a = body(q, (0.0, 0.0, -G))
    m = body(q, (0.2, 0.0, 0.45))
    for _ in range(round(40.0 / DT)):
        obs.sync(off, keep_heading=True)
        obs.update(0.0, 0.0, 0.01, *a, DT, m, False)
    assert obs.bias[2] == pytest.approx(0.01, abs=0.001)
    assert obs.bias[0] == pytest.approx(0.0, abs=0.002) and obs.bias[1] == pytest.approx(0.0, abs=0.002)
    roll, pitch, yaw = euler_from_quaternion(obs.attitude)
    assert math.degrees(yaw - 0.4) == pytest.approx(0.0, abs=1.0)
    assert (roll, pitch) == pytest.approx((0.05, -0.03), abs=0.002)  # the tilt it was given


def test_a_yaw_turn_on_a_gyro_with_a_scale_error_leaves_no_false_heading_bias():
    """A 180 deg turn at 0.8 rad/s (a mission's yaw rate) on a z gyro reading 3 % high (an MPU-6050 within its
    sensitivity tolerance): the compass sees the 5 deg the gyro overcounted, which is not a bias. Nothing is learned
    in the turn and for TURN_HOLD_S after; the heading is pulled back onto the compass all the same."""
    q = quaternion_from_euler(0.0, 0.0, 0.3)
    obs = GyroBiasObserver(wn=0.25)
    obs.reset(q)
    fly_still(obs, q, (0.0, 0.0, 0.0), 20.0)
    rate, yaw = 0.8, 0.3
    for _ in range(round(math.pi / rate / DT)):
        yaw += rate * DT
        qt = quaternion_from_euler(0.0, 0.0, yaw)
        obs.update(0.0, 0.0, 1.03 * rate, *body(qt, (0.0, 0.0, -G)), DT, body(qt, (0.2, 0.0, 0.45)), True)
    qt = quaternion_from_euler(0.0, 0.0, yaw)
    fly_still(obs, qt, (0.0, 0.0, 0.0), 10.0)
    assert abs(obs.bias[2]) < 0.001
    assert math.degrees(math.remainder(euler_from_quaternion(obs.attitude)[2] - yaw, 2 * math.pi)) == pytest.approx(
        0.0, abs=0.5)
