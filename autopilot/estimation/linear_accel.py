"""Linear-acceleration compensation for the attitude filter.

A multirotor's accelerometer cannot tell tilt from acceleration: while it speeds up or brakes, the
specific force leans with the vehicle, and a Madgwick filter fed the raw accelerometer slowly turns its
estimate toward "level" (measured in SIL: 9 deg of error in a 10 deg banked acceleration). ArduPilot's
DCM fixes this with the GPS velocity; we do the same with the position estimate: its velocity, tied to
the position fixes, is differentiated and low-passed, and that acceleration is removed from the
accelerometer before the filter sees it (f - R^T a, which leaves R^T (0, 0, -g)).

At low frequency the velocity follows the fixes, so the acceleration taken from it does not depend on
the attitude estimate; at high frequency it is the filter's own prediction, which cancels exactly and
so does no harm.
"""

from __future__ import annotations

import math

CUTOFF_HZ = 1.0  # slower than the attitude filter needs, faster than a manoeuvre builds up


class KinematicAcceleration:
    """Acceleration (NED, m/s^2) from successive velocity estimates, through a first-order low-pass."""

    def __init__(self, cutoff_hz: float = CUTOFF_HZ) -> None:
        self.cutoff_hz = cutoff_hz
        self.reset()

    def reset(self) -> None:
        self.a = (0.0, 0.0, 0.0)
        self._v: tuple[float, float, float] | None = None

    def update(self, vx: float, vy: float, vz: float, dt: float) -> tuple[float, float, float]:
        if not (dt > 0.0 and math.isfinite(vx + vy + vz)):
            return self.a
        v0 = self._v
        self._v = (vx, vy, vz)
        if v0 is None:
            return self.a
        k = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
        ax, ay, az = self.a
        inv = 1.0 / dt
        self.a = (
            ax + k * ((vx - v0[0]) * inv - ax),
            ay + k * ((vy - v0[1]) * inv - ay),
            az + k * ((vz - v0[2]) * inv - az),
        )
        return self.a


def remove_acceleration(fx: float, fy: float, fz: float, q: tuple[float, float, float, float],
                        a: tuple[float, float, float]) -> tuple[float, float, float]:
    """Specific force f (body) minus the NED acceleration ``a`` rotated into the body by q (body->NED)."""
    w, x, y, z = q
    an, ae, ad = a
    # R^T a, with R the body->NED rotation of q.
    bx = (1 - 2 * (y * y + z * z)) * an + 2 * (x * y + w * z) * ae + 2 * (x * z - w * y) * ad
    by = 2 * (x * y - w * z) * an + (1 - 2 * (x * x + z * z)) * ae + 2 * (y * z + w * x) * ad
    bz = 2 * (x * z + w * y) * an + 2 * (y * z - w * x) * ae + (1 - 2 * (x * x + y * y)) * ad
    return fx - bx, fy - by, fz - bz
