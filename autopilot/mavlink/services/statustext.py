"""STATUSTEXT: every announcement on the bus (T_ANNOUNCEMENT), whoever made it: the commander's mode
changes, refusals and failsafes, the services' own words to the operator, the runtime's reports.

Each is sent as it is published, once. A text longer than one message's 50 characters goes out in chunks
sharing a non-zero ``id``, numbered by ``chunk_seq``; the last chunk ends in a NUL, so a text of exactly
n x 50 characters gets an empty final chunk (MAVLink's STATUSTEXT rules).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import Announcement
from autopilot.core.topics import T_ANNOUNCEMENT

if TYPE_CHECKING:
    from autopilot.core.bus import Bus

CHUNK = 50
MAX_CHUNKS = 20  # longer texts are cut: nobody reads a kilobyte of STATUSTEXT

INFO = mavlink.MAV_SEVERITY_INFO
NOTICE = mavlink.MAV_SEVERITY_NOTICE
WARNING = mavlink.MAV_SEVERITY_WARNING
CRITICAL = mavlink.MAV_SEVERITY_CRITICAL


class StatusText:
    handles: tuple[str, ...] = ()

    def __init__(self, bus: Bus, send: Callable[[mavlink.MAVLink_message], None]) -> None:
        self._send = send
        self._next_id = 0
        self._unsubscribe = bus.subscribe(T_ANNOUNCEMENT, self._announced)

    def _announced(self, a: Announcement) -> None:
        self.send_text(a.text, a.severity)

    def send_text(self, text: str, severity: int = INFO) -> None:
        """One text as STATUSTEXT (in chunks if long). Only for what is not on the bus: a service that
        speaks to the operator publishes an Announcement, which comes here and to everyone else."""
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

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        pass

    needs_tick = False  # acts on messages only: the endpoint skips its tick (see Endpoint.add)

    def tick(self, now_s: float) -> None:
        pass

    def close(self) -> None:
        self._unsubscribe()
