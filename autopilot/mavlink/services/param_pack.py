"""``@PARAM/param.pck``: the whole parameter table as one file, in the packed format PX4 serves over MAVLink FTP
(ArduPilot's, which PX4 adopted and which pymavlink's ``mavftp``, MAVProxy and MAVSDK's param plugin decode).

Layout, little-endian: a 6-byte header (magic, the number of parameters in this file, the number the vehicle has),
then one record per parameter in table order::

    type | flags << 4      1 byte: 3 INT32, 4 FLOAT; flag 1: a default value follows the value
    common | (len-1) << 4  1 byte: how many leading characters the name shares with the previous one (0..15),
                           and the length of the rest (1..16)
    rest of the name       len bytes, no terminator
    value                  4 bytes (int32 or float32)
    default                4 bytes, only with the flag (magic 0x671C files: "?withdefaults=1")

Zero bytes between records are padding (a record never starts with 0, its type is not 0): the writer pads so a
record's value (and default) never straddles an FTP block, as PX4 does, so a block read on its own decodes.
``?start=N&count=M`` selects a window of the table, as PX4's.

Writing one back: the same format, any subset of parameters, magic 0x671B or 0x671C (defaults ignored). The
decoder is strict: a truncated record, an unknown type, a prefix longer than the previous name or a count that
does not match the header refuses the file, and nothing is set.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from autopilot.core.params import INT32, Params
from autopilot.mavlink.services.params import shortest_decimal

PATH = "@PARAM/param.pck"
MAGIC = 0x671B
MAGIC_WITH_DEFAULTS = 0x671C
TYPE_INT32 = 3
TYPE_FLOAT = 4
HEADER = struct.Struct("<HHH")
BLOCK = 239  # an FTP payload's data: what one ReadFile or burst packet carries


class PackError(ValueError):
    """A param.pck that cannot be decoded, or asks for a window the table does not have."""


class Packed(NamedTuple):
    name: str
    type: int  # TYPE_INT32 or TYPE_FLOAT
    value: float  # the int32 or the float32, as a Python number


def is_pack_path(path: str) -> bool:
    """``@PARAM/param.pck`` with or without a query (``?withdefaults=1``), with or without a leading slash."""
    path = path.lstrip("/")
    return path == PATH or path.startswith(PATH + "?")


def _query(path: str) -> dict[str, int]:
    out: dict[str, int] = {}
    _, _, query = path.partition("?")
    for part in filter(None, query.split("&")):
        key, _, value = part.partition("=")
        if key in ("start", "count", "withdefaults"):
            try:
                out[key] = int(value)
            except ValueError:
                raise PackError(f"param.pck: {part!r} is not a whole number") from None
    return out


def _value_bytes(kind: int, value: float) -> bytes:
    return struct.pack("<i", int(value)) if kind == TYPE_INT32 else struct.pack("<f", float(value))


def encode(params: Params, path: str = PATH, block: int = BLOCK) -> bytes:
    """The file ``path`` (with its query) names: the table's current values, optionally with defaults."""
    q = _query(path)
    start, count, with_defaults = q.get("start", 0), q.get("count", 0), q.get("withdefaults", 0)
    table = params.table
    if not 0 <= start < len(table) or not 0 <= count < 0xFFFF or with_defaults not in (0, 1):
        raise PackError(f"param.pck: start {start}, count {count}, withdefaults {with_defaults} out of range")
    chosen = table[start:start + count] if count else table[start:]
    out = bytearray(HEADER.pack(MAGIC_WITH_DEFAULTS if with_defaults else MAGIC, len(chosen), len(table)))
    prev = ""
    for p in chosen:
        kind = TYPE_INT32 if p.type == INT32 else TYPE_FLOAT
        value = _value_bytes(kind, params[p.name])
        default = _value_bytes(kind, p.default) if with_defaults else b""
        extra = default if default and default != value else b""  # PX4 sends a default only where it differs
        common = 0
        while common < min(len(prev), len(p.name), 15) and prev[common] == p.name[common]:
            common += 1
        if common == len(p.name):  # the format cannot say "no new characters": repeat the last one
            common -= 1
        rest = p.name[common:].encode("ascii")
        record = bytes([kind | (0x10 if extra else 0), common | (len(rest) - 1) << 4]) + rest + value + extra
        data_len = len(value) + len(extra)
        end = (len(out) + len(record)) % block
        if 0 < end < data_len:  # the value would straddle a block: pad it into the next one
            out += bytes(data_len - end)
        out += record
        prev = p.name
    return bytes(out)


def decode(data: bytes) -> list[Packed]:
    """Every record of a param.pck, in file order; PackError says what is wrong with a bad one."""
    if len(data) < HEADER.size:
        raise PackError(f"param.pck: {len(data)} bytes, shorter than its 6-byte header")
    magic, num, total = HEADER.unpack_from(data, 0)
    if magic not in (MAGIC, MAGIC_WITH_DEFAULTS):
        raise PackError(f"param.pck: magic 0x{magic:04X}, expected 0x{MAGIC:04X} or 0x{MAGIC_WITH_DEFAULTS:04X}")
    if num > total:
        raise PackError(f"param.pck: header says {num} of {total} parameters")
    out: list[Packed] = []
    prev = ""
    i = HEADER.size
    while i < len(data):
        if data[i] == 0:
            i += 1  # padding
            continue
        if i + 2 > len(data):
            raise PackError(f"param.pck: record at byte {i} is truncated")
        kind, flags = data[i] & 0x0F, data[i] >> 4
        common, length = data[i + 1] & 0x0F, (data[i + 1] >> 4) + 1
        if kind not in (TYPE_INT32, TYPE_FLOAT):
            raise PackError(f"param.pck: record at byte {i} has type {kind} (3 INT32 and 4 FLOAT only)")
        has_default = magic == MAGIC_WITH_DEFAULTS and flags & 1
        end = i + 2 + length + 4 + (4 if has_default else 0)
        if common > len(prev) or common + length > 16 or end > len(data):
            raise PackError(f"param.pck: record at byte {i} is malformed or truncated")
        try:
            name = prev[:common] + data[i + 2:i + 2 + length].decode("ascii")
        except UnicodeDecodeError:
            raise PackError(f"param.pck: record at byte {i} has a name that is not ASCII") from None
        raw = data[i + 2 + length:i + 6 + length]
        value = struct.unpack("<i", raw)[0] if kind == TYPE_INT32 else struct.unpack("<f", raw)[0]
        out.append(Packed(name, kind, value))
        prev = name
        i = end
    if len(out) != num:
        raise PackError(f"param.pck: {len(out)} records, the header says {num}")
    return out


def values_to_set(params: Params, records: list[Packed]) -> dict[str, float]:
    """The name -> value map a written pack asks for, checked against the table's names and types (the values
    themselves are checked by ``Params.set_many``, as PARAM_SET's are). PackError names the first problem."""
    wanted: dict[str, float] = {}
    for r in records:
        try:
            spec = params.spec(r.name)
        except ValueError:
            raise PackError(f"param.pck: {r.name}: no such parameter") from None
        expected = TYPE_INT32 if spec.type == INT32 else TYPE_FLOAT
        if r.type != expected:
            raise PackError(f"param.pck: {r.name} is {spec.type}, the file says {'INT32' if r.type == 3 else 'FLOAT'}")
        wanted[r.name] = float(r.value) if r.type == TYPE_INT32 else shortest_decimal(r.value)
    return wanted
