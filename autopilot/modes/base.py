"""What every flight mode is: its declared needs, its inputs and its demand on the control cascade."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.messages import (
    AttitudeEstimate,
    AttitudeSetpoint,
    FlightMode,
    LocalPosition,
    ManualControl,
    RateSetpoint,
    TrajectorySetpoint,
)

if TYPE_CHECKING:
    from autopilot.core.params import Params


class ModeInputs(NamedTuple):
    now_s: float
    attitude: AttitudeEstimate
    position: LocalPosition
    manual: ManualControl | None  # None when no stick input has arrived
    home: tuple[float, float, float]  # NED, metres
    landed: bool


class ModeOutput(NamedTuple):
    """A demand on the cascade, entered at one level.

    ``trajectory`` alone: position/velocity control, the position controller chooses the attitude.
    ``attitude`` or ``rate``: the mode chooses the attitude (or body rates) itself; if its thrust is
    NaN the altitude controller supplies thrust from ``trajectory``'s z / vz (altitude hold).
    """

    trajectory: TrajectorySetpoint | None = None
    attitude: AttitudeSetpoint | None = None
    rate: RateSetpoint | None = None


@mypyc_attr(serializable=True)
class Mode:
    """A flight mode. Subclasses set the class attributes and implement ``run``.

    The declared needs below are plain attributes, read by the commander every tick. A mode whose needs follow
    its state (a stick mode's altitude hold, offboard's setpoint) assigns them when that state changes, never
    overrides them with a property: compiled (tools/build_compiled.py), a read through ``Mode`` takes the
    attribute's slot and would never see a subclass's property."""

    name: FlightMode
    requires_position = False  # needs a valid horizontal position estimate
    requires_altitude = False  # needs a valid vertical estimate
    manual_throttle = False  # thrust comes straight from the throttle stick
    allows_arming = True  # arming is allowed while this mode is selected
    requires_manual = False  # needs stick input

    def __init__(self, params: Params) -> None:
        self.p = params
        self.done = False  # set when an automatic mode has finished its job
        self.next_mode: FlightMode | None = None  # where the commander goes when done
        self.handover: tuple[float, float, float, float] | None = None  # (x, y, z, yaw) for next_mode
        # A mission's disarm item asks for it here; the commander disarms on the ground only (never forced).
        self.disarm_requested = False

    def enter(self, inputs: ModeInputs) -> None:
        self.done = False
        self.handover = None
        self.disarm_requested = False

    def run(self, inputs: ModeInputs, dt_s: float) -> ModeOutput:
        raise NotImplementedError

    def exit(self) -> None:
        pass


def hold_point(inputs: ModeInputs) -> tuple[float, float, float, float]:
    """Where the vehicle is now, and its heading: the natural point to hold."""
    pos, att = inputs.position, inputs.attitude
    return pos.x_m, pos.y_m, pos.z_m, att.yaw_rad


def deadzone(value: float, width: float) -> float:
    """Zero inside +-width, then rescaled so full stick is still 1."""
    if abs(value) <= width:
        return 0.0
    return math.copysign((abs(value) - width) / (1.0 - width), value) if width < 1.0 else 0.0
