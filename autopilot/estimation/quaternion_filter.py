"""What the quaternion attitude filters share: start-up, north, refusals of the gyro alone, outputs.

Madgwick (``madgwick``), Mahony (``mahony``) and the VQF wrapper (``vqf_filter``) differ only in how a sample
corrects the attitude; this base keeps everything around that, so the three behave the same at the vehicle's
seams (the AttitudeEstimator Protocol of ``autopilot.core.slots``):

Start-up. The first ``init_time`` seconds of samples are averaged (the vehicle is still then -- the gyro
calibration needs that too) and the attitude is set from the mean: roll and pitch from the accelerometer,
yaw from the tilt-compensated magnetometer if MARG samples came. With ``init_time == 0`` the first sample
sets it. ``reset(q)`` instead restarts from a given attitude (an in-flight restart).

North. The filters keep the magnetic frame inside; ``declination`` (rad, east positive) turns every output (and
the attitude given to ``reset`` or ``set_yaw``) to true north. Gravity is the same in both frames, so only the
outputs pay for the rotation.

Frames: body FRD, world NED; the quaternion (w, x, y, z) rotates body vectors into NED, so the gyro
integrates as ``q_dot = 0.5 * q (x) (0, gyro)``. A subclass keeps its attitude in ``self._q`` (magnetic
frame, unit norm), its start-up state in ``self._aligned``, and counts refused samples in ``self.refused``.
"""

from __future__ import annotations

from math import atan2, cos, pi, sin, sqrt
from typing import TYPE_CHECKING, Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.frames import euler_from_quaternion, qmul, quaternion_from_euler
from autopilot.core.messages import AttitudeEstimate, make

if TYPE_CHECKING:
    from collections.abc import Sequence

_INF: Final = float("inf")
DEG: Final = pi / 180.0


def _about_down(angle: float) -> tuple[float, float, float, float]:
    """Rotation by ``angle`` about the world's down axis (a heading change, clockwise from above)."""
    return (cos(0.5 * angle), 0.0, 0.0, sin(0.5 * angle))


def attitude_from_vectors(
    ax: float, ay: float, az: float, mag: Sequence[float] | None = None
) -> tuple[float, float, float, float]:
    """Attitude of a still vehicle from its accelerometer (FRD, any unit) and optionally magnetometer.

    Level, the accelerometer reads (0, 0, -g); rolled right by phi it reads (0, -g sin phi, -g cos phi),
    hence the minus signs. Yaw comes from the field with roll and pitch undone (tilt compensation) and is
    measured from magnetic north; without a magnetometer it is 0.
    """
    roll = atan2(-ay, -az)
    pitch = atan2(ax, sqrt(ay * ay + az * az))
    yaw = 0.0
    if mag is not None:
        mx, my, mz = mag
        cr, sr = cos(roll), sin(roll)
        cp, sp = cos(pitch), sin(pitch)
        # Field in the level (yaw-only) frame: rotate the body reading by roll, then pitch.
        hx = cp * mx + sp * (sr * my + cr * mz)
        hy = cr * my - sr * mz
        yaw = atan2(-hy, hx)
    return quaternion_from_euler(roll, pitch, yaw)


@mypyc_attr(serializable=True)
class QuaternionFilter:
    """The shared part. A subclass adds ``update_imu`` and ``update_marg`` (and its gains), calls
    ``self._average(...)`` while not ``_aligned``, and may override ``_on_reset(given)``."""

    def __init__(self, use_mag: bool = False, init_time: float = 0.0, declination: float = 0.0) -> None:
        self.use_mag = bool(use_mag)
        self.init_time = max(0.0, float(init_time))
        self.set_declination(declination)
        self.refused = 0
        self.reset()

    def set_declination(self, declination: float) -> None:
        """Magnetic declination, rad, east positive: true yaw = magnetic yaw + declination."""
        self.declination = float(declination)
        self._decl = None if self.declination == 0.0 else _about_down(self.declination)

    def reset(self, q: tuple[float, float, float, float] | None = None) -> None:
        """Forget the attitude. With ``q`` None, the next ``init_time`` seconds of samples set it (the
        vehicle must be still); with ``q`` given, filtering restarts from it at once."""
        self._sum = [0.0, 0.0, 0.0]
        self._mag_sum = [0.0, 0.0, 0.0]
        self._n_mag = 0
        self._init_left = self.init_time
        if q is None:
            self._q = (1.0, 0.0, 0.0, 0.0)
            self._aligned = False
        else:
            if self._decl is not None:
                q = qmul(_about_down(-self.declination), q)
            w, x, y, z = q
            r = 1.0 / sqrt(w * w + x * x + y * y + z * z)
            self._q = (w * r, x * r, y * r, z * r)
            self._aligned = True
        self._on_reset(q is not None)

    def _on_reset(self, given: bool) -> None:
        """After ``reset``: ``given`` says it restarted from an attitude (True) or starts up again (False)."""

    def update(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float,
               mag: tuple[float, float, float] | None = None) -> bool:
        """One step; MARG when ``use_mag`` and a magnetometer sample is given, IMU otherwise."""
        if mag is not None and self.use_mag:
            return self.update_marg(gx, gy, gz, ax, ay, az, mag[0], mag[1], mag[2], dt)
        return self.update_imu(gx, gy, gz, ax, ay, az, dt)

    def update_imu(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float) -> bool:
        raise NotImplementedError

    def update_marg(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float,
                    mx: float, my: float, mz: float, dt: float) -> bool:
        raise NotImplementedError

    def propagate(self, gx: float, gy: float, gz: float, dt: float) -> bool:
        """The gyro alone (rad/s, FRD): for when the accelerometer has been declared failed. Heading and tilt
        then drift with the gyro's remaining bias, slowly (0.1 deg/s for a 0.002 rad/s residual)."""
        if not (self._aligned and dt > 0.0):
            self.refused += 1
            return False
        w, x, y, z = self._q
        h = 0.5 * dt
        w2 = w - h * (x * gx + y * gy + z * gz)
        x2 = x + h * (w * gx + y * gz - z * gy)
        y2 = y + h * (w * gy - x * gz + z * gx)
        z2 = z + h * (w * gz + x * gy - y * gx)
        n = w2 * w2 + x2 * x2 + y2 * y2 + z2 * z2
        if not 0.0 < n < _INF:
            self.refused += 1
            return False
        n = 1.0 / sqrt(n)
        self._q = (w2 * n, x2 * n, y2 * n, z2 * n)
        return True

    @property
    def magnetic_quaternion(self) -> tuple[float, float, float, float]:
        """Body->NED in the filter's own (magnetic) frame, declination not applied."""
        return self._q

    def realign(self, q: tuple[float, float, float, float]) -> None:
        """Take ``q`` (body->NED, magnetic frame) as the attitude at once, no start-up boost: an independent
        reference (``gyro_bias.GyroBiasObserver``) found this filter far off."""
        w, x, y, z = q
        r = 1.0 / sqrt(w * w + x * x + y * y + z * z)
        self._q = (w * r, x * r, y * r, z * r)

    def _average(self, ax: float, ay: float, az: float, mag: tuple[float, float, float] | None, dt: float) -> bool:
        """Start-up: the attitude is the one the mean of the samples so far implies."""
        s = self._sum
        s[0] += ax
        s[1] += ay
        s[2] += az
        if mag is not None:
            m = self._mag_sum
            m[0] += mag[0]
            m[1] += mag[1]
            m[2] += mag[2]
            self._n_mag += 1
        use = self._mag_sum if self._n_mag else None
        # Sums, not means: both functions only look at directions.
        self._q = attitude_from_vectors(s[0], s[1], s[2], use)
        self._init_left -= dt
        # Half a step of slack, so that rounding in the sum of dt does not cost one more sample.
        if self._init_left < 0.5 * dt:
            self._aligned = True
        return True

    # --- outputs ---------------------------------------------------------------------------------

    def set_yaw(self, yaw: float) -> None:
        """Turn the estimate to this heading (rad, true), keeping roll and pitch: an external heading
        (motion capture) or an operator's alignment. The magnetometer, if used, then pulls it back."""
        self._q = qmul(_about_down(yaw - self.euler()[2]), self._q)

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        """Body->NED, (w, x, y, z)."""
        return self._q if self._decl is None else qmul(self._decl, self._q)

    @property
    def initialised(self) -> bool:
        """False while the start-up samples are still being averaged."""
        return self._aligned

    def euler(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in radians."""
        return euler_from_quaternion(self.quaternion)

    @property
    def roll(self) -> float:
        return self.euler()[0]

    @property
    def pitch(self) -> float:
        return self.euler()[1]

    @property
    def yaw(self) -> float:
        return self.euler()[2]

    def estimate(self, timestamp_s: float, p: float, q: float, r: float) -> AttitudeEstimate:
        """The topic message; ``p, q, r`` are the bias-corrected body rates the caller fed in."""
        att = self.quaternion
        roll, pitch, yaw = euler_from_quaternion(att)
        w, x, y, z = att
        return make(AttitudeEstimate, (timestamp_s, w, x, y, z, roll, pitch, yaw, p, q, r))
