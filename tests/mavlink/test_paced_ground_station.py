"""``autopilot sil`` at real time, as a ground station sees it, while the paced loop runs its due ticks in batches
(``Sil.PACE_BATCH_S``): requests are still answered within about a millisecond, the telemetry keeps its rates and
the vehicle's clock keeps to the wall clock. The vehicle runs in a process of its own (a thread would share the GIL
with the ground station and time the test, not the vehicle); pymavlink is the ground station, over 127.0.0.1.

On a shared machine any process answers late when the scheduler is busy, so each round trip is timed beside one to
a process that does nothing but echo datagrams (the machine's own wake-up latency, measured at the same moments),
and the vehicle is held to that plus a millisecond or two: held to its batch, it would answer ~8 ms later. A vehicle
that the machine kept waiting for a CPU for more than a tenth of a measurement (``/proc/PID/schedstat``: a dozen
busy processes on two cores) cannot keep real time whatever its loop does: that measurement is skipped, saying so."""

from __future__ import annotations

import random
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as M

from autopilot.runtime.sil import Sil
from tests.processes import SkipIfStarved, free_udp_port, stop

REPO = Path(__file__).resolve().parents[2]
REQUESTS = 30
ECHO = ("import socket, sys\n"
        "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
        "s.bind(('127.0.0.1', int(sys.argv[1])))\n"
        "while True:\n"
        "    data, peer = s.recvfrom(2048)\n"
        "    s.sendto(data, peer)\n")


def _p95(values: list[float]) -> float:
    s = sorted(values)
    return s[round(0.95 * (len(s) - 1))]


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    """A vehicle at 1x on its own UDP port, and a pymavlink ground station that has heard it."""
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    proc = subprocess.Popen([sys.executable, "-m", "autopilot", "sil", "--speed", "1", "--quiet", "--state-dir",
                             str(tmp_path_factory.mktemp("state")), "--mavlink", f"udpout:127.0.0.1:{port}"],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        assert gcs.wait_heartbeat(timeout=30.0) is not None, "the vehicle never sent a HEARTBEAT"
        yield gcs, proc.pid
    finally:
        gcs.close()
        stop(proc)


@pytest.fixture(scope="module")
def echo():
    """A socket connected to a process that sends every datagram straight back."""
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-c", ECHO, str(port)], stdout=subprocess.DEVNULL)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    sock.settimeout(0.2)
    try:
        deadline = time.monotonic() + 20.0
        while True:  # until it is up (before it binds, the datagram is refused)
            assert time.monotonic() < deadline, "the echo process never answered"
            try:
                sock.send(b"up?")
                sock.recv(16)
                break
            except TimeoutError:
                continue
            except ConnectionRefusedError:
                time.sleep(0.05)
        sock.settimeout(1.0)
        yield sock
    finally:
        sock.close()
        stop(proc)


def _echo_s(sock) -> float:
    start = time.perf_counter()
    sock.send(b"ping")
    assert sock.recv(16) == b"ping"
    return time.perf_counter() - start


def _round_trips(gcs, echo, send, answers, rng: random.Random) -> tuple[list[float], list[float]]:
    """Wall seconds from each request to its answer, the requests sent at random phases of the batches; and the
    echo's round trip just before each."""
    times, echoes = [], []
    for _ in range(REQUESTS):
        time.sleep(rng.uniform(0.002, 0.03))
        while gcs.recv_match(blocking=False) is not None:  # what was queued before the request
            pass
        echoes.append(_echo_s(echo))
        start = time.perf_counter()
        send()
        end = start + 1.0
        while (left := end - time.perf_counter()) > 0:
            m = gcs.recv_match(blocking=True, timeout=left)
            if m is not None and answers(m):
                times.append(time.perf_counter() - start)
                break
    return times, echoes


def _judge(what: str, times: list[float], echoes: list[float]) -> None:
    assert len(times) == REQUESTS
    median_ms, p95_ms = statistics.median(times) * 1e3, _p95(times) * 1e3
    echo_median_ms, echo_p95_ms = statistics.median(echoes) * 1e3, _p95(echoes) * 1e3
    print(f"\n  {what}, paced 1x: median {median_ms:.2f} ms, p95 {p95_ms:.2f} ms "
          f"(a bare echo process: median {echo_median_ms:.2f} ms, p95 {echo_p95_ms:.2f} ms)")
    # Held to the batch, the answers would wait up to 32 ms more (16 ms median).
    assert median_ms < echo_median_ms + 2.5
    assert p95_ms < echo_p95_ms + 10.0


def test_param_request_read_is_answered_within_a_millisecond_or_so(vehicle, echo):
    gcs, pid = vehicle
    with SkipIfStarved(pid):
        times, echoes = _round_trips(gcs, echo, lambda: gcs.mav.param_request_read_send(1, 1, b"MPC_XY_CRUISE", -1),
                                     lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_XY_CRUISE",
                                     random.Random(1))
    _judge("PARAM_REQUEST_READ -> PARAM_VALUE", times, echoes)


def test_command_long_is_acknowledged_within_a_millisecond_or_so(vehicle, echo):
    gcs, pid = vehicle
    command = M.MAV_CMD_REQUEST_MESSAGE

    def send() -> None:
        gcs.mav.command_long_send(1, 1, command, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)

    with SkipIfStarved(pid):
        times, echoes = _round_trips(gcs, echo, send,
                                     lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                                     random.Random(2))
    _judge("COMMAND_LONG -> COMMAND_ACK", times, echoes)


def test_telemetry_keeps_its_rates_and_the_vehicle_clock_keeps_to_the_wall(vehicle):
    gcs, pid = vehicle
    window_s = 5.0
    while gcs.recv_match(blocking=False) is not None:
        pass
    counts = {"HEARTBEAT": 0, "ATTITUDE": 0}
    first = last = None  # (wall s, ATTITUDE time_boot_ms)
    with SkipIfStarved(pid):
        start = time.monotonic()
        next_beat = start
        while (now := time.monotonic()) - start < window_s:
            if now >= next_beat:  # as a ground station does, so the vehicle keeps its link
                gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_beat += 1.0
            m = gcs.recv_match(type=["HEARTBEAT", "ATTITUDE"], blocking=True, timeout=0.1)
            if m is None or m.get_srcSystem() != 1:
                continue
            counts[m.get_type()] += 1
            if m.get_type() == "ATTITUDE":
                last = (time.monotonic(), m.time_boot_ms)
                first = first or last
    print(f"\n  paced 1x over {window_s:.0f} s: {counts}, batch {Sil.PACE_BATCH_S * 1e3:.0f} ms")
    assert 4 <= counts["HEARTBEAT"] <= 6  # 1 Hz
    assert 15.0 * window_s * 0.9 <= counts["ATTITUDE"] <= 15.0 * window_s * 1.1  # PX4's 15 Hz
    # The vehicle's clock ran as fast as the wall's over the window, to within a batch and the scheduling noise.
    wall_s, boot_s = last[0] - first[0], (last[1] - first[1]) / 1e3
    assert abs(boot_s - wall_s) < Sil.PACE_BATCH_S + 0.03


def _attitude_arrivals(gcs, window_s: float) -> list[float]:
    """Wall times (perf_counter) at which ATTITUDE datagrams arrived over ``window_s``, read straight off the
    station's socket as they come (one packet a datagram, as the vehicle sends them), HEARTBEATs sent meanwhile."""
    parser = M.MAVLink(None)
    sock = gcs.port
    sock.settimeout(0.05)
    arrivals: list[float] = []
    try:
        start = time.perf_counter()
        next_beat = start
        while (now := time.perf_counter()) - start < window_s:
            if now >= next_beat:
                gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_beat += 1.0
            try:
                data = sock.recv(2048)
            except TimeoutError:
                continue
            at = time.perf_counter()
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1:
                    arrivals.append(at)
    finally:
        sock.setblocking(False)  # as pymavlink keeps it
    return arrivals


def test_a_fast_stream_keeps_its_rate_and_never_bunches_into_a_batch(vehicle):
    """ATTITUDE asked at 50 Hz: the paced loop's batches shrink to half its period (10 ms), so the messages arrive one
    at a time, 20 ms apart on average, where the default 32 ms batch would send them in pairs (gaps of ~0 ms)."""
    gcs, pid = vehicle
    command = M.MAV_CMD_SET_MESSAGE_INTERVAL

    def set_interval(interval_us: float) -> None:
        gcs.mav.command_long_send(1, 1, command, 0, M.MAVLINK_MSG_ID_ATTITUDE, interval_us, 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5.0,
                             condition=f"COMMAND_ACK.command == {command}")
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED

    set_interval(20_000)
    try:
        with SkipIfStarved(pid):
            arrivals = _attitude_arrivals(gcs, 0.5)  # the new rate settles
            arrivals = _attitude_arrivals(gcs, 4.0)
    finally:
        set_interval(0)  # PX4's 15 Hz again, for the other tests of this vehicle
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:], strict=False)]
    bunched = sum(g < 0.003 for g in gaps)
    print(f"\n  ATTITUDE at 50 Hz, paced 1x: {len(arrivals)} in 4 s, median gap "
          f"{statistics.median(gaps) * 1e3:.1f} ms, {bunched} of {len(gaps)} gaps under 3 ms")
    assert 0.9 * 200 <= len(arrivals) <= 1.1 * 200
    assert 0.015 < statistics.median(gaps) < 0.025
    assert bunched <= 0.1 * len(gaps)  # a busy machine can make the station read two at once now and then
