"""AUTOPILOT_VERSION: our software version, a stable id, and the protocol capabilities we really have.

A capability bit is claimed only while some service handles the messages it promises (the server's
routes are asked at each request), so a bit cannot outlive the code behind it: MISSION_INT comes with
the mission service, SET_ATTITUDE_TARGET with the setpoint service. MAVLINK2 is always set (we speak
nothing else). PARAM_ENCODE_BYTEWISE comes with the parameter service, which puts an INT32's bytes into
the float field as PX4 does (QGroundControl and MAVSDK read PX4's values that way); PARAM_FLOAT stays
clear although PX4 still sets it: deprecated, it now means C-cast encoding, which is not ours, and a
client trusting it would misread every INT32. FTP comes with the FTP service (``ftp.py``: param.pck, the logs,
the component metadata). Not claimed because not done: MISSION_FENCE and MISSION_RALLY (QGroundControl then
plans no fence or rally points), TERRAIN, FLIGHT_TERMINATION, COMPASS_CALIBRATION.

Versions are packed as PX4 packs its own (major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE).
``flight_sw_version`` is the PX4 release whose MAVLink interface we answer as (``PX4_INTERFACE``, a
development build): ground stations choose their PX4 behaviour by it, and QGroundControl's PX4 plugin
warns of "unpredictable results" below 1.4.1 and asks an OFFICIAL build to update to the latest stable.
Our own version is ``middleware_sw_version``, and ``flight_custom_version``'s first three bytes (patch,
minor, major), where QGroundControl shows a PX4 vehicle's custom version.

PROTOCOL_VERSION (300) is QGroundControl's second question at connect: without an answer it falls back
to MAVLink 1 for the session. pymavlink 2.4.50's dialects lack the message, so it is defined here from
the spec (common.xml: three uint16 then two uint8[8], CRC extra 217) and added to the dialect's decoder
map, which lets pymavlink ground stations in the same process read it too. As PX4 we say 200, 100..200,
and send zero hashes (we have no build of the C library whose hashes they name).
"""

from __future__ import annotations

import hashlib
import re
import struct
from collections.abc import Callable, Iterable, Sequence

from pymavlink.dialects.v20 import development as mavlink

import autopilot

M = mavlink

# (message types that must all be handled, the bit they earn)
_EARNED_BY: tuple[tuple[tuple[str, ...], int], ...] = (
    (("COMMAND_INT",), M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT),
    (("MISSION_ITEM_INT", "MISSION_REQUEST_INT"), M.MAV_PROTOCOL_CAPABILITY_MISSION_INT),
    (("MISSION_ITEM", "MISSION_REQUEST"), M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT),
    (("PARAM_SET",), M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE),
    (("SET_POSITION_TARGET_LOCAL_NED",), M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED),
    (("SET_POSITION_TARGET_GLOBAL_INT",), M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT),
    (("SET_ATTITUDE_TARGET",), M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET),
    # The mission service takes fence and rally plans over the same messages (QGroundControl plans a geofence
    # and rally points only for a vehicle that claims these).
    (("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL"),
     M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY),
    (("FILE_TRANSFER_PROTOCOL",), M.MAV_PROTOCOL_CAPABILITY_FTP),
)

PX4_INTERFACE = "1.15.0dev"  # standard modes (AVAILABLE_MODES, CURRENT_MODE) came with PX4 v1.15
_RELEASE_TYPES = (("dev", M.FIRMWARE_VERSION_TYPE_DEV), ("rc", M.FIRMWARE_VERSION_TYPE_RC),
                  ("b", M.FIRMWARE_VERSION_TYPE_BETA), ("a", M.FIRMWARE_VERSION_TYPE_ALPHA))


class MAVLink_protocol_version_message(mavlink.MAVLink_message):  # noqa: N801 (pymavlink's naming)
    """Version and capability of the protocol version in use (MAVLink common.xml, message 300)."""

    id = 300
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int,
                 spec_version_hash: Sequence[int], library_version_hash: Sequence[int]) -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.version, self.min_version, self.max_version, *self.spec_version_hash, *self.library_version_hash),
            force_mavlink1=force_mavlink1)


mavlink.mavlink_map.setdefault(MAVLink_protocol_version_message.id, MAVLink_protocol_version_message)


def protocol_version(now_s: float = 0.0) -> MAVLink_protocol_version_message:
    return MAVLink_protocol_version_message(200, 100, 200, [0] * 8, [0] * 8)


def capabilities(handled: Iterable[str]) -> int:
    names = set(handled)
    bits = M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    for needed, bit in _EARNED_BY:
        if names.issuperset(needed):
            bits |= bit
    return bits


def pack_version(version: str) -> int:
    """"1.2.3" -> PX4's 32-bit version word; a pre-release suffix ("rc1", "b2", "a1", ".dev0") sets the
    type byte, none means an official release."""
    match = re.match(r"(\d+)\.(\d+)(?:\.(\d+))?(.*)", version)
    if match is None:
        raise ValueError(f"not a version number: {version!r}")
    major, minor, patch = (int(g or 0) for g in match.groups()[:3])
    suffix = match.group(4).lower().lstrip(".-")
    kind = M.FIRMWARE_VERSION_TYPE_OFFICIAL
    for prefix, release_type in _RELEASE_TYPES:
        if suffix.startswith(prefix):
            kind = release_type
            break
    return (min(major, 255) << 24) | (min(minor, 255) << 16) | (min(patch, 255) << 8) | kind


def stable_uid(system_id: int) -> int:
    """The same non-zero 64-bit id at every start for a given system id (there is no hardware serial)."""
    digest = hashlib.blake2b(f"pyquad-autopilot/{system_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") or 1


class AutopilotVersion:
    """Builds AUTOPILOT_VERSION. ``handled()`` lists the message types the server handles now."""

    def __init__(self, handled: Callable[[], Iterable[str]], system_id: int = 1,
                 version: str = autopilot.__version__) -> None:
        self.handled = handled
        self.interface_version = pack_version(PX4_INTERFACE)
        self.sw_version = pack_version(version)
        self.custom_version = [(self.sw_version >> 8) & 0xFF, (self.sw_version >> 16) & 0xFF,
                               self.sw_version >> 24, 0, 0, 0, 0, 0]
        self.uid = stable_uid(system_id)

    def capabilities(self) -> int:
        return capabilities(self.handled())

    def message(self, now_s: float = 0.0) -> mavlink.MAVLink_autopilot_version_message:
        no_hash = [0] * 8
        return M.MAVLink_autopilot_version_message(
            self.capabilities(), self.interface_version, self.sw_version, 0, 0, self.custom_version, no_hash, no_hash,
            0, 0,
            self.uid, [0] * 18)
