"""What MAVLink FTP costs the loop: ``python -m tools.bench.bench_ftp``.

The FTP service behind a real endpoint, a 2 MB file burst-read without pause (a new burst as soon as one ends):
the time of one server tick while bursting (``BURST_PER_TICK`` packets read, built and encoded), per packet,
and of an idle tick (no session open). Nothing asserts a speed.
"""

from __future__ import annotations

import os
import struct
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.params import Params
from autopilot.mavlink.endpoint import Endpoint
from autopilot.mavlink.services import ftp as F


class _Sink:
    def __init__(self) -> None:
        self.data = b""

    def write(self, data) -> None:
        self.data = bytes(data)


def _request(encoder, sink, opcode: int, session: int = 0, data: bytes = b"", offset: int = 0, size: int = 0):
    payload = F.HEADER.pack(0, session, opcode, size or len(data), 0, 0, 0, offset) + data
    encoder.send(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload.ljust(251, b"\0"))))
    return sink.data


def main(ticks: int = 2000) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        size = 2_000_000
        (scratch / "big.bin").write_bytes(os.urandom(size))
        ep = Endpoint()
        service = ep.add(F.FtpService(Params(), ep.send, lambda text, severity: None, scratch=scratch))
        sink = _Sink()
        gcs = mavlink.MAVLink(sink, srcSystem=255, srcComponent=190)
        ep.receive(_request(gcs, sink, F.OPEN_FILE_RO, data=b"/fs/microsd/ftp/big.bin"), 0.0)
        ep.tick(0.0)
        reply = mavlink.MAVLink(None).parse_buffer(ep.drain()[0])[0]
        session = struct.unpack_from("<HB", bytes(reply.payload))[1]
        packets = 0
        start = time.perf_counter()
        for i in range(ticks):
            if service._sessions[session].burst_offset < 0:
                ep.receive(_request(gcs, sink, F.BURST_READ_FILE, session, offset=(i * 956) % (size - 40_000),
                                    size=239), 0.0)
            ep.tick(i * 0.004)
            packets += len(ep.drain())
        busy = time.perf_counter() - start
        idle_ep = Endpoint()
        idle_ep.add(F.FtpService(Params(), idle_ep.send, lambda text, severity: None))
        start = time.perf_counter()
        for _ in range(20_000):
            idle_ep.tick(0.0)
        idle = (time.perf_counter() - start) / 20_000
    print(f"burst: {busy / ticks * 1e6:.0f} us a tick ({packets / ticks:.1f} packets a tick, "
          f"{busy / packets * 1e6:.0f} us a packet, {packets * 239 / busy / 1e6:.1f} MB/s of CPU); "
          f"idle: {idle * 1e6:.2f} us a tick")


if __name__ == "__main__":
    main()
