"""Component metadata as QGroundControl fetches it: MAV_CMD_REQUEST_MESSAGE(COMPONENT_METADATA) on the vehicle's
server (lockstep SIL, in-memory link), then general.json and the parameter metadata it points at over MAVLink FTP,
each checked against its CRC; the parameter metadata checked against the parameter table, every parameter. MAVSDK's
own ComponentMetadata plugin fetches the same in ``tests/clients/test_ftp_clients.py``."""

from __future__ import annotations

import json
import struct
import zlib

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.params import INT32, TABLE
from autopilot.mavlink.services import ftp as F
from autopilot.mavlink.services.component_metadata import COMP_METADATA_TYPE_PARAMETER, group_of
from tests.mavlink.ftp_helpers import HEADER
from tests.mavlink.helpers import make_rig, of_type
from tests.mavlink.test_mavlink_commands import ack_of, long

M = mavlink
# QGroundControl's parameter metadata types (parameter.schema.json) for our two.
TYPES = {INT32: "Int32", "REAL32": "Float"}


def ftp(rig, opcode: int, data: bytes = b"", session: int = 0, offset: int = 0, size: int | None = None):
    payload = HEADER.pack(rig.ftp_seq, session, opcode, len(data) if size is None else size, 0, 0, 0, offset) + data
    rig.ftp_seq += 1
    answer = rig.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0"))))
    (reply,) = of_type(answer, "FILE_TRANSFER_PROTOCOL")
    raw = bytes(reply.payload)
    _, sess, op, n, _, _, _, _ = HEADER.unpack_from(raw)
    return op, sess, raw[12:12 + n]


def download(rig, uri: str) -> bytes:
    assert uri.startswith("mftp://")
    op, session, data = ftp(rig, F.OPEN_FILE_RO, uri[len("mftp://"):].encode())
    assert op == F.ACK, data
    size = struct.unpack("<I", data)[0]
    out = b""
    while len(out) < size:
        op, _, data = ftp(rig, F.READ_FILE, session=session, offset=len(out), size=239)
        assert op == F.ACK
        out += data
    assert ftp(rig, F.TERMINATE_SESSION, session=session)[0] == F.ACK
    return out


def fetch(rig):
    rig.ftp_seq = 0
    answer = rig.send(long(M.MAV_CMD_REQUEST_MESSAGE, 397))
    assert ack_of(answer, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    (meta,) = of_type(answer, "COMPONENT_METADATA")
    general = download(rig, meta.uri)
    assert zlib.crc32(general) == meta.file_crc
    return meta, json.loads(general)


def test_component_metadata_points_at_a_general_json_listing_our_parameter_metadata():
    rig = make_rig()
    meta, general = fetch(rig)
    assert meta.uri == "mftp://etc/extras/component_general.json"
    assert general["version"] == 1 and general["vendorName"]
    (entry,) = general["metadataTypes"]
    assert entry["type"] == COMP_METADATA_TYPE_PARAMETER and entry["uri"].endswith(".json")  # plain, not .xz
    parameters = download(rig, entry["uri"])
    assert zlib.crc32(parameters) == entry["fileCrc"]


def test_the_parameter_metadata_is_the_table_every_parameter():
    rig = make_rig()
    _, general = fetch(rig)
    doc = json.loads(download(rig, general["metadataTypes"][0]["uri"]))
    assert doc["version"] == 1
    entries = doc["parameters"]
    assert [e["name"] for e in entries] == [p.name for p in TABLE]
    for p, e in zip(TABLE, entries, strict=True):
        assert e["type"] == TYPES[p.type], p.name
        assert (e["default"], e["min"], e["max"]) == (p.default, p.min, p.max), p.name
        if p.type == INT32:  # QGC reads an Int32's bounds as integers
            assert all(isinstance(e[k], int) for k in ("default", "min", "max")), p.name
        assert e.get("units", "") == p.unit and e["shortDesc"] == p.doc and e["group"] == group_of(p.name)
        assert set(e) <= {"name", "type", "default", "min", "max", "units", "shortDesc", "group"}, p.name
    groups = {e["group"] for e in entries}
    assert {"Multicopter Attitude Control", "Multicopter Position Control", "Commander"} <= groups
    assert sum(e["group"] == "Miscellaneous" for e in entries) == 0  # every prefix has its group


def test_the_metadata_files_are_read_only_and_the_crc_is_stable():
    rig = make_rig()
    meta1, _ = fetch(rig)
    op, _, data = ftp(rig, F.CREATE_FILE, b"/etc/extras/component_general.json")
    assert (op, data[0]) == (F.NAK, F.FILE_PROTECTED)
    rig.sil.params.set("MPC_XY_CRUISE", 3.0)  # values change; the metadata (ranges, units, docs) does not
    meta2, _ = fetch(rig)
    assert meta2.file_crc == meta1.file_crc and meta2.uri == meta1.uri
