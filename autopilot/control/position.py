"""Horizontal position loop: the paper's x and y PIDs, giving the roll and pitch setpoints.

Each axis (north, east) runs a PID on the NED position error whose D term is on velocity,
``kd * (v_sp - v)``, with the setpoint's velocity as feed-forward (0 when NaN). A NaN position with a
finite velocity is pure velocity control: P is zero, the integrator holds the trim it had, and the
velocity error acts through kd. Both NaN: the axis is not controlled (no tilt, integrator cleared).

The PID outputs are a tilt demand in rad toward north and east: the gains read "rad of tilt per metre
of error" (and per m/s). For small angles a tilt alpha gives a horizontal acceleration g*tan(alpha), so
the outputs are about a/g: kp = 0.25 rad/m asks ~2.5 m/s^2 per metre of error. The demand is rotated
into the heading frame by the current yaw, limited as a whole (the direction is kept), and turned into
the ZYX Euler roll and pitch whose thrust axis leans exactly that far that way.
In FRD: forward is pitch negative (nose down), right is roll positive.

The limit is applied to the demand, before the attitude loop sees it, and it keeps the altitude
(PX4's PositionControl: vertical thrust first, horizontal gets what is left, MPC_THR_XY_MARG):
- never more than ``tilt_max_rad`` (MPC_TILTMAX_AIR);
- given the altitude loop's vertical thrust demand ``thrust_z`` (fraction of full thrust, the part along
  the vertical), never more tilt than the collective limit ``thrust_max`` leaves room for:
  tan(tilt) <= sqrt(thrust_max^2 - thrust_z^2) / thrust_z, so that thrust_z / cos(tilt) still fits;
- except that the horizontal part always keeps up to ``thrust_xy_margin`` of thrust: when the vertical
  demand alone would take all of ``thrust_max``, vertical is held at sqrt(thrust_max^2 - margin^2) and
  horizontal gets the margin, so a vehicle sinking at full power still steers (PX4's MPC_THR_XY_MARG).
Without a vertical demand (NaN: thrust given from outside) only ``tilt_max_rad`` applies.
The PIDs do not integrate past whichever limit cut the demand.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.control.pid import PID
from autopilot.core.messages import LocalPosition, TrajectorySetpoint

if TYPE_CHECKING:
    from autopilot.core.params import Params

NAN = math.nan


DEG: Final = math.pi / 180.0


def gains_from_params(p: Params) -> tuple[float, float, float, float, float, float, float]:
    """MPC_XY_P, POS_XY_I/D/I_LIM, MPC_TILTMAX_AIR (deg -> rad), MPC_THR_MAX, MPC_THR_XY_MARG: the constructor's.
    MPC_XY_P is PX4's (m/s asked per m of error); the controller wants tilt per metre, through the velocity gain
    POS_XY_D."""
    return (p["MPC_XY_P"] * p["POS_XY_D"], p["POS_XY_I"], p["POS_XY_D"], p["POS_XY_I_LIM"], p["MPC_TILTMAX_AIR"] * DEG,
            p["MPC_THR_MAX"], p["MPC_THR_XY_MARG"])


@mypyc_attr(serializable=True)
class PositionController:
    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float,
        i_limit: float,
        tilt_max_rad: float,
        thrust_max: float = 1.0,
        thrust_xy_margin: float = 0.3,
    ) -> None:
        """Gains in rad/m, rad/(m s), rad/(m/s); ``i_limit`` and ``tilt_max_rad`` in rad; thrusts as fractions
        of full thrust 0..1 (MPC_THR_MAX, MPC_THR_XY_MARG)."""
        self.rejected = 0
        self.north = PID(kp, ki, kd, i_limit)  # limits come from set_gains, with the tilt limit
        self.east = PID(kp, ki, kd, i_limit)
        self.set_gains(kp, ki, kd, i_limit, tilt_max_rad, thrust_max, thrust_xy_margin)
        self.reset()

    @classmethod
    def from_params(cls, params: Params) -> PositionController:
        """The plug-in factory (slot position_controller, name pid): gains from the parameter table."""
        return cls(*gains_from_params(params))

    def params_updated(self, params: Params) -> None:
        self.set_gains(*gains_from_params(params))

    def set_gains(
        self,
        kp: float,
        ki: float,
        kd: float,
        i_limit: float,
        tilt_max_rad: float,
        thrust_max: float = 1.0,
        thrust_xy_margin: float = 0.3,
    ) -> None:
        if not 0.0 < tilt_max_rad < 0.5 * math.pi:
            raise ValueError(f"tilt_max_rad must be in (0, pi/2), got {tilt_max_rad!r}")
        if not (0.0 < thrust_max <= 1.0 and 0.0 <= thrust_xy_margin <= thrust_max):
            raise ValueError(f"need 0 < thrust_max <= 1 and 0 <= thrust_xy_margin <= thrust_max, "
                             f"got {thrust_max!r}, {thrust_xy_margin!r}")
        self.tilt_max = float(tilt_max_rad)
        self.thrust_max = float(thrust_max)
        self.thrust_xy_margin = float(thrust_xy_margin)
        # No single axis may ask more than the whole limit: that bounds each integrator on its own.
        self.north.set_gains(kp, ki, kd, i_limit, -self.tilt_max, self.tilt_max)
        self.east.set_gains(kp, ki, kd, i_limit, -self.tilt_max, self.tilt_max)

    def reset(self) -> None:
        self.north.reset()
        self.east.reset()
        self._last = (0.0, 0.0)
        self.tilt_limit = self.tilt_max  # the limit the last update applied, rad (for logs and tests)

    def tilt_limit_for(self, thrust_z: float, tilt_demand: float) -> float:
        """The largest tilt (rad) that keeps the vertical thrust demand ``thrust_z``, given a demand of
        ``tilt_demand`` rad (it decides how much of the horizontal margin is asked for)."""
        if not thrust_z > 0.0:  # NaN (no vertical demand) or nothing to keep
            return self.tilt_max
        t_max = self.thrust_max
        tilt = min(tilt_demand, self.tilt_max)
        # The horizontal thrust the demand wants at this vertical, up to the margin, is kept free of it.
        kept_xy = min(thrust_z * math.tan(tilt), self.thrust_xy_margin)
        z = min(thrust_z, math.sqrt(t_max * t_max - kept_xy * kept_xy))
        xy = math.sqrt(max(t_max * t_max - z * z, 0.0))
        return min(self.tilt_max, math.atan2(xy, z))

    def update(
        self, sp: TrajectorySetpoint, pos: LocalPosition, yaw_rad: float, dt: float, thrust_z: float = NAN
    ) -> tuple[float, float]:
        """(roll_sp, pitch_sp) in rad for the current heading ``yaw_rad``; ``thrust_z`` the altitude loop's
        vertical thrust demand (fraction of full thrust; NaN: none)."""
        if not math.isfinite(yaw_rad):
            self.rejected += 1
            return self._last
        tilt_n = _axis(self.north, sp.x_m, sp.vx_m_s, pos.x_m, pos.vx_m_s, dt)
        tilt_e = _axis(self.east, sp.y_m, sp.vy_m_s, pos.y_m, pos.vy_m_s, dt)

        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        fwd = c * tilt_n + s * tilt_e
        right = -s * tilt_n + c * tilt_e
        demand = math.hypot(fwd, right)
        self.tilt_limit = limit = self.tilt_limit_for(thrust_z, demand)
        limited = demand > limit
        # The cut applies to this step's output; the flags stop the integrators from the next one.
        self.north.set_saturation(limited and tilt_n > 0.0, limited and tilt_n < 0.0)
        self.east.set_saturation(limited and tilt_e > 0.0, limited and tilt_e < 0.0)
        if demand < 1e-9:
            self._last = (0.0, 0.0)
            return self._last

        # Thrust axis leaning `tilt` toward (fwd, right)/demand: in the heading frame its horizontal part is
        # (-sin(pitch)cos(roll), sin(roll)) and its vertical part cos(pitch)cos(roll) = cos(tilt).
        tilt = min(demand, limit)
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
