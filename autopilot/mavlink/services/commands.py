"""The command protocol: COMMAND_LONG and COMMAND_INT, exactly one COMMAND_ACK for each one received.

A command we do not carry out is answered UNSUPPORTED at once (a ground station then stops asking).
One we do goes to the vehicle (``VehicleCommands``), whose Result decides the answer: ACCEPTED;
TEMPORARILY_REJECTED when the refusal may pass by itself (estimator converging); DENIED otherwise, with the
vehicle's reason as a STATUSTEXT. Handlers are a table keyed by MAV_CMD: a new command is one entry.

As PX4 reads them: ARM_DISARM param1 1 arms, 0 disarms, param2 21196 forces; DO_SET_MODE param1 is
base_mode, param2/3 PX4's main and sub mode (without the custom-mode flag, base_mode's flags pick the
mode), and the SET_MODE message is the same request, answered with DO_SET_MODE's COMMAND_ACK as PX4
does; NAV_TAKEOFF's param7 is the altitude AMSL (COMMAND_INT: z in its frame, LOCAL_NED's down from the local
origin, x/y there 1e4 m; NaN: MIS_TAKEOFF_ALT), raised to MIS_TAKEOFF_ALT above home when lower, as PX4's
navigator does ("Using minimum takeoff altitude": MAVProxy's "takeoff 3" is 3 m AMSL);
NAV_LAND lands where the vehicle is; NAV_RETURN_TO_LAUNCH returns (on the ground it is ACCEPTED and does
nothing, as PX4's return, which does not take off). A NAV_WAYPOINT is a mission item, DENIED as a command.
DO_SET_HOME puts home at the vehicle (param1 1) or at param5/6/7 (lat, lon, AMSL; QGroundControl's "Set Home
Here"); arming then keeps it, as PX4 keeps a home set by hand.

Parameters a command does not use must be 0 or NaN, as PX4 checks them (its mavsdk_tests
``test_mavlink_param_validation.py``): one set to anything else is DENIED, naming it, before the command
is looked at (``UNUSED_PARAMS``).

DO_REPOSITION flies to param5/6/7 (lat, lon, alt; NaN keeps that coordinate; COMMAND_LONG altitudes are
AMSL, COMMAND_INT's follow its frame) and holds there, heading param4 (radians, as the spec and PX4;
NaN keeps it); param1's speed is not used, the hold point being flown to directly. As PX4 it acts in
HOLD, or from any mode with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (QGroundControl's and MAVSDK's way);
without the flag elsewhere PX4 accepts and does nothing, we deny and say why. DO_CHANGE_SPEED's ground
speed (or airspeed: we have no air data) becomes MPC_XY_CRUISE, the speed missions and returns fly, at
once for one under way; it is a parameter write, so it persists (PX4 keeps it only for the flight).
DO_SET_STANDARD_MODE takes a MAV_STANDARD_MODE (``standard_modes``); one we do not fly is FAILED, as the
spec says.

SET_MESSAGE_INTERVAL and REQUEST_MESSAGE work on the telemetry streams (and what other services added to
them): an interval for a message we do not stream (HEARTBEAT included; HIL_STATE_QUATERNION without a
simulator) FAILS, a request for one we do not know is DENIED, both as PX4; a known message with nothing to say
yet (no position, no home) is TEMPORARILY_REJECTED; these answers come without a STATUSTEXT. Messages that
need the request's parameters (AVAILABLE_MODES by index) are in ``requests``. MESSAGE_INTERVAL answers
GET_MESSAGE_INTERVAL and REQUEST_MESSAGE(244, param2 id); the old REQUEST_AUTOPILOT_CAPABILITIES and
GET_HOME_POSITION are requests for AUTOPILOT_VERSION and HOME_POSITION, REQUEST_PROTOCOL_VERSION one for
PROTOCOL_VERSION.
Messages go out on every link (param7, the response target, is not needed: every link gets everything).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.commands import Result, VehicleCommands
from autopilot.core.failures import FailureInjector
from autopilot.core.failures import describe as failure_text
from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import FlightMode
from autopilot.core.params import ParamError
from autopilot.core.units import INT32_MAX
from autopilot.mavlink import identity
from autopilot.mavlink.services import standard_modes
from autopilot.mavlink.services.statustext import CRITICAL, INFO, WARNING
from autopilot.mavlink.state import VehicleState

if TYPE_CHECKING:
    from autopilot.core.params import Params
    from autopilot.mavlink.services.telemetry import Telemetry

M = mavlink
FORCE_MAGIC = 21196  # PX4's param2 for "arm/disarm regardless of checks"
PROTOCOL_VERSION_ID = 300  # pymavlink lacks the message; services/version.py defines it
REPOSITION_MAX_M = 10_000.0  # farther is a mistake, e.g. lat/lon 0 meant as "unset" (NaN is the spec's)

ACCEPTED = M.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = M.MAV_RESULT_DENIED
UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
FAILED = M.MAV_RESULT_FAILED

# Per MAV_CMD, the params (1..7) it does not use and that must be 0 or NaN (PX4's per-command masks). NAV_TAKEOFF's
# param1 (pitch, fixed-wing only) stays free: QGroundControl sends -1 there.
UNUSED_PARAMS: dict[int, tuple[int, ...]] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: (3, 4, 5, 6, 7),
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: (1, 2, 3, 4, 5, 6, 7),
    M.MAV_CMD_NAV_TAKEOFF: (2, 3),
    M.MAV_CMD_NAV_WAYPOINT: (3,),
}

_GLOBAL_AMSL = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
_GLOBAL_RELATIVE = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_ENU, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                 M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD, M.MAV_FRAME_LOCAL_FRD, M.MAV_FRAME_LOCAL_FLU)


class Command(NamedTuple):
    """COMMAND_LONG and COMMAND_INT read alike. ``frame`` is None for COMMAND_LONG (PX4: global, AMSL);
    for COMMAND_INT, param5/param6 are its x/y converted from 1e7 degrees (INT32_MAX, the spec's "not
    given", becomes NaN as COMMAND_LONG says it)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None
    source: tuple[int, int]  # (system, component) that sent it: the ACK goes back there

    @classmethod
    def from_message(cls, msg: mavlink.MAVLink_message) -> Command:
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "COMMAND_INT":
            # x/y: 1e7 degrees in a global frame, 1e4 metres in a local one (the spec's COMMAND_INT fields).
            scale = 1e-4 if msg.frame in _LOCAL_FRAMES else 1e-7
            x = math.nan if msg.x == INT32_MAX else msg.x * scale
            y = math.nan if msg.y == INT32_MAX else msg.y * scale
            params = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)
            return cls(msg.command, params, msg.frame, source)
        if msg.get_type() == "SET_MODE":
            px4 = identity.custom_mode_parts(msg.custom_mode)
            params = (float(msg.base_mode), float(px4.main), float(px4.sub), 0.0, 0.0, 0.0, 0.0)
            return cls(M.MAV_CMD_DO_SET_MODE, params, None, source)
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        return cls(msg.command, params, None, source)


class Answer(NamedTuple):
    result: int
    reason: str = ""  # said as a STATUSTEXT when not empty


def _answer(result: Result) -> Answer:
    if result.ok:
        return Answer(ACCEPTED)
    return Answer(TEMPORARILY_REJECTED if result.temporary else DENIED, result.reason)


def _int(value: float) -> int | None:
    return round(value) if math.isfinite(value) else None


class CommandService:
    handles = ("COMMAND_LONG", "COMMAND_INT", "SET_MODE")

    def __init__(self, state: VehicleState, commands: VehicleCommands, params: Params, origin: GeoOrigin,
                 send: Callable[[mavlink.MAVLink_message], None],
                 say: Callable[[str, int], None], telemetry: Telemetry | None = None,
                 failures: FailureInjector | None = None) -> None:
        """``say(text, severity)`` reaches the operator. ``telemetry`` (the streams) is what
        SET_MESSAGE_INTERVAL and REQUEST_MESSAGE act on; without it those commands are UNSUPPORTED. ``failures``
        is the simulated world INJECT_FAILURE breaks (None: there is none, the command is UNSUPPORTED)."""
        self.state = state
        self.commands = commands
        self.params = params
        self.origin = origin
        self._send = send
        self._say = say
        self.telemetry = telemetry
        self.failures = failures
        # REQUEST_MESSAGE for messages that need its parameters: msg id -> send(params 1..7) -> sent?
        self.requests: dict[int, Callable[[tuple[float, ...]], bool]] = {}
        self.handlers: dict[int, Callable[[Command], Answer]] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_DO_SET_MODE: self.set_mode,
            M.MAV_CMD_DO_SET_STANDARD_MODE: self.set_standard_mode,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_NAV_LAND: self.land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.return_to_launch,
            M.MAV_CMD_NAV_WAYPOINT: lambda cmd: Answer(
                DENIED, "NAV_WAYPOINT is a mission item; to fly to a point use DO_REPOSITION"),
            M.MAV_CMD_DO_REPOSITION: self.reposition,
            M.MAV_CMD_DO_ORBIT: self.orbit,
            M.MAV_CMD_DO_SET_HOME: self.set_home,
            M.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            M.MAV_CMD_INJECT_FAILURE: self.inject_failure,
        }
        if telemetry is not None:
            self.handlers.update({
                M.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
                M.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
                M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
                M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                    lambda cmd: self.send_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, cmd),
                M.MAV_CMD_GET_HOME_POSITION: lambda cmd: self.send_message(M.MAVLINK_MSG_ID_HOME_POSITION, cmd),
                M.MAV_CMD_REQUEST_PROTOCOL_VERSION: lambda cmd: self.send_message(PROTOCOL_VERSION_ID, cmd),
            })

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        cmd = Command.from_message(msg)
        handler = self.handlers.get(cmd.command)
        try:
            answer = _unused_set(cmd)
            if answer is None:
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

    needs_tick = False  # acts on messages only: the endpoint skips its tick (see Endpoint.add)

    def tick(self, now_s: float) -> None:
        pass

    # --- arming and modes ---
    def arm_disarm(self, cmd: Command) -> Answer:
        action = cmd.params[0]
        force = math.isfinite(cmd.params[1]) and round(cmd.params[1]) == FORCE_MAGIC
        c = self.commands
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
        return self._enter(mode)

    def set_standard_mode(self, cmd: Command) -> Answer:
        standard = _int(cmd.params[0])
        mode = standard_modes.from_standard(standard) if standard is not None else None
        if mode is None:
            return Answer(FAILED, f"DO_SET_STANDARD_MODE: standard mode {cmd.params[0]:g} is not one we fly")
        if mode is FlightMode.TAKEOFF:
            return _answer(self.commands.takeoff())  # to MIS_TAKEOFF_ALT, whatever was asked before
        return self._enter(mode)

    def _enter(self, mode: FlightMode) -> Answer:
        if mode is FlightMode.RTL and self.state.landed:
            return Answer(DENIED, "RTL: the vehicle is on the ground")
        return _answer(self.commands.set_mode(mode))

    def takeoff(self, cmd: Command) -> Answer:
        altitude = cmd.params[6]
        minimum = float(self.params["MIS_TAKEOFF_ALT"])
        if not math.isfinite(altitude):
            self._say(f"Using minimum takeoff altitude: {minimum:.2f} m", INFO)  # as PX4's navigator says it
            return _answer(self.commands.takeoff(math.nan))  # MIS_TAKEOFF_ALT
        home_z = self._home_z()
        if home_z is None:
            return Answer(TEMPORARILY_REJECTED, "Takeoff: no position estimate to climb from")
        if cmd.frame in _GLOBAL_RELATIVE:
            above_home = altitude
        elif cmd.frame == M.MAV_FRAME_LOCAL_NED:
            above_home = home_z - altitude  # z down, from the local origin
        elif cmd.frame is None or cmd.frame in _GLOBAL_AMSL:  # AMSL, as PX4 reads COMMAND_LONG
            above_home = altitude - (self.origin.alt_m - home_z)
        else:
            return Answer(DENIED, f"Takeoff: frame {cmd.frame} not supported (GLOBAL, GLOBAL_RELATIVE_ALT, "
                                  "LOCAL_NED)")
        # PX4's navigator: a take-off lower than MIS_TAKEOFF_ALT above home climbs to MIS_TAKEOFF_ALT (MAVProxy's
        # "takeoff 3" is 3 m AMSL in a COMMAND_LONG), and it complains when the difference is more than 10 cm.
        if above_home < minimum:
            if above_home < minimum - 0.1:
                self._say(f"Using minimum takeoff altitude: {minimum:.2f} m", CRITICAL)
            above_home = minimum
        return _answer(self.commands.takeoff(above_home))

    def land(self, cmd: Command) -> Answer:
        return _answer(self.commands.land())

    def return_to_launch(self, cmd: Command) -> Answer:
        if self.state.landed:
            self._say("RTL: landed, nothing to do", INFO)  # PX4's return does not take off either
            return Answer(ACCEPTED)
        return self._enter(FlightMode.RTL)

    # --- guided flight ---
    def reposition(self, cmd: Command) -> Answer:
        _, flags, _, yaw, lat, lon, alt = cmd.params
        home_now = self.state.home
        change_mode = (_int(flags) or 0) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if not change_mode and self.state.mode is not FlightMode.HOLD:
            return Answer(DENIED, "Reposition: only in HOLD, or with the change-mode flag (param2 = 1)")
        if cmd.frame is not None and cmd.frame not in _GLOBAL_AMSL + _GLOBAL_RELATIVE:
            return Answer(DENIED, f"Reposition: frame {cmd.frame} not supported (GLOBAL, GLOBAL_RELATIVE_ALT)")
        x = y = z = math.nan
        if math.isfinite(lat) and math.isfinite(lon):
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return Answer(DENIED, f"Reposition: ({lat:g}, {lon:g}) is not a latitude and longitude")
            x, y, _ = self.origin.to_local(lat, lon, self.origin.alt_m)
            home = home_now or (0.0, 0.0, 0.0)
            if math.hypot(x - home[0], y - home[1]) > REPOSITION_MAX_M:
                return Answer(DENIED, f"Reposition: more than {REPOSITION_MAX_M / 1000:g} km from home")
        if math.isfinite(alt):
            if cmd.frame in _GLOBAL_RELATIVE:
                if home_now is None:
                    return Answer(TEMPORARILY_REJECTED, "Reposition: no home yet for a relative altitude")
                z = home_now[2] - alt
            else:
                z = self.origin.alt_m - alt
        return _answer(self.commands.goto(x, y, z, yaw if math.isfinite(yaw) else math.nan))

    def orbit(self, cmd: Command) -> Answer:
        """DO_ORBIT, as PX4 takes it: param1 radius (m, > 0 clockwise, < 0 counter-clockwise), param2 tangential
        speed (m/s, its sign unused), param3 ORBIT_YAW_BEHAVIOUR, param4 orbits (PX4 ignores it: endless),
        param5/6/7 the centre (lat, lon, alt AMSL: in COMMAND_INT's relative frames too, as PX4); NaN keeps a
        value (no centre on entering: the vehicle is on the circle). Radius and speed beyond the limits are flown
        at the limits (``autopilot.modes.orbit``); a radius of 0 or a bad centre is DENIED."""
        radius, speed, yaw_behaviour, _, lat, lon, alt = cmd.params
        if cmd.frame is not None and cmd.frame not in _GLOBAL_AMSL + _GLOBAL_RELATIVE:
            return Answer(DENIED, f"Orbit: frame {cmd.frame} not supported (GLOBAL, GLOBAL_RELATIVE_ALT)")
        if math.isfinite(yaw_behaviour) and yaw_behaviour not in (0, 1, 2, 3, 4):
            return Answer(DENIED, f"Orbit: yaw behaviour {yaw_behaviour:g} is not one of ORBIT_YAW_BEHAVIOUR 0..4")
        home_now = self.state.home
        x = y = z = math.nan
        if math.isfinite(lat) and math.isfinite(lon):
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return Answer(DENIED, f"Orbit: ({lat:g}, {lon:g}) is not a latitude and longitude")
            x, y, _ = self.origin.to_local(lat, lon, self.origin.alt_m)
            home = home_now or (0.0, 0.0, 0.0)
            if math.hypot(x - home[0], y - home[1]) > REPOSITION_MAX_M:
                return Answer(DENIED, f"Orbit: centre more than {REPOSITION_MAX_M / 1000:g} km from home")
        elif math.isfinite(lat) or math.isfinite(lon):
            return Answer(DENIED, "Orbit: give the centre's latitude and longitude together (or neither)")
        if math.isfinite(alt):
            # AMSL whatever the frame says, as PX4's FlightTaskOrbit reads param7: MAVSDK's do_orbit sends its
            # absolute altitude in a COMMAND_INT left in MAVSDK's default frame, GLOBAL_RELATIVE_ALT.
            z = self.origin.alt_m - alt
        return _answer(self.commands.orbit(radius, abs(speed), yaw_behaviour, x, y, z))

    def set_home(self, cmd: Command) -> Answer:
        use_current, lat, lon, alt = cmd.params[0], cmd.params[4], cmd.params[5], cmd.params[6]
        c = self.commands
        if use_current == 1.0:
            lp = self.state.local_position
            if lp is None or not (lp.xy_valid and lp.z_valid):
                return Answer(TEMPORARILY_REJECTED, "Set home: no position estimate yet")
            return _answer(c.set_home(lp.x_m, lp.y_m, lp.z_m))
        if cmd.frame is not None and cmd.frame not in _GLOBAL_AMSL:
            return Answer(DENIED, f"Set home: frame {cmd.frame} not supported (GLOBAL, altitude AMSL)")
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)
                and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return Answer(DENIED, "Set home: param5..7 must be a latitude, longitude and AMSL altitude")
        x, y, z = self.origin.to_local(lat, lon, alt)
        here = self.state.home or (0.0, 0.0, 0.0)
        if math.hypot(x - here[0], y - here[1]) > REPOSITION_MAX_M:
            return Answer(DENIED, f"Set home: more than {REPOSITION_MAX_M / 1000:g} km from the current home")
        return _answer(c.set_home(x, y, z))

    def change_speed(self, cmd: Command) -> Answer:
        kind, speed = _int(cmd.params[0]), cmd.params[1]
        if kind in (M.SPEED_TYPE_CLIMB_SPEED, M.SPEED_TYPE_DESCENT_SPEED):
            return Answer(DENIED, "DO_CHANGE_SPEED: climb and descent speeds are MPC_Z_VEL_MAX_UP and _DN")
        if kind not in (M.SPEED_TYPE_AIRSPEED, M.SPEED_TYPE_GROUNDSPEED):
            return Answer(DENIED, f"DO_CHANGE_SPEED: unknown speed type {cmd.params[0]:g}")
        if speed == -1.0:
            return Answer(ACCEPTED)  # "no change"
        params = self.params
        if speed == -2.0:
            speed = params.spec("MPC_XY_CRUISE").default
        try:
            speed = params.set("MPC_XY_CRUISE", speed)
        except ParamError as e:
            return Answer(DENIED, f"DO_CHANGE_SPEED: {e}")
        # A mission or return under way flies its trajectory at the new speed from now on (at most MPC_XY_VEL_MAX).
        result = self.commands.set_cruise_speed(speed)
        return Answer(ACCEPTED) if result.ok else Answer(FAILED, f"DO_CHANGE_SPEED: {result.reason}")

    # --- messages on request ---
    def set_message_interval(self, cmd: Command) -> Answer:
        msg_id, interval_us = _int(cmd.params[0]), cmd.params[1]
        if msg_id is None or not math.isfinite(interval_us):
            return Answer(DENIED, "SET_MESSAGE_INTERVAL: message id and interval must be finite")
        assert self.telemetry is not None  # (these handlers are there only with telemetry)
        return Answer(ACCEPTED if self.telemetry.set_interval_us(msg_id, interval_us) else FAILED)

    def get_message_interval(self, cmd: Command) -> Answer:
        msg_id = _int(cmd.params[0])
        if msg_id is None or not 0 <= msg_id <= 0xFFFF:
            return Answer(DENIED, "GET_MESSAGE_INTERVAL: param1 must be a message id")
        assert self.telemetry is not None
        self._send(M.MAVLink_message_interval_message(msg_id, self.telemetry.interval_us(msg_id)))
        return Answer(ACCEPTED)

    def request_message(self, cmd: Command) -> Answer:
        msg_id = _int(cmd.params[0])
        if msg_id is None:
            return Answer(DENIED, "REQUEST_MESSAGE: param1 must be a message id")
        if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            return self.get_message_interval(cmd._replace(params=cmd.params[1:] + (0.0,)))
        return self.send_message(msg_id, cmd)

    def send_message(self, msg_id: int, cmd: Command) -> Answer:
        """The result code alone, no STATUSTEXT: clients ask at connect for whatever they know of, and
        each refusal said aloud would fill the operator's message list."""
        request = self.requests.get(msg_id)
        if request is not None:
            return Answer(ACCEPTED if request(cmd.params) else DENIED)  # e.g. no mode of that index
        assert self.telemetry is not None
        if not self.telemetry.offers(msg_id):
            return Answer(DENIED)  # not a message of ours (ground truth without a simulator)
        return Answer(ACCEPTED if self.telemetry.send_now(msg_id) else TEMPORARILY_REJECTED)

    # --- failure injection ---
    def inject_failure(self, cmd: Command) -> Answer:
        """MAV_CMD_INJECT_FAILURE (param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance, 0 all), as PX4: DENIED
        while SYS_FAILURE_EN is 0 (PX4's MAVLink receiver answers so before any simulator hears of it); UNSUPPORTED
        without a simulated world (``failures`` None: a vehicle on its own hardware, or HIL for now) and for a unit
        and type the world does not model; otherwise the world's answer: ACCEPTED, or DENIED for an instance it does
        not have. The world announces what it did ("Failure injection: gyro off")."""
        unit, kind, instance = (_int(v) for v in cmd.params[:3])
        if not int(self.params["SYS_FAILURE_EN"]):
            return Answer(DENIED, "Failure injection is disabled (SYS_FAILURE_EN 0)")
        if unit is None or kind is None or instance is None:
            return Answer(DENIED, "INJECT_FAILURE: param1..3 (unit, type, instance) must be finite")
        if self.failures is None:
            return Answer(UNSUPPORTED, "Failure injection: no simulated world on this vehicle")
        if not self.failures.supports(unit, kind):
            return Answer(UNSUPPORTED, f"{failure_text(unit, kind)} is not simulated")
        return _answer(self.failures.inject(unit, kind, instance))

    def _home_z(self) -> float | None:
        home = self.state.home
        if home is not None:
            return home[2]
        lp = self.state.local_position
        return lp.z_m if lp is not None and lp.z_valid else None


def _unused_set(cmd: Command) -> Answer | None:
    """DENIED for a parameter the command does not use set to other than 0 or NaN; None if all are clear."""
    for i in UNUSED_PARAMS.get(cmd.command, ()):
        value = cmd.params[i - 1]
        if not (value == 0.0 or math.isnan(value)):
            name = _cmd_name(cmd.command)
            return Answer(DENIED, f"{name}: param{i} is not used and must be 0 or NaN, got {value:g}")
    return None


def _cmd_name(command: int) -> str:
    entry = M.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


def _mode_from_base_flags(base: int) -> FlightMode | None:
    """PX4's reading of a DO_SET_MODE without the custom-mode flag."""
    if base & M.MAV_MODE_FLAG_AUTO_ENABLED:
        return FlightMode.MISSION
    if base & M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
        return FlightMode.POSITION if base & M.MAV_MODE_FLAG_GUIDED_ENABLED else FlightMode.STABILIZED
    return None
