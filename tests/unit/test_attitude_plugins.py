"""The second implementations, open loop: Mahony's complementary filter, the VQF wrapper's frames, and the
PX4-style quaternion attitude controller, each against what its law says."""

from __future__ import annotations

import math
import sys

import pytest

from autopilot.control.attitude_quat import QuaternionAttitudeController, rotation_between
from autopilot.core.frames import euler_from_quaternion, ned_to_body, quaternion_from_euler
from autopilot.core.messages import AttitudeEstimate, AttitudeSetpoint
from autopilot.core.params import Params
from autopilot.core.slots import PluginError
from autopilot.estimation.mahony import Mahony
from autopilot.estimation.vqf_filter import Q_EN, VqfFilter, from_vqf, to_vqf

G = 9.80665
DT = 0.004
DEG = math.pi / 180.0
FIELD_NED = (0.2, 0.0, 0.4)  # gauss: north and down


def sensors(q):
    """Accelerometer (specific force) and magnetometer of a still vehicle at attitude q (body -> NED)."""
    acc = ned_to_body(q, 0.0, 0.0, -G)
    mag = ned_to_body(q, *FIELD_NED)
    return acc, mag


def angle_between(q1, q2) -> float:
    w = abs(sum(a * b for a, b in zip(q1, q2, strict=True)))
    return 2.0 * math.acos(min(1.0, w))


# --- Mahony ---------------------------------------------------------------------------------------------

def test_mahony_corrects_a_tilt_error_at_its_time_constant():
    f = Mahony(kp=1.0, ki=0.0)
    f.reset(quaternion_from_euler(10 * DEG, 0.0, 0.0))  # the vehicle is level
    acc, _ = sensors((1.0, 0.0, 0.0, 0.0))
    for _ in range(250):  # 1 s
        f.update_imu(0.0, 0.0, 0.0, *acc, DT)
    roll = euler_from_quaternion(f.quaternion)[0] / DEG
    assert roll == pytest.approx(10.0 * math.exp(-1.0), abs=0.15)  # d(err)/dt = -kp sin(err): ~exp(-kp t)
    for _ in range(1000):
        f.update_imu(0.0, 0.0, 0.0, *acc, DT)
    assert abs(euler_from_quaternion(f.quaternion)[0]) < 0.1 * DEG


def test_mahony_integral_learns_a_gyro_bias_that_the_proportional_term_alone_leaves_as_an_error():
    bias = 0.01
    q0 = quaternion_from_euler(0.0, 0.0, 0.0)
    acc, _ = sensors(q0)
    p_only, pi = Mahony(kp=1.0, ki=0.0), Mahony(kp=1.0, ki=0.5)
    for f in (p_only, pi):
        f.reset(q0)
        for _ in range(int(60 / DT)):
            f.update_imu(bias, 0.0, 0.0, *acc, DT)
    assert euler_from_quaternion(p_only.quaternion)[0] == pytest.approx(bias / 1.0, rel=0.05)  # e = bias / kp
    assert abs(euler_from_quaternion(pi.quaternion)[0]) < 0.02 * DEG
    assert pi.bias[0] == pytest.approx(-bias, rel=0.02) and abs(pi.bias[1]) < 1e-4


def test_mahony_heading_from_the_magnetometer_leaves_the_tilt_alone():
    truth = quaternion_from_euler(5 * DEG, -3 * DEG, 0.0)
    acc, mag = sensors(truth)
    f = Mahony(kp=1.0, ki=0.0, k_mag=1.0, use_mag=True)
    f.reset(quaternion_from_euler(5 * DEG, -3 * DEG, 30 * DEG))
    for _ in range(250):
        f.update_marg(0.0, 0.0, 0.0, *acc, *mag, DT)
        r, p, _ = euler_from_quaternion(f.quaternion)
        assert abs(r - 5 * DEG) < 0.05 * DEG and abs(p + 3 * DEG) < 0.05 * DEG  # tilt never disturbed
    assert euler_from_quaternion(f.quaternion)[2] / DEG == pytest.approx(30 * math.exp(-1.0), abs=0.5)
    for _ in range(2000):
        f.update_marg(0.0, 0.0, 0.0, *acc, *mag, DT)
    assert angle_between(f.quaternion, truth) < 0.1 * DEG


def test_mahony_starts_up_like_madgwick_and_refuses_bad_samples():
    truth = quaternion_from_euler(4 * DEG, 2 * DEG, 0.0)
    acc, _ = sensors(truth)
    f = Mahony(init_time=0.5)
    for _ in range(int(0.5 / DT) - 1):
        f.update_imu(0.0, 0.0, 0.0, *acc, DT)
    assert not f.initialised
    f.update_imu(0.0, 0.0, 0.0, *acc, DT)
    assert f.initialised and angle_between(f.quaternion, truth) < 1e-6
    before = f.quaternion
    assert not f.update_imu(0.0, 0.0, 0.0, math.nan, 0.0, -G, DT)
    assert not f.update_imu(math.inf, 0.0, 0.0, *acc, DT)
    assert f.refused == 2 and f.quaternion == before


def test_mahony_gains_come_from_the_parameter_table():
    p = Params()
    f = Mahony.from_params(p)
    assert (f.kp, f.ki, f.k_mag) == (p["ATT_MAHONY_KP"], p["ATT_MAHONY_KI"], p["ATT_MAHONY_KMAG"])
    p.set("ATT_MAHONY_KP", 0.7)
    f.params_updated(p)
    assert f.kp == 0.7


# --- VQF ------------------------------------------------------------------------------------------------

def test_vqf_frames_level_north_is_the_ned_to_enu_rotation():
    assert to_vqf((1.0, 0.0, 0.0, 0.0)) == Q_EN
    q = quaternion_from_euler(0.3, -0.2, 1.1)
    assert angle_between(from_vqf(to_vqf(q)), q) < 1e-12
    # VQF itself, fed a still vehicle facing east with our FRD samples, agrees with the mapping.
    np = pytest.importorskip("numpy")
    vqf = pytest.importorskip("vqf")
    truth = quaternion_from_euler(0.0, 0.0, 90 * DEG)
    acc, mag = sensors(truth)
    v = vqf.VQF(DT)
    for _ in range(3000):
        v.update(np.zeros(3), np.array(acc), np.array(mag))
    assert angle_between(from_vqf(tuple(v.getQuat9D())), truth) < 0.5 * DEG


def test_vqf_filter_starts_at_the_averaged_attitude_and_follows_the_gyro():
    pytest.importorskip("vqf")
    truth = quaternion_from_euler(20 * DEG, -10 * DEG, 40 * DEG)
    acc, mag = sensors(truth)
    f = VqfFilter(DT, use_mag=True, init_time=0.5)
    for _ in range(int(0.5 / DT)):
        f.update_marg(0.0, 0.0, 0.0, *acc, *mag, DT)
    assert f.initialised and angle_between(f.quaternion, truth) < 0.01 * DEG
    for _ in range(1000):  # 4 s still: VQF keeps it there
        f.update_marg(0.0, 0.0, 0.0, *acc, *mag, DT)
    assert angle_between(f.quaternion, truth) < 0.2 * DEG
    # Roll at 0.5 rad/s for 1 s from level, the accelerometer following: the gyro's rotation is integrated.
    g = VqfFilter(DT, init_time=0.0)
    level = (1.0, 0.0, 0.0, 0.0)
    g.update_imu(0.0, 0.0, 0.0, *sensors(level)[0], DT)
    for k in range(1, 251):
        a, _ = sensors(quaternion_from_euler(0.5 * k * DT, 0.0, 0.0))
        g.update_imu(0.5, 0.0, 0.0, *a, DT)
    assert euler_from_quaternion(g.quaternion)[0] == pytest.approx(0.5, abs=0.5 * DEG)
    # A lost sample (dt twice the nominal) still turns by the rotation flown.
    before = euler_from_quaternion(g.quaternion)[0]
    g.update_imu(0.5, 0.0, 0.0, *sensors(quaternion_from_euler(before + 0.5 * 2 * DT, 0, 0))[0], 2 * DT)
    assert euler_from_quaternion(g.quaternion)[0] - before == pytest.approx(0.5 * 2 * DT, rel=0.02)
    g.realign(truth)
    assert angle_between(g.quaternion, truth) < 1e-9


def test_vqf_missing_package_is_one_readable_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "vqf", None)  # what an environment without it gives: ImportError
    with pytest.raises(PluginError) as e:
        VqfFilter.from_params(Params())
    assert "pip install 'pyquad-autopilot[research]'" in str(e.value) and "\n" not in str(e.value)


# --- the quaternion attitude controller --------------------------------------------------------------------

def estimate(roll, pitch, yaw, rates=(0.0, 0.0, 0.0)):
    q = quaternion_from_euler(roll, pitch, yaw)
    r, p, y = euler_from_quaternion(q)
    return AttitudeEstimate(1.0, *q, r, p, y, *rates)


def controller(yaw_weight=0.4):
    return QuaternionAttitudeController(6.5, 6.5, 2.8, 220 * DEG, 220 * DEG, 200 * DEG, yaw_weight)


def test_quat_small_errors_give_the_gains_times_the_errors():
    c = controller()
    out = c.update(AttitudeSetpoint(0.0, 0.1, 0.0, 0.0, math.nan, 0.6), estimate(0.0, 0.0, 0.0))
    assert out.roll_rad_s == pytest.approx(6.5 * 2 * math.sin(0.05), rel=1e-9)
    assert abs(out.pitch_rad_s) < 1e-12 and abs(out.yaw_rad_s) < 1e-12
    assert out.thrust == 0.6 and out.timestamp_s == 1.0
    # A pure heading error: weighted down by MC_YAW_WEIGHT, its gain divided by it: still MC_YAW_P per rad.
    out = c.update(AttitudeSetpoint(0.0, 0.0, 0.0, 0.2, math.nan, 0.5), estimate(0.0, 0.0, 0.0))
    assert out.yaw_rad_s == pytest.approx(2.8 / 0.4 * 2 * math.sin(0.4 * 0.1), rel=1e-9)
    assert abs(out.roll_rad_s) < 1e-12 and abs(out.pitch_rad_s) < 1e-12


def test_quat_a_heading_error_about_the_thrust_axis_asks_no_tilt_rates():
    """Tilted 20 deg, the setpoint the same tilt (about the present heading, as the cascade gives it) with the
    heading 1 rad off: only r (a turn about the thrust axis), where the Euler loop turns about the vertical and so
    also asks a pitch rate."""
    from autopilot.control.attitude import AttitudeController
    from autopilot.control.attitude_quat import _thrust_axis, desired_attitude

    q_est = quaternion_from_euler(20 * DEG, 0.0, 0.0)
    q_sp = desired_attitude(20 * DEG, 0.0, 0.0, 1.0)
    assert _thrust_axis(q_sp) == pytest.approx(_thrust_axis(q_est), abs=1e-12)  # the tilt kept, turned about it
    theta = angle_between(q_est, q_sp)
    sp = AttitudeSetpoint(0.0, 20 * DEG, 0.0, 1.0, math.nan, 0.5)
    out = controller().update(sp, estimate(20 * DEG, 0.0, 0.0))
    assert abs(out.roll_rad_s) < 1e-9 and abs(out.pitch_rad_s) < 1e-9
    assert out.yaw_rad_s == pytest.approx(2.8 / 0.4 * 2 * math.sin(0.4 * theta / 2), rel=1e-9)
    euler = AttitudeController(6.5, 6.5, 2.8, 220 * DEG, 220 * DEG, 200 * DEG, 0.4).update(sp, estimate(20 * DEG, 0, 0))
    assert abs(euler.pitch_rad_s) > 0.1


def test_quat_the_heading_setpoint_is_slewed_at_mpc_yawrauto_max():
    """A 180 deg heading step (a goto's): the setpoint turns at MPC_YAWRAUTO_MAX from the present heading, so the
    yaw rate asked is the slewed error's, not the whole step's."""
    slew = 45 * DEG
    c = QuaternionAttitudeController(6.5, 6.5, 2.8, 220 * DEG, 220 * DEG, 200 * DEG, 0.4, slew)
    sp = AttitudeSetpoint(0.0, 0.0, 0.0, math.pi, math.nan, 0.5)
    first = c.update(sp, estimate(0.0, 0.0, 0.0)._replace(timestamp_s=10.0))
    assert abs(first.yaw_rad_s) < 1e-12  # the setpoint starts at the present heading
    out = c.update(sp, estimate(0.0, 0.0, 0.0)._replace(timestamp_s=10.1))  # 0.1 s later, not turned yet
    assert out.yaw_rad_s == pytest.approx(2.8 / 0.4 * 2 * math.sin(0.4 * slew * 0.1 / 2), rel=1e-9)
    c.reset()
    stepped = QuaternionAttitudeController(6.5, 6.5, 2.8, 220 * DEG, 220 * DEG, 200 * DEG, 0.4)
    assert stepped.update(sp, estimate(0.0, 0.0, 0.0)).yaw_rad_s == pytest.approx(200 * DEG)  # unslewed: limited


def test_quat_yaw_rate_feed_forward_turns_about_the_vertical():
    c = controller()
    out = c.update(AttitudeSetpoint(0.0, 0.0, 0.0, math.nan, 0.5, 0.5), estimate(0.0, 0.0, 0.7))
    assert (out.roll_rad_s, out.pitch_rad_s) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert out.yaw_rad_s == pytest.approx(0.5)
    # Banked 30 deg, holding the bank: the vertical seen from the body has a pitch part.
    roll = 30 * DEG
    out = c.update(AttitudeSetpoint(0.0, roll, 0.0, math.nan, 0.5, 0.5), estimate(roll, 0.0, 0.0))
    assert out.pitch_rad_s == pytest.approx(0.5 * math.sin(roll), rel=1e-6)
    assert out.yaw_rad_s == pytest.approx(0.5 * math.cos(roll), rel=1e-6)


def test_quat_upside_down_and_refusals():
    c = controller()
    out = c.update(AttitudeSetpoint(0.0, math.pi, 0.0, 0.0, math.nan, 0.5), estimate(0.0, 0.0, 0.0))
    assert all(math.isfinite(v) for v in out[1:4])
    assert abs(out.roll_rad_s) == pytest.approx(220 * DEG)  # the whole error, limited
    last = out
    out = c.update(AttitudeSetpoint(0.0, math.nan, 0.0, 0.0, math.nan, 0.5), estimate(0.0, 0.0, 0.0))
    assert c.rejected == 1 and out[1:4] == last[1:4]
    assert rotation_between((0, 0, 1), (0, 0, -1))[0] == 0.0  # 180 deg: an axis found, not a NaN
