"""A byte-level MAVLink FTP client for the tests: requests encoded by pymavlink, through the real endpoint and the
FTP service, replies decoded from the bytes the endpoint sent. Also an independent CRC-32 (PX4's, table-driven as
NuttX writes it) and a param.pck encoder written from the format's description, not from ours."""

from __future__ import annotations

import struct
from types import SimpleNamespace

from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink.endpoint import Endpoint
from autopilot.mavlink.services.ftp import FtpService
from tests.mavlink.helpers import BytesGcs

HEADER = struct.Struct("<HBBBBBBI")


def _table() -> list[int]:
    out = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        out.append(c)
    return out


_CRC_TABLE = _table()


def nuttx_crc32(data: bytes) -> int:
    crc = 0
    for b in data:
        crc = _CRC_TABLE[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc


def pack_file(entries, magic: int = 0x671B, count: int | None = None) -> bytes:
    """A param.pck with no shared prefixes: [(name, 'f' or 'i', value)]."""
    body = b""
    for name, kind, value in entries:
        body += bytes([4 if kind == "f" else 3, (len(name) - 1) << 4]) + name.encode()
        body += struct.pack("<f" if kind == "f" else "<i", value)
    n = len(entries) if count is None else count
    return struct.pack("<HHH", magic, n, n) + body


def reply_of(msg) -> SimpleNamespace:
    raw = bytes(msg.payload)
    seq, session, opcode, size, req_opcode, burst_complete, _, offset = HEADER.unpack_from(raw, 0)
    return SimpleNamespace(seq=seq, session=session, opcode=opcode, size=size, req_opcode=req_opcode,
                           burst_complete=burst_complete, offset=offset, data=raw[12:12 + size],
                           src=(msg.get_srcSystem(), msg.get_srcComponent()),
                           to=(msg.target_system, msg.target_component))


class FtpClient:
    """Drives an FtpService behind a real Endpoint. ``request`` returns the replies of that one round (handle and
    tick, as one ``poll`` of the server); ``tick`` runs a round with no request."""

    def __init__(self, params, say=None, **kwargs) -> None:
        self.said: list[tuple[str, int]] = []
        self.ep = Endpoint(raise_errors=True)
        self.service = self.ep.add(FtpService(params, self.ep.send, say or (lambda t, s: self.said.append((t, s))),
                                              **kwargs))
        self.gcs = BytesGcs()
        self.other = BytesGcs(system=254, component=190)
        self.seq = 0
        self.now_s = 0.0

    def request(self, opcode: int, session: int = 0, data: bytes = b"", offset: int = 0, size: int | None = None,
                seq: int | None = None, gcs: BytesGcs | None = None, target=(1, 1)) -> list[SimpleNamespace]:
        if seq is None:
            seq = self.seq
            self.seq = (self.seq + 2) & 0xFFFF
        size = len(data) if size is None else size
        payload = HEADER.pack(seq, session, opcode, size, 0, 0, 0, offset) + data
        msg = mavlink.MAVLink_file_transfer_protocol_message(0, target[0], target[1], list(payload.ljust(251, b"\0")))
        packet = (gcs or self.gcs).encode(msg)
        self.ep.receive(packet, self.now_s)
        return self.tick()

    def tick(self, dt_s: float = 0.004) -> list[SimpleNamespace]:
        self.ep.tick(self.now_s)
        self.now_s += dt_s
        return [reply_of(m) for m in self.gcs.decode(self.ep.drain()) if m.get_type() == "FILE_TRANSFER_PROTOCOL"]

    def one(self, *args, **kwargs) -> SimpleNamespace:
        replies = self.request(*args, **kwargs)
        assert len(replies) == 1, replies
        return replies[0]


class FtpVehicle:
    """A lockstep SIL with its MAVLink server (state directory, flight log store) on UDP, sending to ``url``, stepped
    on a thread paced to ``speed`` times real time (the clients' timeouts and retries are wall-clock, the FTP
    service's idle close is simulated time). A log file of ``log_size`` random bytes is in the store."""

    def __init__(self, tmp, url: str, speed: float = 1.0, log_size: int = 20_000) -> None:
        import os
        import threading

        from autopilot.flightlog.logger import FlightLogger
        from autopilot.mavlink.server import MavlinkServer
        from autopilot.runtime.sil import Sil

        self.log_bytes = os.urandom(log_size)
        day = tmp / "log" / "2026-12-21"
        day.mkdir(parents=True)
        (day / "07_00_00.ulg").write_bytes(self.log_bytes)
        self.sil = Sil(seed=0)
        from autopilot.core.topics import T_ANNOUNCEMENT

        self.said: list[str] = []  # what the operator is told (STATUSTEXT sends each of these)
        self.sil.bus.subscribe(T_ANNOUNCEMENT, lambda a: self.said.append(a.text))
        self.flight_log = FlightLogger(self.sil.bus, self.sil.params, tmp / "log")
        self.server = MavlinkServer(self.sil.bus, self.sil.commands, self.sil.params, self.sil.origin,
                                    urls=[url], state_dir=tmp, flight_log=self.flight_log)
        self.sil.services.append(self.server.poll)
        self.scratch = tmp / "ftp"
        self.speed = speed
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import time

        start_wall, start_sim = time.monotonic(), self.sil.now_s
        try:
            while not self._stop.is_set():
                self.sil.step()
                ahead = (self.sil.now_s - start_sim) / self.speed - (time.monotonic() - start_wall)
                if ahead > 0:
                    time.sleep(ahead)
        except BaseException as e:  # seen by the test in close()
            self.error = e

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.server.close()
        self.flight_log.close()
        assert self.error is None, self.error
        assert not self.server.endpoint.errors, list(self.server.endpoint.errors)
