"""HEARTBEAT out at 1 Hz with PX4's identity and the mode actually flown; ground-station heartbeats
noted and fed to the vehicle's link-loss failsafe every tick (``VehicleCommands.gcs_link``)."""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.commands import VehicleCommands
from autopilot.mavlink import identity
from autopilot.mavlink.services.periodic import Periodic
from autopilot.mavlink.state import VehicleState

PERIOD_S = 1.0


class Heartbeat:
    handles = ("HEARTBEAT",)

    def __init__(self, state: VehicleState, commands: VehicleCommands, send: Callable[[mavlink.MAVLink_message], None],
                 period_s: float = PERIOD_S) -> None:
        self.state = state
        self.commands = commands
        self._send = send
        self.schedule = Periodic(period_s)
        self.gcs_last_seen_s = math.nan  # the latest heartbeat from any ground station
        self.peers: dict[tuple[int, int], tuple[int, float]] = {}  # (sysid, compid) -> (MAV_TYPE, last seen s)

    def gcs_seen_within(self, now_s: float, timeout_s: float) -> bool:
        return now_s - self.gcs_last_seen_s <= timeout_s  # False while none was ever seen (NaN)

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self.peers[(msg.get_srcSystem(), msg.get_srcComponent())] = (msg.type, now_s)
        if msg.type == mavlink.MAV_TYPE_GCS:
            self.gcs_last_seen_s = now_s

    def tick(self, now_s: float) -> None:
        self.commands.gcs_link(now_s, self.gcs_last_seen_s)
        if self.schedule.due(now_s):
            self._send(self.message())

    def message(self) -> mavlink.MAVLink_heartbeat_message:
        state = self.state
        status = state.status
        mode = state.mode
        estimator = state.estimator
        # CALIBRATING while the gyro calibration or a ground calibration (accel, level) runs, as PX4's.
        calibrating = not estimator.gyro_calibrated or bool(estimator.ground_calibration)
        return mavlink.MAVLink_heartbeat_message(
            identity.MAV_TYPE,
            identity.MAV_AUTOPILOT,
            identity.base_mode(mode, status.armed, status.rates_only),
            identity.TO_PX4[mode].custom_mode,
            identity.system_status(status.armed, calibrating, state.attitude is not None),
            3,  # MAVLink version
        )
