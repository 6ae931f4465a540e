"""The log protocol's re-requests and pacing, from a pymavlink ground station over UDP on 127.0.0.1.

MAVProxy's ``log download`` asks for the whole log, then, after 0.7 s without LOG_DATA, for up to 20 gaps at once
(``mavproxy_log.handle_log_data_missing``). Keeping only the latest request (as before, and as PX4) served one gap
per 0.7 s: a 1 MB download took 857 re-requests and 45 s. Here every gap asked for is sent, once, in ascending
order; and LOG_DATA leaves at most ``per_tick`` per tick of loop time, none from the polls between ticks."""

from __future__ import annotations

import os
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink

from autopilot.mavlink.server import MavlinkServer
from autopilot.mavlink.services.logs import DATA_LEN, PER_TICK, TO_END
from autopilot.runtime.assemble import flight_logger
from autopilot.runtime.sil import Sil

M = mavlink
SIZE = 90 * 2000 + 37  # 2001 LOG_DATA, the last one short
WALL_TIMEOUT_S = 20.0


@pytest.fixture
def link(tmp_path):
    data = os.urandom(SIZE)
    folder = tmp_path / "log" / "sess001"
    folder.mkdir(parents=True)
    (folder / "log001.ulg").write_bytes(data)
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    sil = Sil(seed=0)
    server = MavlinkServer(sil.bus, sil.commands, sil.params, sil.origin,
                           urls=[f"udpout:127.0.0.1:{gcs.port.getsockname()[1]}"], raise_errors=True,
                           flight_log=flight_logger(sil, tmp_path / "log", lambda: 1_700_000_000.0))
    sil.services.append(server.poll)
    yield sil, server, gcs, data
    server.close()
    gcs.close()


def _pump(sil, gcs, ticks: int) -> list:
    """Step ``ticks`` ticks, reading the ground station's socket each tick; the LOG_DATA it got."""
    got = []
    deadline = time.monotonic() + WALL_TIMEOUT_S
    for _ in range(ticks):
        sil.step()
        while (m := gcs.recv_match(blocking=False)) is not None:
            if m.get_type() == "LOG_DATA":
                got.append(m)
        assert time.monotonic() < deadline, "wall-clock timeout"
    return got


def test_twenty_gaps_asked_at_once_are_all_sent_once_each(link):
    sil, server, gcs, data = link
    _pump(sil, gcs, 50)  # heard: udpin knows where to answer
    gcs.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    gcs.mav.log_request_data_send(1, 1, 0, 0, TO_END)
    first = _pump(sil, gcs, 200)
    assert len(first) == 2001 and first[-1].count == 37
    # Lost on the way: every 50th block (40 gaps), and a run of 5 at block 1000.
    lost = {b for b in range(0, 2001, 50)} | set(range(1000, 1005))
    received = {m.ofs // DATA_LEN: bytes(m.data[:m.count]) for m in first if m.ofs // DATA_LEN not in lost}
    gaps = []  # MAVProxy's way: runs of missing blocks, at most 20 requests at once
    missing = sorted(lost)
    while missing and len(gaps) < 20:
        start = end = missing.pop(0)
        while missing and missing[0] == end + 1:
            end = missing.pop(0)
        gaps.append((start, end))
    for start, end in gaps:
        gcs.mav.log_request_data_send(1, 1, 0, start * DATA_LEN, (end + 1 - start) * DATA_LEN)
    again = _pump(sil, gcs, 20)
    asked = {b for start, end in gaps for b in range(start, end + 1)}
    assert sorted(m.ofs // DATA_LEN for m in again) == sorted(asked)  # every one, once, ascending
    assert [m.ofs for m in again] == sorted(m.ofs for m in again)
    for m in again:
        received[m.ofs // DATA_LEN] = bytes(m.data[:m.count])
    # The rest as the next round would ask: then the file is whole.
    rest = sorted(lost - asked)
    for b in rest:
        gcs.mav.log_request_data_send(1, 1, 0, b * DATA_LEN, DATA_LEN)
    last = _pump(sil, gcs, 20)
    assert sorted(m.ofs // DATA_LEN for m in last) == rest, (len(rest), [m.ofs // DATA_LEN for m in last])
    for m in last:
        received[m.ofs // DATA_LEN] = bytes(m.data[:m.count])
    assert b"".join(received[b] for b in range(2001)) == data


def test_a_range_asked_twice_is_sent_once_and_another_log_request_replaces_them(link):
    sil, server, gcs, data = link
    _pump(sil, gcs, 50)
    gcs.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    gcs.mav.log_request_data_send(1, 1, 0, 0, 90 * 100)
    gcs.mav.log_request_data_send(1, 1, 0, 90 * 50, 90 * 100)  # overlaps: blocks 50..149
    got = _pump(sil, gcs, 30)
    assert [m.ofs // DATA_LEN for m in got] == list(range(150))
    gcs.mav.log_request_data_send(1, 1, 0, 0, TO_END)
    gcs.mav.log_request_end_send(1, 1)  # stops it all
    assert _pump(sil, gcs, 20) == []


def test_log_data_leaves_per_tick_and_not_from_the_polls_between_ticks(link):
    sil, server, gcs, data = link
    _pump(sil, gcs, 50)
    gcs.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    gcs.mav.log_request_data_send(1, 1, 0, 0, TO_END)
    _pump(sil, gcs, 2)  # the request is read and the first tick's data sent
    per_tick = []
    for _ in range(10):
        sil.step()
        for _ in range(5):  # a paced loop's idle polls, woken by packets, at the same loop time
            server.poll(sil.now_s)  # as Sil.run_paced calls them: the next tick's time
        time.sleep(0.002)
        n = 0
        while (m := gcs.recv_match(blocking=False)) is not None:
            n += m.get_type() == "LOG_DATA"
        per_tick.append(n)
    # The first interval also has the tick read before the loop; then one budget per interval, however many
    # polls (five idle polls each sending a budget would make it 6 x PER_TICK).
    assert per_tick[0] == 2 * PER_TICK and per_tick[1:] == [PER_TICK] * 9
