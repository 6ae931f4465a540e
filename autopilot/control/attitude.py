"""Angle loop: roll, pitch and heading errors -> body-rate setpoints (the paper's angle PIDs, P only).

Formulation: a P law on each Euler angle (ZYX: yaw, then pitch, then roll), giving the Euler-angle
rates wanted, mapped into body rates with the exact kinematics

    p = roll_dot                      - sin(pitch) * yaw_dot
    q = cos(roll) * pitch_dot + sin(roll) * cos(pitch) * yaw_dot
    r = -sin(roll) * pitch_dot + cos(roll) * cos(pitch) * yaw_dot

Because the map is exact, each angle's error decays at its own gain at any attitude the rate loop can
follow, and a heading change while tilted turns about the vertical instead of tipping the vehicle:
the naive "p = Kp*roll error, r = yaw rate" would, at 30 deg of roll, leave out the half of a yaw
command that belongs on the pitch axis, and the tilt would wander while turning. The map itself is
defined everywhere; only the Euler angles fed in become ill-defined near +-90 deg pitch, far outside
a multicopter's tilt limits. Roll/pitch setpoints are the Euler
angles the position controller and the sticks produce, so no conversion sits between them.

Heading: with a finite ``sp.yaw_rad`` the heading error, wrapped to +-pi so that 179 deg -> -179 deg
is a 2 deg turn, drives the yaw rate, plus ``sp.yaw_rate_rad_s`` as feed-forward; with NaN heading
(the paper's angle mode without yaw angle) the yaw rate is commanded directly. Body rates are then
limited per axis (MC_*RATE_MAX, in rad/s here).
"""

from __future__ import annotations

import math

from autopilot.control.pid import clamp
from autopilot.core.messages import AttitudeEstimate, AttitudeSetpoint, RateSetpoint

TWO_PI = 2.0 * math.pi


def wrap_pi(angle: float) -> float:
    """The angle in [-pi, pi]."""
    return math.remainder(angle, TWO_PI)


class AttitudeController:
    def __init__(
        self,
        roll_p: float,
        pitch_p: float,
        yaw_p: float,
        roll_rate_max: float,
        pitch_rate_max: float,
        yaw_rate_max: float,
    ) -> None:
        """Gains in (rad/s) per rad of error; rate limits in rad/s."""
        self.rejected = 0
        self.set_gains(roll_p, pitch_p, yaw_p, roll_rate_max, pitch_rate_max, yaw_rate_max)
        self.reset()

    def set_gains(
        self,
        roll_p: float,
        pitch_p: float,
        yaw_p: float,
        roll_rate_max: float,
        pitch_rate_max: float,
        yaw_rate_max: float,
    ) -> None:
        values = (roll_p, pitch_p, yaw_p, roll_rate_max, pitch_rate_max, yaw_rate_max)
        if not all(math.isfinite(v) and v >= 0.0 for v in values):
            raise ValueError(f"attitude gains and rate limits must be finite and >= 0: {values!r}")
        self.roll_p, self.pitch_p, self.yaw_p = float(roll_p), float(pitch_p), float(yaw_p)
        self.roll_rate_max, self.pitch_rate_max, self.yaw_rate_max = map(float, values[3:])

    def reset(self) -> None:
        self._last_rates = (0.0, 0.0, 0.0)

    def update(self, sp: AttitudeSetpoint, att: AttitudeEstimate) -> RateSetpoint:
        """Rate setpoint stamped with the estimate's time; ``sp.thrust`` passes through.

        A non-finite roll or pitch (setpoint or estimate), or heading when held, is refused: the last
        rates come back and ``rejected`` counts it.
        """
        roll, pitch = att.roll_rad, att.pitch_rad
        heading_hold = math.isfinite(sp.yaw_rad)
        yaw_ff = sp.yaw_rate_rad_s if math.isfinite(sp.yaw_rate_rad_s) else 0.0
        # One isfinite on the sum: NaN and inf survive addition. The estimate's yaw counts only when used.
        needed = roll + pitch + sp.roll_rad + sp.pitch_rad + (att.yaw_rad if heading_hold else 0.0)
        if not math.isfinite(needed):
            self.rejected += 1
            p, q, r = self._last_rates
            return RateSetpoint(att.timestamp_s, p, q, r, sp.thrust)

        roll_dot = self.roll_p * wrap_pi(sp.roll_rad - roll)
        pitch_dot = self.pitch_p * (sp.pitch_rad - pitch)
        yaw_dot = self.yaw_p * wrap_pi(sp.yaw_rad - att.yaw_rad) + yaw_ff if heading_hold else yaw_ff

        sr, cr = math.sin(roll), math.cos(roll)
        sp_, cp = math.sin(pitch), math.cos(pitch)
        p = roll_dot - sp_ * yaw_dot
        q = cr * pitch_dot + sr * cp * yaw_dot
        r = -sr * pitch_dot + cr * cp * yaw_dot

        p = clamp(p, -self.roll_rate_max, self.roll_rate_max)
        q = clamp(q, -self.pitch_rate_max, self.pitch_rate_max)
        r = clamp(r, -self.yaw_rate_max, self.yaw_rate_max)
        self._last_rates = (p, q, r)
        return RateSetpoint(att.timestamp_s, p, q, r, sp.thrust)
