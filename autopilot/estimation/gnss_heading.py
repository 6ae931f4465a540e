"""The heading error seen by the GNSS velocity: PX4's EKF2 yaw reset from GNSS velocity (its EKF-GSF emergency
yaw estimator), in a smaller form.

Why. The position filter rotates the accelerometer into NED with the attitude filter's heading. A heading off by
e turns every horizontal acceleration by e: while the vehicle accelerates (a turn, a stop), the filter's velocity
runs off sideways by |a| sin e, its GNSS fixes are refused, and the vehicle flies a heading-rotated path. Measured
on the datasheet sensors (``autopilot sil``'s default): the gyro's warm-up drift (0.08 deg/s/C, 12 C over 5 min)
ran the Madgwick heading 12 -> 60 deg off in 200 s of mission flight before the compass taught the z gyro bias
(estimation/gyro_bias: it now holds 4-7 deg after calibration, so this is the backstop for a compass that
cannot); at the return's turn the fixes were refused and the vehicle landed 460 m from home (PX4's
rtl_with_geofence). EKF2 carries yaw as a state that the GNSS velocity observes whenever the vehicle accelerates,
and resets yaw onto its GSF estimate when the velocity innovations fail; this filter has no yaw state, so the
observation is made here and the heading is reset from outside, as the in-flight gyro-bias observer realigns.

How. Over windows of ``window_s`` between two fixes, the velocity change the GNSS measured, dv_g, is compared with
the one the accelerometer integrated in NED over the same (delay-corrected) interval, dv_i. If the heading is off
by e, dv_i is dv_g turned by e (horizontally), so e = atan2(sum dv_g x dv_i, sum dv_g . dv_i), the sums weighted
by the windows' own size and forgetting over ``forget_s``. Hovering, both are noise and their sums stay small:
``error`` says nothing until the accumulated |dv_g||dv_i| reaches ``min_energy`` (m/s)^2 -- a few seconds of
turning -- and the two agree in direction (the resultant is ``min_coherence`` of the energy at least).

Pure: numbers in, an angle out; no clock, no I/O. ~1 us per IMU sample.
"""

from __future__ import annotations

from collections import deque
from math import atan2, exp, hypot
from typing import Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

_INF: Final = float("inf")


@mypyc_attr(serializable=True)
class GnssHeading:
    """Heading error of the attitude estimate (rad, estimate minus truth, clockwise from above) from the GNSS
    velocity and the accelerometer in NED."""

    def __init__(self, window_s: float = 1.0, forget_s: float = 30.0, min_energy: float = 8.0,
                 min_coherence: float = 0.8, history_s: float = 3.0) -> None:
        self.window_s, self.forget_s = float(window_s), float(forget_s)
        self.min_energy, self.min_coherence = float(min_energy), float(min_coherence)
        self.history_s = float(history_s)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new flight, a heading reset: what was summed described the old heading)."""
        # (t, integral of a_north dt, integral of a_east dt) after each IMU sample: the accelerometer's velocity.
        self._hist: deque[tuple[float, float, float]] = deque()
        self._sn = self._se = 0.0
        self._anchor: tuple[float, float, float, float, float] | None = None  # t, vn, ve, integrals at t
        self._dot = self._cross = self._energy = 0.0

    def imu(self, t: float, an: float, ae: float, dt: float) -> None:
        """One IMU sample's horizontal acceleration in NED (m/s^2, the accelerometer's bias taken off), ending at t."""
        self._sn += an * dt
        self._se += ae * dt
        h = self._hist
        h.append((t, self._sn, self._se))
        while h[0][0] < t - self.history_s:
            h.popleft()

    def imu_body(self, t: float, fx: float, fy: float, fz: float, q: tuple[float, float, float, float], dt: float,
                 bias_n: float = 0.0, bias_e: float = 0.0) -> None:
        """``imu`` from the specific force (m/s^2, body FRD) and the attitude body->NED (w, x, y, z) it is turned
        with; ``bias_n``, ``bias_e`` the accelerometer's bias in NED (the position filter's estimate)."""
        w, x, y, z = q
        # R f via the quaternion, horizontal rows only (gravity has none): f + 2w (u x f) + 2 u x (u x f).
        tx = 2.0 * (y * fz - z * fy)
        ty = 2.0 * (z * fx - x * fz)
        tz = 2.0 * (x * fy - y * fx)
        self.imu(t, fx + w * tx + y * tz - z * ty - bias_n, fy + w * ty + z * tx - x * tz - bias_e, dt)

    def _integral_at(self, t: float) -> tuple[float, float] | None:
        h = self._hist
        if not h or t < h[0][0]:
            return None
        if t >= h[-1][0]:
            return h[-1][1], h[-1][2]
        lo, hi = 0, len(h) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if h[mid][0] <= t:
                lo = mid
            else:
                hi = mid
        a, b = h[lo], h[hi]
        f = (t - a[0]) / (b[0] - a[0]) if b[0] > a[0] else 0.0
        return a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])

    def fix(self, t: float, vn: float, ve: float) -> None:
        """A GNSS velocity (m/s, NED) valid at time t (its timestamp less any delay it does not show)."""
        if not -_INF < vn + ve + t < _INF:
            return
        s = self._integral_at(t)
        if s is None:
            return
        a = self._anchor
        if a is None or t < a[0]:
            self._anchor = (t, vn, ve, s[0], s[1])
            return
        span = t - a[0]
        if span < self.window_s:
            return
        gn, ge = vn - a[1], ve - a[2]  # what the GNSS says the velocity did
        i_n, i_e = s[0] - a[3], s[1] - a[4]  # what the accelerometer, turned by the estimated heading, says
        w = exp(-span / self.forget_s)
        self._dot = w * self._dot + gn * i_n + ge * i_e
        self._cross = w * self._cross + gn * i_e - ge * i_n
        self._energy = w * self._energy + hypot(gn, ge) * hypot(i_n, i_e)
        self._anchor = (t, vn, ve, s[0], s[1])

    def error(self) -> float | None:
        """The heading error (rad, in (-pi, pi]; the estimate's yaw minus the true one), or None while the
        accelerations seen are too few or disagree."""
        if self._energy < self.min_energy or hypot(self._dot, self._cross) < self.min_coherence * self._energy:
            return None
        return atan2(self._cross, self._dot)
