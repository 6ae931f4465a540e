"""A paced SIL sleeps on its links' sockets between ticks: it wakes for a packet, not to poll an empty link."""

from __future__ import annotations

import socket
import threading

from autopilot.runtime.sil import Sil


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


def _paced(link: _Link, seconds: float, fds=None) -> Sil:
    sil = Sil(seed=0)
    sil.idle.append(link.poll)
    sil.wake_fds.append(fds or (lambda: [link.sock.fileno()]))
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
        _paced(link, 0.1, fds=lambda: None)
        assert link.calls >= 25  # at least once a tick
    finally:
        link.sock.close()
