"""A small-angle P attitude controller: the simplest thing that flies in pyquad's attitude_controller slot.

Each body rate is the gain times its own angle's error (roll -> p, pitch -> q, heading -> r), the textbook law
for small tilts. pyquad's built-in ``euler`` controller maps the Euler rates into body rates exactly and plans
yaw; ``quat`` is PX4's. Comparing this one with them shows what those refinements buy.

The interface (``autopilot.core.slots.AttitudeController``):

- the factory is called once with the parameter table (``params["NAME"]`` gives a value);
- ``update(sp, att)`` every tick: the attitude setpoint and estimate messages in, a ``RateSetpoint`` out;
- ``params_updated(params)`` after any parameter change, ``reset()`` on arming and disarming.
It does no I/O and reads no clock: numbers in, numbers out.
"""

from __future__ import annotations

import math

from autopilot.core.messages import AttitudeEstimate, AttitudeSetpoint, RateSetpoint

DEG = math.pi / 180.0


class SimpleAttitudeController:
    def __init__(self, params) -> None:
        self.params_updated(params)
        self.reset()

    def params_updated(self, params) -> None:
        # The built-in's gains and limits (MC_ROLL_P, ...: rad/s per rad; MC_*RATE_MAX in deg/s), so that the
        # comparison is of the law, not of the tuning. A plug-in needing its own parameter adds it to the one
        # table (autopilot/core/params.py) upstream.
        self.kp = (params["MC_ROLL_P"], params["MC_PITCH_P"], params["MC_YAW_P"])
        self.limit = (params["MC_ROLLRATE_MAX"] * DEG, params["MC_PITCHRATE_MAX"] * DEG,
                      params["MC_YAWRATE_MAX"] * DEG)

    def reset(self) -> None:
        self.last = (0.0, 0.0, 0.0)

    def update(self, sp: AttitudeSetpoint, att: AttitudeEstimate) -> RateSetpoint:
        yaw_ff = sp.yaw_rate_rad_s if math.isfinite(sp.yaw_rate_rad_s) else 0.0
        if math.isfinite(sp.yaw_rad):
            yaw_err = math.remainder(sp.yaw_rad - att.yaw_rad, 2.0 * math.pi)  # 179 -> -179 deg is 2 deg
        else:
            yaw_err = 0.0  # no heading hold: fly the yaw rate alone
        errors = (sp.roll_rad - att.roll_rad, sp.pitch_rad - att.pitch_rad, yaw_err)
        if not all(math.isfinite(e) for e in errors):
            return RateSetpoint(att.timestamp_s, *self.last, sp.thrust)  # refuse a NaN: the last rates
        rates = [k * e for k, e in zip(self.kp, errors, strict=True)]
        rates[2] += yaw_ff
        p, q, r = (max(-lim, min(lim, v)) for v, lim in zip(rates, self.limit, strict=True))
        self.last = (p, q, r)
        return RateSetpoint(att.timestamp_s, p, q, r, sp.thrust)
