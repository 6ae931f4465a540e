"""What the MAVLink side knows of the vehicle: the latest message of each topic on the bus, read when asked.

The services never see the vehicle; they read its state here and ask through ``VehicleCommands``. The vehicle
publishes a request's effect before the request returns (``autopilot.vehicle``), so a service that asks and then
reads sees the answer, as it would reading the commander itself. Before the vehicle has published anything the
start state stands in (disarmed, landed, HOLD, no home), which is what its commander would say.
"""

from __future__ import annotations

import math

from autopilot.core.bus import Bus
from autopilot.core.messages import (
    AttitudeEstimate,
    EstimatorStatus,
    FlightMode,
    LocalPosition,
    MissionProgress,
    VehicleStatus,
)
from autopilot.core.topics import T_ATTITUDE, T_ESTIMATOR_STATUS, T_LOCAL_POSITION, T_MISSION_PROGRESS, T_STATUS

START_STATUS = VehicleStatus(0.0, FlightMode.HOLD.value, False, True, False, False,
                             "Preflight Fail: no sensor data yet", FlightMode.HOLD.value)
START_ESTIMATOR = EstimatorStatus(0.0, False, 0, 0.0, 0.0, 0.0, False, "gyro calibrating")
START_PROGRESS = MissionProgress(0.0, -1, 0, False)


class VehicleState:
    def __init__(self, bus: Bus) -> None:
        self.bus = bus

    @property
    def status(self) -> VehicleStatus:
        return self.bus.latest(T_STATUS) or START_STATUS

    @property
    def estimator(self) -> EstimatorStatus:
        return self.bus.latest(T_ESTIMATOR_STATUS) or START_ESTIMATOR

    @property
    def mission(self) -> MissionProgress:
        return self.bus.latest(T_MISSION_PROGRESS) or START_PROGRESS

    @property
    def attitude(self) -> AttitudeEstimate | None:
        return self.bus.latest(T_ATTITUDE)

    @property
    def local_position(self) -> LocalPosition | None:
        return self.bus.latest(T_LOCAL_POSITION)

    # --- the status, read as the commander's own attributes were ---
    @property
    def mode(self) -> FlightMode:
        """The mode flown now."""
        return FlightMode[self.status.mode]

    @property
    def intended_mode(self) -> FlightMode:
        status = self.status
        return FlightMode[status.intended_mode or status.mode]

    @property
    def armed(self) -> bool:
        return self.status.armed

    @property
    def landed(self) -> bool:
        return self.status.landed

    @property
    def home_yaw_rad(self) -> float:
        """The heading when home was set (rad), NaN if none."""
        return self.status.home_yaw_rad

    @property
    def home(self) -> tuple[float, float, float] | None:
        """Home in local NED, None until it is set."""
        s = self.status
        return None if math.isnan(s.home_x_m) else (s.home_x_m, s.home_y_m, s.home_z_m)

