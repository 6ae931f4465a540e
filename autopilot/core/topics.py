"""The bus's vocabulary: topic names, and the two interfaces a vehicle's edges implement.

Each topic carries one message type of ``autopilot.core.messages`` (named beside it); the latest value of each
is on the bus (``Bus.latest``) and every publish reaches the subscribers. A ``SensorSource`` (JSBSim's sensor
models in SIL, the HIL link, the MPU-6050 driver) yields ``Readings``; a ``MotorSink`` takes ``MotorOutputs``.
"""

from __future__ import annotations

from typing import Final, NamedTuple, Protocol

from autopilot.core.messages import BaroSample, ImuSample, MagSample, MotorOutputs, PositionFix

# Topic names: the bus's whole vocabulary. Final: compiled (tools/build_compiled.py), a Final str is a literal where
# it is used, where a plain module global is a dict lookup at every publish.
T_IMU: Final = "sensor_imu"
T_MAG: Final = "sensor_mag"
T_BARO: Final = "sensor_baro"
T_POSITION_FIX: Final = "sensor_position"  # a mocap or GPS fix, as it arrived (delayed)
T_ATTITUDE: Final = "vehicle_attitude"
T_LOCAL_POSITION: Final = "vehicle_local_position"
T_STATUS: Final = "vehicle_status"
T_TRAJECTORY_SP: Final = "trajectory_setpoint"
T_ATTITUDE_SP: Final = "vehicle_attitude_setpoint"
T_RATE_SP: Final = "vehicle_rates_setpoint"
T_TORQUE_SP: Final = "vehicle_torque_setpoint"
T_MOTORS: Final = "actuator_motors"
T_MANUAL: Final = "manual_control_setpoint"
T_LOOP_TIMING: Final = "loop_timing"  # LoopTiming, published by whoever owns the loop (Sil, HIL, hardware)
T_TRUTH: Final = "sim_truth"  # VehicleTruth: the simulator's ground truth (SIL, HIL), for logs and plots
T_BATTERY: Final = "battery_status"  # BatteryState, published by whoever has a battery (the simulated LiPo in SIL, HIL)
T_ANNOUNCEMENT: Final = "announcement"  # Announcement: every line for the operator, whoever said it
T_ESTIMATOR_STATUS: Final = "estimator_status"  # EstimatorStatus: gyro calibration, attitude filter
T_CALIBRATION: Final = "calibration_event"  # CalibrationEvent: each step of an accel or level calibration as it happens
T_MISSION_PROGRESS: Final = "mission_progress"  # MissionProgress: current item, count, finished
T_ORBIT: Final = "orbit_status"  # OrbitStatus: the orbit flown, while in ORBIT
T_MISSION_ITEM_REACHED: Final = "mission_item_reached"  # MissionItemReached: one per item reached
# The mission the mission mode flies, as set: an ``autopilot.navigation.mission.Mission`` (immutable, its items
# in local NED), published each time it is set. Not a timestamped message: the flight log writes its items.
T_MISSION_PLAN: Final = "mission_plan"


class Readings(NamedTuple):
    """One tick's new samples from the sensor source; None where nothing new arrived."""

    imu: ImuSample | None
    mag: MagSample | None
    baro: BaroSample | None
    position: PositionFix | None


class SensorSource(Protocol):
    def read(self, now_s: float) -> Readings: ...


class MotorSink(Protocol):
    def write(self, motors: MotorOutputs) -> None: ...
