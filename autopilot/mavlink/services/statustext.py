"""STATUSTEXT: the commander's announcements, and any service's words to the operator.

Each tick drains ``commander.messages`` (the commander keeps them until someone does). A text longer
than one message's 50 characters goes out in chunks sharing a non-zero ``id``, numbered by
``chunk_seq``; the last chunk ends in a NUL, so a text of exactly n x 50 characters gets an empty
final chunk (MAVLink's STATUSTEXT rules).
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink

CHUNK = 50
MAX_CHUNKS = 20  # longer texts are cut: nobody reads a kilobyte of STATUSTEXT

INFO = mavlink.MAV_SEVERITY_INFO
NOTICE = mavlink.MAV_SEVERITY_NOTICE
WARNING = mavlink.MAV_SEVERITY_WARNING
CRITICAL = mavlink.MAV_SEVERITY_CRITICAL

# As PX4 logs them: failsafes and failed pre-flight checks are critical (QGC speaks them aloud).
_SEVERITY_BY_PREFIX = (("Failsafe", CRITICAL), ("Preflight Fail", CRITICAL))


def severity_of(text: str) -> int:
    for prefix, severity in _SEVERITY_BY_PREFIX:
        if text.startswith(prefix):
            return severity
    return INFO


class StatusText:
    handles: tuple[str, ...] = ()

    def __init__(self, commander, send: Callable, echo: Callable[[float, str], None] | None = None) -> None:
        """``echo(now_s, text)`` also hears every commander announcement (the CLI prints them), since
        draining the commander's queue takes them away from anyone else reading it."""
        self.commander = commander
        self._send = send
        self.echo = echo
        self._next_id = 0

    def say(self, text: str, severity: int = INFO) -> None:
        data = text.encode("ascii", errors="replace")[:CHUNK * MAX_CHUNKS]
        if len(data) <= CHUNK:
            self._send(mavlink.MAVLink_statustext_message(severity, data, 0, 0))
            return
        self._next_id = self._next_id % 65535 + 1
        chunks = [data[i:i + CHUNK] for i in range(0, len(data), CHUNK)]
        if len(chunks[-1]) == CHUNK:
            chunks.append(b"")
        for seq, chunk in enumerate(chunks):
            self._send(mavlink.MAVLink_statustext_message(severity, chunk, self._next_id, seq))

    def handle(self, msg, now_s: float) -> None:
        pass

    def tick(self, now_s: float) -> None:
        messages = self.commander.messages
        while messages:
            text = messages.popleft()
            self.say(text, severity_of(text))
            if self.echo is not None:
                self.echo(now_s, text)
