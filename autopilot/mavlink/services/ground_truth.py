"""HIL_STATE_QUATERNION on request: the simulator's ground truth, as PX4 SITL sends it to a ground station
(MAVSDK's ``telemetry.set_rate_ground_truth()`` asks with SET_MESSAGE_INTERVAL, others with REQUEST_MESSAGE).

The truth is the latest ``VehicleTruth`` on the bus (``T_TRUTH``), which the SIL and HIL runtimes publish and
nothing else does: a vehicle on its own hardware has none, and there the message stays "not one of ours"
(SET_MESSAGE_INTERVAL FAILED, REQUEST_MESSAGE DENIED), as before. Not streamed unless asked.

Fields as the MAVLink spec has them: the attitude quaternion (w, x, y, z) body FRD -> NED; body rates rad/s;
lat/lon in 1e7 degrees and alt in mm AMSL from the same ``GeoOrigin`` as GLOBAL_POSITION_INT; NED velocities
in cm/s; accelerations in mG, the body-frame specific force (what an ideal accelerometer reads, the same as our
HIL simulator sends); the airspeeds in cm/s. The bus carries no wind, so both airspeeds are the ground-relative
speed, as PX4 reports them for a vehicle without an airspeed sensor.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core import units
from autopilot.core.frames import GeoOrigin
from autopilot.core.topics import T_TRUTH

if TYPE_CHECKING:
    from autopilot.core.bus import Bus

M = mavlink


class GroundTruth:
    def __init__(self, bus: Bus, origin: GeoOrigin) -> None:
        self.bus = bus
        self.origin = origin

    def available(self) -> bool:
        """True once a simulator has published its truth (SIL, HIL); never on hardware."""
        return self.bus.latest(T_TRUTH) is not None

    def message(self, now_s: float) -> mavlink.MAVLink_hil_state_quaternion_message | None:
        t = self.bus.latest(T_TRUTH)
        if t is None:
            return None
        lat, lon, alt_mm = self.origin.to_global_int(t.x_m, t.y_m, t.z_m)
        speed = units.cm_s_speed(math.sqrt(t.vx_m_s ** 2 + t.vy_m_s ** 2 + t.vz_m_s ** 2))
        return M.MAVLink_hil_state_quaternion_message(
            max(0, round(t.timestamp_s * 1e6)), [t.qw, t.qx, t.qy, t.qz], t.p_rad_s, t.q_rad_s, t.r_rad_s,
            lat, lon, alt_mm, units.cm_s(t.vx_m_s), units.cm_s(t.vy_m_s), units.cm_s(t.vz_m_s), speed, speed,
            units.milli_g(t.ax_m_s2), units.milli_g(t.ay_m_s2), units.milli_g(t.az_m_s2))
