import math

import pytest

from autopilot.control.altitude import AltitudeController
from autopilot.control.position import PositionController
from autopilot.core.messages import LocalPosition, TrajectorySetpoint

NAN = math.nan
DEG = math.pi / 180.0
DT = 0.02


def here(x=0.0, y=0.0, z=-2.0, vx=0.0, vy=0.0, vz=0.0):
    return LocalPosition(0.0, x, y, z, vx, vy, vz, xy_valid=True, z_valid=True)


def pos_controller(kp=0.25, ki=0.0, kd=0.35, i_limit=0.1, tilt_max=30.0 * DEG):
    return PositionController(kp, ki, kd, i_limit, tilt_max)


def tilt_of(roll, pitch):
    return math.acos(math.cos(roll) * math.cos(pitch))


# --- position loop ----------------------------------------------------------------------------------


def test_go_north_at_yaw_zero_is_nose_down():
    roll, pitch = pos_controller().update(TrajectorySetpoint(0.0, x_m=0.1, y_m=0.0), here(), 0.0, DT)
    assert roll == pytest.approx(0.0, abs=1e-12)
    assert pitch == pytest.approx(-0.025)  # kp * 0.1 m, tilted forward


def test_go_east_at_yaw_zero_is_right_side_down():
    roll, pitch = pos_controller().update(TrajectorySetpoint(0.0, x_m=0.0, y_m=0.1), here(), 0.0, DT)
    assert roll == pytest.approx(0.025)
    assert pitch == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "yaw_deg, expected",
    [
        (90.0, (-0.025, 0.0)),  # facing east, north is on the left: roll left
        (180.0, (0.0, 0.025)),  # facing south, north is behind: nose up
        (-90.0, (0.025, 0.0)),  # facing west, north is on the right
    ],
)
def test_go_north_rotated_into_the_heading_frame(yaw_deg, expected):
    roll, pitch = pos_controller().update(TrajectorySetpoint(0.0, x_m=0.1, y_m=0.0), here(), yaw_deg * DEG, DT)
    assert (roll, pitch) == pytest.approx(expected, abs=1e-12)


def test_combined_tilt_limited_keeping_the_direction():
    tilt_max = 20.0 * DEG
    pc = pos_controller(tilt_max=tilt_max)
    roll, pitch = pc.update(TrajectorySetpoint(0.0, x_m=100.0, y_m=100.0), here(), 0.0, DT)
    assert tilt_of(roll, pitch) == pytest.approx(tilt_max)
    # The thrust axis leans north-east: forward and right parts equal.
    forward, right = -math.sin(pitch) * math.cos(roll), math.sin(roll)
    assert forward == pytest.approx(right) and forward > 0.0


def test_larger_tilts_are_exact_not_small_angle():
    pc = pos_controller(kp=1.0, tilt_max=60.0 * DEG)
    roll, pitch = pc.update(TrajectorySetpoint(0.0, x_m=0.5, y_m=0.5), here(), 0.0, DT)
    demand = math.hypot(0.5, 0.5)
    assert tilt_of(roll, pitch) == pytest.approx(demand)
    assert roll != pytest.approx(-pitch)  # at 40 deg the Euler angles are no longer equal


def test_velocity_feed_forward_and_d_on_velocity():
    pc = pos_controller()
    sp = TrajectorySetpoint(0.0, x_m=0.0, y_m=0.0, vx_m_s=0.2)
    roll, pitch = pc.update(sp, here(), 0.0, DT)
    assert pitch == pytest.approx(-0.35 * 0.2)  # asked to move north, standing: lean forward
    roll, pitch = pc.update(sp, here(vx=0.2), 0.0, DT)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)  # moving as asked: nothing to do
    roll, pitch = pc.update(TrajectorySetpoint(0.0, x_m=0.0, y_m=0.0), here(vy=0.1), 0.0, DT)
    assert roll == pytest.approx(-0.035)  # drifting east with no feed-forward: lean west


def test_pure_velocity_control_keeps_the_learned_integral():
    pc = pos_controller(ki=0.5)
    for _ in range(10):
        pc.update(TrajectorySetpoint(0.0, x_m=0.1, y_m=0.0), here(), 0.0, DT)
    trim = pc.north.i_term
    assert trim == pytest.approx(10 * 0.5 * 0.1 * DT)
    for _ in range(10):
        roll, pitch = pc.update(TrajectorySetpoint(0.0, vx_m_s=0.2, vy_m_s=0.0), here(x=50.0), 0.0, DT)
    assert pc.north.i_term == trim
    assert pitch == pytest.approx(-(0.35 * 0.2 + trim))  # position (50 m off) plays no part


def test_axis_without_setpoints_is_not_controlled():
    pc = pos_controller(ki=0.5)
    for _ in range(10):
        pc.update(TrajectorySetpoint(0.0, x_m=1.0, y_m=1.0), here(), 0.0, DT)
    roll, pitch = pc.update(TrajectorySetpoint(0.0, x_m=1.0), here(vy=3.0), 0.0, DT)
    assert roll == pytest.approx(0.0, abs=1e-12)
    assert pc.east.i_term == 0.0 and pc.north.i_term > 0.0


def test_position_integrator_stops_at_the_combined_tilt_limit():
    pc = pos_controller(kp=1.0, ki=1.0, i_limit=1.0, tilt_max=0.3)
    sp = TrajectorySetpoint(0.0, x_m=0.25, y_m=0.25)  # each axis 0.25 rad, together 0.354 > 0.3
    for _ in range(100):
        roll, pitch = pc.update(sp, here(), 0.0, DT)
    assert tilt_of(roll, pitch) == pytest.approx(0.3)
    # One step integrated before the limit was seen, none after.
    assert pc.north.i_term == pytest.approx(0.25 * DT)
    assert pc.east.i_term == pytest.approx(0.25 * DT)


def test_non_finite_heading_refused():
    pc = pos_controller()
    good = pc.update(TrajectorySetpoint(0.0, x_m=0.1, y_m=0.0), here(), 0.0, DT)
    assert pc.update(TrajectorySetpoint(0.0, x_m=5.0, y_m=0.0), here(), NAN, DT) == good
    assert pc.rejected == 1


# --- altitude loop ----------------------------------------------------------------------------------


def alt_controller(kp=0.25, ki=0.0, kd=0.25, i_limit=0.2, hover=0.6, tmin=0.08, tmax=0.95):
    return AltitudeController(kp, ki, kd, i_limit, hover, tmin, tmax)


def test_at_setpoint_hover_thrust():
    assert alt_controller().update(-2.0, -2.0, 0.0, DT) == pytest.approx(0.6)


def test_below_setpoint_more_thrust_above_less():
    ac = alt_controller()
    assert ac.update(-2.0, -1.6, 0.0, DT) == pytest.approx(0.6 + 0.25 * 0.4)  # z > z_sp: too low
    assert ac.update(-2.0, -2.4, 0.0, DT) == pytest.approx(0.6 - 0.25 * 0.4)


def test_sinking_gives_more_thrust():
    ac = alt_controller()
    assert ac.update(-2.0, -2.0, 0.5, DT) == pytest.approx(0.6 + 0.25 * 0.5)  # vz down positive
    assert ac.update(-2.0, -2.0, 0.0, DT, vz_sp=0.5) == pytest.approx(0.6 - 0.25 * 0.5)  # asked to descend


def test_tilt_compensation_and_its_bound():
    ac = alt_controller()
    roll, pitch = 25.0 * DEG, -15.0 * DEG
    thrust = ac.update(-2.0, -2.0, 0.0, DT, roll=roll, pitch=pitch)
    assert thrust == pytest.approx(0.6 / (math.cos(roll) * math.cos(pitch)))
    light = alt_controller(hover=0.4)
    assert light.update(-2.0, -2.0, 0.0, DT, roll=80.0 * DEG) == pytest.approx(0.4 / 0.5)  # bound at 60 deg
    assert light.update(-2.0, -2.0, 0.0, DT, roll=60.0 * DEG, pitch=60.0 * DEG) == pytest.approx(0.4 / 0.5)


def test_climb_rate_control_when_z_setpoint_is_nan():
    ac = alt_controller()
    assert ac.update(NAN, -2.0, 0.0, DT, vz_sp=-1.0) == pytest.approx(0.6 + 0.25 * 1.0)
    assert ac.update(NAN, -50.0, -1.0, DT, vz_sp=-1.0) == pytest.approx(0.6)  # climbing as asked
    assert ac.update(NAN, -2.0, 0.2, DT) == pytest.approx(0.6 + 0.25 * 0.2)  # both NaN: hold climb rate 0


def test_thrust_limits_without_windup():
    ac = alt_controller(ki=0.5)
    for _ in range(500):  # 10 s, 10 m too low
        assert ac.update(-12.0, -2.0, 0.0, DT) == 0.95
    assert ac.pid.i_term == 0.0
    # Back 0.1 m from the setpoint: the thrust leaves the limit on the first step.
    assert ac.update(-12.0, -11.9, 0.0, DT) == pytest.approx(0.6 + 0.025 + 0.5 * 0.1 * DT)
    for _ in range(50):
        assert ac.update(-2.0, -12.0, 0.0, DT) == 0.08


def test_thrust_limit_holds_when_tilted():
    ac = alt_controller(ki=1.0)
    for _ in range(200):
        thrust = ac.update(-12.0, -2.0, 0.0, DT, roll=30.0 * DEG)
    assert thrust == 0.95
    assert ac.pid.output == pytest.approx(0.95 * math.cos(30.0 * DEG))


def test_integral_trims_a_wrong_hover_estimate():
    ac = alt_controller(ki=0.5)
    for _ in range(50):
        ac.update(-2.0, -1.9, 0.0, DT)
    assert ac.pid.i_term == pytest.approx(50 * 0.5 * 0.1 * DT)


def test_mixer_collective_flag_stops_the_integrator():
    ac = alt_controller(ki=0.5)
    ac.set_saturation(up=True, down=False)
    for _ in range(50):
        ac.update(-2.0, -1.9, 0.0, DT)
    assert ac.pid.i_term == 0.0


def test_altitude_non_finite_refused():
    ac = alt_controller()
    assert ac.update(-2.0, NAN, 0.0, DT) == 0.6  # before any good update: hover
    good = ac.update(-2.0, -1.9, 0.0, DT)
    assert ac.update(-2.0, -1.9, 0.0, DT, roll=NAN) == good
    assert ac.update(-2.0, -1.9, math.inf, DT) == good
    assert ac.rejected == 3


def test_altitude_gains_checked():
    with pytest.raises(ValueError):
        alt_controller(hover=0.99)


# --- the whole cascade on a toy rigid body: every sign in the chain must agree ------------------------


def test_cascade_flies_a_rigid_body_quad_to_a_point_and_heading():
    from autopilot.control.attitude import AttitudeController
    from autopilot.control.mixer import Mixer, thrust_from_command
    from autopilot.control.pid import PidGains
    from autopilot.control.rate import RateController
    from autopilot.core.messages import AttitudeEstimate, AttitudeSetpoint

    mass, g, ixx, izz = 1.5, 9.81, 0.0458929, 0.0977  # the paper's Ardrone
    f_max, arm, k_yaw = mass * g / 4.0 / 0.6, 0.13, 0.016  # hovers at 0.6; arm as seen from x and y
    attitude = AttitudeController(6.5, 6.5, 2.8, 220.0 * DEG, 220.0 * DEG, 200.0 * DEG)
    rate_gains = PidGains(0.15, 0.2, 0.003, 0.3)
    rates = RateController(rate_gains, rate_gains, PidGains(0.6, 0.3, 0.0, 0.3), d_cutoff_hz=30.0)
    mixer = Mixer(1.0)
    position = pos_controller(ki=0.01)
    altitude = alt_controller(ki=0.08)

    x = y = vx = vy = vz = roll = pitch = p = q = r = 0.0
    z, yaw = -2.0, 0.5
    sp = TrajectorySetpoint(0.0, x_m=2.0, y_m=-1.0, z_m=-3.0, yaw_rad=-2.0)
    dt, sat = 0.004, None
    for k in range(3750):  # 15 s (the altitude integral settles slowly); outer loops at a fifth of the rate
        if k % 5 == 0:
            roll_sp, pitch_sp = position.update(sp, here(x, y, z, vx, vy, vz), yaw, 5 * dt)
            thrust = altitude.update(sp.z_m, z, vz, 5 * dt, roll=roll, pitch=pitch)
        est = AttitudeEstimate(k * dt, 1.0, 0.0, 0.0, 0.0, roll, pitch, yaw, p, q, r)
        rate_sp = attitude.update(AttitudeSetpoint(0.0, roll_sp, pitch_sp, sp.yaw_rad, 0.0, thrust), est)
        motors, sat = mixer.mix(rates.update(rate_sp, p, q, r, dt, sat))
        fl, fr, rr, rl = (thrust_from_command(u, 1.0) * f_max for u in motors[1:])
        # Body rates (FRD), then the ZYX Euler kinematics, then translation in NED.
        p += dt * (arm * (fl + rl - fr - rr) - (izz - ixx) * q * r) / ixx
        q += dt * (arm * (fl + fr - rr - rl) - (ixx - izz) * p * r) / ixx
        r += dt * k_yaw * (fr + rl - fl - rr) / izz
        cr, sr, cp, sp_ = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        roll += dt * (p + (q * sr + r * cr) * sp_ / cp)
        pitch += dt * (q * cr - r * sr)
        yaw += dt * (q * sr + r * cr) / cp
        total = (fl + fr + rr + rl) / mass
        cy, sy = math.cos(yaw), math.sin(yaw)
        vx -= dt * (cy * sp_ * cr + sy * sr) * total
        vy -= dt * (sy * sp_ * cr - cy * sr) * total
        vz += dt * (g - cp * cr * total)
        x, y, z = x + dt * vx, y + dt * vy, z + dt * vz

    assert (x, y, z) == pytest.approx((2.0, -1.0, -3.0), abs=0.1)
    assert math.remainder(yaw + 2.0, 2.0 * math.pi) == pytest.approx(0.0, abs=1.0 * DEG)
    assert abs(roll) < 1.0 * DEG and abs(pitch) < 1.0 * DEG
    assert math.hypot(vx, vy) < 0.05


# --- altitude first: the tilt limit keeps the vertical thrust (PX4's MPC_THR_XY_MARG) -----------------


def keeping_controller(tilt_max=30.0 * DEG, thrust_max=0.95, margin=0.3):
    return PositionController(1.0, 0.0, 0.0, 0.1, tilt_max, thrust_max, margin)


FAR_NORTH = TrajectorySetpoint(0.0, x_m=10.0, y_m=0.0)  # 10 rad of demand: always cut


def test_at_hover_thrust_the_tilt_limit_is_mpc_tiltmax_air():
    pc = keeping_controller()
    roll, pitch = pc.update(FAR_NORTH, here(), 0.0, DT, thrust_z=0.6)
    assert tilt_of(roll, pitch) == pytest.approx(30.0 * DEG)
    assert pc.tilt_limit == pytest.approx(30.0 * DEG)
    roll, pitch = pc.update(FAR_NORTH, here(), 0.0, DT)  # no vertical demand: the same
    assert tilt_of(roll, pitch) == pytest.approx(30.0 * DEG)


def test_a_large_vertical_demand_leaves_horizontal_only_what_is_left():
    pc = keeping_controller()
    # 0.85 of the 0.95 goes to the vertical: tan(tilt) = sqrt(0.95^2 - 0.85^2) / 0.85, 26.6 deg.
    roll, pitch = pc.update(FAR_NORTH, here(), 0.0, DT, thrust_z=0.85)
    tilt = tilt_of(roll, pitch)
    assert tilt == pytest.approx(math.atan2(math.sqrt(0.95**2 - 0.85**2), 0.85))
    assert 0.85 / math.cos(tilt) == pytest.approx(0.95)  # the vertical demand still fits under MPC_THR_MAX
    assert pitch < 0.0 and roll == pytest.approx(0.0, abs=1e-12)  # still toward the demand


def test_a_vertical_demand_above_full_thrust_keeps_the_horizontal_margin():
    pc = keeping_controller()
    for thrust_z in (0.95, 1.3, 5.0):
        roll, pitch = pc.update(FAR_NORTH, here(), 0.0, DT, thrust_z=thrust_z)
        tilt = tilt_of(roll, pitch)
        # At full collective: 0.3 horizontal, sqrt(0.95^2 - 0.3^2) = 0.901 vertical (18.4 deg).
        assert 0.95 * math.sin(tilt) == pytest.approx(0.3)
        assert 0.95 * math.cos(tilt) == pytest.approx(math.sqrt(0.95**2 - 0.3**2))
    # No margin: vertical takes it all, no tilt at all.
    roll, pitch = keeping_controller(margin=0.0).update(FAR_NORTH, here(), 0.0, DT, thrust_z=1.3)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)


def test_a_small_horizontal_demand_inside_the_margin_is_not_cut():
    pc = keeping_controller()
    sp = TrajectorySetpoint(0.0, x_m=0.0, y_m=5.0 * DEG)  # kp 1: 5 deg east
    roll, pitch = pc.update(sp, here(), 0.0, DT, thrust_z=1.3)
    assert tilt_of(roll, pitch) == pytest.approx(5.0 * DEG)
    assert roll > 0.0


def test_position_integrator_stops_at_the_vertical_keeping_limit():
    pc = PositionController(1.0, 1.0, 0.0, 1.0, 30.0 * DEG, 0.95, 0.3)
    sp = TrajectorySetpoint(0.0, x_m=0.4, y_m=0.0)  # 23 deg: inside MPC_TILTMAX_AIR, beyond the margin's 18.4
    for _ in range(100):
        roll, pitch = pc.update(sp, here(), 0.0, DT, thrust_z=1.2)
    assert tilt_of(roll, pitch) == pytest.approx(math.asin(0.3 / 0.95))
    assert pc.north.i_term == pytest.approx(0.4 * DT)  # integrated before the cut was seen, never after


def test_thrust_limits_checked():
    with pytest.raises(ValueError):
        keeping_controller(thrust_max=1.2)
    with pytest.raises(ValueError):
        keeping_controller(thrust_max=0.5, margin=0.6)


def test_altitude_vertical_demand_is_before_the_limits():
    ac = alt_controller()
    assert ac.vertical_demand == pytest.approx(0.6)
    assert ac.update(-12.0, -2.0, 0.0, DT) == 0.95  # 10 m too low: thrust at its limit...
    assert ac.vertical_demand == pytest.approx(0.6 + 0.25 * 10.0)  # ...the demand is what it would take
    ac.update(-2.0, -2.0, 0.0, DT, roll=20.0 * DEG)
    assert ac.vertical_demand == pytest.approx(0.6)  # vertical: the tilt's share is not in it
