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

Yaw comes last (PX4's MC_YAW_WEIGHT and MC_YAWRATE_MAX), because a quadrotor has far less authority in
yaw than in roll and pitch (this one: about a seventeenth) and yaw does not keep it in the air:
- The heading error's weight drops from 1 toward ``yaw_weight`` as the roll/pitch error grows,
  ``w = W + (1 - W) / (1 + (e_rp / yaw_weight_tilt_rad)**2)``, so a large tilt error is corrected first.
- The Euler yaw rate wanted is limited to ``yaw_rate_max`` *before* the map above. Limiting only the
  body r after it, as before, let a 180 deg heading step put several rad/s into p and q while tilted.
- The Euler yaw rate wanted may lead the yaw rate the vehicle actually flies (from the gyro) by at most
  ``yaw_rate_lead_rad_s``. The p and q parts of a turn while tilted are right only at the turn rate
  flown: a turn the yaw motors cannot follow yet (a heading step) would otherwise pitch and roll the
  vehicle by its p and q parts alone, and at 30 deg of tilt that took it past 45 deg and into the ground.
  The rate loop is still asked for more than it can give in yaw, so the turn accelerates as fast as the
  motors allow.
- Beyond a few degrees the heading error asks the yaw rate from which a turn braking at ``yaw_acc``
  (MPC_YAWRAUTO_ACC) stops on the heading, sqrt(2 * yaw_acc * error), instead of yaw_p * error: with
  the little yaw authority there is, the linear law turned a 180 deg step into a 240 deg turn.
  Near the heading (|error| <= yaw_acc / yaw_p^2, 7.7 deg at the defaults) the law is yaw_p * error.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.messages import AttitudeEstimate, AttitudeSetpoint, RateSetpoint, make

if TYPE_CHECKING:
    from autopilot.core.params import Params

TWO_PI = 2.0 * math.pi
YAW_WEIGHT_TILT_RAD = math.radians(10.0)  # roll/pitch error at which the heading weight is half-way down
YAW_RATE_LEAD_RAD_S = 1.0  # how far the yaw rate asked may run ahead of the yaw rate flown


def wrap_pi(angle: float) -> float:
    """The angle in [-pi, pi]."""
    return math.remainder(angle, TWO_PI)


DEG: Final = math.pi / 180.0


def gains_from_params(p: Params) -> tuple[float, float, float, float, float, float, float, float]:
    """MC_ROLL/PITCH/YAW_P, MC_*RATE_MAX (deg/s -> rad/s), MC_YAW_WEIGHT, MPC_YAWRAUTO_ACC (deg/s^2 -> rad/s^2)."""
    return (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"],
            p["MC_ROLLRATE_MAX"] * DEG, p["MC_PITCHRATE_MAX"] * DEG, p["MC_YAWRATE_MAX"] * DEG,
            p["MC_YAW_WEIGHT"], p["MPC_YAWRAUTO_ACC"] * DEG)


@mypyc_attr(serializable=True)
class AttitudeController:
    def __init__(
        self,
        roll_p: float,
        pitch_p: float,
        yaw_p: float,
        roll_rate_max: float,
        pitch_rate_max: float,
        yaw_rate_max: float,
        yaw_weight: float = 1.0,
        yaw_acc: float = math.inf,
        yaw_weight_tilt_rad: float = YAW_WEIGHT_TILT_RAD,
        yaw_rate_lead_rad_s: float = YAW_RATE_LEAD_RAD_S,
    ) -> None:
        """Gains in (rad/s) per rad of error; rate limits in rad/s; ``yaw_weight`` 0..1 (MC_YAW_WEIGHT),
        the heading error's weight while the roll/pitch error is large (1: never reduced); ``yaw_acc`` in
        rad/s^2 (MPC_YAWRAUTO_ACC), the deceleration a large heading step is planned to stop with (inf: the
        heading loop is linear everywhere)."""
        self.rejected = 0
        self.set_gains(roll_p, pitch_p, yaw_p, roll_rate_max, pitch_rate_max, yaw_rate_max, yaw_weight, yaw_acc,
                       yaw_weight_tilt_rad, yaw_rate_lead_rad_s)
        self.reset()

    @classmethod
    def from_params(cls, params: Params) -> AttitudeController:
        """The plug-in factory (slot attitude_controller, name euler): gains from the parameter table."""
        return cls(*gains_from_params(params))

    def params_updated(self, params: Params) -> None:
        self.set_gains(*gains_from_params(params))

    def set_gains(
        self,
        roll_p: float,
        pitch_p: float,
        yaw_p: float,
        roll_rate_max: float,
        pitch_rate_max: float,
        yaw_rate_max: float,
        yaw_weight: float = 1.0,
        yaw_acc: float = math.inf,
        yaw_weight_tilt_rad: float = YAW_WEIGHT_TILT_RAD,
        yaw_rate_lead_rad_s: float = YAW_RATE_LEAD_RAD_S,
    ) -> None:
        values = (roll_p, pitch_p, yaw_p, roll_rate_max, pitch_rate_max, yaw_rate_max)
        if not all(math.isfinite(v) and v >= 0.0 for v in values):
            raise ValueError(f"attitude gains and rate limits must be finite and >= 0: {values!r}")
        if not 0.0 <= yaw_weight <= 1.0:
            raise ValueError(f"yaw_weight must be in [0, 1], got {yaw_weight!r}")
        if not yaw_acc > 0.0:
            raise ValueError(f"yaw_acc must be > 0 (inf: linear heading loop), got {yaw_acc!r}")
        if not (yaw_weight_tilt_rad > 0.0 and yaw_rate_lead_rad_s > 0.0):
            raise ValueError(f"yaw_weight_tilt_rad and yaw_rate_lead_rad_s must be > 0: "
                             f"{yaw_weight_tilt_rad!r}, {yaw_rate_lead_rad_s!r}")
        self.roll_p, self.pitch_p, self.yaw_p = float(roll_p), float(pitch_p), float(yaw_p)
        self.roll_rate_max, self.pitch_rate_max, self.yaw_rate_max = map(float, values[3:])
        self.yaw_weight = float(yaw_weight)
        self.yaw_weight_tilt = float(yaw_weight_tilt_rad)
        self.yaw_rate_lead = float(yaw_rate_lead_rad_s)
        self.yaw_acc = float(yaw_acc)

    def reset(self) -> None:
        self._last_rates = (0.0, 0.0, 0.0)

    def heading_weight(self, roll_err_rad: float, pitch_err_rad: float) -> float:
        """The heading error's weight, 1 with no roll/pitch error, toward ``yaw_weight`` as it grows."""
        w = self.yaw_weight
        if w >= 1.0:
            return 1.0
        scale = self.yaw_weight_tilt
        e2 = (roll_err_rad * roll_err_rad + pitch_err_rad * pitch_err_rad) / (scale * scale)
        return w + (1.0 - w) / (1.0 + e2)

    def heading_rate(self, err_rad: float) -> float:
        """Yaw rate (rad/s) for a heading error: yaw_p * error near the heading; beyond, the rate from which
        a turn decelerating at ``yaw_acc`` stops on the heading (ArduPilot's sqrt_controller), so a large step
        does not overshoot by what the motors cannot brake."""
        kp, acc = self.yaw_p, self.yaw_acc
        linear = acc / (kp * kp) if kp > 0.0 else math.inf
        e = abs(err_rad)
        if e <= linear or not acc > 0.0:
            return kp * err_rad
        rate = math.sqrt(2.0 * acc * (e - 0.5 * linear))
        return rate if err_rad > 0.0 else -rate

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
            return make(RateSetpoint, (att.timestamp_s, p, q, r, sp.thrust))

        # (wrap_pi and clamp written out: five calls a tick on the hot path)
        roll_err = math.remainder(sp.roll_rad - roll, TWO_PI)
        pitch_err = sp.pitch_rad - pitch
        roll_dot = self.roll_p * roll_err
        pitch_dot = self.pitch_p * pitch_err
        if heading_hold:
            w = self.heading_weight(roll_err, pitch_err)
            yaw_dot = w * self.heading_rate(math.remainder(sp.yaw_rad - att.yaw_rad, TWO_PI)) + yaw_ff
        else:
            yaw_dot = yaw_ff

        sr, cr = math.sin(roll), math.cos(roll)
        sp_, cp = math.sin(pitch), math.cos(pitch)
        # The Euler yaw rate flown now, from the gyro (a NaN rate leaves the lead unlimited).
        flown = (sr * att.pitchspeed_rad_s + cr * att.yawspeed_rad_s) / cp
        if math.isfinite(flown):
            lead = self.yaw_rate_lead
            lo, hi = flown - lead, flown + lead
            yaw_dot = lo if yaw_dot < lo else hi if yaw_dot > hi else yaw_dot
        lim = self.yaw_rate_max
        yaw_dot = -lim if yaw_dot < -lim else lim if yaw_dot > lim else yaw_dot

        p = roll_dot - sp_ * yaw_dot
        q = cr * pitch_dot + sr * cp * yaw_dot
        r = -sr * pitch_dot + cr * cp * yaw_dot

        lim_p, lim_q = self.roll_rate_max, self.pitch_rate_max
        p = -lim_p if p < -lim_p else lim_p if p > lim_p else p
        q = -lim_q if q < -lim_q else lim_q if q > lim_q else q
        r = -lim if r < -lim else lim if r > lim else r
        self._last_rates = (p, q, r)
        return make(RateSetpoint, (att.timestamp_s, p, q, r, sp.thrust))
