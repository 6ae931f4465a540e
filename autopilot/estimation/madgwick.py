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

from math import atan2, cos, sin, sqrt

from autopilot.core.frames import euler_from_quaternion, qmul, quaternion_from_euler
from autopilot.core.messages import AttitudeEstimate

_INF = float("inf")


def _about_down(angle: float) -> tuple[float, float, float, float]:
    """Rotation by ``angle`` about the world's down axis (a heading change, clockwise from above)."""
    return (cos(0.5 * angle), 0.0, 0.0, sin(0.5 * angle))


def attitude_from_vectors(
    ax: float, ay: float, az: float, mag: tuple[float, float, float] | None = None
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


class Madgwick:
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

    def set_beta(self, beta: float, beta_init: float | None = None, init_time: float | None = None) -> None:
        """Change the gains; takes effect on the next update (an ongoing high-gain period keeps going)."""
        self.beta = float(beta)
        self.beta_init = None if beta_init is None else float(beta_init)
        if init_time is not None:
            self.init_time = max(0.0, float(init_time))
        boosting = self._boost_left > 0.0 and self.beta_init is not None
        self._gain = self.beta_init if boosting else self.beta

    def set_declination(self, declination: float) -> None:
        """Magnetic declination, rad, east positive: true yaw = magnetic yaw + declination."""
        self.declination = float(declination)
        self._decl = None if self.declination == 0.0 else _about_down(self.declination)

    def reset(self, q: tuple[float, float, float, float] | None = None) -> None:
        """Forget the attitude. With ``q`` None, the next ``init_time`` seconds of samples set it (the
        vehicle must be still); with ``q`` given, filtering restarts from it at once, at the higher gain
        ``beta_init`` for ``init_time`` seconds when ``beta_init`` is set."""
        self._sum = [0.0, 0.0, 0.0]
        self._mag_sum = [0.0, 0.0, 0.0]
        self._n_mag = 0
        self._init_left = self.init_time
        if q is None:
            self._q = (1.0, 0.0, 0.0, 0.0)
            self._aligned = False
            self._boost_left = 0.0
        else:
            if self._decl is not None:
                q = qmul(_about_down(-self.declination), q)
            w, x, y, z = q
            r = 1.0 / sqrt(w * w + x * x + y * y + z * z)
            self._q = (w * r, x * r, y * r, z * r)
            self._aligned = True
            self._boost_left = self.init_time if self.beta_init is not None else 0.0
        self._gain = self.beta_init if self._boost_left > 0.0 else self.beta

    # --- the filter ------------------------------------------------------------------------------

    def update(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float,
               mag: tuple[float, float, float] | None = None) -> bool:
        """One step; MARG when ``use_mag`` and a magnetometer sample is given, IMU otherwise."""
        if mag is not None and self.use_mag:
            return self.update_marg(gx, gy, gz, ax, ay, az, mag[0], mag[1], mag[2], dt)
        return self.update_imu(gx, gy, gz, ax, ay, az, dt)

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

    def _count_boost(self, dt: float) -> None:
        self._boost_left -= dt
        if self._boost_left < 0.5 * dt:
            self._boost_left = 0.0
            self._gain = self.beta

    def _average(self, ax, ay, az, mag, dt) -> bool:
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
        return AttitudeEstimate(timestamp_s, w, x, y, z, roll, pitch, yaw, p, q, r)
