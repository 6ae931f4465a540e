"""The mission protocol: upload, download, clear, set current, progress; the accepted mission persisted.

As the MAVLink mission protocol (mavlink.io/en/services/mission.html) and PX4's ``mavlink_mission.cpp``:

- **Upload** (GCS -> vehicle): MISSION_COUNT, then the vehicle requests each item in turn with
  MISSION_REQUEST_INT (MISSION_REQUEST once the partner has answered with the legacy MISSION_ITEM, as PX4
  switches) and ends with MISSION_ACK. A request unanswered for ``retry_s`` (PX4: 0.25 s) is sent again;
  after ``timeout_s`` (PX4: 5 s) without a word from the partner the upload is dropped with a STATUSTEXT.
  An item past the expected one is answered by re-requesting the expected one; a late duplicate of one
  already stored is dropped (its answer is on its way, and re-requesting each would echo forever). A new
  MISSION_COUNT from the same partner restarts the upload; count 0 clears the mission.
- **Every item is checked on arrival**, the first bad one ends the upload with the MISSION_ACK code that
  names the fault (frame, command, which parameter, sequence); the mission flown until then stays, since only
  a complete upload whose converted Mission validates replaces it (and is on disk first). Accepted: NAV_WAYPOINT,
  TAKEOFF, LAND, RETURN_TO_LAUNCH, LOITER_TIME, LOITER_UNLIM, DELAY (param1 s; not a time of day), DO_CHANGE_SPEED,
  and the camera, gimbal and actuator items of ``PAYLOAD_COMMANDS``, flown as no-ops (no payload here);
  DO_JUMP (param1 the target item, an integer of the mission, else INVALID_PARAM1; param2 the repeat count, an
  integer 0..65535, else INVALID_PARAM2; as PX4's, no "forever") and COMPONENT_ARM_DISARM (param1 1 arm, 0
  disarm, else INVALID_PARAM1; param2 0 or PX4's force 21196, but a mission's disarm is never forced here: it
  disarms on the ground only), in any frame.
- **Download** (vehicle -> GCS): MISSION_REQUEST_LIST -> MISSION_COUNT, the GCS pulls items with
  MISSION_REQUEST_INT (answered MISSION_ITEM_INT) or legacy MISSION_REQUEST (answered MISSION_ITEM, as PX4)
  and ends with its MISSION_ACK. Items go back exactly as they came: the wire form is kept beside the
  converted mission.
- **Fence and rally plans** (MAV_MISSION_TYPE_FENCE, _RALLY) go over the same messages, one transfer at a time
  whatever its type, each type stored (and persisted: ``fence.json``, ``rally.json``) on its own. Fence items:
  NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION (param1 the vertex count, rounded to the nearest, >= 3; a
  polygon's vertices in a row with one command and one count), NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION (param1
  the radius, > 0; 0 an empty circle), NAV_FENCE_RETURN_POINT (one; fixed-wing's); rally items: NAV_RALLY_POINT;
  global frames only.
  Refusals as PX4's: another type's item MAV_MISSION_UNSUPPORTED, a bad count or radius INVALID_PARAM1, a broken
  polygon MAV_MISSION_INVALID, a local frame UNSUPPORTED_FRAME; a refused upload leaves the stored plan. The
  accepted fence goes to the vehicle as a ``Geofence``, the rally points as ``RallyPoint``s (local NED).
  MISSION_CLEAR_ALL with MAV_MISSION_TYPE_ALL clears all three.
- **Progress**: MISSION_CURRENT at 1 Hz and at once on a change (seq, total, mission_state, mission_mode),
  from the vehicle's ``MissionProgress``; MISSION_ITEM_REACHED for each ``MissionItemReached`` it publishes.
  MISSION_SET_CURRENT and MAV_CMD_DO_SET_MISSION_CURRENT move the current item; MAV_CMD_MISSION_START
  switches to the mission and arms, as PX4's commander does. MISSION_CLEAR_ALL empties it; if the mission was
  being flown the vehicle holds where it is (PX4 loiters).

Items are converted to local NED (``frames``) with the server's origin: GLOBAL altitudes are AMSL,
GLOBAL_RELATIVE_ALT ones are above home. Home is set when arming, so before that the current altitude
estimate stands in, and the mission is converted again when the vehicle's home changes. Latitude and
longitude 0 (or NaN in MISSION_ITEM) mean "here" for take-off, land and loiter items, as QGroundControl and
MAVSDK send them (a PX4 multicopter takes off where it stands); a waypoint has no "here". In
MISSION_ITEM_INT global x, y are degrees x 1e7 whatever the frame's name (as PX4 reads them), local ones
metres x 1e4 (the protocol's rule); in MISSION_ITEM both are plain.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core import units
from autopilot.core.commands import Result, VehicleCommands
from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import FlightMode, MissionItemReached
from autopilot.core.params import atomic_write_text
from autopilot.core.topics import T_MISSION_ITEM_REACHED, T_MISSION_PLAN
from autopilot.mavlink.services.commands import Answer
from autopilot.mavlink.services.commands import Command as CommandMessage
from autopilot.mavlink.services.periodic import Periodic
from autopilot.mavlink.services.statustext import CRITICAL, INFO, WARNING
from autopilot.mavlink.state import VehicleState
from autopilot.navigation.geofence import Circle, Geofence, GeofenceError, Polygon, RallyPoint, Shape
from autopilot.navigation.mission import Command, Mission, MissionError, MissionItem

M = mavlink
NAN = math.nan

RETRY_S = 0.25  # PX4 MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT, and the protocol's item timeout
TIMEOUT_S = 5.0  # PX4 MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT: the partner is gone
MAX_ITEMS = 2000  # PX4's dataman capacity for a mission
MAX_DISTANCE_M = 10_000.0  # from the origin, north or east: the flat-earth frames are good to about there
CURRENT_PERIOD_S = 1.0
FILE_NAME = "mission.json"
FILE_FORMAT = "pyquad-mission"
FILE_VERSION = 1
UINT16_MAX = 65535

MISSION = M.MAV_MISSION_TYPE_MISSION
FENCE = M.MAV_MISSION_TYPE_FENCE
RALLY = M.MAV_MISSION_TYPE_RALLY
_TYPES = (MISSION, FENCE, RALLY)
PLAN_NAMES = {MISSION: "Mission", FENCE: "Geofence", RALLY: "Rally points"}
MAX_FENCE_ITEMS = 64  # PX4's fence storage (its test_fence_upload.py's STORED_ITEMS)
MAX_RALLY_ITEMS = 32  # safe points kept; PX4's dataman keeps a few dozen
# Per plan type: the state file and its format name.
PLAN_FILES = {MISSION: (FILE_NAME, FILE_FORMAT), FENCE: ("fence.json", "pyquad-fence"),
              RALLY: ("rally.json", "pyquad-rally")}
FENCE_POLYGON_COMMANDS = {M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True,
                          M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}
FENCE_CIRCLE_COMMANDS = {M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False}

ACCEPTED = M.MAV_MISSION_ACCEPTED
ERROR = M.MAV_MISSION_ERROR
UNSUPPORTED_FRAME = M.MAV_MISSION_UNSUPPORTED_FRAME
UNSUPPORTED = M.MAV_MISSION_UNSUPPORTED
NO_SPACE = M.MAV_MISSION_NO_SPACE
INVALID = M.MAV_MISSION_INVALID
INVALID_PARAM = {1: M.MAV_MISSION_INVALID_PARAM1, 2: M.MAV_MISSION_INVALID_PARAM2, 3: M.MAV_MISSION_INVALID_PARAM3,
                 4: M.MAV_MISSION_INVALID_PARAM4, 5: M.MAV_MISSION_INVALID_PARAM5_X,
                 6: M.MAV_MISSION_INVALID_PARAM6_Y, 7: M.MAV_MISSION_INVALID_PARAM7}
INVALID_SEQUENCE = M.MAV_MISSION_INVALID_SEQUENCE
CANCELLED = M.MAV_MISSION_OPERATION_CANCELLED

_AMSL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
_RELATIVE_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_GLOBAL_FRAMES = _AMSL_FRAMES + _RELATIVE_FRAMES
_LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED,)
_FRAMES = _GLOBAL_FRAMES + _LOCAL_FRAMES + (M.MAV_FRAME_MISSION,)

_COMMANDS = {
    M.MAV_CMD_NAV_WAYPOINT: Command.WAYPOINT,
    M.MAV_CMD_NAV_TAKEOFF: Command.TAKEOFF,
    M.MAV_CMD_NAV_LAND: Command.LAND,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: Command.RETURN_TO_LAUNCH,
    M.MAV_CMD_NAV_LOITER_TIME: Command.LOITER_TIME,
    M.MAV_CMD_NAV_LOITER_UNLIM: Command.LOITER_UNLIM,
    M.MAV_CMD_DO_CHANGE_SPEED: Command.CHANGE_SPEED,
    M.MAV_CMD_NAV_DELAY: Command.DELAY,
    M.MAV_CMD_DO_JUMP: Command.JUMP,
    M.MAV_CMD_COMPONENT_ARM_DISARM: Command.ARM_DISARM,
}
# Camera, gimbal and actuator items, as PX4's mission accepts them (MAVSDK's mission plugin sends the gimbal-manager,
# image, video and trigger-distance ones for its MissionItem's gimbal and camera fields). This vehicle has no
# payload: they are stored, downloaded as uploaded and passed through in order as no-ops. Not here: items that
# would change how the vehicle flies (DO_SET_ROI_*: PX4 yaws a multicopter toward the ROI), gripper, winch.
PAYLOAD_COMMANDS = (
    M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, M.MAV_CMD_DO_MOUNT_CONTROL,
    M.MAV_CMD_DO_MOUNT_CONFIGURE, M.MAV_CMD_DO_SET_CAM_TRIGG_DIST, M.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL,
    M.MAV_CMD_DO_TRIGGER_CONTROL, M.MAV_CMD_DO_DIGICAM_CONTROL, M.MAV_CMD_DO_DIGICAM_CONFIGURE,
    M.MAV_CMD_SET_CAMERA_MODE, M.MAV_CMD_SET_CAMERA_ZOOM, M.MAV_CMD_SET_CAMERA_FOCUS,
    M.MAV_CMD_IMAGE_START_CAPTURE, M.MAV_CMD_IMAGE_STOP_CAPTURE, M.MAV_CMD_VIDEO_START_CAPTURE,
    M.MAV_CMD_VIDEO_STOP_CAPTURE, M.MAV_CMD_DO_SET_ACTUATOR,
)
_COMMANDS.update(dict.fromkeys(PAYLOAD_COMMANDS, Command.PAYLOAD))
# Per command, the params (1..7; 5..7 are x, y, z) it does not use, which must be 0 or NaN, else the item is refused
# INVALID_PARAMn, as PX4's mission checks them (its mavsdk_tests ``test_mavlink_param_validation.py``).
UNUSED_PARAMS: dict[Command, tuple[int, ...]] = {
    Command.WAYPOINT: (3,),  # the pass-by orbit radius: fixed-wing
    Command.TAKEOFF: (1, 2, 3),  # pitch (fixed-wing), empty, the payload's horizontal navigation
    Command.RETURN_TO_LAUNCH: (1, 2, 3, 4),
    Command.DELAY: (5, 6, 7),
    Command.JUMP: (3, 4, 5, 6, 7),
    Command.ARM_DISARM: (3, 4, 5, 6, 7),
}
FORCE_MAGIC = 21196.0  # PX4's "force" in COMPONENT_ARM_DISARM's param2
JUMP_REPEAT_MAX = 65535  # PX4 keeps the repeat count in a uint16
# Items that take no position may come in any supported frame (MAV_FRAME_MISSION is theirs).
_UNPLACED = (Command.RETURN_TO_LAUNCH, Command.CHANGE_SPEED, Command.DELAY, Command.PAYLOAD, Command.JUMP,
             Command.ARM_DISARM)


def _name(enum: str, value: int) -> str:
    entry = M.enums[enum].get(value)
    return entry.name if entry is not None else str(value)


# --- the wire form, kept for download and the state file ---------------------------------------------


def _int_scale(frame: int) -> float:
    if frame in _GLOBAL_FRAMES:
        return units.E7
    return units.LOCAL_E4 if frame in _LOCAL_FRAMES else 1.0


class WireItem(NamedTuple):
    """One mission item as it came over the wire, x and y in plain units: degrees (global frames), metres
    (local frames) or the raw parameter (MAV_FRAME_MISSION). Encoded back, it is the item received."""

    frame: int
    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float
    autocontinue: int = 1

    @classmethod
    def from_message(cls, msg: mavlink.MAVLink_message) -> WireItem:
        x, y = float(msg.x), float(msg.y)
        if msg.get_type() == "MISSION_ITEM_INT" and msg.command == M.MAV_CMD_DO_SET_ACTUATOR:
            # PX4: actuators 5 and 6 (-1..1) travel x 1e7 in the int fields, INT32_MAX "not set" (NaN)
            x, y = (math.nan if v == units.INT32_MAX else v / units.E7 for v in (msg.x, msg.y))
        elif msg.get_type() == "MISSION_ITEM_INT":
            scale = _int_scale(msg.frame)
            x, y = x / scale, y / scale
        return cls(msg.frame, msg.command, msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z,
                   msg.autocontinue)

    def message(self, seq: int, target: tuple[int, int], as_int: bool, current: bool,
                mission_type: int = MISSION) -> mavlink.MAVLink_message:
        head = (*target, seq, self.frame, self.command, int(current), self.autocontinue,
                self.param1, self.param2, self.param3, self.param4)
        if as_int and self.command == M.MAV_CMD_DO_SET_ACTUATOR:
            x, y = (units.INT32_MAX if math.isnan(v) else units.int_field(v, units.E7) for v in (self.x, self.y))
            return M.MAVLink_mission_item_int_message(*head, x, y, self.z, mission_type)
        if as_int:
            scale = _int_scale(self.frame)
            return M.MAVLink_mission_item_int_message(*head, units.int_field(self.x, scale),
                                                      units.int_field(self.y, scale), self.z, mission_type)
        return M.MAVLink_mission_item_message(*head, self.x, self.y, self.z, mission_type)


# --- wire item -> mission item ---------------------------------------------------------------------------


class Refused(Exception):
    """An item we will not fly: ``code`` is the MISSION_ACK type, the text says why."""

    def __init__(self, code: int, reason: str) -> None:
        super().__init__(reason)
        self.code = code


class Converter:
    """Wire items -> MissionItems in local NED for one origin, one home altitude and a distance limit;
    ``total`` the mission's item count, which a DO_JUMP's target must be under (None: not checked here)."""

    def __init__(self, origin: GeoOrigin, home_z_m: float, max_distance_m: float = MAX_DISTANCE_M,
                 total: int | None = None) -> None:
        self.origin = origin
        self.home_z_m = home_z_m
        self.max_distance_m = max_distance_m
        self.total = total

    def item(self, seq: int, w: WireItem) -> MissionItem:
        where = f"item {seq}"
        if w.frame not in _FRAMES:
            raise Refused(UNSUPPORTED_FRAME, f"{where}: frame {_name('MAV_FRAME', w.frame)} not supported "
                                             "(GLOBAL, GLOBAL_RELATIVE_ALT, LOCAL_NED, MISSION)")
        command = _COMMANDS.get(w.command)
        if command is None:
            raise Refused(UNSUPPORTED, f"{where}: command {_name('MAV_CMD', w.command)} not supported")
        where = f"{where} ({_name('MAV_CMD', w.command) if command is Command.PAYLOAD else command.name})"
        values = (w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z)
        # INT32_MAX is MISSION_ITEM_INT's "unset" x, y; a global frame's arrives here divided by 1e7.
        unset = (units.INT32_MAX, units.INT32_MAX / _int_scale(w.frame))
        for i in UNUSED_PARAMS.get(command, ()):
            v = values[i - 1]
            if not (v == 0.0 or math.isnan(v) or (i in (5, 6) and v in unset)):
                raise Refused(INVALID_PARAM[i], f"{where}: param{i} is not used and must be 0 or NaN, got {v:g}")
        if w.frame == M.MAV_FRAME_MISSION and command not in _UNPLACED:
            raise Refused(UNSUPPORTED_FRAME, f"{where}: needs a position frame, not MAV_FRAME_MISSION")
        build = getattr(self, f"_{command.value}")
        return build(seq, w, where)

    # One method per command, named by Command.value.
    def _waypoint(self, seq: int, w: WireItem, where: str) -> MissionItem:
        x, y = self._horizontal(w, where, optional=False)
        return MissionItem(seq, Command.WAYPOINT, x, y, self._down(w, where),
                           hold_time_s=_non_negative(w.param1, 1, where, "hold time", default=0.0),
                           acceptance_radius_m=_radius(w.param2, 2, where),
                           yaw_rad=_yaw(w.param4, where))

    def _takeoff(self, seq: int, w: WireItem, where: str) -> MissionItem:
        x, y = self._horizontal(w, where, optional=True)
        z = self._down(w, where)
        if not z < self.home_z_m:
            raise Refused(INVALID_PARAM[7], f"{where}: altitude {w.z:g} m is not above home")
        return MissionItem(seq, Command.TAKEOFF, x, y, z, yaw_rad=_yaw(w.param4, where))

    def _land(self, seq: int, w: WireItem, where: str) -> MissionItem:
        x, y = self._horizontal(w, where, optional=True)
        return MissionItem(seq, Command.LAND, x, y)

    def _return_to_launch(self, seq: int, w: WireItem, where: str) -> MissionItem:
        return MissionItem(seq, Command.RETURN_TO_LAUNCH)

    def _loiter_time(self, seq: int, w: WireItem, where: str) -> MissionItem:
        # param4 is the fixed-wing exit track (xtrack), not a heading: a multicopter keeps its own.
        hold = _non_negative(w.param1, 1, where, "loiter time")
        x, y, z = self._place(w, where)
        return MissionItem(seq, Command.LOITER_TIME, x, y, z, hold_time_s=hold)

    def _loiter_unlim(self, seq: int, w: WireItem, where: str) -> MissionItem:
        x, y, z = self._place(w, where)
        return MissionItem(seq, Command.LOITER_UNLIM, x, y, z, yaw_rad=_yaw(w.param4, where))

    def _change_speed(self, seq: int, w: WireItem, where: str) -> MissionItem:
        if w.param1 not in (0.0, 1.0):  # airspeed or ground speed: one horizontal speed for a multicopter
            raise Refused(INVALID_PARAM[1], f"{where}: speed type {w.param1:g} not supported "
                                            "(0 airspeed, 1 ground speed)")
        if not (math.isfinite(w.param2) and w.param2 > 0.0):
            raise Refused(INVALID_PARAM[2], f"{where}: speed must be positive m/s, got {w.param2:g} "
                                            "(-1 'no change' and -2 'default' are not supported)")
        return MissionItem(seq, Command.CHANGE_SPEED, speed_m_s=w.param2)

    def _delay(self, seq: int, w: WireItem, where: str) -> MissionItem:
        if w.param1 == -1.0:  # -1: wait for the time of day in param2..4
            raise Refused(INVALID_PARAM[1], f"{where}: a delay until a time of day is not supported "
                                            "(param1 must be the delay in s)")
        return MissionItem(seq, Command.DELAY, hold_time_s=_non_negative(w.param1, 1, where, "delay"))

    def _payload(self, seq: int, w: WireItem, where: str) -> MissionItem:
        if w.command == M.MAV_CMD_DO_SET_ACTUATOR:  # param1..6 are outputs -1..1, NaN: unchanged (param7: index)
            for i, value in enumerate((w.param1, w.param2, w.param3, w.param4, w.x, w.y), start=1):
                if not (math.isnan(value) or -1.0 <= value <= 1.0):
                    raise Refused(INVALID_PARAM[i], f"{where}: actuator {i} must be -1..1 or NaN, got {value:g}")
        return MissionItem(seq, Command.PAYLOAD)

    def _jump(self, seq: int, w: WireItem, where: str) -> MissionItem:
        target = w.param1
        if not (math.isfinite(target) and target == int(target) and target >= 0
                and (self.total is None or target < self.total)):
            of = "" if self.total is None else f" of the {self.total}-item mission"
            raise Refused(INVALID_PARAM[1], f"{where}: jump target {target:g} is not an item{of}")
        repeat = w.param2
        if not (math.isfinite(repeat) and repeat == int(repeat) and 0 <= repeat <= JUMP_REPEAT_MAX):
            raise Refused(INVALID_PARAM[2], f"{where}: repeat count {repeat:g} is not an integer "
                                            f"0..{JUMP_REPEAT_MAX}")
        return MissionItem(seq, Command.JUMP, jump_seq=int(target), repeat_count=int(repeat))

    def _arm_disarm(self, seq: int, w: WireItem, where: str) -> MissionItem:
        if w.param1 not in (0.0, 1.0):
            raise Refused(INVALID_PARAM[1], f"{where}: param1 {w.param1:g} is neither 1 (arm) nor 0 (disarm)")
        if not (w.param2 in (0.0, FORCE_MAGIC) or math.isnan(w.param2)):
            raise Refused(INVALID_PARAM[2], f"{where}: param2 {w.param2:g} is neither 0 nor {FORCE_MAGIC:g} (force)")
        return MissionItem(seq, Command.ARM_DISARM, arm=w.param1 == 1.0)

    # --- positions ---
    def _place(self, w: WireItem, where: str) -> tuple[float, float, float]:
        """All of x, y, z, or none (NaN: where the vehicle is when the item begins)."""
        x, y = self._horizontal(w, where, optional=True)
        return (x, y, self._down(w, where)) if math.isfinite(x) else (NAN, NAN, NAN)

    def _horizontal(self, w: WireItem, where: str, optional: bool) -> tuple[float, float]:
        """North, east (m) of the item; NaN, NaN for "here" when ``optional``."""
        if w.frame in _GLOBAL_FRAMES:
            lat, lon = w.x, w.y
            if optional and ((lat == 0.0 and lon == 0.0) or (math.isnan(lat) and math.isnan(lon))):
                return NAN, NAN
            if not -90.0 <= lat <= 90.0:
                raise Refused(INVALID_PARAM[5], f"{where}: latitude {lat:g} is not -90..90 deg")
            if not units.valid_lat_lon(lat, lon):
                raise Refused(INVALID_PARAM[6], f"{where}: longitude {lon:g} is not -180..180 deg")
            north, east, _ = self.origin.to_local(lat, lon, self.origin.alt_m)
        else:
            north, east = w.x, w.y
            if optional and math.isnan(north) and math.isnan(east):
                return NAN, NAN
            if not math.isfinite(north):
                raise Refused(INVALID_PARAM[5], f"{where}: x {north:g} m is not a number")
            if not math.isfinite(east):
                raise Refused(INVALID_PARAM[6], f"{where}: y {east:g} m is not a number")
        limit = self.max_distance_m
        if abs(north) > limit:
            raise Refused(INVALID_PARAM[5], f"{where}: {north:.0f} m north of the origin, more than {limit:.0f} m")
        if abs(east) > limit:
            raise Refused(INVALID_PARAM[6], f"{where}: {east:.0f} m east of the origin, more than {limit:.0f} m")
        return north, east

    def _down(self, w: WireItem, where: str) -> float:
        if not math.isfinite(w.z):
            raise Refused(INVALID_PARAM[7], f"{where}: altitude {w.z:g} is not a number")
        if w.frame in _AMSL_FRAMES:
            return self.origin.down_m(w.z)
        if w.frame in _RELATIVE_FRAMES:
            return units.down_from_height(w.z, self.home_z_m)
        return w.z  # local NED already


def _non_negative(value: float, param: int, where: str, what: str, default: float | None = None) -> float:
    if math.isnan(value) and default is not None:
        return default
    if not (math.isfinite(value) and value >= 0.0):
        raise Refused(INVALID_PARAM[param], f"{where}: {what} must be >= 0 s, got {value:g}")
    return value


def _radius(value: float, param: int, where: str) -> float:
    """An acceptance radius; 0 and NaN mean the default (NAV_ACC_RAD), as MAVLink's "0 = default"."""
    if math.isnan(value) or value == 0.0:
        return NAN
    if not (math.isfinite(value) and value > 0.0):
        raise Refused(INVALID_PARAM[param], f"{where}: acceptance radius must be > 0 m, got {value:g}")
    return value


def _yaw(value: float, where: str) -> float:
    if math.isinf(value):
        raise Refused(INVALID_PARAM[4], f"{where}: yaw must be finite degrees (or NaN), got {value:g}")
    return units.yaw_from_deg(value)


# --- fence and rally items -> Geofence, rally points ------------------------------------------------------


def _global_frame(w: WireItem, where: str) -> None:
    if w.frame not in _GLOBAL_FRAMES:
        raise Refused(UNSUPPORTED_FRAME, f"{where}: frame {_name('MAV_FRAME', w.frame)} not supported "
                                         "(GLOBAL, GLOBAL_RELATIVE_ALT)")


class FenceBuilder:
    """Fence items one at a time, checked on arrival as PX4 checks them: each polygon's vertices come in a row,
    all with the polygon's command and its vertex count (param1, rounded to the nearest whole number, 3 or more);
    circles have a radius (param1 > 0; 0 is an empty circle, kept but containing nothing); at most one return point
    (kept, flown by fixed-wing only). ``finish``
    refuses a polygon left unfinished. Vertex counts are stored rounded, as PX4 stores them."""

    def __init__(self, converter: Converter, total: int, max_items: int = MAX_FENCE_ITEMS) -> None:
        self.converter = converter
        self.total = total
        self.max_items = max_items
        self.shapes: list[Shape] = []
        self._vertices: list[tuple[float, float]] = []
        self._count = 0
        self._command = 0
        self._return_point = False

    def add(self, seq: int, w: WireItem) -> WireItem:
        where = f"item {seq}"
        inclusion = FENCE_POLYGON_COMMANDS.get(w.command)
        circle = FENCE_CIRCLE_COMMANDS.get(w.command)
        if inclusion is None and circle is None and w.command != M.MAV_CMD_NAV_FENCE_RETURN_POINT:
            raise Refused(UNSUPPORTED, f"{where}: command {_name('MAV_CMD', w.command)} is not a fence item")
        where = f"{where} ({_name('MAV_CMD', w.command)})"
        _global_frame(w, where)
        if self._vertices and w.command != self._command:
            raise Refused(INVALID, f"{where}: the polygon begun has {len(self._vertices)} of its "
                                   f"{self._count} vertices")
        circle = FENCE_CIRCLE_COMMANDS.get(w.command)
        if circle is not None and w.param1 == 0.0:
            # An empty circle, which MAVSDK's geofence plugin sends (at 0, 0) when it is given none: kept for the
            # download, it contains nothing, wherever it is (PX4 takes it so).
            return w
        north, east = self.converter._horizontal(w, where, optional=False)
        if inclusion is not None:
            if self._vertices:  # a vertex of the polygon begun: its count again
                count = self._count
                if not (math.isfinite(w.param1) and math.floor(w.param1 + 0.5) == count):
                    raise Refused(INVALID_PARAM[1], f"{where}: vertex count {w.param1:g}, the polygon's is {count}")
            else:
                count = self._vertex_count(w.param1, seq, where)
            self._count, self._command = count, w.command
            self._vertices.append((north, east))
            if len(self._vertices) == count:
                self.shapes.append(Polygon(tuple(self._vertices), inclusion))
                self._vertices = []
            return w._replace(param1=float(count))
        if circle is not None:
            if not (math.isfinite(w.param1) and w.param1 > 0.0):
                raise Refused(INVALID_PARAM[1], f"{where}: radius must be >= 0 m, got {w.param1:g}")
            self.shapes.append(Circle(north, east, w.param1, circle))
            return w
        if self._return_point:
            raise Refused(INVALID, f"{where}: a second return point")
        self._return_point = True
        return w

    def _vertex_count(self, value: float, seq: int, where: str) -> int:
        if not math.isfinite(value):
            raise Refused(INVALID_PARAM[1], f"{where}: vertex count {value:g} is not a number")
        count = math.floor(value + 0.5)  # to the nearest, halves up (PX4: 2.5 is 3)
        left = self.total - seq + len(self._vertices)  # this polygon's vertices so far and the items still to come
        if not 3 <= count <= min(self.max_items, left):
            raise Refused(INVALID_PARAM[1], f"{where}: vertex count {value:g}: a polygon has 3 to "
                                            f"{min(self.max_items, left)} vertices here")
        return count

    def finish(self) -> Geofence:
        if self._vertices:
            raise Refused(INVALID, f"the last polygon has {len(self._vertices)} of its {self._count} vertices")
        try:
            return Geofence(self.shapes)
        except GeofenceError as e:
            raise Refused(INVALID, str(e)) from e


class RallyBuilder:
    """Rally items: NAV_RALLY_POINT in a global frame (altitude AMSL or above home), each a safe point."""

    def __init__(self, converter: Converter, total: int = 0) -> None:
        self.converter = converter
        self.points: list[RallyPoint] = []

    def add(self, seq: int, w: WireItem) -> WireItem:
        where = f"item {seq}"
        if w.command != M.MAV_CMD_NAV_RALLY_POINT:
            raise Refused(UNSUPPORTED, f"{where}: command {_name('MAV_CMD', w.command)} is not a rally point")
        where = f"{where} (NAV_RALLY_POINT)"
        _global_frame(w, where)
        north, east = self.converter._horizontal(w, where, optional=False)
        self.points.append(RallyPoint(north, east, self.converter._down(w, where)))
        return w

    def finish(self) -> tuple[RallyPoint, ...]:
        return tuple(self.points)


_BUILDERS: dict[int, type[FenceBuilder] | type[RallyBuilder]] = {FENCE: FenceBuilder, RALLY: RallyBuilder}
Plan = Geofence | tuple[RallyPoint, ...]  # what a fence or rally upload builds


# --- the service -----------------------------------------------------------------------------------------

_NO_MISSION = Mission(())


class _Transfer:
    """One upload or download in progress with one partner."""

    def __init__(self, upload: bool, partner: tuple[int, int], count: int, now_s: float,
                 converter: Converter | None = None, mission_type: int = MISSION) -> None:
        self.upload = upload
        self.mission_type = mission_type
        # Fence and rally uploads check their items with a builder; missions with the converter.
        builder = _BUILDERS.get(mission_type)
        self.builder: FenceBuilder | RallyBuilder | None = None
        if builder is not None and upload:
            assert converter is not None  # an upload always has its converter
            self.builder = builder(converter, count)
        self.converter = converter  # upload: one home altitude for every item
        self.partner = partner
        self.count = count
        self.seq = 0  # upload: the item expected next; download: one past the highest item sent
        self.items: list[WireItem] = []
        self.converted: list[MissionItem] = []
        self.as_int = True  # upload: request with MISSION_REQUEST_INT until the partner answers MISSION_ITEM
        self.last_sent_s = now_s
        self.last_heard_s = now_s


class MissionService:
    handles = ("MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_REQUEST_LIST", "MISSION_REQUEST",
               "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT")

    def __init__(self, state: VehicleState, commands: VehicleCommands, origin: GeoOrigin,
                 send: Callable[[mavlink.MAVLink_message], None],
                 say: Callable[[str, int], None], state_dir: str | Path | None = None, retry_s: float = RETRY_S,
                 timeout_s: float = TIMEOUT_S, max_items: int = MAX_ITEMS,
                 max_distance_m: float = MAX_DISTANCE_M) -> None:
        """``state_dir``: where the accepted mission is kept (``mission.json``) and loaded from at start;
        None keeps it in memory only. ``say(text, severity)`` reaches the operator (STATUSTEXT)."""
        self.state = state
        self.commands = commands
        self.origin = origin
        self._send = send
        self._say = say
        self.state_dir = Path(state_dir) if state_dir is not None else None
        self.path = self.state_dir / FILE_NAME if self.state_dir is not None else None
        self.retry_s = retry_s
        self.timeout_s = timeout_s
        self.max_items = max_items
        self.max_distance_m = max_distance_m
        self.schedule = Periodic(CURRENT_PERIOD_S)
        self.wire: tuple[WireItem, ...] = ()  # the accepted mission as uploaded
        # The accepted fence and rally points as uploaded (vertex counts rounded), and what they became.
        self.plans: dict[int, tuple[WireItem, ...]] = {FENCE: (), RALLY: ()}
        self.geofence = Geofence()
        self.rally_points: tuple[RallyPoint, ...] = ()
        self._transfer: _Transfer | None = None
        self._last_upload: tuple[tuple[int, int], int, int] | None = None  # (partner, count, type) last accepted
        self._home_seen = state.home
        self._built_home_z = 0.0
        self._started = False
        self._current_sent: tuple[int, int, int, int] | None = None
        self._reached: deque[int] = deque()  # items reached, for MISSION_ITEM_REACHED at the next tick
        # Actuator values (six, NaN unchanged) a reached DO_SET_ACTUATOR item sets; the server points it at outputs.
        self.on_set_actuator: Callable[[tuple[float, ...]], object] | None = None
        self._unsubscribe = state.bus.subscribe(T_MISSION_ITEM_REACHED, self._on_reached)
        if self.path is not None and self.path.exists():
            self._load_file()
        for mission_type in (FENCE, RALLY):
            path = self._plan_path(mission_type)
            if path is not None and path.exists():
                self._load_plan(mission_type, path)

    def close(self) -> None:
        self._unsubscribe()

    # --- the accepted mission ---
    @property
    def mission(self) -> Mission:
        """The mission the vehicle flies, as last set (T_MISSION_PLAN)."""
        return self.state.bus.latest(T_MISSION_PLAN) or _NO_MISSION

    @property
    def current_seq(self) -> int:
        return self.state.mission.current_seq

    def _on_reached(self, reached: MissionItemReached) -> None:
        self._reached.append(reached.seq)
        item = self.wire[reached.seq] if 0 <= reached.seq < len(self.wire) else None
        if item is not None and item.command == M.MAV_CMD_DO_SET_ACTUATOR and self.on_set_actuator is not None:
            # PX4's navigator sets the outputs when the mission gets to the item (values checked at upload)
            self.on_set_actuator((item.param1, item.param2, item.param3, item.param4, item.x, item.y))

    def _home_z(self) -> float:
        """Home's local z; before arming sets it, where the vehicle is now (0 before any estimate)."""
        home = self.state.home
        if home is not None:
            return home[2]
        lp = self.state.local_position
        return lp.z_m if lp is not None and lp.z_valid else 0.0

    def converter(self, total: int | None = None) -> Converter:
        return Converter(self.origin, self._home_z(), self.max_distance_m, total)

    def _convert_all(self, wire: tuple[WireItem, ...]) -> Mission:
        conv = self.converter(len(wire))
        mission = Mission(conv.item(seq, w) for seq, w in enumerate(wire))
        self._built_home_z = conv.home_z_m
        return mission

    def _fly(self, wire: tuple[WireItem, ...], mission: Mission, keep_current: bool = False) -> None:
        current = self.current_seq
        self.wire = wire
        self.commands.set_mission(mission)
        self._reached.clear()  # the old mission's progress is not this one's
        if keep_current and 0 <= current < len(mission):
            self.commands.set_mission_current(current)
        else:
            self._started = False

    def _accept(self, wire: tuple[WireItem, ...], mission: Mission) -> None:
        """Make a validated mission the one flown: on disk first, so a failed write changes nothing."""
        self._save(wire)
        if not wire and self.state.mode is FlightMode.MISSION:
            # As PX4, which loiters when the mission it flies is cleared.
            result = self.commands.set_mode(FlightMode.HOLD)
            if not result.ok:
                self._say(f"Mission cleared; cannot hold: {result.reason}", WARNING)
        self._fly(wire, mission)

    def _save(self, wire: tuple[WireItem, ...]) -> None:
        if self.path is None:
            return
        doc = {"format": FILE_FORMAT, "version": FILE_VERSION, "items": [w._asdict() for w in wire]}
        atomic_write_text(self.path, json.dumps(doc, indent=1) + "\n")

    def _load_file(self) -> None:
        assert self.path is not None  # loaded only where there is a file
        try:
            doc = json.loads(self.path.read_text())
            if doc.get("format") != FILE_FORMAT or doc.get("version") != FILE_VERSION:
                raise ValueError(f"not a version {FILE_VERSION} {FILE_FORMAT} file")
            wire = tuple(WireItem(**item) for item in doc["items"])
            mission = self._convert_all(wire)
        except (OSError, ValueError, TypeError, KeyError, Refused, MissionError) as e:
            self._say(f"Mission in {self.path} not loaded: {e}", WARNING)
            return
        self._fly(wire, mission)

    # --- the fence and the rally points ---
    def _plan_path(self, mission_type: int) -> Path | None:
        return self.state_dir / PLAN_FILES[mission_type][0] if self.state_dir is not None else None

    def wire_of(self, mission_type: int) -> tuple[WireItem, ...]:
        return self.wire if mission_type == MISSION else self.plans[mission_type]

    def _build_plan(self, mission_type: int, wire: tuple[WireItem, ...]) -> tuple[tuple[WireItem, ...], Plan]:
        """(normalised wire, plan) of a whole fence or rally upload; raises Refused."""
        builder = _BUILDERS[mission_type](self.converter(), len(wire))
        normalised = tuple(builder.add(seq, w) for seq, w in enumerate(wire))
        return normalised, builder.finish()

    def _use_plan(self, mission_type: int, wire: tuple[WireItem, ...], plan: Plan) -> None:
        """Hand a validated fence or rally set to the vehicle and keep its wire form."""
        if mission_type == FENCE:
            assert isinstance(plan, Geofence)  # FenceBuilder's
            result = self.commands.set_geofence(plan)
            self.geofence = plan
        else:
            assert isinstance(plan, tuple)  # RallyBuilder's
            result = self.commands.set_rally_points(plan)
            self.rally_points = plan
        if not result.ok:
            raise OSError(result.reason)  # the vehicle refused it: reported as a store failure
        self.plans[mission_type] = wire

    def _accept_plan(self, mission_type: int, wire: tuple[WireItem, ...], plan: Plan) -> None:
        """On disk first, so a failed write changes nothing; then the vehicle's."""
        path = self._plan_path(mission_type)
        if path is not None:
            _, fmt = PLAN_FILES[mission_type]
            doc = {"format": fmt, "version": FILE_VERSION, "items": [w._asdict() for w in wire]}
            atomic_write_text(path, json.dumps(doc, indent=1) + "\n")
        self._use_plan(mission_type, wire, plan)

    def _load_plan(self, mission_type: int, path: Path) -> None:
        name = PLAN_NAMES[mission_type]
        _, fmt = PLAN_FILES[mission_type]
        try:
            doc = json.loads(path.read_text())
            if doc.get("format") != fmt or doc.get("version") != FILE_VERSION:
                raise ValueError(f"not a version {FILE_VERSION} {fmt} file")
            wire, plan = self._build_plan(mission_type, tuple(WireItem(**item) for item in doc["items"]))
            self._use_plan(mission_type, wire, plan)
        except (OSError, ValueError, TypeError, KeyError, AttributeError, Refused) as e:
            self._say(f"{name} in {path} not loaded: {e}", WARNING)

    def _plan_summary(self, mission_type: int, wire: tuple[WireItem, ...]) -> str:
        if mission_type == RALLY:
            return f"{len(wire)} points"
        fence = self.geofence
        polygons = sum(isinstance(s, Polygon) for s in fence.shapes)
        return f"{polygons} polygons, {len(fence) - polygons} circles"

    def _follow_home(self) -> None:
        """Relative altitudes are above home: convert again when arming sets (or moves) it."""
        home = self.state.home
        if home is None or home == self._home_seen:
            return
        self._home_seen = home
        relative = any(w.frame in _RELATIVE_FRAMES for w in self.wire)
        if not relative or abs(home[2] - self._built_home_z) < 1e-6:
            return
        try:
            mission = self._convert_all(self.wire)
        except (Refused, MissionError) as e:
            self._say(f"Mission kept relative to the old home: {e}", WARNING)
            return
        self._fly(self.wire, mission, keep_current=True)

    # --- messages in ---
    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        t = self._transfer
        if t is not None and t.partner == src:
            t.last_heard_s = now_s
        if kind == "MISSION_COUNT":
            self._count(msg, src, now_s)
        elif kind in ("MISSION_ITEM", "MISSION_ITEM_INT"):
            self._item(msg, src, now_s)
        elif kind == "MISSION_REQUEST_LIST":
            self._request_list(msg, src, now_s)
        elif kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            self._request(msg, src)
        elif kind == "MISSION_ACK":
            self._ack_in(msg, src, now_s)
        elif kind == "MISSION_CLEAR_ALL":
            self._clear(msg, src)
        else:
            self._set_current_msg(msg)

    def _busy_for(self, src: tuple[int, int]) -> bool:
        """Another partner's transfer is under way (a download whose items were all sent is over)."""
        t = self._transfer
        return t is not None and t.partner != src and (t.upload or t.seq < t.count)

    def _refuse_busy(self, src: tuple[int, int], mission_type: int, what: str) -> None:
        self._say(f"Mission {what} refused: busy with another transfer", WARNING)
        self._ack(src, ERROR, mission_type)

    def _max_items(self, mission_type: int) -> int:
        return {MISSION: self.max_items, FENCE: MAX_FENCE_ITEMS, RALLY: MAX_RALLY_ITEMS}[mission_type]

    def _count(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now_s: float) -> None:
        mt = msg.mission_type
        if mt not in _TYPES:
            self._ack(src, UNSUPPORTED, mt)
            return
        if self._busy_for(src):
            self._refuse_busy(src, mt, "upload")
            return
        self._transfer = None  # the same partner starting again abandons what it was doing
        limit = self._max_items(mt)
        if msg.count > limit:
            self._say(f"{PLAN_NAMES[mt]} upload refused: {msg.count} items, at most {limit}", WARNING)
            self._ack(src, NO_SPACE, mt)
            return
        if msg.count == 0:
            self._last_upload = None
            self._clear_types(src, (mt,), mt)
            return
        self._transfer = _Transfer(True, src, msg.count, now_s, self.converter(msg.count), mt)
        self._request_item(self._transfer, now_s)

    def _item(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now_s: float) -> None:
        t = self._transfer
        if t is None or not t.upload or t.partner != src:
            if t is None and self._last_upload == (src, msg.seq + 1, msg.mission_type):
                self._ack(src, ACCEPTED, msg.mission_type)  # the last item again: our final ACK was lost
            elif self._busy_for(src):
                self._refuse_busy(src, msg.mission_type, "item")
            else:
                self._say("Mission item ignored: no upload in progress", WARNING)
                self._ack(src, ERROR, msg.mission_type)
            return
        if msg.mission_type != t.mission_type:
            self._abort(f"item {msg.seq} is of mission type {msg.mission_type}, not "
                        f"{_name('MAV_MISSION_TYPE', t.mission_type)}", ERROR)
            return
        t.as_int = msg.get_type() == "MISSION_ITEM_INT"
        if msg.seq >= t.count:
            self._abort(f"item {msg.seq} of a {t.count}-item mission", INVALID_SEQUENCE)
            return
        if msg.seq != t.seq:
            if msg.seq > t.seq:  # one went missing: ask for it again now
                self._request_item(t, now_s)
            return
        wire = WireItem.from_message(msg)
        try:
            if t.builder is not None:
                wire = t.builder.add(msg.seq, wire)
            else:
                assert t.converter is not None  # a mission upload's
                t.converted.append(t.converter.item(msg.seq, wire))
        except Refused as e:
            self._abort(str(e), e.code)
            return
        t.items.append(wire)
        t.seq += 1
        if t.seq < t.count:
            self._request_item(t, now_s)
            return
        self._finish_upload(t)

    def _finish_upload(self, t: _Transfer) -> None:
        self._transfer = None
        if t.builder is not None:
            self._finish_plan(t)
            return
        try:
            mission = Mission(t.converted)
        except MissionError as e:
            self._say(f"Mission upload refused: {e}", WARNING)
            self._ack(t.partner, INVALID)
            return
        wire = tuple(t.items)
        try:
            self._accept(wire, mission)
        except OSError as e:
            self._say(f"Mission upload failed: cannot store it: {e}", CRITICAL)
            self._ack(t.partner, ERROR)
            return
        assert t.converter is not None  # a mission upload's
        self._built_home_z = t.converter.home_z_m
        self._last_upload = (t.partner, t.count, MISSION)
        self._ack(t.partner, ACCEPTED)
        self._say(f"Mission accepted: {len(mission)} items", INFO)

    def _finish_plan(self, t: _Transfer) -> None:
        mt, name = t.mission_type, PLAN_NAMES[t.mission_type]
        assert t.builder is not None  # a fence or rally upload's
        try:
            plan = t.builder.finish()
        except Refused as e:
            self._say(f"{name} upload refused: {e}", WARNING)
            self._ack(t.partner, e.code, mt)
            return
        wire = tuple(t.items)
        try:
            self._accept_plan(mt, wire, plan)
        except OSError as e:
            self._say(f"{name} upload failed: cannot store it: {e}", CRITICAL)
            self._ack(t.partner, ERROR, mt)
            return
        self._last_upload = (t.partner, t.count, mt)
        self._ack(t.partner, ACCEPTED, mt)
        self._say(f"{name} accepted: {self._plan_summary(mt, wire)}", INFO)

    def _abort(self, reason: str, code: int) -> None:
        t = self._transfer
        assert t is not None  # aborted while one is under way
        self._transfer = None
        self._say(f"{PLAN_NAMES[t.mission_type]} upload refused: {reason}", WARNING)
        self._ack(t.partner, code, t.mission_type)

    def _request_list(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now_s: float) -> None:
        mt = msg.mission_type
        if mt not in _TYPES:
            self._ack(src, UNSUPPORTED, mt)
            return
        if self._busy_for(src):
            self._refuse_busy(src, mt, "download")
            return
        count = len(self.wire_of(mt))
        self._transfer = _Transfer(False, src, count, now_s, mission_type=mt) if count else None
        self._send(M.MAVLink_mission_count_message(*src, count, mt))

    def _request(self, msg: mavlink.MAVLink_message, src: tuple[int, int]) -> None:
        t = self._transfer
        if t is None or t.upload or t.partner != src or msg.mission_type != t.mission_type:
            return  # no download of ours: ignored, as PX4 does (some OSDs send these unasked)
        mt = t.mission_type
        if msg.seq >= t.count:
            self._transfer = None
            self._say(f"{PLAN_NAMES[mt]} download: item {msg.seq} requested of {t.count}", WARNING)
            self._ack(src, ERROR, mt)
            return
        t.seq = max(t.seq, msg.seq + 1)
        current = mt == MISSION and msg.seq == self.current_seq
        self._send(self.wire_of(mt)[msg.seq].message(msg.seq, src, msg.get_type() == "MISSION_REQUEST_INT",
                                                      current, mt))

    def _ack_in(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now_s: float) -> None:
        t = self._transfer
        if t is None or t.partner != src or msg.mission_type != t.mission_type:
            return
        if not t.upload:
            self._transfer = None  # the download is over, whatever the GCS thought of it
        elif msg.type == CANCELLED:
            self._transfer = None
            self._say(f"{PLAN_NAMES[t.mission_type]} upload cancelled", INFO)
        elif msg.type == UNSUPPORTED:
            t.as_int = not t.as_int  # as PX4: the partner does not speak this request; try the other one
            self._request_item(t, now_s)

    def _clear(self, msg: mavlink.MAVLink_message, src: tuple[int, int]) -> None:
        mt = msg.mission_type
        if mt not in (*_TYPES, M.MAV_MISSION_TYPE_ALL):
            self._ack(src, UNSUPPORTED, mt)
            return
        if self._busy_for(src):
            self._refuse_busy(src, mt, "clear")
            return
        self._transfer = None
        self._last_upload = None
        self._clear_types(src, _TYPES if mt == M.MAV_MISSION_TYPE_ALL else (mt,), mt)

    def _clear_types(self, src: tuple[int, int], types: tuple[int, ...], ack_type: int) -> None:
        """Empty each plan type in ``types`` (MAV_MISSION_TYPE_ALL: all three), one answer for the lot."""
        for mt in types:
            try:
                if mt == MISSION:
                    self._accept((), Mission(()))
                else:
                    self._accept_plan(mt, (), Geofence() if mt == FENCE else ())
            except OSError as e:
                self._say(f"{PLAN_NAMES[mt]} clear failed: cannot store it: {e}", CRITICAL)
                self._ack(src, ERROR, ack_type)
                return
        self._ack(src, ACCEPTED, ack_type)

    def _set_current_msg(self, msg: mavlink.MAVLink_message) -> None:
        if not self._set_current(msg.seq):
            self._say(f"WP CURR CMD: item {msg.seq} not in the mission ({len(self.wire)} items)", WARNING)

    def _set_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.wire) or not self.commands.set_mission_current(seq).ok:
            return False
        self._send_current()  # the spec's answer, even when it did not change
        return True

    # --- messages out ---
    def _ack(self, target: tuple[int, int], result: int, mission_type: int = MISSION) -> None:
        self._send(M.MAVLink_mission_ack_message(*target, result, mission_type))

    def _request_item(self, t: _Transfer, now_s: float) -> None:
        build = M.MAVLink_mission_request_int_message if t.as_int else M.MAVLink_mission_request_message
        self._send(build(*t.partner, t.seq, t.mission_type))
        t.last_sent_s = now_s

    def _current_fields(self) -> tuple[int, int, int, int]:
        n = len(self.wire)
        state = self.state
        in_mission = state.mode is FlightMode.MISSION
        if n == 0:
            return 0, UINT16_MAX, M.MISSION_STATE_NO_MISSION, 1 if in_mission else 2
        if in_mission and state.armed:
            self._started = True
        progress = state.mission
        if progress.finished and self._started:
            mission_state = M.MISSION_STATE_COMPLETE
        elif not self._started:
            mission_state = M.MISSION_STATE_NOT_STARTED
        else:
            mission_state = M.MISSION_STATE_ACTIVE if in_mission else M.MISSION_STATE_PAUSED
        return max(progress.current_seq, 0), n, mission_state, 1 if in_mission else 2

    def current_message(self, now_s: float = 0.0) -> mavlink.MAVLink_mission_current_message:
        """MISSION_CURRENT as of now: what the 1 Hz stream sends, and what REQUEST_MESSAGE should."""
        self._current_sent = fields = self._current_fields()
        return M.MAVLink_mission_current_message(*fields)

    def _send_current(self) -> None:
        self._send(self.current_message())

    # --- the tick ---
    def tick(self, now_s: float) -> None:
        self._follow_home()
        reached = self._reached
        while reached:
            self._send(M.MAVLink_mission_item_reached_message(reached.popleft()))
        if self.schedule.due(now_s) or self._current_fields() != self._current_sent:
            self._send_current()
        t = self._transfer
        if t is None:
            return
        if now_s - t.last_heard_s > self.timeout_s:
            self._transfer = None
            if t.upload:  # a download left unacknowledged lost nothing
                self._say("Mission upload: operation timeout", CRITICAL)
        elif t.upload and now_s - t.last_sent_s >= self.retry_s:
            self._request_item(t, now_s)

    # --- commands (added to the command service's table by the server) ---
    def command_handlers(self) -> dict[int, Callable[[CommandMessage], Answer]]:
        return {M.MAV_CMD_MISSION_START: self.start_command,
                M.MAV_CMD_DO_SET_MISSION_CURRENT: self.set_current_command}

    def start_command(self, cmd: CommandMessage) -> Answer:
        """MISSION_START as PX4's commander: the mission mode, armed; param1 the first item (-1: current)."""
        n = len(self.wire)
        if n == 0:
            return Answer(M.MAV_RESULT_DENIED, "Mission start denied: no mission")
        first = cmd.params[0]
        if not (math.isfinite(first) and -1 <= first < n):
            return Answer(M.MAV_RESULT_DENIED, f"Mission start denied: no item {first:g} in {n}")
        if first >= 0:
            self.commands.set_mission_current(int(first))
        c = self.commands
        steps: tuple[Callable[[], Result], ...] = (lambda: c.set_mode(FlightMode.MISSION), c.arm)
        for step in steps:
            result = step()
            if not result.ok:
                code = M.MAV_RESULT_TEMPORARILY_REJECTED if result.temporary else M.MAV_RESULT_DENIED
                return Answer(code, f"Mission start denied: {result.reason}")
        return Answer(M.MAV_RESULT_ACCEPTED)

    def set_current_command(self, cmd: CommandMessage) -> Answer:
        """DO_SET_MISSION_CURRENT: param1 the item (-1: keep), FAILED when it is not in the mission."""
        seq = cmd.params[0]
        if seq == -1:
            seq = max(self.current_seq, 0)
        if not (math.isfinite(seq) and seq == int(seq) and self._set_current(int(seq))):
            return Answer(M.MAV_RESULT_FAILED, f"Set mission current: no item {seq:g} in {len(self.wire)}")
        return Answer(M.MAV_RESULT_ACCEPTED)
