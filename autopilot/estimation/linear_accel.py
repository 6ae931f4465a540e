"""Linear-acceleration compensation for the attitude filter.

A multirotor's accelerometer cannot tell tilt from acceleration: while it speeds up or brakes, the
specific force leans with the vehicle, and a Madgwick filter fed the raw accelerometer turns its
estimate toward "level" (measured in SIL: 9 deg of error in a 10 deg banked acceleration). ArduPilot's
DCM removes the GPS-derived acceleration from the accelerometer; we remove the position estimator's
acceleration, a = R f + g - b, whose bias b is what makes the prediction agree with the position
fixes. Then f - R^T a = R^T (b - g): the filter is pulled toward the gravity direction that the
fixes support, at the IMU rate and with no differentiation lag.

Measured in SIL (roll-angle step, 10 deg held 10 s, mocap): without it 2.8 deg of steady-state error,
with a low-passed derivative of the velocity estimate 0.36 deg, with this 0.24 deg.
"""

from __future__ import annotations

from typing import Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.frames import ned_to_body

_INF: Final = float("inf")


def remove_acceleration(fx: float, fy: float, fz: float, q: tuple[float, float, float, float],
                        a: tuple[float, float, float]) -> tuple[float, float, float]:
    """Specific force f (body) minus the NED acceleration ``a`` rotated into the body by q (body->NED)."""
    bx, by, bz = ned_to_body(q, a[0], a[1], a[2])
    return fx - bx, fy - by, fz - bz


@mypyc_attr(serializable=True)
class FixAcceleration:
    """The horizontal acceleration that GNSS fixes observe: the least-squares slope of their velocity over the
    last ``window_s`` (by the fixes' own timestamps), or None while there are too few fresh ones.

    Why not the position filter's acceleration under GNSS: that is R f + g - b with the attitude filter's own R,
    so f - R^T a = R^T (b - g) and the accelerometer cancels out -- the tilt is then observed only through the
    bias b, which noisy fixes teach slowly. Measured in SIL (GPS, seed 44, 20 s hold): the pitch error wandered
    +-3.5 deg with a 13 s period while b moved only +-0.07 m/s^2 (0.4 deg), and the vehicle swung 0.7 m about its
    own estimate; plain Madgwick kept it under 1 deg. The fixes' velocity does not depend on the estimated
    attitude, so compensating with it keeps the accelerometer's view of the tilt. A slope over 1 s of 10 Hz fixes
    with 0.1 m/s velocity noise is good to about 0.1 m/s^2 (0.6 deg), late by half the window plus the fix delay:
    it follows sustained accelerations (a lean held into a goto), not their onset.
    """

    __slots__ = ("window_s", "stale_s", "_t", "_vn", "_ve", "_a", "_arrived")

    def __init__(self, window_s: float = 1.0, stale_s: float = 0.5) -> None:
        self.window_s = window_s
        self.stale_s = stale_s  # no fix for this long (by arrival): the slope is no longer of now
        self._t: list[float] = []
        self._vn: list[float] = []
        self._ve: list[float] = []
        self._a: tuple[float, float] | None = None
        self._arrived = -_INF

    def reset(self) -> None:
        self._t.clear()
        self._vn.clear()
        self._ve.clear()
        self._a = None

    def add(self, t: float, vn: float, ve: float, now: float) -> None:
        """One fix's velocity (m/s, NED) valid at ``t``, arrived at ``now``; a fix without velocity (NaN) or out of
        order starts over."""
        self._arrived = now
        ts = self._t
        if not (-_INF < vn + ve + t < _INF) or (ts and t <= ts[-1]):
            self.reset()
            return
        ts.append(t)
        self._vn.append(vn)
        self._ve.append(ve)
        while ts[0] < t - self.window_s:
            del ts[0], self._vn[0], self._ve[0]
        n = len(ts)
        if n < 3:
            self._a = None
            return
        tm = sum(ts) / n
        sxx = sum((x - tm) * (x - tm) for x in ts)
        if sxx <= 0.0:
            self._a = None
            return
        mn = sum(self._vn) / n
        me = sum(self._ve) / n
        self._a = (sum((x - tm) * (v - mn) for x, v in zip(ts, self._vn, strict=True)) / sxx,
                   sum((x - tm) * (v - me) for x, v in zip(ts, self._ve, strict=True)) / sxx)

    def acceleration(self, now: float) -> tuple[float, float] | None:
        """The slope (north, east, m/s^2); None without enough fixes, or when the last arrived before now - stale_s."""
        if self._a is None or now - self._arrived > self.stale_s:
            return None
        return self._a
