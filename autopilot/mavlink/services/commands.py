"""The command protocol: COMMAND_LONG and COMMAND_INT, exactly one COMMAND_ACK for each one received.

A command we do not carry out is answered UNSUPPORTED at once (a ground station then stops asking).
One we do goes to the commander, whose Result decides the answer: ACCEPTED; TEMPORARILY_REJECTED when
the refusal may pass by itself (estimator converging); DENIED otherwise, with the commander's reason
as a STATUSTEXT. Handlers are a table keyed by MAV_CMD: a new command is one entry.

As PX4 reads them: ARM_DISARM param1 1 arms, 0 disarms, param2 21196 forces; DO_SET_MODE param1 is
base_mode, param2/3 PX4's main and sub mode (without the custom-mode flag, base_mode's flags pick the
mode); NAV_TAKEOFF's param7 is the altitude AMSL (COMMAND_INT: z in its frame; NaN: MIS_TAKEOFF_ALT);
NAV_LAND lands where the vehicle is.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

from pymavlink.dialects.v20 import development as mavlink

from autopilot.commander import Result
from autopilot.mavlink import identity
from autopilot.mavlink.frames import GeoOrigin
from autopilot.mavlink.services.statustext import CRITICAL, WARNING
from autopilot.modes import FlightMode

M = mavlink
FORCE_MAGIC = 21196  # PX4's param2 for "arm/disarm regardless of checks"

ACCEPTED = M.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = M.MAV_RESULT_DENIED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED


class Command(NamedTuple):
    """COMMAND_LONG and COMMAND_INT read alike. ``frame`` is None for COMMAND_LONG (PX4: global, AMSL);
    for COMMAND_INT, param5/param6 are its x/y converted from 1e7 degrees."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None
    source: tuple[int, int]  # (system, component) that sent it: the ACK goes back there

    @classmethod
    def from_message(cls, msg) -> Command:
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "COMMAND_INT":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
            return cls(msg.command, params, msg.frame, source)
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        return cls(msg.command, params, None, source)


class Answer(NamedTuple):
    result: int
    reason: str = ""  # said as a STATUSTEXT when not empty


def _answer(result: Result) -> Answer:
    if result.ok:
        return Answer(ACCEPTED)
    return Answer(TEMPORARILY_REJECTED if result.temporary else DENIED, result.reason)


class CommandService:
    handles = ("COMMAND_LONG", "COMMAND_INT")

    def __init__(self, vehicle, origin: GeoOrigin, send: Callable, say: Callable[[str, int], None]) -> None:
        self.vehicle = vehicle
        self.origin = origin
        self._send = send
        self._say = say
        self.handlers: dict[int, Callable[[Command], Answer]] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_DO_SET_MODE: self.set_mode,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_NAV_LAND: self.land,
        }

    def handle(self, msg, now_s: float) -> None:
        cmd = Command.from_message(msg)
        handler = self.handlers.get(cmd.command)
        try:
            answer = handler(cmd) if handler is not None else Answer(UNSUPPORTED)
        except Exception:
            self._ack(cmd, M.MAV_RESULT_FAILED)  # a bug still owes the sender its one answer
            raise
        if answer.reason:
            self._say(answer.reason, CRITICAL if "Preflight Fail" in answer.reason else WARNING)
        self._ack(cmd, answer.result)

    def _ack(self, cmd: Command, result: int) -> None:
        system, component = cmd.source
        self._send(M.MAVLink_command_ack_message(cmd.command, result, 0, 0, system, component))

    def tick(self, now_s: float) -> None:
        pass

    # --- the commands ---
    def arm_disarm(self, cmd: Command) -> Answer:
        action = cmd.params[0]
        force = math.isfinite(cmd.params[1]) and round(cmd.params[1]) == FORCE_MAGIC
        c = self.vehicle.commander
        if action == 1.0:
            answer = _answer(c.arm(force=force))
            return answer._replace(reason=f"Arming denied: {answer.reason}") if answer.reason else answer
        if action == 0.0:
            return _answer(c.disarm(force=force))
        return Answer(DENIED, f"ARM_DISARM: param1 must be 1 (arm) or 0 (disarm), got {action:g}")

    def set_mode(self, cmd: Command) -> Answer:
        base, main, sub = cmd.params[0], cmd.params[1], cmd.params[2]
        if not all(math.isfinite(v) for v in (base, main, sub)):
            return Answer(DENIED, "DO_SET_MODE: mode numbers must be finite")
        base = int(base)
        if base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            mode = identity.from_px4(int(main), int(sub))
        else:
            mode = _mode_from_base_flags(base)
        if mode is None:
            return Answer(UNSUPPORTED, f"DO_SET_MODE: PX4 mode {int(main)}.{int(sub)} is not one we fly")
        return _answer(self.vehicle.commander.set_mode(mode))

    def takeoff(self, cmd: Command) -> Answer:
        altitude = cmd.params[6]
        if math.isfinite(altitude):
            home_z = self._home_z()
            if home_z is None:
                return Answer(TEMPORARILY_REJECTED, "Takeoff: no position estimate to climb from")
            if cmd.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                above_home = altitude
            else:  # AMSL, as PX4 reads COMMAND_LONG
                above_home = altitude - (self.origin.alt_m - home_z)
        else:
            above_home = math.nan  # MIS_TAKEOFF_ALT
        return _answer(self.vehicle.commander.takeoff(above_home))

    def land(self, cmd: Command) -> Answer:
        return _answer(self.vehicle.commander.set_mode(FlightMode.LAND))

    def _home_z(self) -> float | None:
        c = self.vehicle.commander
        if c.home is not None:
            return c.home[2]
        lp = self.vehicle.local_position
        return lp.z_m if lp is not None and lp.z_valid else None


def _mode_from_base_flags(base: int) -> FlightMode | None:
    """PX4's reading of a DO_SET_MODE without the custom-mode flag."""
    if base & M.MAV_MODE_FLAG_AUTO_ENABLED:
        return FlightMode.MISSION
    if base & M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
        return FlightMode.POSITION if base & M.MAV_MODE_FLAG_GUIDED_ENABLED else FlightMode.STABILIZED
    return None
