"""What SYS_STATUS says of the sensors and loops: present, enabled, healthy, bit by bit.

The vehicle reports only its IMU and attitude health, so ``SensorWatch`` sits between the vehicle and
its sensor source, passes every reading through untouched and remembers when each kind of sample last
arrived: that is what "healthy" means for a sensor here (fresh), and for the gyro also calibrated.
Position comes from GPS (fixes with satellites) or motion capture (``VISION_POSITION``); which bit is
used follows the fixes that actually arrive.

QGroundControl's "ready to fly" and MAVSDK's ``is_armable`` read the PREARM_CHECK bit (enabled and
healthy when the commander's pre-arm check passes); MAVSDK's calibration and position health read the
gyro, accel, mag, GPS and vision bits.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from pymavlink.dialects.v20 import development as mavlink

from autopilot.modes import FlightMode

# How old a sample may be and still count as healthy, s: a few of each sensor's periods.
IMU_TIMEOUT_S = 0.1
MAG_TIMEOUT_S = 0.5
BARO_TIMEOUT_S = 0.5
POSITION_TIMEOUT_S = 1.0

GYRO = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
ACCEL = mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
MAG = mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
BARO = mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
VISION = mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
RATE_CONTROL = mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
ATTITUDE_CONTROL = mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
YAW_CONTROL = mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
Z_CONTROL = mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
XY_CONTROL = mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
MOTORS = mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
AHRS = mavlink.MAV_SYS_STATUS_AHRS
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


class SensorWatch:
    """A sensor source that is another sensor source, watched. Install with ``SensorWatch.install``."""

    def __init__(self, source) -> None:
        self.source = source
        self.imu_s = self.mag_s = self.baro_s = self.position_s = -math.inf
        self.position_is_gps = False

    @classmethod
    def install(cls, vehicle) -> SensorWatch:
        """Wrap ``vehicle.source`` (once: a second call returns the watch already there)."""
        if isinstance(vehicle.source, cls):
            return vehicle.source
        vehicle.source = watch = cls(vehicle.source)
        return watch

    def read(self, now_s: float):
        r = self.source.read(now_s)
        if r.imu is not None:
            self.imu_s = now_s
        if r.mag is not None:
            self.mag_s = now_s
        if r.baro is not None:
            self.baro_s = now_s
        if r.position is not None:
            self.position_s = now_s
            self.position_is_gps = r.position.num_sats > 0
        return r


class SensorBits(NamedTuple):
    present: int
    enabled: int
    health: int


def sensor_bits(vehicle, watch: SensorWatch, now_s: float) -> SensorBits:
    present = enabled = health = 0

    def bit(flag: int, is_present: bool, is_enabled: bool, is_healthy: bool) -> None:
        nonlocal present, enabled, health
        if is_present:
            present |= flag
            if is_enabled:
                enabled |= flag
            if is_healthy:
                health |= flag

    p = vehicle.p
    c = vehicle.commander
    imu_seen, imu_fresh = watch.imu_s > -math.inf, now_s - watch.imu_s <= IMU_TIMEOUT_S
    bit(GYRO, imu_seen, True, imu_fresh and vehicle.gyro_cal.done)
    bit(ACCEL, imu_seen, True, imu_fresh)
    bit(MAG, watch.mag_s > -math.inf, bool(p["ATT_USE_MAG"]), now_s - watch.mag_s <= MAG_TIMEOUT_S)
    bit(BARO, watch.baro_s > -math.inf, bool(p["EST_USE_BARO"]), now_s - watch.baro_s <= BARO_TIMEOUT_S)
    lp = vehicle.local_position
    position_ok = now_s - watch.position_s <= POSITION_TIMEOUT_S and lp is not None and lp.xy_valid
    bit(GPS if watch.position_is_gps else VISION, watch.position_s > -math.inf, True, position_ok)
    bit(AHRS, True, True, vehicle.health().attitude_ok)
    # The control loops: always there, enabled while they fly the vehicle.
    armed = c.armed
    attitude_loop = armed and c.mode.name is not FlightMode.ACRO
    position_loop = armed and (c.mode.requires_position or c.mode.requires_altitude)
    bit(RATE_CONTROL, True, armed, True)
    bit(ATTITUDE_CONTROL | YAW_CONTROL, True, attitude_loop, True)
    bit(Z_CONTROL, True, position_loop, True)
    bit(XY_CONTROL, True, armed and c.mode.requires_position, True)
    bit(MOTORS, True, armed, True)
    bit(PREARM, True, True, c.armed or c.prearm_check().ok)
    return SensorBits(present, enabled, health)
