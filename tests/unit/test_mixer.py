import math

import pytest

from autopilot.control.mixer import NO_SATURATION, Mixer, MixerSaturation, command_from_thrust, thrust_from_command
from autopilot.core.messages import TorqueSetpoint


def thrusts(mixer, roll=0.0, pitch=0.0, yaw=0.0, thrust=0.0):
    """Each motor's thrust fraction (FL, FR, RR, RL) and the saturation report."""
    motors, sat = mixer.mix(TorqueSetpoint(1.5, roll, pitch, yaw, thrust))
    fac = mixer.thr_mdl_fac
    return [thrust_from_command(u, fac) for u in motors[1:]], sat


def delivered(t):
    """Torques and thrust the four thrust fractions amount to, by the mixer's own sign table."""
    fl, fr, rr, rl = t
    return (
        (fl - fr - rr + rl) / 4.0,
        (fl + fr - rr - rl) / 4.0,
        (-fl + fr - rr + rl) / 4.0,
        (fl + fr + rr + rl) / 4.0,
    )


def test_all_zero_gives_all_motors_zero():
    motors, sat = Mixer().mix(TorqueSetpoint(2.0, 0.0, 0.0, 0.0, 0.0))
    assert tuple(motors) == (2.0, 0.0, 0.0, 0.0, 0.0)
    assert sat is NO_SATURATION


def test_collective_thrust_through_the_thrust_model():
    motors, _ = Mixer(thr_mdl_fac=0.0).mix(TorqueSetpoint(0.0, 0.0, 0.0, 0.0, 0.5))
    assert tuple(motors[1:]) == pytest.approx((0.5,) * 4)
    motors, _ = Mixer(thr_mdl_fac=1.0).mix(TorqueSetpoint(0.0, 0.0, 0.0, 0.0, 0.5))
    assert tuple(motors[1:]) == pytest.approx((math.sqrt(0.5),) * 4)


@pytest.mark.parametrize(
    "axis, expected",
    [
        ("roll", (0.6, 0.4, 0.4, 0.6)),  # right side down: left motors (FL, RL) push harder
        ("pitch", (0.6, 0.6, 0.4, 0.4)),  # nose up: front motors
        ("yaw", (0.4, 0.6, 0.4, 0.6)),  # nose right: the CCW rotors FR and RL speed up
    ],
)
def test_sign_of_each_axis(axis, expected):
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), thrust=0.5, **{axis: 0.1})
    assert t == pytest.approx(expected)
    assert sat is NO_SATURATION


def test_unsaturated_demand_is_delivered_exactly_with_any_thrust_model():
    for fac in (0.0, 0.4, 1.0):
        t, sat = thrusts(Mixer(thr_mdl_fac=fac), roll=0.05, pitch=-0.08, yaw=0.03, thrust=0.45)
        assert delivered(t) == pytest.approx((0.05, -0.08, 0.03, 0.45))
        assert sat is NO_SATURATION


def test_big_roll_at_high_thrust_keeps_the_differential_and_drops_thrust():
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), roll=0.3, thrust=0.9)
    assert t == pytest.approx((1.0, 0.4, 0.4, 1.0))
    assert delivered(t) == pytest.approx((0.3, 0.0, 0.0, 0.7))
    assert sat == MixerSaturation(thrust_pos=True)


def test_roll_near_idle_lifts_thrust():
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), roll=-0.2, thrust=0.05)
    assert t == pytest.approx((0.0, 0.4, 0.4, 0.0))
    assert sat == MixerSaturation(thrust_neg=True)


def test_roll_and_pitch_too_large_for_the_motors_are_scaled_keeping_their_ratio():
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), roll=0.6, pitch=-0.2, thrust=0.5)
    roll, pitch, yaw, thrust = delivered(t)
    assert (roll, pitch) == pytest.approx((0.375, -0.125))  # scaled by 0.5 / 0.8
    assert thrust == pytest.approx(0.5)
    assert max(t) == pytest.approx(1.0) and min(t) == pytest.approx(0.0)
    assert sat == MixerSaturation(roll_pos=True, pitch_neg=True)


def test_yaw_gets_only_the_headroom_left_after_roll():
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), roll=0.3, yaw=0.5, thrust=0.5)
    # Roll puts FL, RL at 0.8 and FR, RR at 0.2: yaw may raise RL and lower RR by 0.2 only.
    assert delivered(t) == pytest.approx((0.3, 0.0, 0.2, 0.5))
    assert sat == MixerSaturation(yaw_pos=True)
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), roll=0.3, yaw=-0.5, thrust=0.5)
    assert delivered(t) == pytest.approx((0.3, 0.0, -0.2, 0.5))
    assert sat == MixerSaturation(yaw_neg=True)


def test_yaw_at_zero_thrust_is_cut_to_nothing():
    t, sat = thrusts(Mixer(), yaw=0.2, thrust=0.0)
    assert t == [0.0, 0.0, 0.0, 0.0]
    assert sat == MixerSaturation(yaw_pos=True)


def test_thrust_demand_outside_0_1_is_clamped_and_reported():
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), thrust=1.3)
    assert t == pytest.approx((1.0,) * 4)
    assert sat == MixerSaturation(thrust_pos=True)
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), thrust=-0.2)
    assert t == [0.0] * 4
    assert sat == MixerSaturation(thrust_neg=True)


@pytest.mark.parametrize("fac", [0.0, 1e-9, 0.3, 0.7, 1.0])
def test_thrust_model_inversion_round_trip(fac):
    for k in range(101):
        thrust = k / 100.0
        u = command_from_thrust(thrust, fac)
        assert 0.0 <= u <= 1.0
        assert thrust_from_command(u, fac) == pytest.approx(thrust, abs=1e-12)
    assert command_from_thrust(0.25, 1.0) == pytest.approx(0.5)  # quadratic: half speed, quarter thrust
    assert command_from_thrust(-0.1, fac) == 0.0 and command_from_thrust(1.1, fac) == 1.0


def test_non_finite_input_refused_with_last_output():
    mixer = Mixer()
    good = mixer.mix(TorqueSetpoint(0.0, 0.1, 0.0, 0.0, 0.5))
    assert mixer.mix(TorqueSetpoint(0.1, math.nan, 0.0, 0.0, 0.5)) is good
    assert mixer.mix(TorqueSetpoint(0.1, 0.0, 0.0, 0.0, math.inf)) is good
    assert mixer.rejected == 2


def test_bad_thrust_model_factor_refused():
    with pytest.raises(ValueError):
        Mixer(thr_mdl_fac=1.5)
    mixer = Mixer(0.5)
    with pytest.raises(ValueError):
        mixer.configure(-0.1)
    assert mixer.thr_mdl_fac == 0.5


# --- priority order: roll/pitch, then collective, then yaw; yaw never moves the collective --------------


def test_yaw_never_moves_the_collective_at_the_top():
    # PX4 lets yaw lower the thrust by up to 15 %; here altitude wins: yaw gets the 0.05 of headroom left.
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), yaw=0.3, thrust=0.95)
    assert delivered(t) == pytest.approx((0.0, 0.0, 0.05, 0.95))
    assert sat == MixerSaturation(yaw_pos=True)


def test_yaw_is_cut_before_roll_and_pitch_and_before_the_collective():
    # Roll and pitch fit at this collective (spread 0.25 around 0.7); yaw does not: only yaw gives way.
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), roll=0.15, pitch=-0.1, yaw=-0.4, thrust=0.7)
    roll, pitch, yaw, thrust = delivered(t)
    assert (roll, pitch, thrust) == pytest.approx((0.15, -0.1, 0.7))
    assert -0.4 < yaw < 0.0 and max(t) == pytest.approx(1.0)  # all the headroom there was, no more
    assert sat == MixerSaturation(yaw_neg=True)


def test_near_idle_roll_lifts_the_collective_but_yaw_does_not():
    # Air mode for roll and pitch (PX4 MC_AIRMODE 1): the collective rises so the roll is delivered...
    t, sat = thrusts(Mixer(thr_mdl_fac=0.0), roll=0.1, yaw=0.2, thrust=0.02)
    roll, pitch, yaw, thrust = delivered(t)
    assert (roll, thrust) == pytest.approx((0.1, 0.1))
    # ...and yaw gets only what that leaves (0.0 here: two motors sit at zero), never more collective.
    assert yaw == pytest.approx(0.0, abs=1e-12)
    assert sat == MixerSaturation(yaw_pos=True, thrust_neg=True)


@pytest.mark.parametrize("fac", [0.0, 1.0])
def test_priority_order_holds_for_any_demand(fac):
    """Random demands: roll/pitch are delivered whenever they fit the motors' range, the collective
    whenever roll/pitch fit around it, yaw is only ever reduced (same sign), and the collective and the
    roll/pitch delivered do not depend on the yaw asked."""
    import random

    rng = random.Random(1)
    mixer = Mixer(thr_mdl_fac=fac)
    for _ in range(3000):
        roll, pitch, yaw = (rng.uniform(-0.6, 0.6) for _ in range(3))
        thrust = rng.uniform(-0.1, 1.1)
        t, sat = thrusts(mixer, roll, pitch, yaw, thrust)
        d_roll, d_pitch, d_yaw, d_thrust = delivered(t)
        rp = abs(roll) + abs(pitch)
        if rp <= 0.5:
            assert (d_roll, d_pitch) == pytest.approx((roll, pitch), abs=1e-9)
            if rp <= min(thrust, 1.0 - thrust):
                assert d_thrust == pytest.approx(thrust, abs=1e-9)
                assert not (sat.thrust_pos or sat.thrust_neg)
        assert d_yaw * yaw >= -1e-12 and abs(d_yaw) <= abs(yaw) + 1e-9
        if abs(d_yaw) < abs(yaw) - 1e-9:
            assert max(t) >= 1.0 - 1e-9 or min(t) <= 1e-9  # yaw was given all the headroom there was
            assert sat.yaw_pos or sat.yaw_neg
        without_yaw = delivered(thrusts(mixer, roll, pitch, 0.0, thrust)[0])
        assert (d_roll, d_pitch, d_thrust) == pytest.approx((without_yaw[0], without_yaw[1], without_yaw[3]),
                                                              abs=1e-9)


def test_yaw_given_up_delivers_the_collective_a_failed_pair_has_no_room_for():
    # The failed motor's diagonal (FR, RL) spends all its room on the roll/pitch torque: FR - RL = 0.8. With yaw
    # flown, one shared collective had to stay within 1 - 0.4 and the 0.8 asked was cut to 0.6 (the sink on the
    # mission leg); with yaw given up, the healthy pair (FL, RR) takes what the other cannot.
    healthy, failed = Mixer(thr_mdl_fac=0.0), Mixer(thr_mdl_fac=0.0)
    failed.yaw_enabled = False
    ask = dict(roll=-0.2, pitch=0.2, thrust=0.8)
    before, sat_before = thrusts(healthy, **ask)
    assert delivered(before)[3] == pytest.approx(0.6)
    assert sat_before.thrust_pos
    t, sat = thrusts(failed, **ask)
    roll, pitch, _, collective = delivered(t)
    assert (roll, pitch, collective) == pytest.approx((-0.2, 0.2, 0.8))
    assert t == pytest.approx((1.0, 1.0, 1.0, 0.2))
    assert not (sat.thrust_pos or sat.thrust_neg or sat.roll_pos or sat.roll_neg or sat.pitch_pos or sat.pitch_neg)


def test_yaw_given_up_gives_the_most_collective_the_four_can_and_says_so():
    failed = Mixer(thr_mdl_fac=0.0)
    failed.yaw_enabled = False
    t, sat = thrusts(failed, roll=0.1, pitch=0.2, thrust=0.95)  # pairs' torques 0.3 (FL-RR) and 0.1 (FR-RL)
    roll, pitch, _, collective = delivered(t)
    assert (roll, pitch) == pytest.approx((0.1, 0.2))
    assert collective == pytest.approx((1.0 - 0.3 + 1.0 - 0.1) / 2)  # each pair's mean at its own top
    assert max(t) == pytest.approx(1.0) and min(t) >= 0.0
    assert sat.thrust_pos and not sat.thrust_neg  # the altitude loop's anti-windup is told
    # Near idle the same, downwards: the pair with the larger torque holds its mean up, the other comes down.
    t, sat = thrusts(failed, roll=0.1, pitch=0.2, thrust=0.05)
    assert delivered(t)[3] == pytest.approx((0.3 + 0.1) / 2)
    assert min(t) == pytest.approx(0.0)
    assert sat.thrust_neg and not sat.thrust_pos


def test_yaw_given_up_with_room_for_both_pairs_flies_one_collective():
    # The pairs' means differ only where one has no room: otherwise no yaw torque is made (the turn stays slow).
    failed = Mixer(thr_mdl_fac=0.0)
    failed.yaw_enabled = False
    t, sat = thrusts(failed, roll=-0.1, pitch=0.15, thrust=0.55)
    assert delivered(t) == pytest.approx((-0.1, 0.15, 0.0, 0.55))
    assert sat is NO_SATURATION
