"""TIMESYNC, answered as the spec says: a request (tc1 == 0) comes back with tc1 = our time and ts1
echoed, so the requester can measure the round trip and our clock's offset. Our time is the tick clock
(time since boot, as PX4's hrt) in nanoseconds; in lockstep SIL that is simulated time. A TIMESYNC with
tc1 != 0 answers a request of someone else's and is not for us (we send none)."""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink


class Timesync:
    handles = ("TIMESYNC",)

    def __init__(self, send: Callable[[mavlink.MAVLink_message], None]) -> None:
        self._send = send

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        if msg.tc1 == 0:
            self._send(mavlink.MAVLink_timesync_message(round(now_s * 1e9), msg.ts1))

    needs_tick = False  # acts on messages only: the endpoint skips its tick (see Endpoint.add)

    def tick(self, now_s: float) -> None:
        pass
