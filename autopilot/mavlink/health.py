"""What SYS_STATUS says of the sensors and loops: present, enabled, healthy, bit by bit.

The vehicle publishes every sample as it arrives (T_IMU, T_MAG, T_BARO, T_POSITION_FIX), so ``SensorWatch``
subscribes to them and remembers when each kind last arrived: that is what "healthy" means for a sensor here
(fresh), and for the gyro also calibrated (``EstimatorStatus``). Position comes from GPS (fixes with
satellites) or motion capture (``VISION_POSITION``); which bit is used follows the fixes that actually arrive.
The loops' bits follow the ``VehicleStatus``: armed, the mode flown and what it needs.

QGroundControl's "ready to fly" and MAVSDK's ``is_armable`` read the PREARM_CHECK bit (enabled and
healthy when the commander's pre-arm check passes); MAVSDK's calibration and position health read the
gyro, accel, mag, GPS and vision bits.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from autopilot.core.topics import T_BARO, T_IMU, T_MAG, T_POSITION_FIX
from autopilot.mavlink.state import VehicleState

if TYPE_CHECKING:
    from autopilot.core.bus import Bus
    from autopilot.core.messages import BaroSample, ImuSample, MagSample, PositionFix
    from autopilot.core.params import Params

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
    """When each kind of sample last arrived, on the loop's clock.

    A sample carries the time it was taken, not when it arrived, so arrival is the time of the loop's tick:
    ``tick(now_s)`` comes first in every round of the server (before the vehicle reads its sensors in the
    same tick), and every sample published after it arrived at ``now_s``."""

    def __init__(self, bus: Bus) -> None:
        self.now_s = -math.inf
        self.imu_s = self.mag_s = self.baro_s = self.position_s = -math.inf
        self.position_is_gps = False
        self._unsubscribe = [bus.subscribe(T_IMU, self._imu), bus.subscribe(T_MAG, self._mag),
                             bus.subscribe(T_BARO, self._baro), bus.subscribe(T_POSITION_FIX, self._position)]

    def tick(self, now_s: float) -> None:
        self.now_s = now_s

    def close(self) -> None:
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []

    def _imu(self, sample: ImuSample) -> None:
        self.imu_s = self.now_s

    def _mag(self, sample: MagSample) -> None:
        self.mag_s = self.now_s

    def _baro(self, sample: BaroSample) -> None:
        self.baro_s = self.now_s

    def _position(self, fix: PositionFix) -> None:
        self.position_s = self.now_s
        self.position_is_gps = fix.num_sats > 0


class SensorBits(NamedTuple):
    present: int
    enabled: int
    health: int


def sensor_bits(state: VehicleState, params: Params, watch: SensorWatch, now_s: float) -> SensorBits:
    present = enabled = health = 0

    def bit(flag: int, is_present: bool, is_enabled: bool, is_healthy: bool) -> None:
        nonlocal present, enabled, health
        if is_present:
            present |= flag
            if is_enabled:
                enabled |= flag
            if is_healthy:
                health |= flag

    p = params
    estimator = state.estimator
    imu_seen, imu_fresh = watch.imu_s > -math.inf, now_s - watch.imu_s <= IMU_TIMEOUT_S
    bit(GYRO, imu_seen, True, imu_fresh and estimator.gyro_calibrated)
    bit(ACCEL, imu_seen, True, imu_fresh)
    bit(MAG, watch.mag_s > -math.inf, bool(p["ATT_USE_MAG"]), now_s - watch.mag_s <= MAG_TIMEOUT_S)
    bit(BARO, watch.baro_s > -math.inf, bool(p["EST_USE_BARO"]), now_s - watch.baro_s <= BARO_TIMEOUT_S)
    lp = state.local_position
    position_ok = now_s - watch.position_s <= POSITION_TIMEOUT_S and lp is not None and lp.xy_valid
    bit(GPS if watch.position_is_gps else VISION, watch.position_s > -math.inf, True, position_ok)
    bit(AHRS, True, True, estimator.attitude_ok)
    # The control loops: always there, enabled while they fly the vehicle.
    status = state.status
    armed = status.armed
    attitude_loop = armed and status.mode != FlightMode.ACRO.value
    position_loop = armed and (status.requires_position or status.requires_altitude)
    bit(RATE_CONTROL, True, armed, True)
    bit(ATTITUDE_CONTROL | YAW_CONTROL, True, attitude_loop, True)
    bit(Z_CONTROL, True, position_loop, True)
    bit(XY_CONTROL, True, armed and status.requires_position, True)
    bit(MOTORS, True, armed, True)
    bit(PREARM, True, True, armed or status.prearm_ok)
    return SensorBits(present, enabled, health)
