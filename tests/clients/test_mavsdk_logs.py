"""MAVSDK (v4, the native binding) downloads the flight log that is still being written, as MAVSDK-Python's
``logfile_download.py`` does against a vehicle that logs from boot (``SDLOG_MODE`` 2): LOG_ENTRY announces the size
at the listing, MAVSDK asks for that many bytes in chunks of 512 x 90 (the last one short) and completes when it
has them all; the vehicle keeps writing meanwhile. PX4 serves the size it announced; so do we, and the file MAVSDK
writes is the first ``size_bytes`` of the log on disk, byte for byte. Every await has a wall-clock timeout."""

from __future__ import annotations

import time

import pytest
from mavsdk.asyncio.plugins.log_files import LogFilesResult

from tests.clients.test_mavsdk import Flight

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
    written = on_disk[0].read_bytes()
    assert len(written) > size  # still being written: it grew during the download
    assert target.read_bytes() == written[:size]
