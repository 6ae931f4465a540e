"""Flight modes: each a class that turns inputs (sticks, a target, a mission) into a demand on the cascade."""

from autopilot.core.messages import FlightMode
from autopilot.modes.auto import Land, Mission, ReturnToLaunch, Takeoff
from autopilot.modes.base import Mode, ModeInputs, ModeOutput
from autopilot.modes.follow_target import FollowTarget
from autopilot.modes.manual import Acro, AltitudeHold, Stabilized
from autopilot.modes.orbit import Orbit
from autopilot.modes.position import Hold, Offboard, PositionControl

__all__ = [
    "Acro",
    "AltitudeHold",
    "FlightMode",
    "FollowTarget",
    "Hold",
    "Land",
    "Mission",
    "Mode",
    "ModeInputs",
    "ModeOutput",
    "Offboard",
    "Orbit",
    "PositionControl",
    "ReturnToLaunch",
    "Stabilized",
    "Takeoff",
]
