"""FOLLOW_TARGET: a tracker's position and velocity (MAVSDK's FollowMe, a ground station's follow-me), for the
FOLLOW_TARGET mode (PX4's AUTO.FOLLOW_TARGET).

As PX4 reads it: taken in any mode (the vehicle's estimate is ready when the mode is entered), flown only in
FOLLOW_TARGET. ``est_capabilities`` says which fields are valid: bit 0 (POS) lat/lon/alt, bit 1 (VEL) vel.
A position is lat/lon together (degrees * 1e7; alt AMSL, NaN for a 2D tracker), a velocity vx/vy together
(vz alone), NED m/s. A field a bit calls valid but that is not a number, or a latitude/longitude off the
globe (a sender's NaN cast to an integer) or implausibly far (REMOTE_MAX_M), is not taken; a message with
nothing valid left is dropped with a STATUSTEXT, at most one a second (trackers stream at 1-10 Hz).
The message has no acknowledgement.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from autopilot.core.commands import VehicleCommands
from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import NAN, FollowTargetFix
from autopilot.mavlink.services.statustext import WARNING

if TYPE_CHECKING:
    from pymavlink.dialects.v20 import development as mavlink

CAP_POS = 1
CAP_VEL = 2
REMOTE_MAX_M = 10_000.0  # a target farther from the origin is a mistake (lat/lon 0 meant as "unset")
SAY_EVERY_S = 1.0


def fix_from_message(msg: mavlink.MAVLink_message, now_s: float, origin: GeoOrigin) -> tuple[FollowTargetFix | None,
                     str]:
    """The fix a FOLLOW_TARGET carries, or None and why not."""
    caps = msg.est_capabilities
    x = y = z = vx = vy = vz = NAN
    why = ""
    if caps & CAP_POS:
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            why = "position off the globe"
        else:
            alt = msg.alt if math.isfinite(msg.alt) else origin.alt_m
            x, y, z = origin.to_local(lat, lon, alt)
            if not math.isfinite(msg.alt):
                z = NAN
            if math.hypot(x, y) > REMOTE_MAX_M:
                why = f"target {math.hypot(x, y) / 1000.0:.0f} km away"
                x = y = z = NAN
    if caps & CAP_VEL:
        if math.isfinite(msg.vel[0]) and math.isfinite(msg.vel[1]):
            vx, vy = float(msg.vel[0]), float(msg.vel[1])
        if math.isfinite(msg.vel[2]):
            vz = float(msg.vel[2])
    if math.isnan(x) and math.isnan(vx) and math.isnan(vz):
        return None, why or "no valid field (est_capabilities)"
    return FollowTargetFix(now_s, x, y, z, vx, vy, vz), ""


class FollowTargetService:
    handles = ("FOLLOW_TARGET",)

    def __init__(self, commands: VehicleCommands, origin: GeoOrigin, say: Callable[[str, int], None]) -> None:
        self.commands = commands
        self.origin = origin
        self._say = say
        self._said_s = -math.inf
        self.received = 0
        self.dropped = 0

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self.received += 1
        fix, why = fix_from_message(msg, now_s, self.origin)
        if fix is not None:
            result = self.commands.set_follow_target(fix)
            why = "" if result.ok else result.reason
        if why:
            self.dropped += 1
            if now_s - self._said_s >= SAY_EVERY_S:
                self._said_s = now_s
                self._say(f"FOLLOW_TARGET dropped: {why}"[:50], WARNING)  # STATUSTEXT holds 50

    needs_tick = False  # acts on messages only: the endpoint skips its tick (see Endpoint.add)

    def tick(self, now_s: float) -> None:
        pass
