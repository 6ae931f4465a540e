"""Component metadata: how QGroundControl and MAVSDK learn our parameters' units, ranges and descriptions.

The client asks MAV_CMD_REQUEST_MESSAGE(COMPONENT_METADATA); the answer carries the MAVLink FTP URI and CRC32 of a
*general* metadata file (``general.json``, schema ``component_metadata/general.schema.json``), which lists the other
metadata files; we list one, the parameter metadata (COMP_METADATA_TYPE_PARAMETER), in QGroundControl's parameter
schema (``parameter.schema.json``: name, type, default, min, max, units, shortDesc, group), generated from the one
parameter table when the server starts. Both files are served by the FTP service (``ftp.py``) under
``/etc/extras/`` (PX4's place) as plain JSON: the spec allows xz, and a ``.json`` URI says it is not.

The CRCs are the standard CRC-32 (zlib's) of the bytes served, fixed from boot as the message definition asks: a
client that has a file of that CRC cached does not download it again.

pymavlink 2.4.50's dialects lack COMPONENT_METADATA (397), so it is defined here from common.xml (uint32
time_boot_ms, uint32 file_crc, char uri[100]; CRC extra 182, computed as the MAVLink generator does) and added to
the dialect's decoder map, as ``version.py`` does for PROTOCOL_VERSION.
"""

from __future__ import annotations

import json
import struct
import zlib

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.params import INT32, Param

MSG_ID_COMPONENT_METADATA = 397
COMP_METADATA_TYPE_GENERAL = 0
COMP_METADATA_TYPE_PARAMETER = 1
GENERAL_PATH = "/etc/extras/component_general.json"
PARAMETERS_PATH = "/etc/extras/parameters.json"

# Parameter groups, by name prefix (QGroundControl's parameter editor lists them by group).
_GROUPS = (
    ("MC_", "Multicopter Attitude Control"), ("MPC_", "Multicopter Position Control"),
    ("POS_", "Position Control (pyquad)"), ("ATT_", "Attitude Estimator"), ("EST_", "Position Estimator"),
    ("CAL_", "Sensor Calibration"), ("IMU_", "Sensors"), ("SENS_", "Sensors"), ("EKF2_", "EKF2"),
    ("PWM_", "PWM Outputs"), ("PCA_", "PWM Outputs"), ("NAV_", "Mission"), ("MIS_", "Mission"),
    ("TRJ_", "Mission"), ("RTL_", "Return Mode"), ("COM_", "Commander"), ("LNDMC_", "Land Detector"),
    ("FD_", "Failure Detector"), ("BAT_", "Battery Calibration"), ("SDLOG_", "SD Logging"),
    ("SYS_", "System"), ("SIM_", "Simulator"), ("CA_", "Geometry"), ("THR_", "Multicopter Attitude Control"),
    ("LOOP_", "System"), ("GF_", "Geofence"),
    ("FLW_", "Follow target"), ("MAV_", "MAVLink"),
)


def mftp_uri(path: str) -> str:
    """QGroundControl and MAVSDK take what follows ``mftp://`` as the FTP path."""
    return "mftp://" + path.lstrip("/")


def crc32(data: bytes) -> int:
    return zlib.crc32(data) & 0xFFFFFFFF


def group_of(name: str) -> str:
    for prefix, group in _GROUPS:
        if name.startswith(prefix):
            return group
    return "Miscellaneous"


def _number(p: Param, x: float) -> float | int:
    return int(x) if p.type == INT32 else float(x)


def parameter_entry(p: Param) -> dict[str, object]:
    entry: dict[str, object] = {
        "name": p.name,
        "type": "Int32" if p.type == INT32 else "Float",
        "default": _number(p, p.default),
        "min": _number(p, p.min),
        "max": _number(p, p.max),
        "shortDesc": p.doc,
        "group": group_of(p.name),
    }
    if p.unit:
        entry["units"] = p.unit
    return entry


def parameters_json(table: tuple[Param, ...]) -> bytes:
    doc = {"version": 1, "scope": "Firmware", "parameters": [parameter_entry(p) for p in table]}
    return json.dumps(doc, indent=1).encode()


def general_json(parameters: bytes, vendor: str, model: str, firmware: str) -> bytes:
    doc = {
        "version": 1,
        "vendorName": vendor,
        "modelName": model,
        "firmwareVersion": firmware,
        "hardwareVersion": "",
        "metadataTypes": [
            {"type": COMP_METADATA_TYPE_PARAMETER, "uri": mftp_uri(PARAMETERS_PATH), "fileCrc": crc32(parameters)},
        ],
    }
    return json.dumps(doc, indent=1).encode()


class MAVLink_component_metadata_message(mavlink.MAVLink_message):  # noqa: N801 (pymavlink's naming)
    """The general metadata file's URI and CRC (MAVLink common.xml, message 397)."""

    id = MSG_ID_COMPONENT_METADATA
    msgname = "COMPONENT_METADATA"
    fieldnames = ["time_boot_ms", "file_crc", "uri"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint32_t", "uint32_t", "char"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {"time_boot_ms": "ms"}
    native_format = bytearray(b"<IIc")
    orders = [0, 1, 2]
    lengths = [1, 1, 1]
    array_lengths = [0, 0, 100]
    crc_extra = 182
    unpacker = struct.Struct("<II100s")
    instance_field = None
    instance_offset = -1

    def __init__(self, time_boot_ms: int, file_crc: int, uri: bytes | str) -> None:
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.time_boot_ms, self.file_crc = time_boot_ms, file_crc
        self.uri = uri.decode("ascii", errors="replace").split("\x00", 1)[0] if isinstance(uri, bytes) else uri

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(self.time_boot_ms, self.file_crc,
                                                                  self.uri.encode("ascii")),
                          force_mavlink1=force_mavlink1)


mavlink.mavlink_map.setdefault(MSG_ID_COMPONENT_METADATA, MAVLink_component_metadata_message)


class ComponentMetadata:
    """The two files (path -> bytes, for the FTP service) and the message that points at them."""

    def __init__(self, table: tuple[Param, ...], vendor: str = "pyquad", model: str = "pyquad quadrotor",
                 firmware: str = "") -> None:
        parameters = parameters_json(table)
        general = general_json(parameters, vendor, model, firmware)
        self.files: dict[str, bytes] = {GENERAL_PATH: general, PARAMETERS_PATH: parameters}
        self.general_crc = crc32(general)

    def message(self, now_s: float = 0.0) -> MAVLink_component_metadata_message:
        return MAVLink_component_metadata_message(int(now_s * 1000) & 0xFFFFFFFF, self.general_crc,
                                                  mftp_uri(GENERAL_PATH))
