"""The stick modes: the paper's rate and angle stabilisation, each with altitude hold switchable on."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.messages import NAN, AttitudeSetpoint, FlightMode, RateSetpoint, TrajectorySetpoint
from autopilot.modes.base import Mode, ModeInputs, ModeOutput, deadzone

if TYPE_CHECKING:
    from autopilot.core.params import Params

DEG = math.pi / 180.0


@mypyc_attr(serializable=True)
class ClimbStick:
    """Altitude hold from the throttle stick: centre holds, up climbs, down descends.

    The held altitude can also be set directly (``target_z_m``), which is how a script or the
    altitude-step experiment commands a new altitude.
    """

    def __init__(self, params: Params) -> None:
        self.p = params
        self.target_z_m = NAN

    def reset(self, z_m: float) -> None:
        self.target_z_m = z_m

    def update(self, inputs: ModeInputs, dt_s: float) -> TrajectorySetpoint:
        throttle = inputs.manual.throttle if inputs.manual is not None else 0.5
        stick = deadzone(2.0 * throttle - 1.0, self.p["MPC_HOLD_DZ"])
        if stick == 0.0:
            return TrajectorySetpoint(inputs.now_s, z_m=self.target_z_m, vz_m_s=0.0)
        vmax = self.p["MPC_Z_VEL_MAX_UP"] if stick > 0 else self.p["MPC_Z_VEL_MAX_DN"]
        vz = -stick * vmax  # NED: climbing is negative z
        # Move the held altitude with the stick, but never run far ahead of the vehicle.
        self.target_z_m += vz * dt_s
        lead = 1.0
        z = inputs.position.z_m
        self.target_z_m = min(max(self.target_z_m, z - lead), z + lead)
        return TrajectorySetpoint(inputs.now_s, z_m=self.target_z_m, vz_m_s=vz)


class _StickMode(Mode):
    """Shared by acro and stabilized: sticks in, optional altitude hold."""

    def __init__(self, params: Params, altitude_hold: bool = False) -> None:
        super().__init__(params)
        self.altitude_hold = False
        self._hold_altitude(altitude_hold)
        self.climb = ClimbStick(params)

    def _hold_altitude(self, on: bool) -> None:
        # The needs follow the hold (see Mode): the altitude estimate with it, the throttle stick without.
        self.altitude_hold = on
        self.requires_altitude = on
        self.manual_throttle = not on

    def enter(self, inputs: ModeInputs) -> None:
        super().enter(inputs)
        self.climb.reset(inputs.position.z_m)

    def set_altitude_hold(self, on: bool, inputs: ModeInputs) -> None:
        if on and not self.altitude_hold:
            self.climb.reset(inputs.position.z_m)
        self._hold_altitude(on)

    def _thrust(self, inputs: ModeInputs, dt_s: float) -> tuple[float, TrajectorySetpoint | None]:
        if self.altitude_hold:
            return NAN, self.climb.update(inputs, dt_s)
        throttle = inputs.manual.throttle if inputs.manual is not None else 0.0
        return throttle, None


class Acro(_StickMode):
    """Rate stabilisation: sticks command body rates."""

    name = FlightMode.ACRO
    requires_manual = True

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        m = inputs.manual
        thrust, traj = self._thrust(inputs, dt_s)
        roll, pitch, yaw = (m.roll, m.pitch, m.yaw) if m is not None else (0.0, 0.0, 0.0)
        rate = RateSetpoint(
            inputs.now_s,
            roll * self.p["MC_ACRO_R_MAX"] * DEG,
            -pitch * self.p["MC_ACRO_P_MAX"] * DEG,  # stick forward = nose down = negative pitch rate
            yaw * self.p["MC_ACRO_Y_MAX"] * DEG,
            thrust,
        )
        return ModeOutput(trajectory=traj, rate=rate)


class Stabilized(_StickMode):
    """Angle stabilisation: sticks command roll and pitch angles and the yaw rate."""

    name = FlightMode.STABILIZED
    requires_manual = True

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        m = inputs.manual
        thrust, traj = self._thrust(inputs, dt_s)
        roll, pitch, yaw = (m.roll, m.pitch, m.yaw) if m is not None else (0.0, 0.0, 0.0)
        tilt = self.p["MPC_MAN_TILT_MAX"] * DEG
        att = AttitudeSetpoint(
            inputs.now_s, roll * tilt, -pitch * tilt, NAN, yaw * self.p["MPC_MAN_Y_MAX"] * DEG, thrust
        )
        return ModeOutput(trajectory=traj, attitude=att)


class AltitudeHold(Stabilized):
    """Angle stabilisation with altitude hold always on (PX4's Altitude mode)."""

    name = FlightMode.ALTITUDE
    requires_manual = False  # with no sticks it holds level at its altitude

    def __init__(self, params: Params) -> None:
        super().__init__(params, altitude_hold=True)

    def set_altitude_hold(self, on: bool, inputs: ModeInputs) -> None:
        pass  # always on
