"""What the end-to-end tests share: free loopback ports, stopping a subprocess that must not linger, and telling
a timing measurement apart from a machine too busy to time anything."""

from __future__ import annotations

import socket
import subprocess
import time
from pathlib import Path

import pytest


def free_ports(n: int, kind: int = socket.SOCK_DGRAM) -> list[int]:
    """``n`` distinct free ports on 127.0.0.1 (held open together while picked, so no two are the same)."""
    sockets = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, kind)
            sockets.append(s)
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


def free_udp_port() -> int:
    return free_ports(1)[0]


def stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """SIGTERM (the autopilot's finally blocks then run), then SIGKILL if it is still there."""
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=timeout_s)


def runqueue_wait_s(pid: int | str = "thread-self") -> float:
    """How long a process (or this thread) has waited, runnable, for a CPU: the kernel's schedstat, seconds."""
    return int(Path(f"/proc/{pid}/schedstat").read_text().split()[1]) / 1e9


class SkipIfStarved:
    """``with SkipIfStarved(pid):`` around a timing measurement skips the test, saying so, if the machine kept
    the measured process (default: this thread) waiting for a CPU for more than ``share`` of the measurement: on a
    shared machine a dozen busy processes on two cores make any real-time loop late, whatever its code does."""

    def __init__(self, pid: int | str = "thread-self", share: float = 0.1) -> None:
        self.pid, self.share = pid, share

    def __enter__(self) -> SkipIfStarved:
        self.wall0, self.wait0 = time.monotonic(), runqueue_wait_s(self.pid)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        wall, waited = time.monotonic() - self.wall0, runqueue_wait_s(self.pid) - self.wait0
        if exc_type is None and waited > self.share * wall:
            pytest.skip(f"the machine kept the measured process waiting for a CPU {waited * 1e3:.0f} ms of "
                        f"{wall:.1f} s: too busy to judge its timing")
