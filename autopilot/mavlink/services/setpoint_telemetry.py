"""What the vehicle is asked to do, as PX4 streams it: ATTITUDE_TARGET (the attitude and rate setpoints
the cascade flies, with thrust) and POSITION_TARGET_LOCAL_NED (the trajectory setpoint), so a ground
station or a log viewer can draw setpoint against estimate; while orbiting, ORBIT_EXECUTION_STATUS (the signed
radius, the centre in MAV_FRAME_GLOBAL, its altitude AMSL), from which QGroundControl draws the circle.
Registered on ``Telemetry`` with ``add_stream``; nothing to say while disarmed (no setpoint is flown)."""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import FlightMode
from autopilot.core.topics import T_ATTITUDE_SP, T_ORBIT, T_RATE_SP, T_TRAJECTORY_SP
from autopilot.mavlink.state import VehicleState

M = mavlink
ATTITUDE_TARGET_HZ = 2.0  # PX4's "Normal" link rates
POSITION_TARGET_HZ = 1.5
ORBIT_STATUS_HZ = 2.0

# POSITION_TARGET_TYPEMASK bits for what a NaN setpoint field leaves free.
_IGNORE_POSITION = (M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
                    M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_IGNORE_VELOCITY = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE, M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
                    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_IGNORE_ACCEL = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad) -> Hamilton quaternion (w, x, y, z), body FRD to world NED."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _ms(t_s: float) -> int:
    return int(t_s * 1000.0) & 0xFFFFFFFF


def _or_zero(value: float) -> float:
    return value if math.isfinite(value) else 0.0


class SetpointTelemetry:
    def __init__(self, state: VehicleState, origin: GeoOrigin | None = None) -> None:
        self.state = state
        self.origin = origin

    def streams(self) -> list[tuple[int, Callable[[float], mavlink.MAVLink_message | None], float]]:
        """(message id, build(now_s), default rate Hz) for ``Telemetry.add_stream``."""
        return [(M.MAVLINK_MSG_ID_ATTITUDE_TARGET, self.attitude_target, ATTITUDE_TARGET_HZ),
                (M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, self.position_target_local_ned, POSITION_TARGET_HZ),
                (M.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS, self.orbit_execution_status, ORBIT_STATUS_HZ)]

    def orbit_execution_status(self, now_s: float) -> mavlink.MAVLink_message | None:
        orbit = self.state.bus.latest(T_ORBIT)
        if orbit is None or self.origin is None or self.state.mode is not FlightMode.ORBIT:
            return None
        if not all(math.isfinite(v) for v in orbit[1:5]):
            return None  # no circle yet
        lat, lon, alt = self.origin.to_global(orbit.x_m, orbit.y_m, orbit.z_m)
        return M.MAVLink_orbit_execution_status_message(int(now_s * 1e6), orbit.radius_m, M.MAV_FRAME_GLOBAL,
                                                        round(lat * 1e7), round(lon * 1e7), alt)

    def attitude_target(self, now_s: float) -> mavlink.MAVLink_attitude_target_message | None:
        state, bus = self.state, self.state.bus
        rate = bus.latest(T_RATE_SP)
        if not state.armed or rate is None:
            return None
        att = bus.latest(T_ATTITUDE_SP)  # the last one flown: none is made while rates are flown directly
        mask = 0
        if att is not None and math.isfinite(att.roll_rad) and math.isfinite(att.pitch_rad):
            attitude = state.attitude
            yaw = att.yaw_rad if math.isfinite(att.yaw_rad) else (attitude.yaw_rad if attitude else 0.0)
            q = quaternion_from_euler(att.roll_rad, att.pitch_rad, yaw)
        else:  # acro, or offboard rates: no attitude is asked for
            q = (1.0, 0.0, 0.0, 0.0)
            mask |= M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        return M.MAVLink_attitude_target_message(_ms(rate.timestamp_s), mask, list(q), _or_zero(rate.roll_rad_s),
                                                 _or_zero(rate.pitch_rad_s), _or_zero(rate.yaw_rad_s),
                                                 _or_zero(rate.thrust))

    def position_target_local_ned(self, now_s: float) -> mavlink.MAVLink_position_target_local_ned_message | None:
        sp = self.state.bus.latest(T_TRAJECTORY_SP)
        if not self.state.armed or sp is None:
            return None
        mask = _IGNORE_ACCEL if not math.isfinite(sp.az_m_s2) else (M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                                                                    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE)
        for bit, value in zip(_IGNORE_POSITION, (sp.x_m, sp.y_m, sp.z_m), strict=True):
            mask |= 0 if math.isfinite(value) else bit
        for bit, value in zip(_IGNORE_VELOCITY, (sp.vx_m_s, sp.vy_m_s, sp.vz_m_s), strict=True):
            mask |= 0 if math.isfinite(value) else bit
        mask |= 0 if math.isfinite(sp.yaw_rad) else M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        mask |= 0 if math.isfinite(sp.yawspeed_rad_s) else M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        return M.MAVLink_position_target_local_ned_message(
            _ms(sp.timestamp_s), M.MAV_FRAME_LOCAL_NED, mask, _or_zero(sp.x_m), _or_zero(sp.y_m), _or_zero(sp.z_m),
            _or_zero(sp.vx_m_s), _or_zero(sp.vy_m_s), _or_zero(sp.vz_m_s), 0.0, 0.0, _or_zero(sp.az_m_s2),
            _or_zero(sp.yaw_rad), _or_zero(sp.yawspeed_rad_s))
