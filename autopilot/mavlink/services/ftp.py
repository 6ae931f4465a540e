"""MAVLink FTP (FILE_TRANSFER_PROTOCOL, mavlink.io/en/services/ftp.html), as PX4's ``mavlink_ftp`` answers it.

What it serves (a virtual tree; nothing outside it is reachable):

- ``@PARAM/param.pck`` (``param_pack.py``): read, the whole table packed (``?withdefaults=1``, ``?start=&count=``);
  write (CreateFile/OpenFileWO, WriteFile, TerminateSession), the pack is applied at TerminateSession through
  ``Params.set_many``, the path PARAM_SET takes: every value checked, all or nothing, persisted; a refused pack
  NAKs the TerminateSession (FailErrno, EINVAL, as PX4) and a STATUSTEXT says why.
- ``/fs/microsd/log`` (PX4's log directory on the SD card) and its alias ``@MAV_LOG``: the flight log store,
  read-only (list, read, CRC). Logs are erased through the log protocol (LOG_ERASE), which spares the log being
  written; FTP cannot.
- ``/etc/extras/component_general.json`` and ``parameters.json``: the component metadata
  (``component_metadata.py``), read-only.
- ``/fs/microsd/ftp``: a scratch directory in the state directory, the only place a client may create, write,
  truncate, rename and remove files and directories (none without a state directory).

Paths are taken apart into names: an empty name or ``.`` is dropped, ``..`` anywhere is refused (FileProtected)
before any lookup, and a real path is checked to stay inside its mount after symlinks are resolved. Writing where
it is not allowed is FileProtected too.

Protocol, as PX4: every request is answered with its ``seq_number`` + 1, ``req_opcode`` the request's opcode, an
ACK or a NAK whose first data byte is the error (FailErrno adds the errno). ``MAX_SESSIONS`` files may be open at
once, each owned by the system/component that opened it; one more Open is NoSessionsAvailable; a session that saw
no request for ``IDLE_CLOSE_S`` is closed. A request identical to the last one answered (same sender, same bytes:
seq, session, opcode, offset, data) is a retry after a lost reply: the reply is sent again, not the operation done
again (which matters for writes, removes and renames). PX4 compares the seq only; MAVProxy runs several transfers
from one system id, each counting its seq from 0, and would get another transfer's reply. BurstReadFile answers
with a stream of ACKs, ``BURST_PER_TICK`` a tick (the rest the next ticks: a download never takes more than a slice
of the control loop), until the end of the file, which is a NAK EOF, as PX4's stream; ``burst_complete`` is set on a
packet that ends a ``BURST_CHUNK`` (the client asks for the rest with a new burst), so one request never holds the
link for long.

CalcFileCRC32 is PX4's CRC-32 (NuttX ``crc32part``: the reflected 0xEDB88320 polynomial, initial value 0, no final
inversion), which is what MAVSDK compares its local file with.
"""

from __future__ import annotations

import contextlib
import errno
import os
import struct
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.params import ParamError, Params
from autopilot.mavlink.services import param_pack
from autopilot.mavlink.services.statustext import INFO, WARNING

# Opcodes
TERMINATE_SESSION, RESET_SESSIONS, LIST_DIRECTORY, OPEN_FILE_RO, READ_FILE, CREATE_FILE = 1, 2, 3, 4, 5, 6
WRITE_FILE, REMOVE_FILE, CREATE_DIRECTORY, REMOVE_DIRECTORY, OPEN_FILE_WO, TRUNCATE_FILE = 7, 8, 9, 10, 11, 12
RENAME, CALC_FILE_CRC32, BURST_READ_FILE, LIST_DIRECTORY_WITH_TIME = 13, 14, 15, 16
ACK, NAK = 128, 129
# NAK error codes
FAIL, FAIL_ERRNO, INVALID_DATA_SIZE, INVALID_SESSION, NO_SESSIONS_AVAILABLE, EOF = 1, 2, 3, 4, 5, 6
UNKNOWN_COMMAND, FILE_EXISTS, FILE_PROTECTED, FILE_NOT_FOUND = 7, 8, 9, 10

HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst_complete, padding, offset
DATA_LEN = 251 - HEADER.size  # 239
MAX_SESSIONS = 4
IDLE_CLOSE_S = 30.0  # PX4 closes idle sessions after 30 s
BURST_PER_TICK = 4  # 4 x ~263 bytes a tick: ~260 kB/s at 250 Hz, a small share of a tick's time
BURST_CHUNK = 35_000  # bytes one BurstReadFile request streams at most (PX4's figure)

LOG_MOUNTS = (("fs", "microsd", "log"), ("@MAV_LOG",))
SCRATCH_MOUNT = ("fs", "microsd", "ftp")


def px4_crc32(data: bytes, crc: int = 0) -> int:
    """NuttX's crc32part: zlib's CRC-32 without the inversions before and after."""
    return ~zlib.crc32(data, ~crc & 0xFFFFFFFF) & 0xFFFFFFFF


class FtpError(Exception):
    def __init__(self, code: int, err: int = 0) -> None:
        super().__init__(code, err)
        self.code, self.err = code, err


@dataclass
class Request:
    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes


@dataclass
class Session:
    id: int
    owner: tuple[int, int]  # (system, component) of the opener
    read: Callable[[int, int], bytes] | None = None  # (offset, n) -> bytes, None for a write session
    size: int = 0
    file: IO[bytes] | None = None  # the open real file, if any
    pack: bytearray | None = None  # a param.pck being written
    last_s: float = 0.0
    # the burst under way, if any
    burst_offset: int = -1
    burst_seq: int = 0
    burst_sent: int = 0
    burst_to: tuple[int, int] = (0, 0)
    burst_size: int = 0  # bytes a packet, as the request asked (0: as many as fit)


def _oserror(e: OSError) -> FtpError:
    if e.errno == errno.ENOENT:
        return FtpError(FILE_NOT_FOUND)
    if e.errno == errno.EEXIST:
        return FtpError(FILE_EXISTS)
    return FtpError(FAIL_ERRNO, (e.errno or errno.EIO) & 0xFF)


class _Mount:
    def __init__(self, root: Path, writable: bool) -> None:
        self.root = root
        self.writable = writable


class FtpService:
    handles = ("FILE_TRANSFER_PROTOCOL",)

    def __init__(self, params: Params, send: Callable[[mavlink.MAVLink_message], None], say: Callable[[str, int], None],
                 log_root: Path | None = None, scratch: Path | None = None,
                 files: Mapping[str, bytes] | None = None, burst_per_tick: int = BURST_PER_TICK) -> None:
        """``log_root``: the flight log store's root (None: no logs); ``scratch``: the writable directory (None:
        nothing writable but param.pck); ``files``: virtual read-only files, path -> bytes (the metadata)."""
        self.params = params
        self._send = send
        self._say = say
        self.burst_per_tick = burst_per_tick
        self._mounts: dict[tuple[str, ...], _Mount] = {}
        if log_root is not None:
            for m in LOG_MOUNTS:
                self._mounts[m] = _Mount(Path(log_root), False)
        if scratch is not None:
            self._mounts[SCRATCH_MOUNT] = _Mount(Path(scratch), True)
        self._files: dict[tuple[str, ...], bytes] = {tuple(_names(p)): bytes(b) for p, b in (files or {}).items()}
        self._files[tuple(_names(param_pack.PATH))] = b""  # listed; read through param_pack
        self._sessions: dict[int, Session] = {}
        self._last_reply: tuple[tuple[int, int], bytes, mavlink.MAVLink_file_transfer_protocol_message] | None = None
        self._burst_cursor = 0
        self.now_s = 0.0

    # --- the wire ---
    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self.now_s = now_s
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        raw = bytes(msg.payload)
        if len(raw) < HEADER.size:
            raw = raw.ljust(HEADER.size, b"\0")
        seq, session, opcode, size, req_opcode, burst_complete, _, offset = HEADER.unpack_from(raw, 0)
        req = Request(seq, session, opcode, size, req_opcode, burst_complete, offset,
                      raw[HEADER.size:HEADER.size + min(size, DATA_LEN)])
        last = self._last_reply
        request = raw[:HEADER.size + min(size, DATA_LEN)]
        if last is not None and last[0] == sender and last[1] == request:
            # The reply was lost and the request repeated: answer again, do nothing again. The whole request must be
            # the same, not only its seq: MAVProxy's transfers each count their own seq from 0 on one system id.
            self._send(last[2])
            return
        try:
            if size > DATA_LEN:
                raise FtpError(INVALID_DATA_SIZE)
            reply_session, data, reply_offset = self._dispatch(req, sender)
            if reply_session is None:  # a burst: its ACKs come from tick()
                self._last_reply = None
                return
            out = self._reply(sender, seq, reply_session, ACK, opcode, data, reply_offset)
        except (OSError, ValueError) as unexpected:  # what no branch above names: still an answer, Fail
            e = FtpError(FAIL)
            self._say(f"FTP: {opcode} failed: {unexpected}", WARNING)
            data = _nak_data(e)
            out = self._reply(sender, seq, req.session, NAK, opcode, data, offset)
        except FtpError as e:
            data = _nak_data(e)
            out = self._reply(sender, seq, req.session, NAK, opcode, data, offset)
            if e.code == NO_SESSIONS_AVAILABLE:  # PX4: a retry of the Open must be able to succeed later
                self._last_reply = None
                return
        # Like PX4, keep small replies only: the large ones are reads, which are safe to do again.
        self._last_reply = (sender, request, out) if len(data) <= 4 else None

    def _reply(self, to: tuple[int, int], req_seq: int, session: int, opcode: int, req_opcode: int, data: bytes,
               offset: int, burst_complete: int = 0, seq: int | None = None
               ) -> mavlink.MAVLink_file_transfer_protocol_message:
        seq = (req_seq + 1) & 0xFFFF if seq is None else seq & 0xFFFF
        payload = HEADER.pack(seq, session & 0xFF, opcode, len(data), req_opcode, burst_complete, 0, offset) + data
        msg = mavlink.MAVLink_file_transfer_protocol_message(0, to[0], to[1], list(payload.ljust(251, b"\0")))
        self._send(msg)
        return msg

    def _dispatch(self, req: Request, sender: tuple[int, int]) -> tuple[int | None, bytes, int]:
        """(reply session, reply data, reply offset), None as session for a burst, or FtpError."""
        op = req.opcode
        if op in (LIST_DIRECTORY, LIST_DIRECTORY_WITH_TIME):
            return req.session, self._list(_path(req.data), req.offset, op == LIST_DIRECTORY_WITH_TIME), req.offset
        if op in (OPEN_FILE_RO, CREATE_FILE, OPEN_FILE_WO):
            s = self._open(_path(req.data), op, sender, req.session)
            return s.id, struct.pack("<I", s.size), 0
        if op == READ_FILE:
            s = self._session(req.session, sender)
            if s.read is None:
                raise FtpError(FAIL_ERRNO, errno.EBADF)
            data = self._read(s, req.offset, min(req.size or DATA_LEN, DATA_LEN))
            if not data:
                raise FtpError(EOF)
            return s.id, data, req.offset
        if op == BURST_READ_FILE:
            s = self._session(req.session, sender)
            if s.read is None:
                raise FtpError(FAIL_ERRNO, errno.EBADF)
            s.burst_offset, s.burst_seq, s.burst_sent, s.burst_to = req.offset, (req.seq + 1) & 0xFFFF, 0, sender
            s.burst_size = min(req.size, DATA_LEN) or DATA_LEN  # pymavlink asks for 80-byte packets, MAVSDK 239
            return None, b"", 0
        if op == WRITE_FILE:
            s = self._session(req.session, sender)
            return s.id, struct.pack("<I", self._write(s, req.offset, req.data)), req.offset
        if op == TERMINATE_SESSION:
            self._terminate(self._session(req.session, sender))
            return req.session, b"", 0
        if op == RESET_SESSIONS:
            for s in list(self._sessions.values()):
                self._close(s)
            return req.session, b"", 0
        if op == CALC_FILE_CRC32:
            return req.session, struct.pack("<I", self._crc(_path(req.data))), 0
        if op in (REMOVE_FILE, REMOVE_DIRECTORY, CREATE_DIRECTORY, TRUNCATE_FILE):
            self._modify(op, _path(req.data), req.offset)
            return req.session, b"", 0
        if op == RENAME:
            parts = req.data.split(b"\0")
            if len(parts) < 2 or not parts[0] or not parts[1]:
                raise FtpError(FAIL_ERRNO, errno.EINVAL)
            self._rename(parts[0].decode("ascii", "replace"), parts[1].decode("ascii", "replace"))
            return req.session, b"", 0
        raise FtpError(UNKNOWN_COMMAND)

    # --- the tree ---
    def _resolve(self, path: str) -> tuple[Any, ...]:  # (kind, *what): as the docstring says
        """("param", query) | ("file", bytes) | ("dir", child names) | ("real", Path, mount) ; FtpError."""
        if param_pack.is_pack_path(path):
            return ("param", path.lstrip("/"))
        names = _names(path.split("?", 1)[0])
        key = tuple(names)
        if key in self._files:
            return ("file", self._files[key])
        for mount_names, mount in sorted(self._mounts.items(), key=lambda kv: -len(kv[0])):
            if key[:len(mount_names)] == mount_names:
                real = mount.root.joinpath(*key[len(mount_names):])
                try:
                    inside = real.resolve().is_relative_to(mount.root.resolve())
                except OSError:
                    inside = False
                if not inside:
                    raise FtpError(FILE_PROTECTED)  # a symlink out of the mount
                return ("real", real, mount)
        children = sorted({k[len(key)] for k in (*self._files, *self._mounts) if len(k) > len(key)
                           and k[:len(key)] == key})
        if children:
            return ("dir", children)
        raise FtpError(FILE_NOT_FOUND)

    def _list(self, path: str, offset: int, with_time: bool = False) -> bytes:
        """ListDirectory: "F<name> TAB <size>" and "D<name>"; ListDirectoryWithTime (PX4's opcode 16, which MAVProxy
        tries first): "<name> TAB <size> TAB <mtime>" for both, directories with size 0, mtime 0 when unknown."""
        kind, *rest = self._resolve(path)
        entries: list[bytes] = []

        def entry(is_dir: bool, name: str, size: int = 0, mtime: float = 0) -> bytes:
            if with_time:
                return (b"D" if is_dir else b"F") + f"{name}\t{size}\t{int(mtime)}".encode()
            return b"D" + name.encode() if is_dir else b"F" + f"{name}\t{size}".encode()

        if kind == "dir":
            for name in rest[0]:
                full = f"{path.rstrip('/')}/{name}"
                sub = self._resolve(full)
                if sub[0] == "file":
                    entries.append(entry(False, name, len(sub[1])))
                elif sub[0] == "param":
                    entries.append(entry(False, name, len(param_pack.encode(self.params))))
                else:
                    entries.append(entry(True, name))
        elif kind == "real":
            real, mount = rest
            if real == mount.root and not real.exists():
                raise FtpError(EOF)  # no log yet: an empty directory
            if not real.is_dir():
                raise FtpError(FILE_NOT_FOUND)
            try:
                items = sorted(real.iterdir())
            except OSError as e:
                raise _oserror(e) from None
            for item in items:
                try:
                    st = item.stat()
                    if item.is_dir():
                        entries.append(entry(True, item.name, 0, st.st_mtime))
                    elif item.is_file():
                        entries.append(entry(False, item.name, st.st_size, st.st_mtime))
                except OSError:
                    continue  # deleted meanwhile
        else:
            raise FtpError(FILE_NOT_FOUND)
        out = bytearray()
        for line in entries[offset:]:
            if len(out) + len(line) + 1 > DATA_LEN:
                break
            out += line + b"\0"
        if not out:
            raise FtpError(EOF)  # past the last entry (or an empty directory), as PX4
        return bytes(out)

    # --- sessions ---
    def _session(self, session_id: int, sender: tuple[int, int]) -> Session:
        s = self._sessions.get(session_id)
        if s is None or s.owner != sender:
            raise FtpError(INVALID_SESSION)
        s.last_s = self.now_s
        return s

    def _open(self, path: str, op: int, sender: tuple[int, int], requested: int = 0) -> Session:
        if len(self._sessions) >= MAX_SESSIONS:
            raise FtpError(NO_SESSIONS_AVAILABLE)
        for_write = op != OPEN_FILE_RO
        kind, *rest = self._resolve_for_write(path) if for_write else self._resolve(path)
        # The id the request names when it is free: ArduPilot lets the client choose, and MAVProxy routes replies
        # to its transfers by it; else the lowest free id. A client that always asks for 0 (MAVSDK 4.1 sends 0
        # whatever the Open's ACK said, as PX4 answered before it had several sessions) gets 0.
        sid = requested if requested not in self._sessions else min(set(range(256)) - set(self._sessions))
        s = Session(sid, sender, last_s=self.now_s)
        if kind == "param":
            if for_write:
                s.pack = bytearray()
            else:
                try:
                    data = param_pack.encode(self.params, rest[0])
                except param_pack.PackError:
                    raise FtpError(FAIL_ERRNO, errno.EINVAL) from None
                s.read, s.size = _bytes_reader(data), len(data)
        elif kind == "file":
            if for_write:
                raise FtpError(FILE_PROTECTED)
            s.read, s.size = _bytes_reader(rest[0]), len(rest[0])
        elif kind == "dir":
            raise FtpError(FILE_PROTECTED) if for_write else FtpError(FAIL_ERRNO, errno.EISDIR)
        else:
            real, mount = rest
            if for_write and not mount.writable:
                raise FtpError(FILE_PROTECTED)
            try:
                if real.is_dir():
                    raise FtpError(FAIL_ERRNO, errno.EISDIR)
                if for_write:
                    mode = "wb" if op == CREATE_FILE else ("r+b" if real.exists() else "wb")
                    s.file = open(real, mode)  # noqa: SIM115 (held for the session)
                else:
                    f = s.file = open(real, "rb")  # noqa: SIM115
                    s.size = os.fstat(f.fileno()).st_size

                    def read(offset: int, n: int, f: IO[bytes] = f) -> bytes:
                        f.seek(offset)
                        return f.read(n)

                    s.read = read
                    return self._opened(s)
                s.size = os.fstat(s.file.fileno()).st_size
            except OSError as e:
                raise _oserror(e) from None
        return self._opened(s)

    def _opened(self, s: Session) -> Session:
        self._sessions[s.id] = s
        return s

    def _read(self, s: Session, offset: int, n: int) -> bytes:
        if offset >= s.size:
            return b""
        assert s.read is not None  # a read session: READ_FILE and BURST_READ_FILE check it
        try:
            return s.read(offset, n)
        except (OSError, ValueError) as e:
            raise FtpError(FAIL_ERRNO, getattr(e, "errno", None) or errno.EIO) from None

    def _write(self, s: Session, offset: int, data: bytes) -> int:
        if s.pack is not None:
            if offset > len(s.pack) or offset + len(data) > 0xFFFF:  # a pack has no holes, and is small
                raise FtpError(FAIL_ERRNO, errno.EINVAL)
            s.pack[offset:offset + len(data)] = data
            return len(data)
        if s.file is None or s.read is not None:
            raise FtpError(FAIL_ERRNO, errno.EBADF)  # a read-only session
        try:
            s.file.seek(offset)
            return s.file.write(data)
        except OSError as e:
            raise _oserror(e) from None

    def _terminate(self, s: Session) -> None:
        pack = s.pack
        self._close(s)
        if pack is None:
            return
        try:
            values = param_pack.values_to_set(self.params, param_pack.decode(bytes(pack)))
            self.params.set_many(values)
        except (param_pack.PackError, ParamError) as e:
            self._say(f"param.pck refused, nothing set: {e}", WARNING)
            raise FtpError(FAIL_ERRNO, errno.EINVAL) from None
        self._say(f"param.pck: {len(values)} parameters set", INFO)

    def _close(self, s: Session) -> None:
        if s.file is not None:
            with contextlib.suppress(OSError):
                s.file.close()
        self._sessions.pop(s.id, None)

    # --- the other operations ---
    def _crc(self, path: str) -> int:
        kind, *rest = self._resolve(path)
        if kind == "file":
            return px4_crc32(rest[0])
        if kind == "param":
            try:
                return px4_crc32(param_pack.encode(self.params, rest[0]))
            except param_pack.PackError:
                raise FtpError(FAIL_ERRNO, errno.EINVAL) from None
        if kind == "dir":
            raise FtpError(FAIL_ERRNO, errno.EISDIR)
        crc = 0
        try:
            with open(rest[0], "rb") as f:
                while chunk := f.read(65536):
                    crc = px4_crc32(chunk, crc)
        except IsADirectoryError:
            raise FtpError(FAIL_ERRNO, errno.EISDIR) from None
        except OSError as e:
            raise _oserror(e) from None
        return crc

    def _resolve_for_write(self, path: str) -> tuple[Any, ...]:
        """As ``_resolve``; a path outside every mount is FileProtected (nothing may be created there)."""
        try:
            return self._resolve(path)
        except FtpError as e:
            if e.code == FILE_NOT_FOUND:
                raise FtpError(FILE_PROTECTED) from None
            raise

    def _writable(self, path: str) -> Path:
        kind, *rest = self._resolve_for_write(path)
        if kind != "real" or not rest[1].writable:
            raise FtpError(FILE_PROTECTED)
        if rest[0] == rest[1].root:
            raise FtpError(FILE_PROTECTED)  # the mount itself stays
        return rest[0]

    def _modify(self, op: int, path: str, offset: int) -> None:
        real = self._writable(path)
        try:
            if op == REMOVE_FILE:
                if real.is_dir():
                    raise FtpError(FAIL_ERRNO, errno.EISDIR)
                real.unlink()
            elif op == REMOVE_DIRECTORY:
                real.rmdir()
            elif op == CREATE_DIRECTORY:
                real.mkdir()
            else:
                if not real.is_file():
                    raise FtpError(FILE_NOT_FOUND) if not real.exists() else FtpError(FAIL_ERRNO, errno.EISDIR)
                os.truncate(real, offset)
        except OSError as e:
            raise _oserror(e) from None

    def _rename(self, old: str, new: str) -> None:
        src, dst = self._writable(old), self._writable(new)
        if not src.exists():
            raise FtpError(FILE_NOT_FOUND)
        try:
            os.replace(src, dst)  # both inside the scratch directory: one file system
        except OSError as e:
            raise _oserror(e) from None

    # --- the tick: bursts, idle sessions ---
    def tick(self, now_s: float) -> None:
        self.now_s = now_s
        if not self._sessions:
            return  # the usual tick: nothing open, nothing to do
        for s in [s for s in self._sessions.values() if now_s - s.last_s > IDLE_CLOSE_S]:
            self._close(s)
            self._say(f"FTP: session {s.id} closed after {IDLE_CLOSE_S:g} s without a request", WARNING)
        budget = self.burst_per_tick
        while budget:
            bursting = sorted(s.id for s in self._sessions.values() if s.burst_offset >= 0)
            if not bursting:
                return
            # Round robin, one packet each: two downloads share the budget.
            sid = next((i for i in bursting if i >= self._burst_cursor), bursting[0])
            self._burst_cursor = sid + 1
            self._burst_one(self._sessions[sid])
            budget -= 1

    def _burst_one(self, s: Session) -> None:
        s.last_s = self.now_s
        seq, s.burst_seq = s.burst_seq, (s.burst_seq + 1) & 0xFFFF
        offset = s.burst_offset
        try:
            data = self._read(s, offset, s.burst_size)
        except FtpError as e:
            s.burst_offset = -1
            self._reply(s.burst_to, 0, s.id, NAK, BURST_READ_FILE, _nak_data(e), offset, seq=seq)
            return
        if not data:
            s.burst_offset = -1
            self._reply(s.burst_to, 0, s.id, NAK, BURST_READ_FILE, bytes([EOF]), offset, seq=seq)
            return
        s.burst_offset += len(data)
        s.burst_sent += len(data)
        complete = s.burst_sent >= BURST_CHUNK
        if complete:
            s.burst_offset = -1
        self._reply(s.burst_to, 0, s.id, ACK, BURST_READ_FILE, data, offset, burst_complete=int(complete), seq=seq)


def _nak_data(e: FtpError) -> bytes:
    return bytes([e.code, e.err]) if e.code == FAIL_ERRNO else bytes([e.code])


def _bytes_reader(data: bytes) -> Callable[[int, int], bytes]:
    return lambda offset, n: data[offset:offset + n]


def _path(data: bytes) -> str:
    return data.split(b"\0", 1)[0].decode("ascii", errors="replace")


def _names(path: str) -> list[str]:
    names = [n for n in path.split("/") if n not in ("", ".")]
    if ".." in names:
        raise FtpError(FILE_PROTECTED)
    return names
