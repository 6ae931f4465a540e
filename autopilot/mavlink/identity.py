"""Who we say we are on the wire: PX4's encodings of vehicle type, flight mode and state.

Ground stations (QGroundControl, MAVSDK, MAVProxy) pick their PX4 code path from HEARTBEAT.autopilot and
then read the flight mode from ``custom_mode``, which PX4 packs as ``main_mode << 16 | sub_mode << 24``
(``px4_custom_mode.h``: the union's bytes 2 and 3). ``base_mode`` carries the flags PX4's HEARTBEAT
stream derives from the control mode of each navigation state (``ModeUtil/control_mode.cpp``):
custom mode always, armed, manual input for the stick modes, stabilize where an attitude loop runs,
and auto + stabilize + guided for the automatic modes.

Every translation between our FlightMode and PX4's numbers is in this file, both ways.
"""

from __future__ import annotations

from typing import NamedTuple

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode

MAV_TYPE = mavlink.MAV_TYPE_QUADROTOR
MAV_AUTOPILOT = mavlink.MAV_AUTOPILOT_PX4

# PX4_CUSTOM_MAIN_MODE
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7

# PX4_CUSTOM_SUB_MODE_AUTO
SUB_AUTO_READY = 1
SUB_AUTO_TAKEOFF = 2
SUB_AUTO_LOITER = 3
SUB_AUTO_MISSION = 4
SUB_AUTO_RTL = 5
SUB_AUTO_LAND = 6
SUB_AUTO_FOLLOW_TARGET = 8

# PX4_CUSTOM_SUB_MODE_POSCTL
SUB_POSCTL_ORBIT = 1


class Px4Mode(NamedTuple):
    main: int
    sub: int = 0

    @property
    def custom_mode(self) -> int:
        return self.main << 16 | self.sub << 24


def custom_mode_parts(custom_mode: int) -> Px4Mode:
    return Px4Mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


TO_PX4: dict[FlightMode, Px4Mode] = {
    FlightMode.ACRO: Px4Mode(MAIN_ACRO),
    FlightMode.STABILIZED: Px4Mode(MAIN_STABILIZED),
    FlightMode.ALTITUDE: Px4Mode(MAIN_ALTCTL),
    FlightMode.POSITION: Px4Mode(MAIN_POSCTL),
    FlightMode.OFFBOARD: Px4Mode(MAIN_OFFBOARD),
    FlightMode.HOLD: Px4Mode(MAIN_AUTO, SUB_AUTO_LOITER),
    FlightMode.TAKEOFF: Px4Mode(MAIN_AUTO, SUB_AUTO_TAKEOFF),
    FlightMode.LAND: Px4Mode(MAIN_AUTO, SUB_AUTO_LAND),
    FlightMode.RTL: Px4Mode(MAIN_AUTO, SUB_AUTO_RTL),
    FlightMode.MISSION: Px4Mode(MAIN_AUTO, SUB_AUTO_MISSION),
    FlightMode.FOLLOW_TARGET: Px4Mode(MAIN_AUTO, SUB_AUTO_FOLLOW_TARGET),
    FlightMode.ORBIT: Px4Mode(MAIN_POSCTL, SUB_POSCTL_ORBIT),  # as PX4 reports its Orbit mode
}
assert set(TO_PX4) == set(FlightMode), "every flight mode needs a PX4 encoding"

_AUTO_SUBS = {px4.sub: mode for mode, px4 in TO_PX4.items() if px4.main == MAIN_AUTO}
_MAIN_ONLY = {px4.main: mode for mode, px4 in TO_PX4.items() if px4.main != MAIN_AUTO and px4.sub == 0}


def from_px4(main: int, sub: int = 0) -> FlightMode | None:
    """The flight mode a PX4 (main, sub) pair asks for; None for one we do not fly.

    As PX4's commander reads DO_SET_MODE / SET_MODE: the POSCTL sub-mode is ignored but for ORBIT, AUTO without a
    sub-mode means mission, and MANUAL on a multicopter is angle-stabilised flight, our STABILIZED.
    """
    if main == MAIN_AUTO:
        return FlightMode.MISSION if sub == 0 else _AUTO_SUBS.get(sub)
    if main == MAIN_MANUAL:
        return FlightMode.STABILIZED
    if main == MAIN_POSCTL and sub == SUB_POSCTL_ORBIT:
        return FlightMode.ORBIT
    return _MAIN_ONLY.get(main)


_F = mavlink
_MANUAL = _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_STABILIZE = _F.MAV_MODE_FLAG_STABILIZE_ENABLED
_AUTO = _F.MAV_MODE_FLAG_AUTO_ENABLED | _F.MAV_MODE_FLAG_STABILIZE_ENABLED | _F.MAV_MODE_FLAG_GUIDED_ENABLED

_MODE_FLAGS: dict[FlightMode, int] = {
    FlightMode.ACRO: _MANUAL,  # rates only: no attitude loop
    FlightMode.STABILIZED: _MANUAL | _STABILIZE,
    FlightMode.ALTITUDE: _MANUAL | _STABILIZE,
    FlightMode.POSITION: _MANUAL | _STABILIZE,
    FlightMode.OFFBOARD: _STABILIZE,
    FlightMode.HOLD: _AUTO,
    FlightMode.TAKEOFF: _AUTO,
    FlightMode.LAND: _AUTO,
    FlightMode.RTL: _AUTO,
    FlightMode.MISSION: _AUTO,
    FlightMode.FOLLOW_TARGET: _AUTO,
    FlightMode.ORBIT: _AUTO,
}


def base_mode(mode: FlightMode, armed: bool, rates_only: bool = False) -> int:
    """HEARTBEAT.base_mode. ``rates_only``: offboard flying body-rate setpoints, where PX4 runs no
    attitude loop and so drops the stabilize flag."""
    flags = _F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _MODE_FLAGS[mode]
    if mode is FlightMode.OFFBOARD and rates_only:
        flags &= ~_STABILIZE
    if armed:
        flags |= _F.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def system_status(armed: bool, calibrating: bool, estimating: bool) -> int:
    """HEARTBEAT.system_status (MAV_STATE): ACTIVE armed, STANDBY disarmed with an attitude estimate;
    before that CALIBRATING while the start-up gyro calibration runs, then BOOT until the filter is up."""
    if armed:
        return _F.MAV_STATE_ACTIVE
    if calibrating:
        return _F.MAV_STATE_CALIBRATING
    if not estimating:
        return _F.MAV_STATE_BOOT
    return _F.MAV_STATE_STANDBY
