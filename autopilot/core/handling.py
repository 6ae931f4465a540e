"""Handling the airframe on the ground: the interface a simulated world offers to play the person who picks the
vehicle up and puts it down on a side, for the ground calibrations (accelerometer six sides, level horizon).

Only a simulated world implements ``AirframeHandler`` (SIL: ``autopilot.runtime.sil.Sil.handling``); a vehicle on
its own hardware has a person instead, and the MAVLink edge answers UNSUPPORTED. The flight stack never sees it:
it meets a turned airframe only in what its sensors read, exactly as it would meet a person's hands.
"""

from __future__ import annotations

from typing import Protocol

from autopilot.core.commands import Result

# PX4's calibration sides (detect_orientation_str's order) and where each puts the airframe: roll, pitch in
# degrees, from resting on its legs (body axes, applied roll then pitch: the specific force reads +-g on one axis).
SIDE_ATTITUDES_DEG = {
    "back": (0.0, 90.0),  # tail down: x reads +g
    "front": (0.0, -90.0),  # nose down
    "left": (-90.0, 0.0),  # left side down: y reads +g
    "right": (90.0, 0.0),
    "up": (180.0, 0.0),  # upside down: z reads +g
    "down": (0.0, 0.0),  # right side up, on its legs
}
SIDE_NAMES = tuple(SIDE_ATTITUDES_DEG)


class AirframeHandler(Protocol):
    def place(self, roll_deg: float, pitch_deg: float, turn_s: float) -> Result:
        """Pick the airframe up and hold it still at this roll and pitch from resting (a few degrees off, as a
        hand places it), turning it there over ``turn_s`` seconds. Refused while armed."""
        ...

    def place_side(self, side: str, turn_s: float) -> Result:
        """Hold it on one of PX4's calibration sides (``SIDE_NAMES``)."""
        ...

    def release(self, turn_s: float) -> Result:
        """Put it back on its legs: from then on the sensors read the simulator's own attitude again."""
        ...

    def spin(self, turns: float, duration_s: float) -> Result:
        """Turn the held airframe ``turns`` full circles about the vertical over ``duration_s`` seconds."""
        ...

    def set_auto(self, on: bool) -> Result:
        """``on``: follow the vehicle's calibration prompts (T_CALIBRATION) unattended, as a person reading the
        ground station would: each pending side in turn (turned a full circle when the magnetometer's asks), back
        on its legs for the level horizon and at the end."""
        ...
