"""Mahony's explicit complementary filter (Mahony, Hamel, Pflimlin 2008), as PX4's attitude_estimator_q runs it.

The correction is a rate: the cross product of the measured and the estimated direction of a known world vector
(a rotation axis scaled by the sine of the angle between them), fed back through a PI law onto the gyro,

    e = d_meas x d_est (+ the heading error about the world vertical, with the magnetometer)
    omega = gyro + kp * e + b,    b += ki * e * dt  (each axis within bias_max)
    q_dot = 0.5 * q (x) (0, omega)

so that, unlike Madgwick's fixed slew rate, a small error is corrected in proportion (time constant 1 / kp) and
the integral learns whatever gyro bias the vehicle's observer left. Signs in our frames: world down (0, 0, 1) seen
from the body is the third row of R(q), d_est = (2(xz - wy), 2(yz + wx), 1 - 2(x^2 + y^2)); the accelerometer
reads the reaction to gravity, so the measured down is d_meas = -a / |a| (as in ``madgwick``).

Heading (MARG), as PX4 does it rather than with a second cross product: the field rotated into the world, its
horizontal direction atan2(h_y, h_x) is the heading error in the filter's magnetic frame (0 when the estimate is
right; positive when the estimated yaw is too large), corrected about the world vertical with its own gain
``k_mag``: e_mag = R^T (0, 0, -err). Tilt then never depends on the magnetometer.

Gains (parameters): ATT_MAHONY_KP (PX4's ATT_W_ACC), ATT_MAHONY_KI (PX4's ATT_W_GYRO_BIAS: here the filter's own
integral; the vehicle's gyro-bias observer keeps ATT_W_GYRO_BIAS), ATT_MAHONY_KMAG (PX4's ATT_W_MAG), ATT_BIAS_MAX.
Start-up (averaging for ATT_INIT_TIME), north (ATT_MAG_DECL) and outputs are ``QuaternionFilter``'s.
"""

from __future__ import annotations

from math import atan2, sqrt
from typing import TYPE_CHECKING, Final

from autopilot.estimation.quaternion_filter import DEG, QuaternionFilter

if TYPE_CHECKING:
    from autopilot.core.params import Params

_INF: Final = float("inf")
SPIN_RATE_MAX_RAD_S = 0.175  # above this body rate the bias is not learned (PX4's attitude_estimator_q)


class Mahony(QuaternionFilter):
    """PI complementary filter. ``kp`` (rad/s per unit of sin(error)), ``ki`` (rad/s^2 per unit), ``k_mag``
    (rad/s per rad of heading error), ``bias_max`` (rad/s, per axis of the integral)."""

    def __init__(self, kp: float = 0.2, ki: float = 0.1, k_mag: float = 0.1, bias_max: float = 0.2,
                 use_mag: bool = False, init_time: float = 0.0, declination: float = 0.0) -> None:
        self.set_gains(kp, ki, k_mag, bias_max)
        self.bias = (0.0, 0.0, 0.0)
        super().__init__(use_mag, init_time, declination)

    @classmethod
    def from_params(cls, params: Params) -> Mahony:
        """The plug-in factory (slot attitude_estimator, name mahony)."""
        return cls(params["ATT_MAHONY_KP"], params["ATT_MAHONY_KI"], params["ATT_MAHONY_KMAG"], params["ATT_BIAS_MAX"],
                   bool(params["ATT_USE_MAG"]), params["ATT_INIT_TIME"], params["ATT_MAG_DECL"] * DEG)

    def params_updated(self, params: Params) -> None:
        self.set_gains(params["ATT_MAHONY_KP"], params["ATT_MAHONY_KI"], params["ATT_MAHONY_KMAG"],
                       params["ATT_BIAS_MAX"])
        self.use_mag = bool(params["ATT_USE_MAG"])
        self.init_time = max(0.0, float(params["ATT_INIT_TIME"]))
        self.set_declination(params["ATT_MAG_DECL"] * DEG)

    def set_gains(self, kp: float, ki: float, k_mag: float, bias_max: float) -> None:
        values = (kp, ki, k_mag, bias_max)
        if not all(v >= 0.0 and v < _INF for v in values):
            raise ValueError(f"Mahony gains must be finite and >= 0: {values!r}")
        self.kp, self.ki, self.k_mag, self.bias_max = map(float, values)

    def _on_reset(self, given: bool) -> None:
        # A new start forgets the learned bias too: it belonged to the attitude error of the old estimate.
        self.bias = (0.0, 0.0, 0.0)

    def update_imu(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float) -> bool:
        """Gyro (rad/s, FRD) and accelerometer specific force (any unit, FRD) over ``dt`` seconds."""
        n = ax * ax + ay * ay + az * az
        if not (0.0 < n < _INF and dt > 0.0):
            self.refused += 1
            return False
        if not self._aligned:
            return self._average(ax, ay, az, None, dt)
        ex, ey, ez = self._accel_error(ax, ay, az, n)
        return self._step(gx, gy, gz, ex, ey, ez, dt)

    def update_marg(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float,
                    mx: float, my: float, mz: float, dt: float) -> bool:
        """As ``update_imu`` plus the magnetometer (any unit, FRD) for heading."""
        n = ax * ax + ay * ay + az * az
        nm = mx * mx + my * my + mz * mz
        if not (0.0 < n < _INF and 0.0 < nm < _INF and dt > 0.0):
            self.refused += 1
            return False
        if not self._aligned:
            return self._average(ax, ay, az, (mx, my, mz), dt)
        ex, ey, ez = self._accel_error(ax, ay, az, n)
        w, x, y, z = self._q
        # The field in the world: rows 0 and 1 of R(q) applied to the body reading.
        hx = (1.0 - 2.0 * (y * y + z * z)) * mx + 2.0 * (x * y - w * z) * my + 2.0 * (x * z + w * y) * mz
        hy = 2.0 * (x * y + w * z) * mx + (1.0 - 2.0 * (x * x + z * z)) * my + 2.0 * (y * z - w * x) * mz
        if hx * hx + hy * hy > 0.0:  # a field straight down has no heading to give
            err = atan2(hy, hx)
            k = -self.k_mag * err
            # R^T (0, 0, k): the world vertical seen from the body, the third row of R, times k.
            ex += k * 2.0 * (x * z - w * y)
            ey += k * 2.0 * (y * z + w * x)
            ez += k * (1.0 - 2.0 * (x * x + y * y))
        return self._step(gx, gy, gz, ex, ey, ez, dt)

    def _accel_error(self, ax: float, ay: float, az: float, n: float) -> tuple[float, float, float]:
        """kp * (d_meas x d_est): the accelerometer's correction rate (rad/s, body)."""
        n = -1.0 / sqrt(n)
        mx, my, mz = ax * n, ay * n, az * n  # measured down
        w, x, y, z = self._q
        vx, vy, vz = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)  # estimated down
        kp = self.kp
        return kp * (my * vz - mz * vy), kp * (mz * vx - mx * vz), kp * (mx * vy - my * vx)

    def _step(self, gx: float, gy: float, gz: float, ex: float, ey: float, ez: float, dt: float) -> bool:
        ki = self.ki
        bx, by, bz = self.bias
        # The integral of the whole correction (kp included: ATT_MAHONY_KI per unit of it, as PX4's bias), learned
        # only while turning slowly (PX4's 10 deg/s): a fast turn's error is the filter's lag, not a bias.
        if ki > 0.0 and gx * gx + gy * gy + gz * gz < SPIN_RATE_MAX_RAD_S * SPIN_RATE_MAX_RAD_S:
            lim = self.bias_max
            bx = min(max(bx + ki * ex * dt, -lim), lim)
            by = min(max(by + ki * ey * dt, -lim), lim)
            bz = min(max(bz + ki * ez * dt, -lim), lim)
        wx, wy, wz = gx + ex + bx, gy + ey + by, gz + ez + bz
        w, x, y, z = self._q
        h = 0.5 * dt
        w2 = w - h * (x * wx + y * wy + z * wz)
        x2 = x + h * (w * wx + y * wz - z * wy)
        y2 = y + h * (w * wy - x * wz + z * wx)
        z2 = z + h * (w * wz + x * wy - y * wx)
        n = w2 * w2 + x2 * x2 + y2 * y2 + z2 * z2
        if not 0.0 < n < _INF:  # NaN or inf in the gyro
            self.refused += 1
            return False
        n = 1.0 / sqrt(n)
        self._q = (w2 * n, x2 * n, y2 * n, z2 * n)
        self.bias = (bx, by, bz)
        return True
