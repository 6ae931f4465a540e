"""PX4's ULog format, encoded: NamedTuple messages in, bytes out. No files, no clock.

ULog (docs.px4.io, "ULog File Format") is what PX4 users' tools read: pyulog, Flight Review, PlotJuggler.
It is self-describing and streamable, so a file cut anywhere still parses up to its last whole message.
A file is

    header        b"ULog\\x01\\x12\\x35", version 1, uint64 start time (microseconds)
    definitions   FLAG_BITS (first), INFO key/values, FORMAT per topic, PARAMETER (+ defaults)
    data          ADD_LOGGED_MSG (topic name -> msg_id), then DATA, LOGGING, PARAMETER changes, SYNC

and every message after the header is ``uint16 size, uint8 type, payload``, little-endian.

Formats come from the message's NamedTuple fields. The first field must be ``timestamp_s``; it becomes
ULog's ``uint64_t timestamp`` in microseconds, the field every ULog reader indexes by. The rest:

    float -> float (float32), or double for the fields named in ``double_fields``
    bool  -> bool
    int   -> int32_t
    str   -> char[N], UTF-8, cut to N bytes, NUL-padded (ULog strings carry no terminator)

float32 is the default because the log is written every tick and float32 halves it: our values (metres
within a few km of the origin, radians, rad/s, 0..1 commands) keep 7 significant digits, a millimetre at
10 km. Latitudes, longitudes or anything needing more should be listed in ``double_fields``. A value too
big for float32 is logged as +-inf, an integer beyond int32 is clamped, rather than dropping the message.
Fields are packed without alignment padding, which ULog allows (padding is only PX4's struct layout).
"""

from __future__ import annotations

import math
import struct
import typing
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"
STR_LEN = 40  # bytes of a str field, unless the format is told otherwise

# Message types.
FLAG_BITS, FORMAT, INFO, INFO_MULTIPLE, PARAMETER, PARAMETER_DEFAULT = b"B", b"F", b"I", b"M", b"P", b"Q"
ADD_LOGGED_MSG, DATA, LOGGING, SYNC, DROPOUT = b"A", b"D", b"L", b"S", b"O"

# Log levels of LOGGING messages: ASCII digits, as syslog's (and PX4's) EMERG..DEBUG.
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO_LEVEL, DEBUG = (ord("0") + i for i in range(8))

_FLOAT32_MAX = 3.4028234663852886e38
_INT32 = (-(2**31), 2**31 - 1)
_STAMP = struct.Struct("<Q")
stamp_us_into = _STAMP.pack_into  # a DATA message's timestamp, whole microseconds, written over the double packed
# What packing a message as it is given can raise (a NaN time, a value out of range, a message of another type).
PACK_ERRORS = (struct.error, ValueError, OverflowError, TypeError)
_CODES = {"float": "f", "double": "d", "bool": "?", "int32_t": "i", "uint32_t": "I", "uint64_t": "Q",
          "int64_t": "q", "uint8_t": "B", "int8_t": "b", "uint16_t": "H", "int16_t": "h"}


def _message(kind: bytes, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ValueError(f"ULog message of {len(payload)} bytes: at most 65535")
    return struct.pack("<H", len(payload)) + kind + payload


def file_header(start_us: int) -> bytes:
    """The 16-byte header: magic, version, the log's start on the vehicle clock (microseconds)."""
    return MAGIC + bytes([VERSION]) + struct.pack("<Q", max(0, int(start_us)))


def flag_bits() -> bytes:
    """FLAG_BITS, required first: no compatibility flags, no appended data."""
    return _message(FLAG_BITS, bytes(16) + struct.pack("<3Q", 0, 0, 0))


def _key_value(key: str, value: Any, ulog_type: str | None) -> bytes:
    if ulog_type is None:
        if isinstance(value, str):
            ulog_type = f"char[{len(value.encode())}]"
        elif isinstance(value, bool):
            ulog_type = "bool"
        elif isinstance(value, int):
            ulog_type = "int32_t"
        elif isinstance(value, float):
            ulog_type = "float"
        else:
            raise TypeError(f"ULog value {key}={value!r}: str, bool, int or float")
    name = f"{ulog_type} {key}".encode()
    if len(name) > 255:
        raise ValueError(f"ULog key {key!r} is too long")
    data: bytes  # (value is Any: str, bool, int or float)
    if ulog_type.startswith("char["):
        data = value.encode()
    else:
        data = struct.pack("<" + _CODES[ulog_type], value)
    return bytes([len(name)]) + name + data


def info(key: str, value: Any, ulog_type: str | None = None) -> bytes:
    """INFO: one key and value (``sys_name``, ``ver_sw``...); the type is inferred unless given."""
    return _message(INFO, _key_value(key, value, ulog_type))


def info_multiple(key: str, value: str, continued: bool = False) -> bytes:
    """INFO_MULTIPLE: a value that may come in several parts (``continued`` for the later ones)."""
    return _message(INFO_MULTIPLE, bytes([int(continued)]) + _key_value(key, value, None))


def _param_type(value: float, is_int: bool) -> tuple[Any, str]:
    return (int(value), "int32_t") if is_int else (float(value), "float")


def parameter(name: str, value: float, is_int: bool) -> bytes:
    """PARAMETER: in the definitions the value at the start, in the data a change."""
    v, t = _param_type(value, is_int)
    return _message(PARAMETER, _key_value(name, v, t))


def parameter_default(name: str, value: float, is_int: bool) -> bytes:
    """PARAMETER_DEFAULT: the system default (type bit 0), so readers can show what was changed."""
    v, t = _param_type(value, is_int)
    return _message(PARAMETER_DEFAULT, b"\x01" + _key_value(name, v, t))


def logging(level: int, timestamp_us: int, text: str) -> bytes:
    """LOGGING: a line of text for the operator (``level`` one of EMERGENCY..DEBUG)."""
    return _message(LOGGING, struct.pack("<BQ", level, max(0, int(timestamp_us))) + text.encode(errors="replace"))


def sync() -> bytes:
    """SYNC: a magic a reader can resynchronise on after corruption."""
    return _message(SYNC, SYNC_MAGIC)


def dropout(duration_ms: int) -> bytes:
    """DROPOUT: this many milliseconds of data were lost (e.g. a failed write)."""
    return _message(DROPOUT, struct.pack("<H", min(max(0, int(duration_ms)), 0xFFFF)))


def add_logged(name: str, msg_id: int, multi_id: int = 0) -> bytes:
    """ADD_LOGGED_MSG: DATA with ``msg_id`` are instances of the format ``name``."""
    return _message(ADD_LOGGED_MSG, struct.pack("<BH", multi_id, msg_id) + name.encode())


class Field(NamedTuple):
    ulog_type: str  # e.g. "float", "char[40]"
    name: str
    kind: type  # the Python type it holds: float, bool, int or str
    size: int  # bytes


def fields_of(message_type: type, double_fields: Iterable[str] = (), str_lengths: dict[str, int] | None = None,
              ) -> list[Field]:
    """The ULog fields of a NamedTuple type whose first field is ``timestamp_s``."""
    names = getattr(message_type, "_fields", None)
    if not names or names[0] != "timestamp_s":
        raise TypeError(f"{message_type.__name__}: a NamedTuple whose first field is timestamp_s")
    hints = typing.get_type_hints(message_type)
    doubles, lengths = set(double_fields), str_lengths or {}
    out = [Field("uint64_t", "timestamp", int, 8)]
    for name in names[1:]:
        kind = hints.get(name)
        if kind is float:
            out.append(Field("double", name, float, 8) if name in doubles else Field("float", name, float, 4))
        elif kind is bool:
            out.append(Field("bool", name, bool, 1))
        elif kind is int:
            out.append(Field("int32_t", name, int, 4))
        elif kind is str:
            n = lengths.get(name, STR_LEN)
            out.append(Field(f"char[{n}]", name, str, n))
        else:
            raise TypeError(f"{message_type.__name__}.{name}: {kind!r} cannot be logged (float, bool, int or str)")
    return out


class TopicFormat:
    """One topic's FORMAT, derived from its message type, and the encoder of its DATA messages."""

    def __init__(self, name: str, message_type: type, double_fields: Iterable[str] = (),
                 str_lengths: dict[str, int] | None = None) -> None:
        if not name or any(c in name for c in ":; []"):
            raise ValueError(f"ULog topic name {name!r}: no spaces, brackets, ':' or ';'")
        self.name = name
        self.message_type = message_type
        self.fields = fields_of(message_type, double_fields, str_lengths)
        codes = "".join(f"{f.size}s" if f.kind is str else _CODES[f.ulog_type] for f in self.fields)
        self._struct = struct.Struct("<" + codes)
        # The same layout with the timestamp as the message holds it, a double (8 bytes too): see appender.
        self._as_given = struct.Struct("<d" + codes[1:])
        self.size = self._struct.size
        self._has_str = any(f.kind is str for f in self.fields)

    def format_message(self) -> bytes:
        text = f"{self.name}:" + "".join(f"{f.ulog_type} {f.name};" for f in self.fields)
        return _message(FORMAT, text.encode())

    def encoder(self, msg_id: int) -> Callable[[tuple[Any, ...]], bytes]:
        """``encode(message) -> bytes`` of one DATA message; TypeError if the message is not of this format."""
        prefix = struct.pack("<H", 2 + self.size) + DATA + struct.pack("<H", msg_id)
        pack, coerce = self._struct.pack, self.coerce
        if self._has_str:
            strings = [(i, f.size) for i, f in enumerate(self.fields) if f.kind is str]

            def encode_with_strings(m: tuple[Any, ...]) -> bytes:
                # The common case (ASCII strings that fit, the status at 50 Hz) without coerce's walk over every
                # field: the same bytes, as an ASCII string is its own cut; anything else is coerced.
                try:
                    values = list(m)
                    values[0] = int(m[0] * 1e6 + 0.5)
                    for i, size in strings:
                        v = values[i]
                        if type(v) is not str or len(v) > size or not v.isascii():
                            raise ValueError(v)
                        values[i] = v.encode()
                    return prefix + pack(*values)
                except (struct.error, ValueError, OverflowError, TypeError, IndexError):
                    return prefix + pack(*coerce(m))

            return encode_with_strings

        def encode(m: tuple[Any, ...]) -> bytes:
            try:  # the common case in one call; anything unusual (NaN time, overflow, a float int) is coerced
                return prefix + pack(int(m[0] * 1e6 + 0.5), *m[1:])
            except (struct.error, ValueError, OverflowError, TypeError):
                return prefix + pack(*coerce(m))

        return encode

    def appender(self, msg_id: int) -> Callable[[bytearray, tuple[Any, ...]], None]:
        """``append(buf, message)``: ``encoder(msg_id)(message)`` written onto the end of ``buf``, the same bytes,
        without the bytes objects an encode makes (the flight log writes several messages a tick: this halves
        their cost); TypeError, and ``buf`` as it was, if the message is not of this format."""
        encode = self.encoder(msg_id)
        packing = self.packer(msg_id)
        if packing is None:
            def append_encoded(buf: bytearray, m: tuple[Any, ...]) -> None:
                buf += encode(m)

            return append_encoded
        blank, at, pack_into = packing
        stamp_into = stamp_us_into

        def append(buf: bytearray, m: tuple[Any, ...]) -> None:
            n = len(buf)
            buf += blank
            try:
                # The fields packed in place as they are, then the timestamp's 8 bytes overwritten with its whole
                # microseconds. The arguments as one tuple concatenation: ``pack_into(buf, n, *m)`` compiled builds
                # a list and extends it item by item (a NamedTuple is not an exact tuple), 30 % more instructions.
                args: tuple[Any, ...] = (buf, n + at) + m
                pack_into(*args)
                stamp_into(buf, n + at, int(m[0] * 1e6 + 0.5))
            except PACK_ERRORS:
                del buf[n:]
                buf += encode(m)  # anything unusual: coerced there, or its TypeError

        return append

    def packer(self, msg_id: int) -> tuple[bytes, int, Callable[..., None]] | None:
        """What ``appender`` packs a message in place with, for a writer that does it inline (the flight log's bus
        callbacks, a call a message fewer): ``(blank, at, pack_into)``, the DATA message's bytes with its fields
        zeroed, where the fields start in them, and the ``pack_into`` of the fields as the message holds them (the
        timestamp a double); then ``stamp_us_into(buf, start + at, microseconds)``. A ``PACK_ERRORS`` exception
        means the message needs ``appender``'s careful path. None for a format with strings (encoded whole)."""
        if self._has_str:
            return None
        head = struct.pack("<H", 2 + self.size) + DATA + struct.pack("<H", msg_id)
        return head + bytes(self.size), len(head), self._as_given.pack_into

    def coerce(self, m: tuple[Any, ...]) -> list[Any]:
        """The values as the format packs them: timestamp in whole microseconds (>= 0, 0 if not finite),
        floats clamped to +-inf beyond float32, ints clamped to int32, strings encoded and cut."""
        if len(m) != len(self.fields):
            raise TypeError(f"{self.name}: a {type(m).__name__} of {len(m)} fields is not a "
                            f"{self.message_type.__name__} ({len(self.fields)})")
        t = float(m[0])
        out: list[Any] = [int(t * 1e6 + 0.5) if math.isfinite(t) and t > 0 else 0]
        for f, v in zip(self.fields[1:], m[1:], strict=True):
            if f.kind is float:
                v = float(v)
                if f.ulog_type == "float" and abs(v) > _FLOAT32_MAX and math.isfinite(v):
                    v = math.copysign(math.inf, v)
            elif f.kind is bool:
                v = bool(v)
            elif f.kind is int:
                v = int(v) if not isinstance(v, float) or math.isfinite(v) else 0
                v = min(max(v, _INT32[0]), _INT32[1])
            else:
                # Cut at a character boundary: half a UTF-8 sequence would make the string unreadable.
                v = str(v).encode(errors="replace")[:f.size].decode(errors="ignore").encode()
            out.append(v)
        return out
