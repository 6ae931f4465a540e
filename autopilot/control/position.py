"""Horizontal position loop: the paper's x and y PIDs, giving the roll and pitch setpoints.

Each axis (north, east) runs a PID on the NED position error whose D term is on velocity,
``kd * (v_sp - v)``, with the setpoint's velocity as feed-forward (0 when NaN). A NaN position with a
finite velocity is pure velocity control: P is zero, the integrator holds the trim it had, and the
velocity error acts through kd. Both NaN: the axis is not controlled (no tilt, integrator cleared).

The PID outputs are a tilt demand in rad toward north and east: the gains read "rad of tilt per metre
of error" (and per m/s). For small angles a tilt alpha gives a horizontal acceleration g*tan(alpha), so
the outputs are about a/g: kp = 0.25 rad/m asks ~2.5 m/s^2 per metre of error. The demand is rotated
into the heading frame by the current yaw, limited to ``tilt_max_rad`` as a whole (the direction is
kept), and turned into the ZYX Euler roll and pitch whose thrust axis leans exactly that far that way.
In FRD: forward is pitch negative (nose down), right is roll positive.
"""

from __future__ import annotations

import math

from autopilot.control.pid import PID
from autopilot.core.messages import LocalPosition, TrajectorySetpoint


class PositionController:
    def __init__(self, kp: float, ki: float, kd: float, i_limit: float, tilt_max_rad: float) -> None:
        """Gains in rad/m, rad/(m s), rad/(m/s); ``i_limit`` and ``tilt_max_rad`` in rad."""
        self.rejected = 0
        self.north = PID(kp, ki, kd, i_limit)  # limits come from set_gains, with the tilt limit
        self.east = PID(kp, ki, kd, i_limit)
        self.set_gains(kp, ki, kd, i_limit, tilt_max_rad)
        self.reset()

    def set_gains(self, kp: float, ki: float, kd: float, i_limit: float, tilt_max_rad: float) -> None:
        if not 0.0 < tilt_max_rad < 0.5 * math.pi:
            raise ValueError(f"tilt_max_rad must be in (0, pi/2), got {tilt_max_rad!r}")
        self.tilt_max = float(tilt_max_rad)
        # No single axis may ask more than the whole limit: that bounds each integrator on its own.
        self.north.set_gains(kp, ki, kd, i_limit, -self.tilt_max, self.tilt_max)
        self.east.set_gains(kp, ki, kd, i_limit, -self.tilt_max, self.tilt_max)

    def reset(self) -> None:
        self.north.reset()
        self.east.reset()
        self._last = (0.0, 0.0)

    def update(self, sp: TrajectorySetpoint, pos: LocalPosition, yaw_rad: float, dt: float) -> tuple[float, float]:
        """(roll_sp, pitch_sp) in rad for the current heading ``yaw_rad``."""
        if not math.isfinite(yaw_rad):
            self.rejected += 1
            return self._last
        tilt_n = _axis(self.north, sp.x_m, sp.vx_m_s, pos.x_m, pos.vx_m_s, dt)
        tilt_e = _axis(self.east, sp.y_m, sp.vy_m_s, pos.y_m, pos.vy_m_s, dt)

        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        fwd = c * tilt_n + s * tilt_e
        right = -s * tilt_n + c * tilt_e
        demand = math.hypot(fwd, right)
        limited = demand > self.tilt_max
        # The cut applies to this step's output; the flags stop the integrators from the next one.
        self.north.set_saturation(limited and tilt_n > 0.0, limited and tilt_n < 0.0)
        self.east.set_saturation(limited and tilt_e > 0.0, limited and tilt_e < 0.0)
        if demand < 1e-9:
            self._last = (0.0, 0.0)
            return self._last

        # Thrust axis leaning `tilt` toward (fwd, right)/demand: in the heading frame its horizontal part is
        # (-sin(pitch)cos(roll), sin(roll)) and its vertical part cos(pitch)cos(roll) = cos(tilt).
        tilt = min(demand, self.tilt_max)
        k = math.sin(tilt) / demand
        roll = math.asin(k * right)
        pitch = math.atan2(-k * fwd, math.cos(tilt))
        self._last = (roll, pitch)
        return self._last


def _axis(pid: PID, p_sp: float, v_sp: float, p: float, v: float, dt: float) -> float:
    if math.isfinite(p_sp):
        v_ff = v_sp if math.isfinite(v_sp) else 0.0
        return pid.update(p_sp, p, dt, measurement_rate=v, setpoint_rate=v_ff)
    if math.isfinite(v_sp):
        # Zero position error: P is silent and the integral keeps the trim (wind) it had learned.
        return pid.update(0.0, 0.0, dt, measurement_rate=v, setpoint_rate=v_sp)
    pid.reset()
    return 0.0
