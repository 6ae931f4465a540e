"""Altitude loop: the paper's z PID, giving collective thrust 0..1.

NED z points down, so the PID works on height (-z): a vehicle below its setpoint (z > z_sp) gets more
thrust. The D term is on vertical velocity, ``kd * (vz - vz_sp)`` in NED terms (sinking faster than
asked -> more thrust). The hover thrust is the feed-forward, so the integral only trims the error in
MPC_THR_HOVER. The PID produces the *vertical* part of thrust; dividing by cos(roll)*cos(pitch) keeps
that part when tilted, bounded at ``max_tilt_comp_rad`` so a vehicle on its side does not go to full
power. The thrust limits are applied to the PID in vertical terms, so its integral stops at them.

An acceleration setpoint ``az_sp`` (NED, up negative; NaN none) scales the hover feed-forward by
1 - az/g: the thrust that makes that acceleration, so a setpoint that starts or stops a climb is followed
without lag (the PID would otherwise learn of it only from the error it leaves).
``vertical_demand`` is the vertical thrust the PID asks before its limits: the position loop keeps the
tilt to what leaves room for it under MPC_THR_MAX (altitude first, horizontal gets the rest).
Climb-rate control: with z_sp NaN and vz_sp finite, the position error is dropped; the integral holds
the trim it had and kd acts on the climb-rate error. Both NaN is treated as a climb rate of zero.
"""

from __future__ import annotations

import math
from typing import Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.control.pid import PID
from autopilot.core.frames import GRAVITY_M_S2

NAN = math.nan
G: Final = GRAVITY_M_S2


@mypyc_attr(serializable=True)
class AltitudeController:
    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float,
        i_limit: float,
        hover_thrust: float,
        thrust_min: float,
        thrust_max: float,
        max_tilt_comp_rad: float = math.radians(60.0),
    ) -> None:
        """Gains in thrust fraction per m, per (m s), per m/s; thrusts as fractions 0..1."""
        self.rejected = 0
        self.pid = PID(kp, ki, kd, i_limit)
        self.set_gains(kp, ki, kd, i_limit, hover_thrust, thrust_min, thrust_max, max_tilt_comp_rad)
        self.reset()

    def set_gains(
        self,
        kp: float,
        ki: float,
        kd: float,
        i_limit: float,
        hover_thrust: float,
        thrust_min: float,
        thrust_max: float,
        max_tilt_comp_rad: float = math.radians(60.0),
    ) -> None:
        if not 0.0 <= thrust_min <= hover_thrust <= thrust_max <= 1.0:
            limits = (thrust_min, hover_thrust, thrust_max)
            raise ValueError(f"need 0 <= thrust_min <= hover_thrust <= thrust_max <= 1, got {limits!r}")
        if not 0.0 <= max_tilt_comp_rad < 0.5 * math.pi:
            raise ValueError(f"max_tilt_comp_rad must be in [0, pi/2), got {max_tilt_comp_rad!r}")
        self.pid.set_gains(kp, ki, kd, i_limit)
        self.hover_thrust, self.thrust_min, self.thrust_max = float(hover_thrust), float(thrust_min), float(thrust_max)
        self._min_tilt_gain = math.cos(max_tilt_comp_rad)

    def reset(self) -> None:
        self.pid.reset()
        self.thrust = self.hover_thrust  # what a refused first update returns
        self.vertical_demand = self.hover_thrust  # thrust fraction along the vertical, before the limits

    def set_saturation(self, up: bool, down: bool) -> None:
        """The mixer's collective flags: it had to cut thrust (``up``) or add thrust (``down``)."""
        self.pid.set_saturation(up, down)

    def update(
        self,
        z_sp: float,
        z: float,
        vz: float,
        dt: float,
        vz_sp: float = NAN,
        roll: float = 0.0,
        pitch: float = 0.0,
        az_sp: float = NAN,
    ) -> float:
        """Collective thrust 0..1 from NED altitude (m), vertical velocity (m/s, down positive), attitude (rad)."""
        tilt_gain = math.cos(roll) * math.cos(pitch)
        if not math.isfinite(tilt_gain):
            self.rejected += 1
            return self.thrust
        if tilt_gain < self._min_tilt_gain:
            tilt_gain = self._min_tilt_gain
        pid = self.pid
        # PID.set_output_limits without its call and check (every tick; 0 <= min <= max and a positive gain keep
        # the limits in order).
        pid.out_min, pid.out_max = self.thrust_min * tilt_gain, self.thrust_max * tilt_gain

        climb_ff = -vz_sp if math.isfinite(vz_sp) else 0.0
        hover = self.hover_thrust * (1.0 - az_sp / G) if math.isfinite(az_sp) else self.hover_thrust
        refused_before = pid.rejected
        if math.isfinite(z_sp):
            vertical = pid.update(-z_sp, -z, dt, -vz, climb_ff, hover)
        else:
            vertical = pid.update(0.0, 0.0, dt, -vz, climb_ff, hover)
        if pid.rejected != refused_before:
            self.rejected += 1  # the PID's last output predates the hover feed-forward on a first step
            return self.thrust
        self.vertical_demand = pid.p_term + pid.i_term + pid.d_term + pid.ff_term
        thrust, lo, hi = vertical / tilt_gain, self.thrust_min, self.thrust_max
        self.thrust = thrust = lo if thrust < lo else hi if thrust > hi else thrust
        return thrust
