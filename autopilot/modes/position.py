"""Modes that fly to or hold a point: position (sticks), hold (the paper's position hold), offboard."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Final

from autopilot.core.messages import NAN, AttitudeSetpoint, FlightMode, RateSetpoint, TrajectorySetpoint, make
from autopilot.modes.base import Mode, ModeInputs, ModeOutput, deadzone, hold_point
from autopilot.modes.manual import ClimbStick

if TYPE_CHECKING:
    from autopilot.core.params import Params

DEG: Final = math.pi / 180.0


class Hold(Mode):
    """Hold a point (x, y, z, yaw): where the vehicle was when the mode began, or a commanded target."""

    name = FlightMode.HOLD
    requires_position = True
    requires_altitude = True

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.target: tuple[float, ...] = (NAN, NAN, NAN, NAN)  # (x, y, z m, yaw rad)

    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        self.target = hold_point(inputs)

    def set_target(self, x_m: float, y_m: float, z_m: float, yaw_rad: float = NAN) -> None:
        """Fly to and hold this point; NaN keeps the present value of that coordinate."""
        old = self.target
        self.target = tuple(n if math.isfinite(n) else o for n, o in zip((x_m, y_m, z_m, yaw_rad), old, strict=True))

    # On the ground it asks for this much below the vehicle: thrust stays low and it stays put (as PX4's
    # Hold does before a take-off), however the altitude estimate wanders.
    GROUND_PUSH_M = 1.0

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        x, y, z, yaw = self.target
        if inputs.landed:
            pos = inputs.position
            sp = make(TrajectorySetpoint, (inputs.now_s, pos.x_m, pos.y_m, pos.z_m + self.GROUND_PUSH_M, 0.0, 0.0, 0.0,
                                           yaw, NAN, NAN))
            return make(ModeOutput, (sp, None, None))
        # make(): every tick of a hold (a NamedTuple's own __new__ is a Python frame).
        return make(ModeOutput, (make(TrajectorySetpoint, (inputs.now_s, x, y, z, NAN, NAN, NAN, yaw, NAN, NAN)),
                                 None, None))


class PositionControl(Mode):
    """Sticks command horizontal velocity in the heading frame and climb rate; centred sticks hold."""

    name = FlightMode.POSITION
    requires_position = True
    requires_altitude = True

    # Below this speed a released stick locks the position; above, the vehicle first brakes.
    LOCK_SPEED_M_S = 0.5

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.climb = ClimbStick(params)
        self.lock: tuple[float, float] | None = None
        self.yaw_rad = NAN

    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        x, y, z, self.yaw_rad = hold_point(inputs)
        self.lock = (x, y)
        self.climb.reset(z)

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        m = inputs.manual
        dz = self.p["MPC_HOLD_DZ"]
        fwd = deadzone(m.pitch, dz) if m else 0.0
        right = deadzone(m.roll, dz) if m else 0.0
        yaw_stick = deadzone(m.yaw, dz) if m else 0.0
        vert = self.climb.update(inputs, dt_s)
        if yaw_stick:
            self.yaw_rad = inputs.attitude.yaw_rad
        yaw_rate = yaw_stick * self.p["MPC_MAN_Y_MAX"] * DEG
        pos = inputs.position
        if fwd or right:
            self.lock = None
            vmax = min(self.p["MPC_VEL_MANUAL"], self.p["MPC_XY_VEL_MAX"])
            c, s = math.cos(inputs.attitude.yaw_rad), math.sin(inputs.attitude.yaw_rad)
            vn, ve = vmax * (c * fwd - s * right), vmax * (s * fwd + c * right)
            sp = TrajectorySetpoint(inputs.now_s, NAN, NAN, vert.z_m, vn, ve, vert.vz_m_s, NAN, yaw_rate)
            return ModeOutput(trajectory=sp)
        if self.lock is None:
            if math.hypot(pos.vx_m_s, pos.vy_m_s) > self.LOCK_SPEED_M_S:
                sp = TrajectorySetpoint(inputs.now_s, NAN, NAN, vert.z_m, 0.0, 0.0, vert.vz_m_s, NAN, yaw_rate)
                return ModeOutput(trajectory=sp)
            self.lock = (pos.x_m, pos.y_m)
        yaw = NAN if yaw_stick else self.yaw_rad
        sp = TrajectorySetpoint(inputs.now_s, *self.lock, vert.z_m, vz_m_s=vert.vz_m_s, yaw_rad=yaw,
                                yawspeed_rad_s=yaw_rate if yaw_stick else NAN)
        return ModeOutput(trajectory=sp)


class Offboard(Mode):
    """External setpoints (PX4 offboard, ArduPilot guided): the latest trajectory, attitude or rate setpoint.

    Until the first setpoint arrives it holds where it entered.
    """

    name = FlightMode.OFFBOARD

    def __init__(self, params: Params) -> None:
        super().__init__(params)
        self.setpoint: TrajectorySetpoint | AttitudeSetpoint | RateSetpoint | None = None
        self.requires_position, self.requires_altitude = _needs(None)
        self.setpoint_time_s = NAN
        self._hold: TrajectorySetpoint | None = None
        self._z_now_m = NAN
        self._hold_z_m = NAN

    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        x, y, z, yaw = hold_point(inputs)
        self._hold = TrajectorySetpoint(inputs.now_s, x, y, z, yaw_rad=yaw)
        self._z_now_m = self._hold_z_m = z

    def set_setpoint(self, setpoint: AttitudeSetpoint | RateSetpoint | TrajectorySetpoint, now_s: float) -> None:
        """The latest external setpoint. An attitude or rate setpoint with NaN thrust asks for altitude
        hold: the altitude held is the one the vehicle had when such setpoints began."""
        if not isinstance(setpoint, TrajectorySetpoint) and math.isnan(setpoint.thrust):
            previous = self.setpoint
            if previous is None or isinstance(previous, TrajectorySetpoint) or not math.isnan(previous.thrust):
                self._hold_z_m = self._z_now_m
        self.setpoint = setpoint
        self.requires_position, self.requires_altitude = _needs(setpoint)  # (see Mode: assigned, not a property)
        self.setpoint_time_s = now_s

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        self._z_now_m = inputs.position.z_m
        sp = self.setpoint
        if isinstance(sp, TrajectorySetpoint):
            return ModeOutput(trajectory=_speed_limited(sp, self.p["MPC_XY_VEL_MAX"]))
        altitude = None
        if sp is not None and math.isnan(sp.thrust):
            altitude = TrajectorySetpoint(inputs.now_s, z_m=self._hold_z_m, vz_m_s=0.0)
        if isinstance(sp, AttitudeSetpoint):
            return ModeOutput(trajectory=altitude, attitude=sp)
        if isinstance(sp, RateSetpoint):
            return ModeOutput(trajectory=altitude, rate=sp)
        return ModeOutput(trajectory=self._hold)


def _needs(sp: TrajectorySetpoint | AttitudeSetpoint | RateSetpoint | None) -> tuple[bool, bool]:
    """(requires_position, requires_altitude) of offboard flying ``sp``. What it needs follows what it is asked to
    fly (PX4's offboard control mode): a position or velocity setpoint needs the horizontal position estimate,
    anything with z, vz or a NaN thrust the altitude; an attitude or rate setpoint with its own thrust needs neither.
    Before the first setpoint it holds where it entered: both."""
    if sp is None:
        return True, True
    if isinstance(sp, TrajectorySetpoint):
        return (not (math.isnan(sp.x_m) and math.isnan(sp.y_m) and math.isnan(sp.vx_m_s) and math.isnan(sp.vy_m_s)),
                not (math.isnan(sp.z_m) and math.isnan(sp.vz_m_s)))
    return False, math.isnan(sp.thrust)


def _speed_limited(sp: TrajectorySetpoint, vmax_m_s: float) -> TrajectorySetpoint:
    """The horizontal velocity scaled down to MPC_XY_VEL_MAX, keeping its direction."""
    speed = math.hypot(sp.vx_m_s, sp.vy_m_s)
    if not speed > vmax_m_s:  # NaN (no velocity asked) passes too
        return sp
    k = vmax_m_s / speed
    return sp._replace(vx_m_s=sp.vx_m_s * k, vy_m_s=sp.vy_m_s * k)
