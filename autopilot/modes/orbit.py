"""Orbit (PX4's Orbit mode, FlightTaskOrbit; MAV_CMD_DO_ORBIT, MAVSDK's ``action.do_orbit``): circle a centre.

As PX4 flies it:
- The circle: ``radius_m`` from the centre (1 m .. MC_ORBIT_RAD_MAX), at ``velocity_m_s`` along it, the sign
  the direction (> 0 clockwise seen from above, as DO_ORBIT's signed radius); the speed is at most
  MAX_SPEED_M_S, MPC_XY_VEL_MAX and what MAX_ACCEL_M_S2 of centripetal acceleration allows on that radius
  (v^2 / r: a small radius matters more than a high speed), so any command is flown, the limits applied.
- Heading (ORBIT_YAW_BEHAVIOUR, MC_ORBIT_YAW_MOD when the command leaves it): 0 front to the centre, 1 the heading
  when the orbit was commanded, 2 uncontrolled (the yaw rate held at zero), 3 front along the circle, 4 the yaw
  stick (flown as 1: no stick is needed for an orbit). The heading turns at most MPC_YAWRAUTO_MAX; 0 and 3 add the
  orbit's angular speed v / r as a feed-forward.
- Approach: from wherever it is when the orbit is commanded (or changed), a straight line at MPC_XY_CRUISE to the
  nearest point of the circle, facing it, then round; "on the circle" is within ON_CIRCLE_M of the radius and
  ON_CIRCLE_ALT_M (PX4's NAV_MC_ALT_RAD) of the altitude. On the circle the setpoint is the point of the circle
  at the vehicle's bearing, with the tangential velocity as feed-forward: the position loop pulls the radius
  error in.
- No centre given: the vehicle's position is on the circle, the centre ``radius_m`` south of it (where PX4's
  activation puts it); no altitude: the present one (on entering) or the circle's (when already orbiting).

``status()`` is what ORBIT_EXECUTION_STATUS reports: the signed radius, the centre and the altitude.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from autopilot.core.messages import NAN, FlightMode, OrbitStatus, TrajectorySetpoint
from autopilot.modes.base import Mode, ModeInputs, ModeOutput

if TYPE_CHECKING:
    from autopilot.core.params import Params

DEG = math.pi / 180.0
RADIUS_MIN_M = 1.0  # PX4's _radius_min
MAX_SPEED_M_S = 10.0  # PX4's _velocity_max
MAX_ACCEL_M_S2 = 2.0  # PX4's _acceleration_max: the centripetal acceleration an orbit may ask for
DEFAULT_SPEED_M_S = 1.0  # PX4's speed before any is commanded
ON_CIRCLE_M = 2.0  # PX4's _horizontal_acceptance_radius
ON_CIRCLE_ALT_M = 0.8  # PX4's NAV_MC_ALT_RAD default
GROUND_PUSH_M = 1.0  # on the ground: ask a little below, so it stays put (as Hold)

FRONT_TO_CENTER, HOLD_INITIAL_HEADING, UNCONTROLLED, FRONT_TANGENT, RC_CONTROLLED = range(5)


def _wrap(angle_rad: float) -> float:
    return math.remainder(angle_rad, 2.0 * math.pi)


class Orbit(Mode):
    name = FlightMode.ORBIT
    requires_position = True
    requires_altitude = True
    allows_arming = False  # it circles in the air: take off first

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.radius_m = RADIUS_MIN_M
        self.velocity_m_s = DEFAULT_SPEED_M_S
        self.center = (NAN, NAN)
        self.z_m = NAN
        self.yaw_behaviour = FRONT_TO_CENTER
        self.approaching = True
        self._initial_yaw_rad = NAN
        self._yaw_sp_rad = NAN
        self._here: tuple[float, float, float, float] = (NAN, NAN, NAN, NAN)  # x, y, z, yaw at the last tick

    # --- the command ---
    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        pos, yaw = inputs.position, inputs.attitude.yaw_rad
        self._here = (pos.x_m, pos.y_m, pos.z_m, yaw)
        self.radius_m = RADIUS_MIN_M
        self.velocity_m_s = DEFAULT_SPEED_M_S
        self.center = (pos.x_m - self.radius_m, pos.y_m)
        self.z_m = pos.z_m
        self.yaw_behaviour = _flown_behaviour(int(self.p["MC_ORBIT_YAW_MOD"]))
        self._initial_yaw_rad = self._yaw_sp_rad = yaw
        self.approaching = True

    def configure(self, radius_m: float = NAN, velocity_m_s: float = NAN, yaw_behaviour: float = NAN,
                  x_m: float = NAN, y_m: float = NAN, z_m: float = NAN, fresh: bool = False) -> None:
        """DO_ORBIT's parameters, NaN keeping what is flown. ``fresh``: the orbit was just entered, so without a
        centre the vehicle is on the circle (the centre ``radius`` south of it)."""
        speed = abs(self.velocity_m_s)
        clockwise = self.velocity_m_s > 0.0
        if math.isfinite(radius_m):
            clockwise = radius_m > 0.0
            self.radius_m = min(max(abs(radius_m), RADIUS_MIN_M), self.p["MC_ORBIT_RAD_MAX"])
        if math.isfinite(velocity_m_s):
            speed = abs(velocity_m_s)
        speed = min(speed, MAX_SPEED_M_S, self.p["MPC_XY_VEL_MAX"], math.sqrt(MAX_ACCEL_M_S2 * self.radius_m))
        self.velocity_m_s = speed if clockwise else -speed
        if math.isfinite(yaw_behaviour):
            self.yaw_behaviour = _flown_behaviour(int(yaw_behaviour))
        x, y, z, yaw = self._here
        self._initial_yaw_rad = yaw  # PX4 keeps the heading at each command for HOLD_INITIAL_HEADING
        if math.isfinite(x_m) and math.isfinite(y_m):
            self.center = (x_m, y_m)
        elif fresh:
            self.center = (x - self.radius_m, y)
        if math.isfinite(z_m):
            self.z_m = z_m
        self.approaching = True  # new parameters: to the circle again, straight

    def status(self, now_s: float) -> OrbitStatus:
        return OrbitStatus(now_s, math.copysign(self.radius_m, self.velocity_m_s), *self.center, self.z_m,
                           self.yaw_behaviour)

    # --- flying ---
    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        pos, yaw = inputs.position, inputs.attitude.yaw_rad
        self._here = (pos.x_m, pos.y_m, pos.z_m, yaw)
        if inputs.landed:
            return ModeOutput(trajectory=TrajectorySetpoint(inputs.now_s, pos.x_m, pos.y_m, pos.z_m + GROUND_PUSH_M,
                                                            0.0, 0.0, 0.0, self._yaw_sp_rad))
        p = self.p
        cx, cy = self.center
        dx, dy = pos.x_m - cx, pos.y_m - cy
        d = math.hypot(dx, dy)
        ux, uy = (dx / d, dy / d) if d > 1e-6 else (1.0, 0.0)  # on the centre: leave northward
        r, v = self.radius_m, self.velocity_m_s
        if self.approaching and abs(d - r) < ON_CIRCLE_M and abs(pos.z_m - self.z_m) < ON_CIRCLE_ALT_M:
            self.approaching = False
        if self.approaching:
            tx, ty = cx + ux * r, cy + uy * r  # the nearest point of the circle
            ex, ey = tx - pos.x_m, ty - pos.y_m
            error = math.hypot(ex, ey)
            reach = p["MPC_XY_CRUISE"] / p["MPC_XY_P"] if p["MPC_XY_P"] > 0.0 else math.inf
            if error > reach:  # a far circle is flown to at the cruise speed, not at whatever the error asks
                tx, ty = pos.x_m + ex * reach / error, pos.y_m + ey * reach / error
            if error > ON_CIRCLE_M:
                self._yaw_sp_rad = self._slew(math.atan2(ey, ex), dt_s)
            return ModeOutput(trajectory=TrajectorySetpoint(inputs.now_s, tx, ty, self.z_m, yaw_rad=self._yaw_sp_rad))
        # On the circle: the point at the vehicle's bearing, moving along the tangent (clockwise: (-uy, ux)).
        sign = 1.0 if v > 0.0 else -1.0
        vx, vy = -uy * v, ux * v
        yaw_sp, yawspeed = self._heading(ux, uy, sign, abs(v) / r, dt_s)
        return ModeOutput(trajectory=TrajectorySetpoint(inputs.now_s, cx + ux * r, cy + uy * r, self.z_m, vx, vy, 0.0,
                                                        yaw_sp, yawspeed))

    def _heading(self, ux: float, uy: float, sign: float, rate_rad_s: float, dt_s: float) -> tuple[float, float]:
        b = self.yaw_behaviour
        if b == UNCONTROLLED:
            return NAN, 0.0
        if b == HOLD_INITIAL_HEADING:
            self._yaw_sp_rad = self._slew(self._initial_yaw_rad, dt_s)
            return self._yaw_sp_rad, NAN
        if b == FRONT_TANGENT:
            wanted = math.atan2(sign * ux, -sign * uy)
        else:  # FRONT_TO_CENTER
            wanted = math.atan2(-uy, -ux)
        self._yaw_sp_rad = self._slew(wanted, dt_s)
        return self._yaw_sp_rad, sign * rate_rad_s

    def _slew(self, wanted: float, dt_s: float) -> float:
        """The heading setpoint toward ``wanted`` at most MPC_YAWRAUTO_MAX (PX4's SlewRateYaw)."""
        if not math.isfinite(self._yaw_sp_rad):
            return wanted
        step = self.p["MPC_YAWRAUTO_MAX"] * DEG * dt_s
        return _wrap(self._yaw_sp_rad + min(max(_wrap(wanted - self._yaw_sp_rad), -step), step))


def _flown_behaviour(b: int) -> int:
    """ORBIT_YAW_BEHAVIOUR as flown: out of range is PX4's default (front to the centre), the yaw stick holds."""
    if b == RC_CONTROLLED:
        return HOLD_INITIAL_HEADING
    return b if 0 <= b <= 4 else FRONT_TO_CENTER
