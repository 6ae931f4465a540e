"""MAVLink standard modes: which modes we fly, under which standard and PX4 names, and which one now.

AVAILABLE_MODES goes out on MAV_CMD_REQUEST_MESSAGE, for one mode by its index (1..n, param2) or for all
(param2 0), as the standard-modes spec asks; CURRENT_MODE on every change of the mode flown or intended,
and at the spec's 0.5 Hz through the telemetry streams; AVAILABLE_MODES_MONITOR on request, its ``seq``
always 0 because our list never changes.

A mode is standard where the spec's description fits what it flies: POSITION_HOLD is our POSITION (sticks
move it, released it holds position and altitude), ALTITUDE_HOLD our ALTITUDE, SAFE_RECOVERY our RTL (the
spec: "more commonly referred to as RTL"), MISSION, LAND and TAKEOFF. The rest are custom modes with
PX4's names (standard modes carry no name: the ground station has its own). ``custom_mode`` is always
PX4's encoding, so any listed mode can also be set with DO_SET_MODE. Enum values are pymavlink's.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from autopilot.mavlink import identity
from autopilot.mavlink.state import VehicleState

M = mavlink
CURRENT_MODE_HZ = 0.5  # the spec's nominal rate, besides every change

STANDARD: dict[FlightMode, int] = {
    FlightMode.POSITION: M.MAV_STANDARD_MODE_POSITION_HOLD,
    FlightMode.ALTITUDE: M.MAV_STANDARD_MODE_ALTITUDE_HOLD,
    FlightMode.RTL: M.MAV_STANDARD_MODE_SAFE_RECOVERY,
    FlightMode.MISSION: M.MAV_STANDARD_MODE_MISSION,
    FlightMode.LAND: M.MAV_STANDARD_MODE_LAND,
    FlightMode.TAKEOFF: M.MAV_STANDARD_MODE_TAKEOFF,
    FlightMode.ORBIT: M.MAV_STANDARD_MODE_ORBIT,
}
_FROM_STANDARD = {standard: mode for mode, standard in STANDARD.items()}

# PX4's names for the custom ones (``mode_util::nav_state_names``).
CUSTOM_NAMES: dict[FlightMode, str] = {
    FlightMode.ACRO: "Acro",
    FlightMode.STABILIZED: "Stabilized",
    FlightMode.HOLD: "Hold",
    FlightMode.OFFBOARD: "Offboard",
    FlightMode.FOLLOW_TARGET: "Follow Target",
}
assert set(STANDARD) | set(CUSTOM_NAMES) == set(FlightMode), "every flight mode is listed once"

# For pilots who know what they ask for: rate control, raw angle control, a companion computer's modes.
ADVANCED = frozenset({FlightMode.ACRO, FlightMode.STABILIZED, FlightMode.OFFBOARD})

MODES: tuple[FlightMode, ...] = tuple(FlightMode)  # index i + 1 on the wire


def standard_of(mode: FlightMode) -> int:
    return STANDARD.get(mode, M.MAV_STANDARD_MODE_NON_STANDARD)


def from_standard(standard: int) -> FlightMode | None:
    """The mode a MAV_STANDARD_MODE asks for; None for one we do not fly (NON_STANDARD included)."""
    return _FROM_STANDARD.get(standard)


class StandardModes:
    handles: tuple[str, ...] = ()

    def __init__(self, state: VehicleState, send: Callable[[mavlink.MAVLink_message], None]) -> None:
        self.state = state
        self._send = send
        self._reported: tuple[FlightMode, FlightMode] | None = None

    def available_mode(self, index: int) -> mavlink.MAVLink_available_modes_message:
        """AVAILABLE_MODES for mode ``index`` (1-based)."""
        mode = MODES[index - 1]
        properties = M.MAV_MODE_PROPERTY_ADVANCED if mode in ADVANCED else 0
        custom = identity.TO_PX4[mode].custom_mode
        return M.MAVLink_available_modes_message(len(MODES), index, standard_of(mode), custom, properties,
                                                 CUSTOM_NAMES.get(mode, "").encode())

    def request(self, params: tuple[float, ...]) -> bool:
        """MAV_CMD_REQUEST_MESSAGE(AVAILABLE_MODES): param2 0 sends all modes, 1..n one; False otherwise."""
        index = params[1]
        return math.isfinite(index) and index == round(index) and self.send_available(int(index))

    def send_available(self, index: int) -> bool:
        if index == 0:
            for i in range(1, len(MODES) + 1):
                self._send(self.available_mode(i))
            return True
        if 1 <= index <= len(MODES):
            self._send(self.available_mode(index))
            return True
        return False

    def current_mode(self, now_s: float = 0.0) -> mavlink.MAVLink_current_mode_message:
        mode = self.state.mode
        return M.MAVLink_current_mode_message(standard_of(mode), identity.TO_PX4[mode].custom_mode,
                                              identity.TO_PX4[self.state.intended_mode].custom_mode)

    def monitor(self, now_s: float = 0.0) -> mavlink.MAVLink_available_modes_monitor_message:
        return M.MAVLink_available_modes_monitor_message(0)

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        pass

    def tick(self, now_s: float) -> None:
        state = (self.state.mode, self.state.intended_mode)
        if state != self._reported:
            self._reported = state
            self._send(self.current_mode(now_s))
