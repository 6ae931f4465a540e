"""MAV_CMD_USER_1: the simulator's hands, to turn the airframe for the ground calibrations (SIL only).

A person turns a real vehicle from side to side while QGroundControl shows PX4's "[cal]" prompts; in SIL the
simulated world plays that person (``autopilot.core.handling.AirframeHandler``). MAVLink has no command for it, and
PX4's SITL none either, so it is MAVLink's first user-defined command, MAV_CMD_USER_1 (31010): a COMMAND_LONG any
ground station can send (pymavlink, MAVProxy's ``long USER_1 ...``, MAVSDK's command passthrough), answered by a
COMMAND_ACK that refuses in the protocol's own words, and handed to the simulated world as INJECT_FAILURE is: the
flight stack never sees it. Without a simulated world (the Pi) it is UNSUPPORTED.

    param1 0: put it back on its legs                         param4: turn time, s (NaN: 1.5)
    param1 1: hold it at roll param2, pitch param3 (degrees from resting)
    param1 2: hold it on PX4's calibration side param2 (0 back, 1 front, 2 left, 3 right, 4 up, 5 down)
    param1 3: param2 1 follows the calibration prompts unattended (auto), 0 stops
    param1 4: turn it param2 full circles about the vertical over param4 seconds (NaN: 4)

A ground station that places or spins it plays the person itself: the unattended hands (``autopilot sil``'s default)
stop following the prompts, as two people turning one airframe would fight (param1 3, param2 1 brings them back).
A placement is a few degrees off, as a hand's. Refused while armed (TEMPORARILY_REJECTED); a bad parameter is
DENIED and changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.handling import SIDE_NAMES, AirframeHandler
from autopilot.mavlink.services.commands import Answer, Command

M = mavlink
MAV_CMD_SIM_HANDLE = M.MAV_CMD_USER_1
DEFAULT_TURN_S = 1.5


class HandlingService:
    handles: tuple[str, ...] = ()  # through the command service's table

    def __init__(self, handler: AirframeHandler | None) -> None:
        self.handler = handler

    def command_handlers(self) -> dict[int, Callable[[Command], Answer]]:
        return {MAV_CMD_SIM_HANDLE: self.handle_command}

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        pass

    needs_tick = False  # acts on messages only: the endpoint skips its tick (see Endpoint.add)

    def tick(self, now_s: float) -> None:
        pass

    def handle_command(self, cmd: Command) -> Answer:
        h = self.handler
        if h is None:
            return Answer(M.MAV_RESULT_UNSUPPORTED, "Airframe handling: no simulated world on this vehicle")
        action, a, b, turn_s = cmd.params[:4]
        turn_s = DEFAULT_TURN_S if math.isnan(turn_s) else turn_s
        if not math.isfinite(action) or action not in (0, 1, 2, 3, 4):
            return Answer(M.MAV_RESULT_DENIED, "Airframe handling: param1 must be 0, 1, 2, 3 or 4")
        if action == 0:
            result = h.release(turn_s)
        elif action == 1:
            result = h.place(a, b, turn_s)
        elif action == 2:
            if not (math.isfinite(a) and a == int(a) and 0 <= a < len(SIDE_NAMES)):
                return Answer(M.MAV_RESULT_DENIED,
                              "Airframe handling: side must be 0..5 (back front left right up down)")
            result = h.place_side(SIDE_NAMES[int(a)], turn_s)
        elif action == 4:
            result = h.spin(a, 4.0 if math.isnan(cmd.params[3]) else turn_s)
        else:
            if a not in (0, 1):
                return Answer(M.MAV_RESULT_DENIED, "Airframe handling: auto must be 0 or 1")
            result = h.set_auto(a == 1)
        if result.ok:
            if action != 3:
                h.set_auto(False)  # this ground station turns it now, not the unattended hands as well
            return Answer(M.MAV_RESULT_ACCEPTED)
        return Answer(M.MAV_RESULT_TEMPORARILY_REJECTED if result.temporary else M.MAV_RESULT_DENIED,
                      f"Airframe handling: {result.reason}")
