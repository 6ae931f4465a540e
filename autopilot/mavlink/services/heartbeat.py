"""HEARTBEAT out at 1 Hz with PX4's identity and the mode actually flown; ground-station heartbeats
noted and fed to the commander's link-loss failsafe every tick."""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink import identity
from autopilot.mavlink.services.periodic import Periodic
from autopilot.messages import RateSetpoint
from autopilot.modes import FlightMode

PERIOD_S = 1.0


class Heartbeat:
    handles = ("HEARTBEAT",)

    def __init__(self, vehicle, send: Callable, period_s: float = PERIOD_S) -> None:
        self.vehicle = vehicle
        self._send = send
        self.schedule = Periodic(period_s)
        self.gcs_last_seen_s = math.nan  # the latest heartbeat from any ground station
        self.peers: dict[tuple[int, int], tuple[int, float]] = {}  # (sysid, compid) -> (MAV_TYPE, last seen s)

    def gcs_seen_within(self, now_s: float, timeout_s: float) -> bool:
        return now_s - self.gcs_last_seen_s <= timeout_s  # False while none was ever seen (NaN)

    def handle(self, msg, now_s: float) -> None:
        self.peers[(msg.get_srcSystem(), msg.get_srcComponent())] = (msg.type, now_s)
        if msg.type == mavlink.MAV_TYPE_GCS:
            self.gcs_last_seen_s = now_s

    def tick(self, now_s: float) -> None:
        self.vehicle.commander.gcs_link(now_s, self.gcs_last_seen_s)
        if self.schedule.due(now_s):
            self._send(self.message())

    def message(self) -> mavlink.MAVLink_heartbeat_message:
        v = self.vehicle
        c = v.commander
        mode = c.mode.name
        rates_only = mode is FlightMode.OFFBOARD and isinstance(getattr(c.mode, "setpoint", None), RateSetpoint)
        return mavlink.MAVLink_heartbeat_message(
            identity.MAV_TYPE,
            identity.MAV_AUTOPILOT,
            identity.base_mode(mode, c.armed, rates_only),
            identity.TO_PX4[mode].custom_mode,
            identity.system_status(c.armed, not v.gyro_cal.done, v.attitude is not None),
            3,  # MAVLink version
        )
