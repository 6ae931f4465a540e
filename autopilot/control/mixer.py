"""Quad-X mixer: normalised torques and collective thrust -> four motor commands, with saturation flags.

Motors in the paper's order, clockwise from front-left. Each motor's thrust fraction is
``thrust + s_roll*roll + s_pitch*pitch + s_yaw*yaw`` with

    motor  position     spin  s_roll s_pitch s_yaw
    FL     front-left   CW      +1     +1     -1
    FR     front-right  CCW     -1     +1     +1
    RR     rear-right   CW      -1     -1     -1
    RL     rear-left    CCW     +1     -1     +1

FRD signs: positive roll (right side down) needs more thrust on the left, positive pitch (nose up) more
at the front, and positive yaw (nose right, clockwise from above) is the reaction to the CCW rotors
speeding up.

When the demand does not fit in [0, 1] per motor, attitude wins over thrust and yaw comes last:
roll and pitch are scaled down only if their spread alone exceeds the motors' range, then collective
thrust shifts to make them fit (this lifts thrust off zero for a large correction near idle, as PX4's
air mode for roll and pitch does), then yaw gets what headroom is left. Yaw never moves the collective
(PX4 lets it take up to 15 % of thrust; here the altitude demand wins over yaw), and roll, pitch and the
collective come out the same whatever yaw is asked. The flags say which axes could not be delivered
in which direction, for the rate PIDs' and the altitude loop's anti-windup. Keeping the collective
the altitude loop asks for at the top is the position loop's job: it limits the tilt so that the
vertical demand fits under MPC_THR_MAX (control/position.py).

With yaw given up after a motor failure (``Mixer.yaw_enabled``) the two diagonal pairs' collectives are set apart
where one pair's roll/pitch torque leaves it no room for the demand, so that the collective asked is still
delivered (``_pair_collectives``): the yaw this makes is the vehicle's turn, already let go.

Finally the command is the thrust model inverted (PX4's THR_MDL_FAC):
``thrust = fac*u**2 + (1 - fac)*u``, with u the fraction of maximum rotor speed; fac=1 is a rotor
whose thrust is quadratic in speed, fac=0 a motor whose thrust is linear in command.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.control.pid import clamp
from autopilot.core.messages import MotorOutputs, TorqueSetpoint, make

if TYPE_CHECKING:
    from autopilot.core.params import Params


class MixerSaturation(NamedTuple):
    """Which demands the mixer had to cut, by axis and sign of the demand.

    ``roll_pos``: a larger roll torque cannot be delivered (the positive demand was cut); and so on.
    ``thrust_pos``: collective thrust was lowered below the demand, ``thrust_neg``: raised above it.
    """

    roll_pos: bool = False
    roll_neg: bool = False
    pitch_pos: bool = False
    pitch_neg: bool = False
    yaw_pos: bool = False
    yaw_neg: bool = False
    thrust_pos: bool = False
    thrust_neg: bool = False


NO_SATURATION = MixerSaturation()


def thrust_from_command(u: float, thr_mdl_fac: float) -> float:
    """Relative thrust 0..1 of a motor commanded to u (fraction of maximum rotor speed)."""
    return thr_mdl_fac * u * u + (1.0 - thr_mdl_fac) * u


def command_from_thrust(thrust: float, thr_mdl_fac: float) -> float:
    """The command u in [0, 1] that gives relative thrust ``thrust``: the positive root of the model.

    Written as 2t / (b + sqrt(b^2 + 4 f t)) rather than the schoolbook (-b + sqrt(...)) / 2f, which
    divides by zero at f = 0 and loses digits to cancellation for small f.
    """
    if thrust <= 0.0:
        return 0.0
    if thrust >= 1.0:
        return 1.0
    b = 1.0 - thr_mdl_fac
    return 2.0 * thrust / (b + math.sqrt(b * b + 4.0 * thr_mdl_fac * thrust))


def _pair_collectives(roll: float, pitch: float, thrust: float) -> tuple[float, float]:
    """Yaw given up (a motor failure): the yaw freedom spent on the collective. Returns the collectives of the pairs
    (front-left, rear-right) and (front-right, rear-left).

    On a quad X each diagonal pair holds one torque alone: front-left minus rear-right is 2(roll + pitch), front-right
    minus rear-left is 2(pitch - roll); the pairs' means add up to the collective, and their difference is yaw. With
    yaw free the two means need not be equal, so the failed motor's pair, whose torque takes all its room (the rate
    loop drives the suspect to a limit and its partner to the other), no longer drags the healthy pair's collective
    down with it, as one shared collective did (motor stuck on the mission leg, seed 2: the rear-left cut to 0 and
    the front-left and rear-right held under 0.9 while the altitude loop asked 0.95; it touched down at 3.2 m/s).
    Each mean is kept as close to the demand as its pair's torque leaves room for, and what one pair cannot give the
    other takes, up to its own room: the collective asked is delivered whenever the four motors together can, and the
    means differ (the vehicle turns faster) only then. Nothing here needs to know which motor failed, which the
    detector cannot tell ("motor 1 weak or 2 stuck"): a weak motor's partner comes down to it, a stuck-high one's
    rises to it, through the rate loop as before.

    ``roll`` and ``pitch`` fit (|roll| + |pitch| <= 0.5, the caller's cut): each pair's range below is not empty."""
    demand = clamp(thrust, 0.0, 1.0)
    d_a, d_b = roll + pitch, pitch - roll  # half of each pair's difference: FL - RR, FR - RL
    lo_a, hi_a = abs(d_a), 1.0 - abs(d_a)
    lo_b, hi_b = abs(d_b), 1.0 - abs(d_b)
    m_a = clamp(demand, lo_a, hi_a)
    m_b = clamp(demand + (demand - m_a), lo_b, hi_b)  # written so that room for both gives both exactly the demand
    m_a = clamp(demand + (demand - m_b), lo_a, hi_a)  # what the second pair could not take, back to the first
    return m_a, m_b


@mypyc_attr(serializable=True)
class Mixer:
    def __init__(self, thr_mdl_fac: float = 1.0) -> None:
        self.rejected = 0
        self.yaw_enabled = True  # False after a motor failure: yaw is given up (see ``mix``); the vehicle sets it
        self.configure(thr_mdl_fac)
        self.reset()

    @classmethod
    def from_params(cls, params: Params) -> Mixer:
        """The plug-in factory (slot mixer, name quad_x): THR_MDL_FAC from the parameter table."""
        return cls(params["THR_MDL_FAC"])

    def params_updated(self, params: Params) -> None:
        self.configure(params["THR_MDL_FAC"])

    def configure(self, thr_mdl_fac: float) -> None:
        if not 0.0 <= thr_mdl_fac <= 1.0:
            raise ValueError(f"thr_mdl_fac must be in [0, 1], got {thr_mdl_fac!r}")
        self.thr_mdl_fac = float(thr_mdl_fac)

    def reset(self) -> None:
        self._last = (MotorOutputs(0.0, 0.0, 0.0, 0.0, 0.0), NO_SATURATION)

    def mix(self, t: TorqueSetpoint) -> tuple[MotorOutputs, MixerSaturation]:
        roll, pitch, yaw, thrust = t.roll, t.pitch, t.yaw, t.thrust
        if not self.yaw_enabled:
            # A motor has failed: three good rotors can hold thrust, roll and pitch but not yaw as well (Mueller
            # and D'Andrea's relaxed hover: the vehicle turns, and stays level). Asking yaw too would take the
            # headroom the failed motor's neighbours need for the attitude, as it did before (a fly-away).
            yaw = 0.0
        if not math.isfinite(roll + pitch + yaw + thrust):
            self.rejected += 1
            return self._last

        # Roll and pitch: every sign combination occurs on some motor, so the widest offset is |r|+|p|.
        rp = abs(roll) + abs(pitch)
        rp_cut = rp > 0.5
        if rp_cut:
            k = 0.5 / rp
            roll_out, pitch_out, rp = roll * k, pitch * k, 0.5
        else:
            roll_out, pitch_out = roll, pitch

        if self.yaw_enabled:
            # Collective: the demand clamped to [0, 1], then shifted so that roll and pitch fit.
            # (clamp(clamp(thrust, 0, 1), rp, 1 - rp) written out: this runs every tick)
            x = 0.0 if thrust < 0.0 else 1.0 if thrust > 1.0 else thrust
            hi = 1.0 - rp
            thr_a = thr_b = thr = rp if x < rp else hi if x > hi else x
        else:
            # Each diagonal pair its own collective (the same as above where both have room, bit for bit).
            thr_a, thr_b = _pair_collectives(roll_out, pitch_out, thrust)
            thr = 0.5 * (thr_a + thr_b)
        fl = thr_a + roll_out + pitch_out
        fr = thr_b - roll_out + pitch_out
        rr = thr_a - roll_out - pitch_out
        rl = thr_b + roll_out - pitch_out

        # Yaw: raises FR and RL, lowers FL and RR, by no more than the room those motors have left.
        if yaw >= 0.0:
            yaw_out = min(yaw, 1.0 - fr, 1.0 - rl, fl, rr)
        else:
            yaw_out = max(yaw, -fr, -rl, fl - 1.0, rr - 1.0)
        yaw_out = yaw_out if yaw_out * yaw > 0.0 else 0.0  # float dust at a limit must not flip its sign

        fac = self.thr_mdl_fac
        if fac == 1.0:
            # The default, rotor speed as command: u = sqrt(thrust), inlined (this runs every tick).
            sqrt = math.sqrt
            a, b, c, d = fl - yaw_out, fr + yaw_out, rr - yaw_out, rl + yaw_out
            motors = make(MotorOutputs, (
                t.timestamp_s,
                0.0 if a <= 0.0 else 1.0 if a >= 1.0 else sqrt(a),
                0.0 if b <= 0.0 else 1.0 if b >= 1.0 else sqrt(b),
                0.0 if c <= 0.0 else 1.0 if c >= 1.0 else sqrt(c),
                0.0 if d <= 0.0 else 1.0 if d >= 1.0 else sqrt(d),
            ))
        else:
            motors = make(MotorOutputs, (
                t.timestamp_s,
                command_from_thrust(fl - yaw_out, fac),
                command_from_thrust(fr + yaw_out, fac),
                command_from_thrust(rr - yaw_out, fac),
                command_from_thrust(rl + yaw_out, fac),
            ))

        yaw_cut = yaw_out != yaw
        if rp_cut or yaw_cut or thr != thrust:
            # make(), in field order (roll, pitch, yaw, thrust; pos, neg): a saturated flight cuts every tick.
            sat = make(MixerSaturation, (
                rp_cut and roll > 0.0,
                rp_cut and roll < 0.0,
                rp_cut and pitch > 0.0,
                rp_cut and pitch < 0.0,
                yaw_cut and yaw > 0.0,
                yaw_cut and yaw < 0.0,
                thr < thrust,
                thr > thrust,
            ))
        else:
            sat = NO_SATURATION
        self._last = (motors, sat)
        return self._last
