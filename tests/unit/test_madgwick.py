"""Madgwick filter: frames and signs, start-up, convergence, accuracy, tracking, and agreement with the
independent ``ahrs`` package on the same data."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from ahrs.filters import Madgwick as AhrsMadgwick

from autopilot.core.frames import euler_from_quaternion, quaternion_from_euler
from autopilot.estimation.madgwick import Madgwick, attitude_from_vectors

G = 9.81
FIELD_NED = (0.2, 0.0, 0.45)  # gauss, magnetic north and down (northern hemisphere); yaw is magnetic
DEG = math.pi / 180.0


# --- truth helpers ---------------------------------------------------------------------------------


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def to_body(q, v):
    """World (NED) vector seen from the body: R^T v."""
    w, x, y, z = q
    r = qmul(qmul((w, -x, -y, -z), (0.0, *v)), q)
    return r[1:]


def angle_between(q1, q2):
    """Rotation angle (rad) taking one attitude to the other."""
    w, x, y, z = qmul((q1[0], -q1[1], -q1[2], -q1[3]), q2)
    # atan2 rather than acos(w): acos loses half the digits near zero.
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))


def tilt_error(q1, q2):
    """Angle (rad) between the two attitudes' down axes: roll/pitch error, blind to heading."""
    a = to_body(q1, (0.0, 0.0, 1.0))
    b = to_body(q2, (0.0, 0.0, 1.0))
    cross = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    return math.atan2(math.sqrt(sum(c * c for c in cross)), sum(u * v for u, v in zip(a, b, strict=True)))


def integrate(q, w, dt):
    """Exact step of q_dot = 0.5 q (x) (0, w) for constant body rate w over dt."""
    n = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    if n == 0.0:
        return q
    h = 0.5 * n * dt
    s = math.sin(h) / n
    return qmul(q, (math.cos(h), w[0] * s, w[1] * s, w[2] * s))


def sensors(q, gyro, rng, gyro_noise=0.0, acc_noise=0.0, mag_noise=0.0):
    """Ideal IMU of a body at attitude q, not accelerating: specific force = -gravity, in the body."""
    acc = to_body(q, (0.0, 0.0, -G))
    mag = to_body(q, FIELD_NED)
    return (
        tuple(g + rng.gauss(0.0, gyro_noise) for g in gyro),
        tuple(a + rng.gauss(0.0, acc_noise) for a in acc),
        tuple(m + rng.gauss(0.0, mag_noise) for m in mag),
    )


def rotation_truth(duration, dt, substeps=4):
    """A tumbling trajectory: known body rates, integrated finely. Yields (t, q, gyro) per filter step."""
    q = quaternion_from_euler(0.2, -0.1, 0.5)
    t = 0.0
    h = dt / substeps
    for _ in range(int(duration / dt)):
        for _ in range(substeps):
            t += h
            w = (0.8 * math.sin(1.1 * t), 0.6 * math.cos(0.7 * t), 0.5 * math.sin(0.5 * t + 0.3))
            q = integrate(q, w, h)
        # The gyro a real sensor would give over the step: the rate at its middle is close enough.
        tm = t - 0.5 * dt
        gyro = (0.8 * math.sin(1.1 * tm), 0.6 * math.cos(0.7 * tm), 0.5 * math.sin(0.5 * tm + 0.3))
        yield t, q, gyro


# --- frames, signs, conversions ------------------------------------------------------------------


def test_euler_round_trip_and_yaw_sign():
    for roll, pitch, yaw in [(0.3, -0.2, 2.5), (-1.2, 0.7, -3.0), (0.0, 0.0, 0.5)]:
        r, p, y = euler_from_quaternion(quaternion_from_euler(roll, pitch, yaw))
        assert (r, p, y) == pytest.approx((roll, pitch, yaw), abs=1e-12)
    # Yaw +90 deg: the nose (body x) points east (NED y).
    q = quaternion_from_euler(0.0, 0.0, math.pi / 2)
    assert to_body(q, (0.0, 1.0, 0.0)) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


def test_level_at_rest_is_identity():
    f = Madgwick(beta=0.1)
    assert f.update_imu(0.0, 0.0, 0.0, 0.0, 0.0, -G, 0.004)
    assert angle_between(f.quaternion, (1.0, 0.0, 0.0, 0.0)) < 1e-9


def test_accelerometer_sign_roll_right_reads_negative_y():
    # Rolled right (right wing down), the reaction to gravity leans to the body's left: ay < 0.
    q = quaternion_from_euler(0.4, 0.0, 0.0)
    acc = to_body(q, (0.0, 0.0, -G))
    assert acc[1] < 0.0 and acc[2] < 0.0
    f = Madgwick(beta=0.1)
    f.update_imu(0.0, 0.0, 0.0, *acc, 0.004)
    assert f.roll == pytest.approx(0.4, abs=1e-9)
    # Nose up: the reaction has a forward component.
    acc = to_body(quaternion_from_euler(0.0, 0.3, 0.0), (0.0, 0.0, -G))
    assert acc[0] > 0.0
    assert euler_from_quaternion(attitude_from_vectors(*acc))[1] == pytest.approx(0.3, abs=1e-9)


def test_gyro_signs_integrate_in_frd():
    f = Madgwick(beta=0.0)
    f.reset((1.0, 0.0, 0.0, 0.0))
    for _ in range(250):
        f.update_imu(0.0, 0.0, 0.4, 0.0, 0.0, -G, 0.004)  # positive yaw rate: nose to the right
    assert f.yaw == pytest.approx(0.4, abs=1e-4)
    f.reset((1.0, 0.0, 0.0, 0.0))
    for _ in range(250):
        f.update_imu(0.3, 0.0, 0.0, 0.0, 0.0, -G, 0.004)
    assert f.roll == pytest.approx(0.3, abs=1e-4)


# --- start-up --------------------------------------------------------------------------------------


def test_initial_attitude_from_averaged_accel_and_tilt_compensated_mag():
    rng = random.Random(1)
    truth = quaternion_from_euler(20 * DEG, -10 * DEG, 60 * DEG)
    f = Madgwick(beta=0.03, use_mag=True, init_time=0.5)
    dt = 0.004
    for _ in range(125):
        gyro, acc, mag = sensors(truth, (0.0, 0.0, 0.0), rng, 0.01, 0.3, 0.02)
        assert f.initialised is False
        f.update(*gyro, *acc, dt, mag=mag)
    assert f.initialised
    # One noisy sample would be off by ~2 deg; the mean of 125 is within a fraction of one.
    roll, pitch, yaw = f.euler()
    assert roll == pytest.approx(20 * DEG, abs=0.4 * DEG)
    assert pitch == pytest.approx(-10 * DEG, abs=0.4 * DEG)
    assert yaw == pytest.approx(60 * DEG, abs=1.0 * DEG)
    # The declination-free field direction defines north: the mag is tilt-compensated, not raw atan2.
    raw = math.atan2(-mag[1], mag[0])
    assert abs(raw - 60 * DEG) > 5 * DEG


def test_without_init_time_the_first_sample_sets_the_attitude():
    truth = quaternion_from_euler(-25 * DEG, 15 * DEG, 0.0)
    f = Madgwick(beta=0.03, init_time=0.0)
    f.update_imu(0.0, 0.0, 0.0, *to_body(truth, (0.0, 0.0, -G)), 0.004)
    assert f.initialised
    assert angle_between(f.quaternion, truth) < 1e-9


def test_converges_from_a_level_start_to_30_deg_roll():
    truth = quaternion_from_euler(30 * DEG, 0.0, 0.0)
    acc = to_body(truth, (0.0, 0.0, -G))
    dt = 0.004
    f = Madgwick(beta=0.03)
    f.reset((1.0, 0.0, 0.0, 0.0))  # start skipped: filtering from level at once
    err = []
    for _ in range(int(12.0 / dt)):
        f.update_imu(0.0, 0.0, 0.0, *acc, dt)
        err.append(tilt_error(f.quaternion, truth))
    # The correction slews at most 2*beta = 3.4 deg/s: still far off after 2 s, in within 10 s.
    assert err[int(2.0 / dt)] > 15 * DEG
    assert max(err[int(10.0 / dt):]) < 0.5 * DEG


def test_high_initial_gain_pulls_a_poor_guess_in_quickly():
    truth = quaternion_from_euler(30 * DEG, -20 * DEG, 0.0)
    acc = to_body(truth, (0.0, 0.0, -G))
    dt = 0.004
    f = Madgwick(beta=0.03, beta_init=2.0, init_time=0.5)
    f.reset((1.0, 0.0, 0.0, 0.0))
    for _ in range(int(0.5 / dt)):
        f.update_imu(0.0, 0.0, 0.0, *acc, dt)
    assert tilt_error(f.quaternion, truth) < 0.5 * DEG
    assert f._gain == 0.03  # back to the flight gain once the period is over


# --- accuracy ------------------------------------------------------------------------------------


def test_static_accuracy_with_noisy_sensors():
    rng = random.Random(2)
    truth = quaternion_from_euler(5 * DEG, -8 * DEG, 0.0)
    dt = 0.004
    f = Madgwick(beta=0.03, init_time=0.5)
    sq = 0.0
    n = 0
    for i in range(int(20.0 / dt)):
        # A residual gyro bias of 0.4 deg/s, and white noise about twice an MPU-6050's at this rate.
        gyro, acc, _ = sensors(truth, (0.005, -0.005, 0.0), rng, gyro_noise=0.01, acc_noise=0.1)
        f.update_imu(*gyro, *acc, dt)
        if i * dt > 1.0:
            sq += tilt_error(f.quaternion, truth) ** 2
            n += 1
    assert math.sqrt(sq / n) < 0.25 * DEG


@pytest.mark.parametrize("use_mag", [False, True])
def test_tracks_a_known_rotation(use_mag):
    rng = random.Random(3)
    dt = 0.004
    f = Madgwick(beta=0.05, use_mag=use_mag)
    worst_tilt = worst = 0.0
    first = True
    for t, q, gyro in rotation_truth(20.0, dt):
        # A gyro bias of half a degree per second: integrating the gyro alone would drift 10 deg here.
        gyro = (gyro[0] + 0.01, gyro[1] - 0.01, gyro[2] + 0.005)
        g, a, m = sensors(q, gyro, rng, gyro_noise=0.005, acc_noise=0.1, mag_noise=0.005)
        if first:
            f.reset(q)
            first = False
        assert f.update(*g, *a, dt, mag=m)
        if t > 1.0:
            worst_tilt = max(worst_tilt, tilt_error(f.quaternion, q))
            worst = max(worst, angle_between(f.quaternion, q))
    assert worst_tilt < 1.0 * DEG
    # Heading too: from the magnetometer in MARG; in IMU the tumbling lets gravity see every gyro axis.
    assert worst < 2.0 * DEG


def test_marg_finds_heading_and_imu_does_not():
    truth = quaternion_from_euler(0.0, 0.0, 90 * DEG)
    rng = random.Random(4)
    dt = 0.004
    marg = Madgwick(beta=0.1, use_mag=True)
    imu = Madgwick(beta=0.1, use_mag=False)
    for f in (marg, imu):
        f.reset((1.0, 0.0, 0.0, 0.0))
    for _ in range(int(15.0 / dt)):
        g, a, m = sensors(truth, (0.0, 0.0, 0.0), rng, 0.005, 0.1, 0.005)
        marg.update(*g, *a, dt, mag=m)
        imu.update(*g, *a, dt, mag=m)  # use_mag False: the magnetometer is ignored
    assert marg.yaw == pytest.approx(90 * DEG, abs=1.0 * DEG)
    assert abs(imu.yaw) < 3 * DEG


# --- against the ahrs package --------------------------------------------------------------------
#
# ahrs implements the same x-io algorithm in the frame its docs assume: z-up sensor axes (FLU; a level
# accelerometer reads +g) and a z-up world (its gravity reference is (0, 0, 1) "up"; with x north that is
# NWU). Our frames differ from those by a half-turn about x in both body (FRD -> FLU) and world
# (NED -> NWU), so every vector's y and z change sign and the quaternion maps as
# q_ahrs = qx (x) q (x) qx* = (w, x, -y, -z). The objective and its gradient map by the same sign flips,
# so the two filters must agree to rounding, step by step.


def flu(v):
    return np.array([v[0], -v[1], -v[2]])


def to_ahrs(q):
    return np.array([q[0], q[1], -q[2], -q[3]])


@pytest.mark.parametrize("use_mag", [False, True])
def test_agrees_with_ahrs_package(use_mag):
    rng = random.Random(5)
    dt = 0.004
    beta = 0.1
    ours = Madgwick(beta=beta, use_mag=use_mag)
    theirs = AhrsMadgwick(gain=beta, Dt=dt)
    q_start = quaternion_from_euler(0.3, -0.2, 1.0)  # deliberately wrong, so the correction works hard
    ours.reset(q_start)
    q_theirs = to_ahrs(q_start)
    worst = 0.0
    for _, q, gyro in rotation_truth(4.0, dt):
        g, a, m = sensors(q, gyro, rng, 0.01, 0.2, 0.01)
        ours.update(*g, *a, dt, mag=m)
        if use_mag:
            q_theirs = theirs.updateMARG(q_theirs, gyr=flu(g), acc=flu(a), mag=flu(m), dt=dt)
        else:
            q_theirs = theirs.updateIMU(q_theirs, gyr=flu(g), acc=flu(a), dt=dt)
        worst = max(worst, float(np.max(np.abs(to_ahrs(ours.quaternion) - q_theirs))))
    assert worst < 1e-9
    # And the run did move: the filters were not both sitting still.
    assert angle_between(ours.quaternion, q_start) > 0.5


# --- refusals ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad",
    [
        (math.nan, 0.0, 0.0, 0.0, 0.0, -G, 0.004),
        (0.0, math.inf, 0.0, 0.0, 0.0, -G, 0.004),
        (0.0, 0.0, 0.0, math.nan, 0.0, -G, 0.004),
        (0.0, 0.0, 0.0, 0.0, -math.inf, -G, 0.004),
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.004),  # a dead sensor's all-zero read
        (0.0, 0.0, 0.0, 0.0, 0.0, -G, math.nan),
        (0.0, 0.0, 0.0, 0.0, 0.0, -G, 0.0),
    ],
)
def test_refuses_bad_imu_samples(bad):
    f = Madgwick(beta=0.1)
    f.reset(quaternion_from_euler(0.1, 0.2, 0.3))
    before = f.quaternion
    assert f.update_imu(*bad) is False
    assert f.quaternion == before
    assert f.refused == 1
    assert f.update_imu(0.01, 0.0, 0.0, 0.0, 0.0, -G, 0.004) is True
    assert f.refused == 1 and f.quaternion != before


@pytest.mark.parametrize("mag", [(math.nan, 0.0, 0.4), (0.2, math.inf, 0.4), (0.0, 0.0, 0.0)])
def test_refuses_bad_magnetometer_samples(mag):
    f = Madgwick(beta=0.1, use_mag=True)
    f.reset((1.0, 0.0, 0.0, 0.0))
    assert f.update(0.01, 0.0, 0.0, 0.0, 0.0, -G, 0.004, mag=mag) is False
    assert f.quaternion == (1.0, 0.0, 0.0, 0.0) and f.refused == 1


def test_refused_samples_do_not_enter_the_start_up_average():
    f = Madgwick(beta=0.03, init_time=0.02)
    assert f.update_imu(0.0, 0.0, 0.0, math.nan, 0.0, -G, 0.01) is False
    assert f.update_imu(0.0, 0.0, 0.0, 0.0, 0.0, -G, 0.01)
    assert f.update_imu(0.0, 0.0, 0.0, 0.0, 0.0, -G, 0.01)
    assert f.initialised and f.refused == 1
    assert angle_between(f.quaternion, (1.0, 0.0, 0.0, 0.0)) < 1e-12


def test_estimate_message_carries_attitude_and_rates():
    f = Madgwick(beta=0.1)
    f.update_imu(0.0, 0.0, 0.0, *to_body(quaternion_from_euler(0.2, 0.1, 0.0), (0.0, 0.0, -G)), 0.004)
    m = f.estimate(12.5, 0.1, 0.2, 0.3)
    assert m.timestamp_s == 12.5 and (m.qw, m.qx, m.qy, m.qz) == f.quaternion
    assert (m.roll_rad, m.pitch_rad) == pytest.approx((0.2, 0.1), abs=1e-9)
    assert (m.rollspeed_rad_s, m.pitchspeed_rad_s, m.yawspeed_rad_s) == (0.1, 0.2, 0.3)


def test_declination_turns_magnetic_heading_to_true():
    # The field points 10 deg east of true north; the vehicle faces true north.
    decl = 10 * DEG
    field = (0.2 * math.cos(decl), 0.2 * math.sin(decl), 0.45)
    truth = quaternion_from_euler(0.1, -0.05, 0.0)
    acc, mag = to_body(truth, (0.0, 0.0, -G)), to_body(truth, field)
    plain = Madgwick(beta=0.1, use_mag=True)
    plain.update(0.0, 0.0, 0.0, *acc, 0.004, mag=mag)
    assert plain.yaw == pytest.approx(-decl, abs=1e-9)  # magnetic heading
    f = Madgwick(beta=0.1, use_mag=True, declination=decl)
    f.update(0.0, 0.0, 0.0, *acc, 0.004, mag=mag)
    assert angle_between(f.quaternion, truth) < 1e-9
    # Filtering on stays in the true frame, and reset takes a true attitude.
    for _ in range(500):
        f.update(0.001, 0.0, 0.0, *acc, 0.004, mag=mag)
    assert f.yaw == pytest.approx(0.0, abs=0.2 * DEG)
    f.reset(truth)
    assert angle_between(f.quaternion, truth) < 1e-9


def test_set_yaw_turns_heading_and_keeps_tilt():
    f = Madgwick(beta=0.1, declination=0.05)
    f.reset(quaternion_from_euler(0.2, -0.1, 1.0))
    f.set_yaw(-2.0)
    assert f.euler() == pytest.approx((0.2, -0.1, -2.0), abs=1e-9)


def test_benchmark_runs_and_lists_every_filter():
    from tools.bench.bench_madgwick import run

    rows = run(repeats=1, n_samples=200)
    names = [r[0] for r in rows]
    for name in ("ours IMU (update_imu)", "ours MARG (update_marg)", "imufusion Ahrs.update",
                 "ahrs Madgwick.updateMARG"):
        assert name in names
    assert all(r[1] > 0.0 for r in rows)
