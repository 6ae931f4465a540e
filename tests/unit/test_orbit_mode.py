"""The Orbit mode as a pure class: what DO_ORBIT's parameters become (limits, signs, NaN keeping a value), the
approach to the circle, and the setpoint on it (the point at the vehicle's bearing, the tangential velocity, the
heading of each ORBIT_YAW_BEHAVIOUR)."""

from __future__ import annotations

import math

import pytest

from autopilot.core.messages import NAN, AttitudeEstimate, LocalPosition
from autopilot.core.params import Params
from autopilot.modes.base import ModeInputs
from autopilot.modes.orbit import MAX_ACCEL_M_S2, ON_CIRCLE_M, Orbit

DT = 0.02


def inputs(x: float, y: float, z: float = -10.0, yaw: float = 0.0, t: float = 0.0, landed: bool = False):
    att = AttitudeEstimate(t, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, yaw, 0.0, 0.0, 0.0)
    pos = LocalPosition(t, x, y, z, 0.0, 0.0, 0.0, xy_valid=True, z_valid=True)
    return ModeInputs(t, att, pos, None, (0.0, 0.0, 0.0), landed)


@pytest.fixture
def orbit():
    o = Orbit(Params())
    o.enter(inputs(3.0, 4.0, yaw=0.7))
    return o


def test_entering_without_a_command_puts_the_vehicle_on_a_1_m_circle_heading_kept(orbit):
    assert orbit.center == (2.0, 4.0) and orbit.radius_m == 1.0 and orbit.velocity_m_s == 1.0
    assert orbit.z_m == -10.0
    status = orbit.status(5.0)
    assert status.timestamp_s == 5.0 and status.radius_m == 1.0 and (status.x_m, status.y_m) == (2.0, 4.0)


def test_a_command_without_a_centre_on_entering_has_the_vehicle_on_the_circle(orbit):
    orbit.configure(10.0, 2.0, NAN, fresh=True)
    assert orbit.center == (3.0 - 10.0, 4.0)  # the centre radius south of the vehicle
    orbit.configure(-5.0)  # already orbiting: the centre stays, the direction follows the radius's sign
    assert orbit.center == (-7.0, 4.0) and orbit.radius_m == 5.0 and orbit.velocity_m_s == pytest.approx(-2.0)
    assert orbit.status(0.0).radius_m == -5.0


def test_radius_and_speed_are_flown_within_pxs_limits(orbit):
    p = orbit.p
    orbit.configure(0.2, 5.0, NAN, 0.0, 0.0)
    assert orbit.radius_m == 1.0  # at least 1 m
    assert orbit.velocity_m_s == pytest.approx(math.sqrt(MAX_ACCEL_M_S2 * 1.0))  # v^2/r at most 2 m/s^2
    orbit.configure(p["MC_ORBIT_RAD_MAX"] * 3, 50.0)
    assert orbit.radius_m == p["MC_ORBIT_RAD_MAX"]
    assert orbit.velocity_m_s == pytest.approx(10.0)  # PX4's largest orbit speed
    p.set("MPC_XY_VEL_MAX", 4.0)
    orbit.configure(NAN, 9.0)
    assert orbit.velocity_m_s == pytest.approx(4.0)
    orbit.configure(-50.0, NAN)  # the speed kept, the direction the new radius's
    assert orbit.velocity_m_s == pytest.approx(-4.0)


def test_on_the_circle_the_setpoint_is_the_bearing_point_moving_along_the_tangent(orbit):
    orbit.configure(10.0, 2.0, 0, 0.0, 0.0, -10.0)  # clockwise about the origin
    out = orbit.run(inputs(0.0, 10.5, yaw=0.0), DT).trajectory  # east of the centre, 0.5 m outside
    assert not orbit.approaching
    assert (out.x_m, out.y_m, out.z_m) == pytest.approx((0.0, 10.0, -10.0))
    assert (out.vx_m_s, out.vy_m_s) == pytest.approx((-2.0, 0.0))  # clockwise from east: southward
    assert out.yawspeed_rad_s == pytest.approx(0.2)  # v / r, the orbit's angular speed
    # Facing the centre (west) is turned to at MPC_YAWRAUTO_MAX from the heading on entering (0.7 rad): a tick's step.
    assert out.yaw_rad == pytest.approx(0.7 - math.radians(orbit.p["MPC_YAWRAUTO_MAX"]) * DT)
    orbit.configure(-10.0)
    out = orbit.run(inputs(0.0, 10.0), DT).trajectory
    assert (out.vx_m_s, out.vy_m_s) == pytest.approx((2.0, 0.0))  # counter-clockwise: northward
    assert out.yawspeed_rad_s == pytest.approx(-0.2)


@pytest.mark.parametrize(("behaviour", "yaw", "yawspeed"), [
    (0, -math.pi / 2, 0.2),  # front to the centre: west, from east of it
    (1, 0.3, NAN),  # the heading when commanded
    (2, NAN, 0.0),  # uncontrolled: no heading, the yaw rate held
    (3, math.pi, 0.2),  # front along the circle: south, clockwise from east
    (4, 0.3, NAN),  # the yaw stick: flown as the initial heading
])
def test_each_yaw_behaviour(behaviour, yaw, yawspeed):
    o = Orbit(Params())
    o.enter(inputs(0.0, 10.0, yaw=0.3))
    o.configure(10.0, 2.0, behaviour, 0.0, 0.0, -10.0)
    o._yaw_sp_rad = NAN  # no slew from the previous heading: the behaviour's own
    out = o.run(inputs(0.0, 10.0, yaw=0.3), DT).trajectory
    for got, want in ((out.yaw_rad, yaw), (out.yawspeed_rad_s, yawspeed)):
        assert (math.isnan(got) and math.isnan(want)) or math.remainder(got - want, 2 * math.pi) == pytest.approx(0.0)


def test_a_far_circle_is_approached_straight_at_the_cruise_speed_then_circled(orbit):
    p = orbit.p
    orbit.configure(10.0, 2.0, 0, 0.0, 0.0, -10.0)
    out = orbit.run(inputs(0.0, 40.0, z=-10.0), DT).trajectory  # 30 m east of the circle
    assert orbit.approaching
    reach = p["MPC_XY_CRUISE"] / p["MPC_XY_P"]
    assert (out.x_m, out.y_m) == pytest.approx((0.0, 40.0 - reach))  # toward the nearest point, a carrot
    assert math.isnan(out.vx_m_s) and out.z_m == -10.0
    # Turning to face the circle (west) from the heading it had (0.7 rad) at MPC_YAWRAUTO_MAX: one tick's step.
    assert out.yaw_rad == pytest.approx(0.7 - math.radians(p["MPC_YAWRAUTO_MAX"]) * DT)
    out = orbit.run(inputs(0.0, 10.0 + ON_CIRCLE_M + 0.5, z=-10.0), DT).trajectory
    assert orbit.approaching and (out.x_m, out.y_m) == pytest.approx((0.0, 10.0))
    orbit.run(inputs(0.0, 10.0 + ON_CIRCLE_M - 0.5, z=-12.0), DT)  # near the radius, too high: still approaching
    assert orbit.approaching
    orbit.run(inputs(0.0, 10.0 + ON_CIRCLE_M - 0.5, z=-10.2), DT)
    assert not orbit.approaching
    orbit.configure(NAN, 3.0)  # new parameters: straight to the circle again, as PX4
    assert orbit.approaching


def test_on_the_ground_it_asks_for_a_little_below_and_stays_put(orbit):
    out = orbit.run(inputs(3.0, 4.0, z=0.0, landed=True), DT).trajectory
    assert (out.x_m, out.y_m) == (3.0, 4.0) and out.z_m > 0.0
