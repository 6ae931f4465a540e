import math

import pytest

from autopilot.control.attitude import AttitudeController, wrap_pi
from autopilot.control.mixer import Mixer, MixerSaturation
from autopilot.control.pid import PidGains
from autopilot.control.rate import RateController
from autopilot.core.messages import AttitudeEstimate, AttitudeSetpoint, RateSetpoint, TorqueSetpoint

NAN = math.nan
DEG = math.pi / 180.0


def rate_controller(**kw):
    gains = dict(
        roll=PidGains(0.15, 0.2, 0.003, 0.3),
        pitch=PidGains(0.15, 0.2, 0.003, 0.3),
        yaw=PidGains(0.6, 0.3, 0.0, 0.3),
    )
    gains.update(kw)
    return RateController(**gains)


# --- rate loop ----------------------------------------------------------------------------------------


def test_rate_error_signs_and_thrust_pass_through():
    rc = rate_controller()
    out = rc.update(RateSetpoint(3.0, 1.0, -2.0, 0.5, 0.42), 0.0, 0.0, 0.0, 0.004)
    assert isinstance(out, TorqueSetpoint)
    assert (out.timestamp_s, out.thrust) == (3.0, 0.42)
    # P plus one step of I
    assert out.roll == pytest.approx(0.15 * 1.0 + 0.2 * 1.0 * 0.004)
    assert out.pitch == pytest.approx(0.15 * -2.0 + 0.2 * -2.0 * 0.004)
    assert out.yaw == pytest.approx(0.6 * 0.5 + 0.3 * 0.5 * 0.004)


def test_rolling_faster_than_asked_gives_negative_torque():
    rc = rate_controller()
    out = rc.update(RateSetpoint(0.0, 0.0, 0.0, 0.0, 0.5), 1.0, 0.0, 0.0, 0.004)
    assert out.roll < 0.0 and out.pitch == 0.0 and out.yaw == 0.0


def test_torques_limited():
    rc = rate_controller(torque_limit=0.4)
    out = rc.update(RateSetpoint(0.0, 50.0, -50.0, 50.0, 0.5), 0.0, 0.0, 0.0, 0.004)
    assert (out.roll, out.pitch, out.yaw) == (0.4, -0.4, 0.4)


def test_gyro_derivative_goes_through_the_cutoff():
    rc = RateController(
        roll=PidGains(0.0, 0.0, 0.01, 0.0), pitch=PidGains(0, 0, 0, 0), yaw=PidGains(0, 0, 0, 0), d_cutoff_hz=30.0
    )
    sp = RateSetpoint(0.0, 0.0, 0.0, 0.0, 0.5)
    rc.update(sp, 0.0, 0.0, 0.0, 0.004)
    out = rc.update(sp, 0.1, 0.0, 0.0, 0.004)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 30.0 * 0.004)
    assert out.roll == pytest.approx(-0.01 * alpha * 0.1 / 0.004)


def test_mixer_saturation_stops_only_the_saturated_axis_integrator():
    rc = rate_controller()
    sp = RateSetpoint(0.0, 1.0, 1.0, 0.0, 0.5)
    sat = MixerSaturation(roll_pos=True)
    for _ in range(100):
        rc.update(sp, 0.0, 0.0, 0.0, 0.004, saturation=sat)
    assert rc.roll.i_term == 0.0
    assert rc.pitch.i_term == pytest.approx(0.2 * 1.0 * 0.4)
    rc.update(sp, 0.0, 0.0, 0.0, 0.004)  # no report: no saturation
    assert rc.roll.i_term == pytest.approx(0.2 * 0.004)


def test_rate_loop_and_mixer_close_the_anti_windup_loop():
    rc, mixer = rate_controller(), Mixer()
    sat = None
    # Within each PID's own limit, but together more roll and pitch than the motors can give.
    sp = RateSetpoint(0.0, 2.5, 2.5, 0.0, 0.5)
    for _ in range(250):
        torque = rc.update(sp, 0.0, 0.0, 0.0, 0.004, saturation=sat)
        _, sat = mixer.mix(torque)
    assert sat.roll_pos and sat.pitch_pos
    assert abs(torque.roll) < 1.0
    # Integrated once, before the first report; without it, 1 s of this error would reach the 0.3 limit.
    assert rc.roll.i_term == pytest.approx(0.2 * 2.5 * 0.004)
    assert rc.pitch.i_term == pytest.approx(0.2 * 2.5 * 0.004)


def test_rate_reset_clears_integrators():
    rc = rate_controller()
    for _ in range(10):
        rc.update(RateSetpoint(0.0, 1.0, 1.0, 1.0, 0.5), 0.0, 0.0, 0.0, 0.004)
    rc.reset()
    assert (rc.roll.i_term, rc.pitch.i_term, rc.yaw.i_term) == (0.0, 0.0, 0.0)


# --- angle loop ---------------------------------------------------------------------------------------


def att(roll=0.0, pitch=0.0, yaw=0.0, t=7.0):
    return AttitudeEstimate(t, 1.0, 0.0, 0.0, 0.0, roll, pitch, yaw, 0.0, 0.0, 0.0)


def att_sp(roll=0.0, pitch=0.0, yaw=NAN, yaw_rate=0.0, thrust=0.5):
    return AttitudeSetpoint(0.0, roll, pitch, yaw, yaw_rate, thrust)


def attitude_controller(rate_max=220.0 * DEG, yaw_rate_max=200.0 * DEG):
    return AttitudeController(6.5, 6.0, 2.8, rate_max, rate_max, yaw_rate_max)


def test_angle_error_signs_level():
    ac = attitude_controller()
    out = ac.update(att_sp(roll=0.1, pitch=-0.05, thrust=0.33), att())
    assert isinstance(out, RateSetpoint)
    assert (out.timestamp_s, out.thrust) == (7.0, 0.33)
    assert (out.roll_rad_s, out.pitch_rad_s, out.yaw_rad_s) == pytest.approx((0.65, -0.3, 0.0))
    out = ac.update(att_sp(), att(roll=0.1, pitch=-0.05))
    assert (out.roll_rad_s, out.pitch_rad_s) == pytest.approx((-0.65, 0.3), abs=0.01)


def test_rates_limited():
    ac = attitude_controller(rate_max=1.0, yaw_rate_max=0.5)
    out = ac.update(att_sp(roll=1.0, pitch=-1.0, yaw_rate=3.0), att())
    assert (out.roll_rad_s, out.pitch_rad_s, out.yaw_rad_s) == (1.0, -1.0, 0.5)
    out = ac.update(att_sp(roll=-1.0, pitch=1.0, yaw=-2.5), att(yaw=1.0))
    assert (out.roll_rad_s, out.pitch_rad_s, out.yaw_rad_s) == (-1.0, 1.0, 0.5)  # -3.5 rad wraps to +2.78


def test_heading_error_wraps_across_pi():
    ac = attitude_controller()
    out = ac.update(att_sp(yaw=179.0 * DEG), att(yaw=-179.0 * DEG))
    assert out.yaw_rad_s == pytest.approx(2.8 * -2.0 * DEG)  # 2 deg to the left, not 358 to the right
    out = ac.update(att_sp(yaw=-179.0 * DEG), att(yaw=179.0 * DEG))
    assert out.yaw_rad_s == pytest.approx(2.8 * 2.0 * DEG)
    assert wrap_pi(3.0 * math.pi / 2.0) == pytest.approx(-math.pi / 2.0)
    assert abs(wrap_pi(-7.0 * math.pi)) == pytest.approx(math.pi)
    assert wrap_pi(0.25 + 4.0 * math.pi) == pytest.approx(0.25)


def test_heading_hold_adds_feed_forward_and_rate_mode_ignores_heading():
    ac = attitude_controller()
    out = ac.update(att_sp(yaw=0.3, yaw_rate=0.2), att(yaw=0.1))
    assert out.yaw_rad_s == pytest.approx(2.8 * 0.2 + 0.2)
    out = ac.update(att_sp(yaw=NAN, yaw_rate=0.2), att(yaw=0.1))
    assert out.yaw_rad_s == pytest.approx(0.2)
    out = ac.update(att_sp(yaw=NAN, yaw_rate=0.2), att(yaw=NAN))  # no heading estimate needed here
    assert out.yaw_rad_s == pytest.approx(0.2)
    out = ac.update(att_sp(yaw=0.5, yaw_rate=NAN), att(yaw=0.5))
    assert out.yaw_rad_s == 0.0


def test_yaw_rate_while_tilted_turns_about_the_vertical():
    ac = attitude_controller()
    roll, pitch = 20.0 * DEG, -15.0 * DEG
    out = ac.update(att_sp(roll=roll, pitch=pitch, yaw_rate=1.0), att(roll=roll, pitch=pitch))
    # The world's vertical seen in the body frame: the third row of R(body->NED).
    vertical = (-math.sin(pitch), math.sin(roll) * math.cos(pitch), math.cos(roll) * math.cos(pitch))
    assert (out.roll_rad_s, out.pitch_rad_s, out.yaw_rad_s) == pytest.approx(vertical)


def test_pitch_correction_while_rolled_maps_into_q_and_r():
    ac = attitude_controller()
    roll = 30.0 * DEG
    out = ac.update(att_sp(roll=roll, pitch=0.1), att(roll=roll))
    # The pitch (Euler) axis is the body y axis seen after roll: (0, cos(roll), -sin(roll)).
    assert (out.roll_rad_s, out.pitch_rad_s, out.yaw_rad_s) == pytest.approx(
        (0.0, 0.6 * math.cos(roll), -0.6 * math.sin(roll))
    )


def test_non_finite_attitude_refused_with_last_rates():
    ac = attitude_controller()
    good = ac.update(att_sp(roll=0.1), att())
    out = ac.update(att_sp(roll=0.1, thrust=0.7), att(roll=NAN))
    assert (out.roll_rad_s, out.pitch_rad_s, out.yaw_rad_s) == (good.roll_rad_s, good.pitch_rad_s, good.yaw_rad_s)
    assert out.thrust == 0.7
    ac.update(att_sp(yaw=1.0), att(yaw=math.inf))
    assert ac.rejected == 2


def test_attitude_set_gains():
    ac = attitude_controller()
    ac.set_gains(1.0, 2.0, 3.0, 10.0, 10.0, 10.0)
    out = ac.update(att_sp(roll=0.1, pitch=0.1, yaw=0.1), att())
    assert (out.roll_rad_s, out.pitch_rad_s, out.yaw_rad_s) == pytest.approx((0.1, 0.2, 0.3))
    with pytest.raises(ValueError):
        ac.set_gains(-1.0, 2.0, 3.0, 10.0, 10.0, 10.0)


# --- yaw comes last: the heading loop cannot tip the vehicle -------------------------------------------


def att_rates(roll=0.0, pitch=0.0, yaw=0.0, p=0.0, q=0.0, r=0.0):
    return AttitudeEstimate(7.0, 1.0, 0.0, 0.0, 0.0, roll, pitch, yaw, p, q, r)


def yaw_last_controller(yaw_weight=0.4, yaw_acc=60.0 * DEG):
    return AttitudeController(6.5, 6.5, 2.8, 220.0 * DEG, 220.0 * DEG, 200.0 * DEG, yaw_weight, yaw_acc)


def test_heading_step_while_banked_asks_little_pitch_or_roll_rate():
    """The issue's failure: a 180 deg heading step at 30 deg of roll. The Euler yaw rate wanted used to be
    2.8 * pi = 8.8 rad/s, limited only as body r after the map, so q got sin(30 deg) * 8.8 -> the 3.8 rad/s
    pitch-rate limit while the yaw motors could not turn it at all: the vehicle pitched over."""
    roll = 30.0 * DEG
    sp = att_sp(roll=roll, yaw=math.pi - 0.01)
    for ac in (attitude_controller(), yaw_last_controller()):
        out = ac.update(sp, att_rates(roll=roll))  # not yet turning
        # The turn asked runs at most 1 rad/s ahead of the turn flown (0 here): its p and q parts too.
        assert abs(out.pitch_rad_s) <= math.sin(roll) * 1.0 + 1e-12
        assert abs(out.roll_rad_s) <= 1e-12
        assert out.yaw_rad_s == pytest.approx(math.cos(roll) * 1.0)
        # Turning already at 1.5 rad/s about the vertical: the rate asked may lead that by 1 rad/s.
        flying = att_rates(roll=roll, q=math.sin(roll) * 1.5, r=math.cos(roll) * 1.5)
        out = ac.update(sp, flying)
        assert out.pitch_rad_s == pytest.approx(math.sin(roll) * 2.5)
        assert out.yaw_rad_s == pytest.approx(math.cos(roll) * 2.5)


def test_euler_yaw_rate_is_limited_before_the_map():
    ac = AttitudeController(6.5, 6.5, 2.8, 10.0, 10.0, 0.5)
    roll = 30.0 * DEG
    # Turning as fast as asked (no lead limit acting): the whole turn, its p and q parts too, is capped.
    out = ac.update(att_sp(roll=roll, yaw_rate=3.0), att_rates(roll=roll, q=math.sin(roll) * 3.0,
                                                              r=math.cos(roll) * 3.0))
    assert out.pitch_rad_s == pytest.approx(math.sin(roll) * 0.5)
    assert out.yaw_rad_s == pytest.approx(math.cos(roll) * 0.5)


def test_heading_weight_drops_with_the_roll_pitch_error():
    ac = yaw_last_controller(yaw_weight=0.4)
    assert ac.heading_weight(0.0, 0.0) == 1.0
    assert ac.heading_weight(10.0 * DEG, 0.0) == pytest.approx(0.7)  # half-way at 10 deg
    assert ac.heading_weight(6.0 * DEG, -8.0 * DEG) == pytest.approx(0.7)  # the tilt error as a whole
    assert ac.heading_weight(60.0 * DEG, 0.0) == pytest.approx(0.4 + 0.6 / 37.0)
    assert yaw_last_controller(yaw_weight=1.0).heading_weight(60.0 * DEG, 0.0) == 1.0
    # In the loop: a 5 deg heading error alone gets the full gain, with 20 deg of roll error a third less.
    alone = ac.update(att_sp(yaw=5.0 * DEG), att_rates())
    assert alone.yaw_rad_s == pytest.approx(2.8 * 5.0 * DEG)
    busy = ac.update(att_sp(roll=20.0 * DEG, yaw=5.0 * DEG), att_rates())
    assert busy.yaw_rad_s == pytest.approx(2.8 * 5.0 * DEG * (0.4 + 0.6 / 5.0))


def test_heading_law_is_linear_near_the_heading_and_stoppable_beyond():
    ac = yaw_last_controller(yaw_acc=60.0 * DEG)
    acc, kp = 60.0 * DEG, 2.8
    linear = acc / kp**2  # 7.65 deg
    for e in (0.0, 1.0 * DEG, -5.0 * DEG, linear):
        assert ac.heading_rate(e) == pytest.approx(kp * e)
    for e in (linear * 1.0001, 30.0 * DEG, 90.0 * DEG, math.pi):
        rate = ac.heading_rate(e)
        assert rate == pytest.approx(math.sqrt(2.0 * acc * (e - 0.5 * linear)))
        assert rate == -ac.heading_rate(-e)
        assert rate * rate <= 2.0 * acc * e  # braking at acc from this rate stops before the heading
        assert rate < kp * e
    # Continuous, with the same slope, where the two meet.
    assert ac.heading_rate(linear * (1 + 1e-9)) == pytest.approx(kp * linear)
    # With no acceleration limit the law is the paper's P everywhere.
    assert attitude_controller().heading_rate(math.pi) == pytest.approx(2.8 * math.pi)


def test_heading_step_on_a_yaw_axis_that_brakes_at_the_planned_rate_does_not_overshoot():
    """A toy yaw axis that accelerates at no more than MPC_YAWRAUTO_ACC (the rate loop gives all it has):
    a 180 deg step settles without passing the heading, where the linear law overshot by ~60 deg."""
    acc = 60.0 * DEG
    for ac, overshoot_max in ((yaw_last_controller(yaw_acc=acc), 1.0 * DEG), (attitude_controller(), None)):
        yaw, r, dt, target, worst = 0.0, 0.0, 0.004, math.pi - 0.01, 0.0
        for _ in range(5000):  # 20 s
            out = ac.update(att_sp(yaw=target), att_rates(yaw=yaw, r=r))
            r += max(-acc * dt, min(acc * dt, (out.yaw_rad_s - r) * dt / 0.05))  # a 50 ms lag, accel-limited
            yaw += r * dt
            worst = max(worst, yaw - target)
        assert yaw == pytest.approx(target, abs=0.5 * DEG)
        if overshoot_max is None:
            assert worst > 20.0 * DEG  # the linear law, for contrast
        else:
            assert worst < overshoot_max


def test_yaw_weight_and_acceleration_checked():
    with pytest.raises(ValueError):
        yaw_last_controller(yaw_weight=1.5)
    with pytest.raises(ValueError):
        yaw_last_controller(yaw_acc=0.0)
