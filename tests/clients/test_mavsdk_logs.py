"""MAVSDK (v4, the native binding) downloads the flight log that is still being written, as MAVSDK-Python's
``logfile_download.py`` does against a vehicle that logs from boot (``SDLOG_MODE`` 2): LOG_ENTRY announces the size
at the listing, MAVSDK asks for that many bytes in chunks of 512 x 90 (the last one short) and completes when it
has them all; the vehicle keeps writing meanwhile. PX4 serves the size it announced; so do we, and the file MAVSDK
writes is the first ``size_bytes`` of the log on disk, byte for byte; also through a relay that loses LOG_DATA (every
ninth, and the last), which MAVSDK asks for again. Every await has a wall-clock timeout."""

from __future__ import annotations

import socket
import threading
import time

import pytest
from mavsdk.asyncio.plugins.log_files import LogFilesAsync, LogFilesResult

from tests.clients.mavsdk_session import MavsdkSil
from tests.clients.test_mavsdk import Flight
from tests.processes import free_udp_port

CHUNK_BYTES = 512 * 90  # MAVSDK's chunk: 512 LOG_DATA of 90 bytes


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    state = tmp_path_factory.mktemp("mavsdk_logs")
    # QGroundControl's .params line: from boot, so a log is being written while nobody flies.
    (state / "params.params").write_text("1\t1\tSDLOG_MODE\t2\t6\n")
    f = Flight(state)
    yield f
    f.close()


def test_the_log_being_written_downloads_to_100_percent_byte_identical(flight, tmp_path):
    # More than one chunk, so the download crosses a chunk boundary and ends with a short chunk.
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        on_disk = sorted((flight.state_dir / "log").rglob("*.ulg"))
        if on_disk and on_disk[0].stat().st_size > CHUNK_BYTES + 1000:
            break
        time.sleep(0.5)
    assert len(on_disk) == 1, on_disk
    entries = flight.run(flight.log_files.get_entries(), 20.0)
    assert len(entries) == 1
    size = entries[0].size_bytes
    assert size > CHUNK_BYTES and size % CHUNK_BYTES != 0
    target = tmp_path / "live.ulg"

    async def download():
        seen = []
        async for result, progress in flight.log_files.download_log_file(entries[0], str(target)):
            seen.append((result, progress.progress))
        return seen

    seen = flight.run(download(), 60.0)
    assert seen[-1] == (LogFilesResult.SUCCESS, pytest.approx(1.0))
    assert [p for _, p in seen] == sorted(p for _, p in seen)
    deadline = time.monotonic() + 10.0
    while on_disk[0].stat().st_size <= size and time.monotonic() < deadline:
        time.sleep(0.2)
    written = on_disk[0].read_bytes()
    assert len(written) > size  # the log listed was still being written: it grew past what was announced
    assert target.read_bytes() == written[:size]


class LossyRelay:
    """A UDP relay between the vehicle and MAVSDK that loses LOG_DATA, as a loaded machine's socket buffers do: every
    ``every``-th one, and the file's last one (at ``last_ofs``) the first time it passes, so the download ends on a
    re-request. Everything else passes both ways."""

    LOG_DATA = 120

    def __init__(self, client_port: int, every: int = 9) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.client = ("127.0.0.1", client_port)
        self.every, self.last_ofs = every, -1
        self.vehicle = None
        self.passed = self.dropped = self.last_dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _lose(self, data: bytes) -> bool:
        # MAVLink 2: 0xFD, len, flags x2, seq, sys, comp, msgid (3 bytes LE), then LOG_DATA's ofs (uint32) first.
        if len(data) < 14 or data[0] != 0xFD or int.from_bytes(data[7:10], "little") != self.LOG_DATA:
            return False
        ofs = int.from_bytes(data[10:14], "little")
        if ofs == self.last_ofs and not self.last_dropped:
            self.last_dropped = 1
            return True
        self.passed += 1
        return self.passed % self.every == 0

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            if addr == self.client:
                if self.vehicle is not None:
                    self.sock.sendto(data, self.vehicle)
                continue
            self.vehicle = addr
            if self._lose(data):
                self.dropped += 1
            else:
                self.sock.sendto(data, self.client)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()


def test_a_lossy_link_still_downloads_to_100_percent_byte_identical(tmp_path):
    """Every ninth LOG_DATA lost, and the last one: MAVSDK re-requests the gaps (the first one after the chunk's
    last bin, or on its timeout), the vehicle serves them, and the download still completes byte for byte."""
    (tmp_path / "params.params").write_text("1\t1\tSDLOG_MODE\t2\t6\n")
    client_port = free_udp_port()
    relay = LossyRelay(client_port)
    try:
        session = MavsdkSil(tmp_path, ["--speed", "2", "--profile", "gps", "--duration", "300"],
                            listen_port=client_port, send_port=relay.port)
    except BaseException:
        relay.close()
        raise
    run, system = session.run, session.system
    try:
        log_files = LogFilesAsync(system)
        deadline = time.monotonic() + 30.0
        on_disk: list = []
        while time.monotonic() < deadline:
            on_disk = sorted((tmp_path / "log").rglob("*.ulg"))
            if on_disk and on_disk[0].stat().st_size > 2 * CHUNK_BYTES:
                break
            time.sleep(0.5)
        entries = run(log_files.get_entries(), 20.0)
        size = entries[0].size_bytes
        relay.last_ofs = (size - 1) // 90 * 90
        target = tmp_path / "lossy.ulg"

        async def download():
            return [(r, p.progress) async for r, p in log_files.download_log_file(entries[0], str(target))]

        seen = run(download(), 120.0)
        assert seen[-1] == (LogFilesResult.SUCCESS, pytest.approx(1.0))
        assert relay.dropped >= size // 90 // 10 and relay.last_dropped  # the loss happened, the last one too
        # Not longer either: the lost last bin, asked for again as 90 bytes, is served to the size announced.
        assert target.read_bytes() == on_disk[0].read_bytes()[:size]
    finally:
        session.close()
        relay.close()
