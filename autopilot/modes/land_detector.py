"""Landed or flying: from what the vehicle does (climb rate, speed) and what it is asked (thrust).

Like PX4's multicopter land detector without the range finder: landed is the start state; the
vehicle is flying once it climbs with real thrust; it is landed again when, for LNDMC_TRIG_TIME, it
neither moves vertically nor horizontally while the controller asks for little thrust -- or while it is
asked to go down and does not (PX4's "hit ground": an offboard descent or a setpoint below the ground holds
the thrust up, at a fraction of hover no threshold can tell from flight, but nothing flies still while
commanded down).
"""

from __future__ import annotations

import math

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)


@mypyc_attr(serializable=True)
class LandDetector:
    TAKEOFF_CLIMB_M_S = 0.2  # upward speed that, with flying thrust, means it left the ground
    LOW_THRUST_OF_HOVER = 0.35  # thrust below this fraction of hover cannot carry the vehicle
    MAX_GROUND_SPEED_M_S = 1.0
    # Still, asked down, and below this fraction of hover: the ground carries part of the weight (still in the air
    # takes at least hover thrust).
    HELD_UP_OF_HOVER = 0.9

    def __init__(self, z_vel_max_m_s: float, trigger_time_s: float, rot_max_rad_s: float = math.inf) -> None:
        self.z_vel_max_m_s = z_vel_max_m_s
        self.trigger_time_s = trigger_time_s
        self.rot_max_rad_s = rot_max_rad_s
        self.landed = True
        self._quiet_since_s: float | None = None

    def set_config(self, z_vel_max_m_s: float, trigger_time_s: float, rot_max_rad_s: float = math.inf) -> None:
        self.z_vel_max_m_s = z_vel_max_m_s
        self.trigger_time_s = trigger_time_s
        self.rot_max_rad_s = rot_max_rad_s

    def update(self, now_s: float, armed: bool, thrust: float, hover_thrust: float,
               vz_m_s: float, ground_speed_m_s: float, descent_demanded: bool = False,
               rotation_rad_s: float = 0.0) -> bool:
        """``rotation_rad_s``: the body's angular speed; a vehicle turning faster than LNDMC_ROT_MAX is not resting
        on the ground, whatever its thrust (a stuck motor spins it while it climbs on little thrust)."""
        if not armed:
            self.landed = True
            self._quiet_since_s = None
            return True
        if self.landed:
            if thrust > 0.8 * hover_thrust and vz_m_s < -self.TAKEOFF_CLIMB_M_S:
                self.landed = False
                self._quiet_since_s = None
            return self.landed
        quiet = (
            rotation_rad_s < self.rot_max_rad_s
            and abs(vz_m_s) < self.z_vel_max_m_s
            and ground_speed_m_s < self.MAX_GROUND_SPEED_M_S
            and (thrust < self.LOW_THRUST_OF_HOVER * hover_thrust
                 or (descent_demanded and thrust < self.HELD_UP_OF_HOVER * hover_thrust))
        )
        if not quiet:
            self._quiet_since_s = None
        elif self._quiet_since_s is None:
            self._quiet_since_s = now_s
        elif now_s - self._quiet_since_s >= self.trigger_time_s:
            self.landed = True
        return self.landed
