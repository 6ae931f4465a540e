"""A paced SIL sleeps on its links' sockets between ticks: it wakes for a packet, not to poll an empty link."""

from __future__ import annotations

import select
import socket
import threading
import time

from autopilot.runtime.sil import Sil
from tests.processes import SkipIfStarved


class _Link:
    """An idle callback over a real UDP socket on 127.0.0.1, counting its calls and the datagrams it takes."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.calls = 0
        self.taken: list[bytes] = []

    def poll(self, now_s: float) -> None:
        self.calls += 1
        try:
            while True:
                self.taken.append(self.sock.recv(100))
        except BlockingIOError:
            pass


def _linked(link: _Link, fds=None) -> Sil:
    sil = Sil(seed=0)
    sil.idle.append(link.poll)
    sil.wake_fds.append(fds or (lambda: [link.sock.fileno()]))
    return sil


def _paced(link: _Link, seconds: float, fds=None) -> Sil:
    sil = _linked(link, fds)
    sil.run_paced(seconds=seconds, speed=1.0)
    return sil


def test_with_nothing_arriving_the_idle_links_are_never_polled():
    link = _Link()
    try:
        sil = _paced(link, 0.3)
        assert sil.ticks >= 75  # 0.3 s at 250 Hz
        assert link.calls == 0  # the 0.5 ms polling did ~8 calls per 4 ms tick
    finally:
        link.sock.close()


def test_a_packet_arriving_between_ticks_is_taken_before_the_next_tick():
    link = _Link()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        timer = threading.Timer(0.1, lambda: sender.sendto(b"ping", link.sock.getsockname()))
        timer.start()
        _paced(link, 0.3)
        timer.join(timeout=5)
        assert link.taken == [b"ping"]
        assert 1 <= link.calls <= 3
    finally:
        sender.close()
        link.sock.close()


def test_a_link_without_a_descriptor_is_polled_as_before():
    link = _Link()
    try:
        with SkipIfStarved():
            _paced(link, 0.1, fds=lambda: None)
        assert link.calls >= 25  # every IDLE_POLL_S while waiting: more than once a tick's time
    finally:
        link.sock.close()


def _tick_walls(link: _Link, seconds: float, batch_s: float | None = None,
                burst_limit_s: float | None = None) -> tuple[Sil, list[float], float]:
    """A paced run with nothing arriving; the wall time of every tick (from the run's start) and the run's length.
    ``burst_limit_s``: a sender of timed messages that allows bursts no longer than this (simulated seconds)."""
    sil = Sil(seed=0)
    if burst_limit_s is not None:
        sil.burst_limits.append(lambda: burst_limit_s)
    sil.idle.append(link.poll)
    sil.wake_fds.append(lambda: [link.sock.fileno()])
    walls: list[float] = []
    step = sil.step

    def timed_step():
        walls.append(time.monotonic())
        return step()

    sil.step = timed_step
    with SkipIfStarved():  # a loop kept from the CPU falls behind and runs back to back, batching or not
        t0 = time.monotonic()
        sil.run_paced(seconds=seconds, speed=1.0, batch_s=batch_s)
        elapsed = time.monotonic() - t0
    return sil, [w - t0 for w in walls], elapsed


def _wakes(walls: list[float]) -> int:
    """Bursts of ticks: a new one wherever the loop slept (a gap of more than 1.5 ms between two ticks)."""
    return 1 + sum(b - a > 0.0015 for a, b in zip(walls, walls[1:], strict=False))


def test_with_nothing_arriving_the_due_ticks_run_in_batches_and_keep_to_the_wall_clock():
    link = _Link()
    try:
        sil, walls, elapsed = _tick_walls(link, 1.0)
        ticks = len(walls)
        assert ticks == 250
        per_wake = Sil.PACE_BATCH_S * sil.loop_hz  # 8 ticks a wake-up at 250 Hz
        assert _wakes(walls) <= 1.5 * ticks / per_wake  # not one per tick (250)
        # Simulated time keeps to the wall clock: each tick runs no earlier than its time and at most a batch late
        # (a median, as the machine is shared), and the run lasts as long as it simulates.
        lateness = sorted(w - k * sil.dt_s for k, w in enumerate(walls))
        assert lateness[0] > -0.001
        assert lateness[len(lateness) // 2] < Sil.PACE_BATCH_S
        assert abs(elapsed - 1.0) < Sil.PACE_BATCH_S + 0.02
        assert link.calls == 0
    finally:
        link.sock.close()


def test_a_batch_of_zero_wakes_for_every_tick():
    link = _Link()
    try:
        _sil, walls, _elapsed = _tick_walls(link, 0.4, batch_s=0.0)
        assert _wakes(walls) >= 0.8 * len(walls)
    finally:
        link.sock.close()


def test_a_burst_limit_shortens_the_batches_and_how_late_a_tick_runs():
    """A sender that allows bursts of 8 ms (the MAVLink server with a 62.5 Hz stream) gets them: twice as many
    wake-ups a second as ticks over two, and no tick more than a burst late, where the default batch would run 8
    ticks a wake-up, the first 28 ms late."""
    link = _Link()
    try:
        sil, walls, _elapsed = _tick_walls(link, 1.0, burst_limit_s=0.008)
        assert len(walls) == 250
        assert _wakes(walls) >= 0.8 * len(walls) / 2  # 2 ticks a wake-up (125), not 8 (31)
        lateness = sorted(w - k * sil.dt_s for k, w in enumerate(walls))
        assert lateness[0] > -0.001
        assert lateness[len(lateness) // 2] < 0.008
        # A limit longer than the batch changes nothing: the batch is the longest a burst ever gets.
        sil, walls, _elapsed = _tick_walls(link, 1.0, burst_limit_s=1.0)
        per_wake = Sil.PACE_BATCH_S * sil.loop_hz
        assert 0.5 * len(walls) / per_wake <= _wakes(walls) <= 1.5 * len(walls) / per_wake
    finally:
        link.sock.close()


def test_a_packet_wakes_a_batching_loop_at_once(monkeypatch):
    """Sent 5 ms into a 32 ms batch wait, the packet is taken within a couple of milliseconds, not at the batch: from
    when it was sent if the loop was waiting, or from the loop's next wait if it was running ticks then (a loop behind
    the wall clock runs its due ticks back to back before it waits: timed from the send alone, a full suite run on a
    loaded machine once measured 71 ms)."""
    link = _Link()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken_at: list[float] = []
    waits: list[float] = []  # when the loop went into select
    poll, real_select = link.poll, select.select

    def timed_poll(now_s: float) -> None:
        poll(now_s)
        taken_at.append(time.monotonic())

    def timed_select(*args):
        waits.append(time.monotonic())
        return real_select(*args)

    link.poll = timed_poll
    monkeypatch.setattr(select, "select", timed_select)
    try:
        sent_at: list[float] = []

        def send() -> None:
            sent_at.append(time.monotonic())
            sender.sendto(b"ping", link.sock.getsockname())

        sil = _linked(link)
        timer = threading.Timer(0.105, send)
        timer.start()
        with SkipIfStarved():
            sil.run_paced(seconds=0.3, speed=1.0)
        timer.join(timeout=5)
        assert link.taken == [b"ping"]
        # The wait the packet ended (or found it waiting): the last one before it was taken.
        ended = max(w for w in waits if w <= taken_at[0])
        assert taken_at[0] - max(sent_at[0], ended) < 0.005  # the batch would have held it up to 32 ms
    finally:
        sender.close()
        link.sock.close()
