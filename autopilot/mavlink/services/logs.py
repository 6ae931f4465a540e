"""The log protocol: list the flight logs, send one (or part of one), erase them. As PX4's
``mavlink_log_handler.cpp`` answers QGroundControl's log download page and MAVSDK's LogFiles plugin:

- LOG_REQUEST_LIST (start, end) -> one LOG_ENTRY per log from ``start`` to ``end`` (0xFFFF: the last), with
  its id, the number of logs, the highest id, the UTC time of its start and its size. No logs: one
  LOG_ENTRY with id 0 and num_logs 0, as the message's definition asks. The list is taken once per
  request; ids in later requests refer to it (0 = the oldest log, see ``autopilot.flightlog.store``).
- LOG_REQUEST_DATA (id, ofs, count) -> LOG_DATA of 90 bytes each from ``ofs``, ``count`` bytes or to the end
  of the file as LOG_ENTRY announced it (count 0xFFFFFFFF is "all", as QGroundControl asks; a log still being
  written is served to the size listed, as PX4 does); the last one may be shorter. A request
  at or past the end gets one LOG_DATA with count 0, so the requester knows. A new request is added to the
  ones still to send: that is how a ground station re-requests the chunks it missed (QGroundControl asks for
  each gap it finds, MAVProxy for up to 20 at once), and the ranges are sent in ascending order, each byte
  once however often it was asked for. (PX4 keeps only the latest request; with MAVProxy that served one gap
  per 0.7 s of its silence timer: a 1 MB download took 857 re-requests.) Another log's request replaces them.
  An id that is not in the list is ignored and changes nothing, as PX4 and ArduPilot do (the protocol has no
  refusal message).
- LOG_REQUEST_END stops sending; LOG_ERASE deletes every log except the one being written.

Sending is rate-limited: at most ``per_tick`` messages per tick of loop time (PX4 limits itself by the free
space in the link's buffer), none from the idle polls between ticks, so a download never takes more than a
slice of the control loop and leaves evenly spread.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from pymavlink.dialects.v20 import development as mavlink

from autopilot.flightlog.store import LogFile, LogStore

M = mavlink
PER_TICK = 16
DATA_LEN = 90  # LOG_DATA's payload
TO_END = 0xFFFFFFFF
LAST = 0xFFFF


class LogService:
    handles = ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE")

    def __init__(self, store: LogStore | None, send: Callable[[mavlink.MAVLink_message], None],
                 active: Callable[[], Path | None] = lambda: None,
                 per_tick: int = PER_TICK) -> None:
        """``store`` holds the logs (None: the vehicle keeps none); ``active()`` is the log being written,
        which an erase leaves alone."""
        self.store = store
        self._send = send
        self._active = active
        self.per_tick = per_tick
        self._listed: list[LogFile] | None = None  # the list the ids of requests refer to
        self._entries: deque[LogFile] = deque()  # LOG_ENTRY still to send
        self._file: BinaryIO | None = None
        self._file_id = -1
        self._ofs = 0
        self._end = 0  # the byte after the last to send; == _ofs when idle
        # Ranges [start, end) of the file asked for and not sent yet, beyond the one under way: sorted, disjoint.
        self._pending: list[tuple[int, int]] = []
        self._last_tick_s = math.nan

    def _list(self) -> list[LogFile]:
        return self.store.entries() if self.store is not None else []

    # --- requests ---
    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        kind = msg.get_type()
        if kind == "LOG_REQUEST_LIST":
            self._request_list(msg.start, msg.end)
        elif kind == "LOG_REQUEST_DATA":
            self._request_data(msg.id, msg.ofs, msg.count)
        elif kind == "LOG_REQUEST_END":
            self._entries.clear()
            self._close()
        else:
            self._erase()

    def _request_list(self, start: int, end: int) -> None:
        self._listed = logs = self._list()
        if not logs:
            self._entries = deque()
            self._send(M.MAVLink_log_entry_message(0, 0, 0, 0, 0))
            return
        last = len(logs) - 1 if end == LAST else min(end, len(logs) - 1)
        self._entries = deque(logs[start:last + 1])

    def _request_data(self, log_id: int, ofs: int, count: int) -> None:
        logs = self._listed if self._listed is not None else self._list()
        if not 0 <= log_id < len(logs):
            return
        entry = logs[log_id]
        if log_id != self._file_id or self._file is None:
            self._close()
            try:
                self._file = open(entry.path, "rb")  # noqa: SIM115 (held for the transfer)
            except OSError:
                return  # erased meanwhile: as good as a bad id
            self._file_id = log_id
        # The size LOG_ENTRY announced, as PX4 serves it, not the live one: a log still being written grows, and
        # MAVSDK re-asks for a lost last bin as a whole 90 bytes, writes whatever count comes back and checks
        # nothing past the announced size (served live, its file came out longer than the log it listed). A new
        # LOG_REQUEST_LIST announces the size reached since.
        size = entry.size
        if ofs >= size:
            self._send(M.MAVLink_log_data_message(log_id, ofs, 0, bytes(DATA_LEN)))
            if self._ofs >= self._end and not self._pending:
                self._ofs = self._end = ofs
            return
        end = size if count == TO_END else min(size, ofs + count)
        # Added to what is still to send, not instead of it: MAVProxy asks for up to 20 gaps at once, and serving
        # only the last (as a replacement would) left it 0.7 s of silence per gap (1 MB: 857 re-requests, 45 s).
        ranges = [*self._pending, (ofs, end)]
        if self._ofs < self._end:
            ranges.append((self._ofs, self._end))
        self._pending = _merged(ranges)
        self._next_range()

    def _erase(self) -> None:
        self._entries.clear()
        self._close()
        self._listed = None
        if self.store is not None:
            self.store.erase_all(keep=self._active())

    def _close(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file, self._file_id = None, -1
        self._ofs = self._end = 0
        self._pending = []

    def _next_range(self) -> None:
        """The lowest pending range becomes the one under way (ascending order: what a client's gap search wants)."""
        if self._pending:
            self._ofs, self._end = self._pending.pop(0)

    # --- the tick ---
    def tick(self, now_s: float) -> None:
        # One budget per tick of loop time: the idle polls between ticks (a paced loop wakes on every packet
        # that arrives) send nothing, so LOG_DATA leaves evenly, per_tick a tick, not in a burst per wake-up.
        if now_s == self._last_tick_s:
            return
        self._last_tick_s = now_s
        budget = self.per_tick
        n = len(self._listed) if self._listed else 0
        while budget and self._entries:
            e = self._entries.popleft()
            self._send(M.MAVLink_log_entry_message(e.id, n, n - 1, e.time_utc, e.size))
            budget -= 1
        while budget and self._file is not None:
            if self._ofs >= self._end:
                if not self._pending:
                    return
                self._next_range()  # several short ranges (gaps) share a tick's budget
            try:
                self._file.seek(self._ofs)
                data = self._file.read(min(budget * DATA_LEN, self._end - self._ofs))
            except (OSError, ValueError):
                self._close()
                return
            if not data:  # shorter than it was (rewritten meanwhile): end there
                self._send(M.MAVLink_log_data_message(self._file_id, self._ofs, 0, bytes(DATA_LEN)))
                self._end = self._ofs
                self._pending = []
                return
            for i in range(0, len(data), DATA_LEN):
                chunk = data[i:i + DATA_LEN]
                self._send(M.MAVLink_log_data_message(self._file_id, self._ofs + i, len(chunk),
                                                      chunk.ljust(DATA_LEN, b"\0")))
                budget -= 1
            self._ofs += len(data)

def _merged(ranges: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Sorted, disjoint: overlapping or touching ranges joined."""
    out: list[tuple[int, int]] = []
    for start, end in sorted(r for r in ranges if r[0] < r[1]):
        if out and start <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], end))
        else:
            out.append((start, end))
    return out
