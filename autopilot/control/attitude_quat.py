"""Quaternion attitude loop, as PX4's AttitudeControl (mc_att_control): attitude error -> body-rate setpoints.

Beside the paper's Euler loop (``attitude.AttitudeController``, name ``euler``) as plug-in ``quat``. The law
(Brescianini, Hehn, D'Andrea, "Nonlinear quadrocopter attitude control", ETH 2013, which PX4 follows):

1. Reduced attitude first. The thrust axis is what keeps the vehicle in the air, so the shortest rotation that
   tilts the present thrust axis e_z onto the desired one e_z_d (both in the world) is taken whole,
   q_red = rot(e_z -> e_z_d) (x) q; what remains of the full setpoint, q_mix = q_red^-1 (x) q_d, is a pure
   rotation about the thrust axis (the yaw part).
2. Yaw weighted by MC_YAW_WEIGHT (w): only the fraction w of that yaw rotation is kept in the desired attitude,
   q_d' = q_red (x) (cos(w * a), 0, 0, sin(w * b)), a = acos(q_mix.w), b = asin(q_mix.z), and the yaw gain is
   divided by w so that a pure heading error is still corrected at MC_YAW_P; a tilt error meanwhile is not
   delayed by yaw, which the motors can barely push (about a seventeenth of the roll authority here).
   When the thrust axes are opposite (a 180 deg tilt error) the reduced rotation is undefined and the full
   setpoint is used.
3. Error: q_e = q^-1 (x) q_d' (body frame), the rate setpoint is 2 * sign(q_e.w) * q_e.xyz times the gains (the
   sin(angle/2)-scaled axis, so a 180 deg error does not flip), plus the yaw-rate feed-forward turned about the
   world's vertical (seen from the body), then each axis limited to MC_*RATE_MAX.

The setpoint's roll and pitch are a tilt about the present heading (see ``desired_attitude``), as everywhere in
this cascade; the heading is then ``sp.yaw_rad``. Heading: a finite ``sp.yaw_rad`` is held; NaN flies
``sp.yaw_rate_rad_s`` alone (the desired yaw is the present
one, so there is no heading error). The Euler loop's extras (the yaw-rate lead, the braking curve of
MPC_YAWRAUTO_ACC) are not PX4's attitude loop and are not here: PX4 shapes yaw in the setpoint instead, moving
the heading setpoint toward its target at most MPC_YAWRAUTO_MAX (its auto modes' FlightTaskAuto), and since our
setpoints jump (a goto's heading is a step), that slew is done here, at the loop's input. Without it a 180 deg
heading flip during a 4 m goto asked the full MC_YAWRATE_MAX of a yaw the motors cannot give, and the vehicle
sank 1.9-2.3 m out of a 2.5 m hover (seeds 0, 1), where the Euler loop held its height to 0.02 m.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.control.attitude import wrap_pi
from autopilot.control.pid import clamp
from autopilot.core.frames import quaternion_from_euler
from autopilot.core.messages import AttitudeEstimate, AttitudeSetpoint, RateSetpoint

if TYPE_CHECKING:
    from autopilot.core.params import Params
    from autopilot.core.slots import Quaternion

DEG: Final = math.pi / 180.0
_EPS: Final = 1e-5


def _mul(a: Quaternion, b: Quaternion) -> Quaternion:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _conj(q: Quaternion) -> Quaternion:
    return (q[0], -q[1], -q[2], -q[3])


def _thrust_axis(q: Quaternion) -> tuple[float, float, float]:
    """The body z axis in the world: R(q)'s third column."""
    w, x, y, z = q
    return 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)


def rotation_between(u: tuple[float, float, float], v: tuple[float, float, float]) -> tuple[float, float, float, float]:
    """The shortest rotation taking unit vector ``u`` onto ``v``; for opposite vectors, 180 deg about an axis
    perpendicular to ``u`` (the one along u's smallest component, as PX4's Quaternion(src, dst))."""
    ux, uy, uz = u
    vx, vy, vz = v
    cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    d = ux * vx + uy * vy + uz * vz
    if cx * cx + cy * cy + cz * cz < _EPS * _EPS and d < 0.0:
        ax, ay, az = abs(ux), abs(uy), abs(uz)
        if ax < ay:
            e = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
        else:
            e = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
        cx, cy, cz = uy * e[2] - uz * e[1], uz * e[0] - ux * e[2], ux * e[1] - uy * e[0]
        w = 0.0
    else:
        w = d + math.sqrt((ux * ux + uy * uy + uz * uz) * (vx * vx + vy * vy + vz * vz))
    n = 1.0 / math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w * n, cx * n, cy * n, cz * n)


def desired_attitude(roll: float, pitch: float, yaw_now: float, yaw_sp: float) -> tuple[float, float, float, float]:
    """The attitude to fly: the thrust axis the tilt setpoint asks, with the heading ``yaw_sp``.

    The tilt setpoint (roll, pitch) is about the *present* heading: the position controller computes it in the
    frame of the estimated yaw, the sticks lean the vehicle as it points, and the Euler loop reads roll and pitch
    errors independently of the heading. So the thrust axis is R_z(yaw_now) R_y(pitch) R_x(roll) e3, and the
    desired attitude is the one (Euler ZYX, as PX4's bodyzToAttitude) with that thrust axis and yaw ``yaw_sp``.
    Building it from (roll, pitch, yaw_sp) instead would, on a 180 deg heading change, point the thrust the wrong
    way: measured, a goto with a heading flip flew 40 m past its target.
    """
    cr, sr = math.cos(roll), math.sin(roll)
    tx, ty, tz = math.sin(pitch) * cr, -sr, math.cos(pitch) * cr  # R_y(pitch) R_x(roll) e3
    d = yaw_now - yaw_sp
    if d != 0.0:  # the axis seen from the heading wanted
        c, s = math.cos(d), math.sin(d)
        tx, ty = c * tx - s * ty, s * tx + c * ty
        roll, pitch = math.asin(clamp(-ty, -1.0, 1.0)), math.atan2(tx, tz)
    return quaternion_from_euler(roll, pitch, yaw_sp)


@mypyc_attr(serializable=True)
class QuaternionAttitudeController:
    """Gains in (rad/s) per rad of error (MC_ROLL_P, MC_PITCH_P, MC_YAW_P); rate limits in rad/s; ``yaw_weight``
    0..1 (MC_YAW_WEIGHT)."""

    def __init__(self, roll_p: float, pitch_p: float, yaw_p: float, roll_rate_max: float, pitch_rate_max: float,
                 yaw_rate_max: float, yaw_weight: float = 1.0, yaw_slew_rad_s: float = math.inf) -> None:
        """``yaw_slew_rad_s``: the heading setpoint's largest rate of change (MPC_YAWRAUTO_MAX; inf: steps)."""
        self.rejected = 0
        self.set_gains(roll_p, pitch_p, yaw_p, roll_rate_max, pitch_rate_max, yaw_rate_max, yaw_weight,
                       yaw_slew_rad_s)
        self.reset()

    @classmethod
    def from_params(cls, params: Params) -> QuaternionAttitudeController:
        """The plug-in factory (slot attitude_controller, name quat)."""
        return cls(*gains_from_params(params))

    def params_updated(self, params: Params) -> None:
        self.set_gains(*gains_from_params(params))

    def set_gains(self, roll_p: float, pitch_p: float, yaw_p: float, roll_rate_max: float, pitch_rate_max: float,
                  yaw_rate_max: float, yaw_weight: float = 1.0, yaw_slew_rad_s: float = math.inf) -> None:
        values = (roll_p, pitch_p, yaw_p, roll_rate_max, pitch_rate_max, yaw_rate_max)
        if not all(math.isfinite(v) and v >= 0.0 for v in values):
            raise ValueError(f"attitude gains and rate limits must be finite and >= 0: {values!r}")
        if not 0.0 <= yaw_weight <= 1.0:
            raise ValueError(f"yaw_weight must be in [0, 1], got {yaw_weight!r}")
        if not yaw_slew_rad_s > 0.0:
            raise ValueError(f"yaw_slew_rad_s must be > 0 (inf: no slew), got {yaw_slew_rad_s!r}")
        self.yaw_slew = float(yaw_slew_rad_s)
        self.yaw_weight = float(yaw_weight)
        # PX4: the yaw gain is divided by the weight, so that the weighted-down yaw error still turns at MC_YAW_P.
        yaw_gain = yaw_p / self.yaw_weight if self.yaw_weight > 1e-4 else yaw_p
        self.gains = (float(roll_p), float(pitch_p), float(yaw_gain))
        self.limits = tuple(map(float, values[3:]))

    def reset(self) -> None:
        self._last_rates = (0.0, 0.0, 0.0)
        self._yaw_sp = math.nan  # the slewed heading setpoint (NaN: start from the present heading)
        self._last_s = math.nan

    def _slewed_heading(self, target: float, yaw_now: float, t_s: float) -> float:
        """The heading setpoint moved toward ``target`` by at most yaw_slew * dt since the last call."""
        prev, last = self._yaw_sp, self._last_s
        self._last_s = t_s
        if math.isnan(prev) or not math.isfinite(self.yaw_slew):
            prev = yaw_now if math.isfinite(self.yaw_slew) else target
        dt = t_s - last if math.isfinite(last) else 0.0
        step = self.yaw_slew * min(max(dt, 0.0), 0.1)
        self._yaw_sp = yaw = wrap_pi(prev + clamp(wrap_pi(target - prev), -step, step))
        return yaw

    def update(self, sp: AttitudeSetpoint, att: AttitudeEstimate) -> RateSetpoint:
        """Rate setpoint stamped with the estimate's time; ``sp.thrust`` passes through. A non-finite roll or
        pitch setpoint, estimate quaternion, or heading when held, is refused: the last rates, ``rejected`` + 1."""
        q = (att.qw, att.qx, att.qy, att.qz)
        yaw_now = att.yaw_rad
        hold = math.isfinite(sp.yaw_rad)
        yaw_sp = sp.yaw_rad if hold else yaw_now
        if not math.isfinite(sp.roll_rad + sp.pitch_rad + yaw_sp + q[0] + q[1] + q[2] + q[3]):
            self.rejected += 1
            p, qq, r = self._last_rates
            return RateSetpoint(att.timestamp_s, p, qq, r, sp.thrust)
        if hold:
            yaw_sp = self._slewed_heading(yaw_sp, yaw_now, att.timestamp_s)
        else:
            self._yaw_sp, self._last_s = math.nan, att.timestamp_s  # a later hold starts from where it points
        qd = desired_attitude(sp.roll_rad, sp.pitch_rad, yaw_now, yaw_sp)

        # 1. The reduced attitude: tilt the thrust axis the shortest way.
        red = rotation_between(_thrust_axis(q), _thrust_axis(qd))
        if abs(red[1]) > 1.0 - _EPS or abs(red[2]) > 1.0 - _EPS:
            q_red = qd  # opposite thrust axes: no shortest way, the full attitude
        else:
            q_red = _mul(red, q)
        # 2. Only yaw_weight of the remaining rotation about the thrust axis.
        mw, _, _, mz = _mul(_conj(q_red), qd)
        if mw < 0.0:
            mw, mz = -mw, -mz
        mw, mz = clamp(mw, -1.0, 1.0), clamp(mz, -1.0, 1.0)
        yw = self.yaw_weight
        qd = _mul(q_red, (math.cos(yw * math.acos(mw)), 0.0, 0.0, math.sin(yw * math.asin(mz))))
        # 3. The error in the body, as a sin(angle/2)-scaled axis, times the gains.
        ew, ex, ey, ez = _mul(_conj(q), qd)
        s = 2.0 if ew >= 0.0 else -2.0
        kr, kp, ky = self.gains
        p, qq, r = s * ex * kr, s * ey * kp, s * ez * ky
        yaw_ff = sp.yaw_rate_rad_s
        if math.isfinite(yaw_ff):
            # The world's vertical seen from the body (R^T e3: R's third row) turns the yaw rate into body rates.
            w, x, y, z = q
            p += 2.0 * (x * z - w * y) * yaw_ff
            qq += 2.0 * (y * z + w * x) * yaw_ff
            r += (1.0 - 2.0 * (x * x + y * y)) * yaw_ff
        lr, lp, ly = self.limits
        p, qq, r = clamp(p, -lr, lr), clamp(qq, -lp, lp), clamp(r, -ly, ly)
        self._last_rates = (p, qq, r)
        return RateSetpoint(att.timestamp_s, p, qq, r, sp.thrust)


def gains_from_params(p: Params) -> tuple[float, float, float, float, float, float, float, float]:
    """MC_ROLL/PITCH/YAW_P, MC_*RATE_MAX (deg/s -> rad/s), MC_YAW_WEIGHT, MPC_YAWRAUTO_MAX (deg/s -> rad/s)."""
    return (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"], p["MC_ROLLRATE_MAX"] * DEG, p["MC_PITCHRATE_MAX"] * DEG,
            p["MC_YAWRATE_MAX"] * DEG, p["MC_YAW_WEIGHT"], p["MPC_YAWRAUTO_MAX"] * DEG)
