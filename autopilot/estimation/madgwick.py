"""Madgwick attitude filter (x-io's gradient-descent AHRS), IMU and MARG variants, in our frames.

Frames: body FRD, world NED; the quaternion (w, x, y, z) rotates body vectors into NED, so the gyro
integrates as ``q_dot = 0.5 * q (x) (0, gyro)``.

Signs. Madgwick's correction asks: which attitude makes a known world direction, seen from the body,
match what a sensor measures? We use world "down" (0, 0, 1) in NED. An accelerometer at rest measures
the reaction to gravity, which points *up* -- level, it reads (0, 0, -9.81) -- so the measured down
direction in the body is ``-accel / |accel|``: every update negates the accelerometer. The magnetometer
needs no sign change: the field itself points north and (in the northern hemisphere) down, and, as in
Madgwick's paper, the reference is the measured field rotated into the world and flattened onto the
north axis, ``b = (|h_xy|, 0, h_z)``, which holds in NED as written for any z-vertical frame.

Start-up, north and the outputs are ``quaternion_filter.QuaternionFilter``'s, shared with Mahony and VQF;
this module is the correction step and its gain.

Start-up. A filter started at identity spends seconds (at the usual gain) swinging to the true tilt,
so the first ``init_time`` seconds of samples are averaged instead (the vehicle is still then -- the
gyro calibration needs that too) and the attitude is set from the mean: roll and pitch from the
accelerometer, yaw from the tilt-compensated magnetometer if ``update_marg`` brought samples. With
``init_time == 0`` the first sample sets it. ``reset(q)`` instead starts from a given attitude (an
in-flight restart, where averaging would be wrong) and, when ``beta_init`` is given, runs the higher
gain for ``init_time`` seconds so that a poor guess is pulled in quickly.

North. The magnetometer finds magnetic north; ``declination`` (rad, east positive) turns every output
(and the attitude given to ``reset`` or ``set_yaw``) to true north, so that yaw agrees with a GPS or
simulator frame. Inside, the filter keeps the magnetic frame: gravity is the same in both, so only the
outputs pay for the rotation. Without a magnetometer (or with a motion-capture frame, whose "north" is
its own x axis) heading is whatever ``set_yaw`` or ``reset`` last said, 0 at start-up.

Refusals. A sample with a NaN or inf, a zero accelerometer (what a dead I2C read returns; it cannot be
normalised), a zero magnetometer in MARG, or a non-positive dt leaves the state unchanged, is counted
in ``refused`` and returns False.

Cost. The updates are written out in scalar floats with the constant factor 2 of the gradient dropped
(the step is normalised, so a scale does not matter): ~1.5 us (IMU) per call here, see
tools/bench/bench_madgwick.py.
"""

from __future__ import annotations

from math import sqrt
from typing import TYPE_CHECKING, Final

from autopilot.core.frames import euler_from_quaternion, quaternion_from_euler
from autopilot.estimation.quaternion_filter import DEG, QuaternionFilter, _about_down, attitude_from_vectors

if TYPE_CHECKING:
    from autopilot.core.params import Params

# Older imports name these here.
__all__ = ["Madgwick", "QuaternionFilter", "_about_down", "attitude_from_vectors", "euler_from_quaternion",
           "quaternion_from_euler"]

_INF: Final = float("inf")


class Madgwick(QuaternionFilter):
    """Madgwick filter. ``beta`` (rad/s) is the slew rate of the correction: it turns the attitude toward
    what the accelerometer (and magnetometer) say at 2*beta rad/s, whatever the size of the error."""

    def __init__(self, beta: float = 0.03, use_mag: bool = False, beta_init: float | None = None,
                 init_time: float = 0.0, declination: float = 0.0) -> None:
        self.use_mag = bool(use_mag)
        self._boost_left = 0.0
        self.set_beta(beta, beta_init, init_time)
        self.set_declination(declination)
        self.refused = 0
        self.reset()

    @classmethod
    def from_params(cls, params: Params) -> Madgwick:
        """The plug-in factory (slot attitude_estimator, name madgwick): ATT_BETA, ATT_BETA_INIT, ATT_INIT_TIME,
        ATT_USE_MAG, ATT_MAG_DECL from the parameter table."""
        return cls(params["ATT_BETA"], bool(params["ATT_USE_MAG"]), params["ATT_BETA_INIT"], params["ATT_INIT_TIME"],
                   params["ATT_MAG_DECL"] * DEG)

    def params_updated(self, params: Params) -> None:
        self.set_beta(params["ATT_BETA"], params["ATT_BETA_INIT"], params["ATT_INIT_TIME"])
        self.use_mag = bool(params["ATT_USE_MAG"])
        self.set_declination(params["ATT_MAG_DECL"] * DEG)

    def set_beta(self, beta: float, beta_init: float | None = None, init_time: float | None = None) -> None:
        """Change the gains; takes effect on the next update (an ongoing high-gain period keeps going)."""
        self.beta = float(beta)
        self.beta_init = None if beta_init is None else float(beta_init)
        if init_time is not None:
            self.init_time = max(0.0, float(init_time))
        # (one condition, not a stored bool: mypy narrows beta_init only on the test itself)
        self._gain = self.beta_init if self._boost_left > 0.0 and self.beta_init is not None else self.beta

    def _on_reset(self, given: bool) -> None:
        # Restarted from a given attitude: the higher gain for init_time seconds pulls a poor guess in quickly.
        self._boost_left = self.init_time if given and self.beta_init is not None else 0.0
        self._gain = self.beta_init if self._boost_left > 0.0 and self.beta_init is not None else self.beta

    # --- the filter ------------------------------------------------------------------------------

    def update_imu(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float) -> bool:
        """Gyro (rad/s, FRD) and accelerometer specific force (any unit, FRD) over ``dt`` seconds."""
        n = ax * ax + ay * ay + az * az
        if not (0.0 < n < _INF and dt > 0.0):
            self.refused += 1
            return False
        if not self._aligned:
            return self._average(ax, ay, az, None, dt)
        # Measured down direction in the body: minus the normalised specific force.
        n = -1.0 / sqrt(n)
        w, x, y, z = self._q
        # Objective: world down seen from the body, minus the measurement.
        f1 = 2.0 * (x * z - w * y) - ax * n
        f2 = 2.0 * (w * x + y * z) - ay * n
        f3 = 1.0 - 2.0 * (x * x + y * y) - az * n
        # Its gradient J^T f, halved.
        sw = x * f2 - y * f1
        sx = z * f1 + w * f2 - 2.0 * x * f3
        sy = z * f2 - w * f1 - 2.0 * y * f3
        sz = x * f1 + y * f2
        # The step below is repeated in update_marg rather than shared: a call costs a tenth of the update.
        k = sw * sw + sx * sx + sy * sy + sz * sz
        # A zero gradient means the attitude already fits the measurement exactly.
        k = self._gain * dt / sqrt(k) if k > 0.0 else 0.0
        h = 0.5 * dt
        w2 = w - h * (x * gx + y * gy + z * gz) - k * sw
        x2 = x + h * (w * gx + y * gz - z * gy) - k * sx
        y2 = y + h * (w * gy - x * gz + z * gx) - k * sy
        z2 = z + h * (w * gz + x * gy - y * gx) - k * sz
        n = w2 * w2 + x2 * x2 + y2 * y2 + z2 * z2
        # NaN or inf in the gyro, or an absurd dt, shows up here.
        if not 0.0 < n < _INF:
            self.refused += 1
            return False
        n = 1.0 / sqrt(n)
        self._q = (w2 * n, x2 * n, y2 * n, z2 * n)
        if self._boost_left > 0.0:
            self._count_boost(dt)
        return True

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
        n = -1.0 / sqrt(n)
        nm = 1.0 / sqrt(nm)
        mx *= nm
        my *= nm
        mz *= nm
        w, x, y, z = self._q
        # The rotation matrix body->NED, entry by entry.
        xx, yy, zz = x * x, y * y, z * z
        r00, r11, r22 = 1.0 - 2.0 * (yy + zz), 1.0 - 2.0 * (xx + zz), 1.0 - 2.0 * (xx + yy)
        r01, r10 = 2.0 * (x * y - w * z), 2.0 * (x * y + w * z)
        r02, r20 = 2.0 * (x * z + w * y), 2.0 * (x * z - w * y)
        r12, r21 = 2.0 * (y * z - w * x), 2.0 * (y * z + w * x)
        # The field in the world; the reference keeps its vertical part and puts the horizontal on north.
        hx = r00 * mx + r01 * my + r02 * mz
        hy = r10 * mx + r11 * my + r12 * mz
        c = r20 * mx + r21 * my + r22 * mz
        a = sqrt(hx * hx + hy * hy)
        # Objective: the references (down, and the field (a, 0, c)) seen from the body, minus the measurements.
        f1 = r20 - ax * n
        f2 = r21 - ay * n
        f3 = r22 - az * n
        f4 = a * r00 + c * r20 - mx
        f5 = a * r01 + c * r21 - my
        f6 = a * r02 + c * r22 - mz
        # Half the gradient J^T f; the field's vertical part c works through the same terms as gravity.
        g1, g2, g3 = f1 + c * f4, f2 + c * f5, f3 + c * f6
        sw = x * g2 - y * g1 + a * (y * f6 - z * f5)
        sx = z * g1 + w * g2 - 2.0 * x * g3 + a * (y * f5 + z * f6)
        sy = z * g2 - w * g1 - 2.0 * y * g3 + a * (x * f5 + w * f6 - 2.0 * y * f4)
        sz = x * g1 + y * g2 + a * (x * f6 - w * f5 - 2.0 * z * f4)
        k = sw * sw + sx * sx + sy * sy + sz * sz
        k = self._gain * dt / sqrt(k) if k > 0.0 else 0.0
        h = 0.5 * dt
        w2 = w - h * (x * gx + y * gy + z * gz) - k * sw
        x2 = x + h * (w * gx + y * gz - z * gy) - k * sx
        y2 = y + h * (w * gy - x * gz + z * gx) - k * sy
        z2 = z + h * (w * gz + x * gy - y * gx) - k * sz
        n = w2 * w2 + x2 * x2 + y2 * y2 + z2 * z2
        if not 0.0 < n < _INF:
            self.refused += 1
            return False
        n = 1.0 / sqrt(n)
        self._q = (w2 * n, x2 * n, y2 * n, z2 * n)
        if self._boost_left > 0.0:
            self._count_boost(dt)
        return True

    def _count_boost(self, dt: float) -> None:
        self._boost_left -= dt
        if self._boost_left < 0.5 * dt:
            self._boost_left = 0.0
            self._gain = self.beta

