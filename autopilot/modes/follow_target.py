"""Follow target (PX4's AUTO.FOLLOW_TARGET, what MAVSDK's FollowMe flies): keep station on a moving target.

As PX4's FlightTaskAutoFollowTarget behaves: the vehicle holds FLW_TGT_DST metres from the target's
estimate (``navigation.follow_target``), at FLW_TGT_FA degrees from the target's course (0 in front, 90
right, 180 behind, clockwise), FLW_TGT_HT above home (FLW_TGT_ALT_M 2: above the target), facing the target.
The course is the estimate's direction of motion while it moves faster than COURSE_MIN_SPEED_M_S, else the
last one (at first the vehicle's heading). The angle flown turns toward the wanted one at most
FLW_TGT_MAX_VEL / distance rad/s, so a change of angle or of course swings the vehicle round the target
instead of through it. The target's velocity is the feed-forward, plus the swing's tangential speed.

Sticks (MANUAL_CONTROL, while fresh) adjust the station as PX4's do: throttle the height (1.5 m/s at full
deflection), pitch the distance (forward farther, 2 m/s), roll the angle (right clockwise, 1.5 rad/s, at
most FLW_TGT_MAX_VEL / distance). The adjustments last until the mode is left; the parameters are unchanged.

A lost target (no fix for TARGET_TIMEOUT_S, or none yet) is not chased: the vehicle holds where it was when
it lost it, heading kept, as PX4 does, and follows again when fixes return.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from autopilot.core.messages import NAN, FlightMode, FollowTargetFix, TrajectorySetpoint
from autopilot.modes.base import Mode, ModeInputs, ModeOutput, deadzone, hold_point
from autopilot.navigation.follow_target import TargetFilter

if TYPE_CHECKING:
    from autopilot.core.params import Params

DEG = math.pi / 180.0
COURSE_MIN_SPEED_M_S = 0.5  # slower than this the course is not updated (noise would spin it)
FACE_MIN_DISTANCE_M = 1.0  # closer than this the heading is kept (the bearing is noise)
# PX4's FlightTaskAutoFollowTarget stick adjustment speeds at full deflection.
DISTANCE_ADJUST_M_S = 2.0
HEIGHT_ADJUST_M_S = 1.5
ANGLE_ADJUST_RAD_S = 1.5
MANUAL_FRESH_S = 1.0
GROUND_PUSH_M = 1.0  # on the ground: ask a little below, so it stays put (as Hold)


def _wrap(angle_rad: float) -> float:
    return math.remainder(angle_rad, 2.0 * math.pi)


class FollowTarget(Mode):
    name = FlightMode.FOLLOW_TARGET
    requires_position = True
    requires_altitude = True
    allows_arming = False  # it never takes off: arm in Hold, take off, then follow

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.filter = TargetFilter(params["FLW_TGT_RS"])
        self.course_rad = NAN
        self.angle_rad = NAN  # the angle (from north, clockwise) at which the vehicle is held, rate-limited
        self.distance_adjust_m = 0.0
        self.height_adjust_m = 0.0
        self.angle_adjust_rad = 0.0
        self._hold: tuple[float, float, float, float] | None = None  # where it holds while the target is lost
        self._yaw_rad = NAN

    # --- input ---
    def set_fix(self, fix: FollowTargetFix) -> None:
        """A target fix (any mode: the estimate is ready when the mode is entered)."""
        self.filter.set_responsiveness(self.p["FLW_TGT_RS"])
        self.filter.update(fix.timestamp_s, fix.x_m, fix.y_m, fix.z_m, fix.vx_m_s, fix.vy_m_s, fix.vz_m_s)

    # --- the mode ---
    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        self.distance_adjust_m = self.height_adjust_m = self.angle_adjust_rad = 0.0
        self.course_rad = inputs.attitude.yaw_rad
        self.angle_rad = NAN
        self._hold = hold_point(inputs)
        self._yaw_rad = inputs.attitude.yaw_rad

    def distance_m(self) -> float:
        return max(self.p["FLW_TGT_DST"] + self.distance_adjust_m, 1.0)

    def height_m(self) -> float:
        return self.p["FLW_TGT_HT"] + self.height_adjust_m

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        pos = inputs.position
        if inputs.landed:
            return ModeOutput(trajectory=TrajectorySetpoint(inputs.now_s, pos.x_m, pos.y_m, pos.z_m + GROUND_PUSH_M,
                                                            0.0, 0.0, 0.0, self._yaw_rad))
        target = self.filter.estimate(inputs.now_s)
        if target is None:
            if self._hold is None:
                self._hold = (pos.x_m, pos.y_m, pos.z_m, inputs.attitude.yaw_rad)
            x, y, z, yaw = self._hold
            return ModeOutput(trajectory=TrajectorySetpoint(inputs.now_s, x, y, z, yaw_rad=yaw))
        self._hold = None  # followed again: a later loss holds where that one happens
        self._sticks(inputs, dt_s)
        p = self.p
        distance = self.distance_m()
        speed = math.hypot(target.vx_m_s, target.vy_m_s)
        if speed > COURSE_MIN_SPEED_M_S:
            self.course_rad = math.atan2(target.vy_m_s, target.vx_m_s)
        wanted = _wrap(self.course_rad + p["FLW_TGT_FA"] * DEG + self.angle_adjust_rad)
        if not math.isfinite(self.angle_rad):
            self.angle_rad = wanted
        max_rate = p["FLW_TGT_MAX_VEL"] / distance
        step = min(max(_wrap(wanted - self.angle_rad), -max_rate * dt_s), max_rate * dt_s)
        rate = step / dt_s if dt_s > 0.0 else 0.0
        self.angle_rad = _wrap(self.angle_rad + step)
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        x_sp, y_sp = target.x_m + distance * c, target.y_m + distance * s
        # Feed-forward: the target's velocity and the swing round it.
        vx_ff = target.vx_m_s - distance * rate * s
        vy_ff = target.vy_m_s + distance * rate * c
        vmax = p["MPC_XY_VEL_MAX"]
        ff = math.hypot(vx_ff, vy_ff)
        if ff > vmax:
            vx_ff, vy_ff = vx_ff * vmax / ff, vy_ff * vmax / ff
        x_sp, y_sp = self._carrot(x_sp, y_sp, pos.x_m, pos.y_m)
        if int(p["FLW_TGT_ALT_M"]) == 2 and math.isfinite(target.z_m):
            z_sp, vz_ff = target.z_m - self.height_m(), target.vz_m_s
        else:
            z_sp, vz_ff = inputs.home[2] - self.height_m(), 0.0
        dx, dy = target.x_m - pos.x_m, target.y_m - pos.y_m
        if math.hypot(dx, dy) > FACE_MIN_DISTANCE_M:
            self._yaw_rad = math.atan2(dy, dx)
        return ModeOutput(trajectory=TrajectorySetpoint(inputs.now_s, x_sp, y_sp, z_sp, vx_ff, vy_ff, vz_ff,
                                                        self._yaw_rad))

    def _carrot(self, x_sp: float, y_sp: float, x: float, y: float) -> tuple[float, float]:
        """The position setpoint no farther from the vehicle than the position loop turns into MPC_XY_VEL_MAX
        (its speed per metre of error is MPC_XY_P): a far station is flown to at that speed, not
        at whatever the error would ask."""
        p = self.p
        reach = p["MPC_XY_VEL_MAX"] / p["MPC_XY_P"] if p["MPC_XY_P"] > 0.0 else math.inf
        ex, ey = x_sp - x, y_sp - y
        error = math.hypot(ex, ey)
        if error <= reach:
            return x_sp, y_sp
        return x + ex * reach / error, y + ey * reach / error

    def _sticks(self, inputs: ModeInputs, dt_s: float) -> None:
        m = inputs.manual
        if m is None or inputs.now_s - m.timestamp_s > MANUAL_FRESH_S:
            return
        dz = self.p["MPC_HOLD_DZ"]
        climb = deadzone(2.0 * (m.throttle - 0.5), dz)
        farther = deadzone(m.pitch, dz)
        clockwise = deadzone(m.roll, dz)
        height = self.height_m() + climb * HEIGHT_ADJUST_M_S * dt_s
        self.height_adjust_m = max(height, 0.0) - self.p["FLW_TGT_HT"]  # never below home
        distance = self.distance_m() + farther * DISTANCE_ADJUST_M_S * dt_s
        self.distance_adjust_m = max(distance, 1.0) - self.p["FLW_TGT_DST"]
        rate = min(ANGLE_ADJUST_RAD_S, self.p["FLW_TGT_MAX_VEL"] / self.distance_m())
        self.angle_adjust_rad = _wrap(self.angle_adjust_rad + clockwise * rate * dt_s)
