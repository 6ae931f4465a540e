"""In-flight gyro-bias learning: a small Mahony complementary filter whose only output is the gyro bias.

Why. The ground calibration (``gyro_cal``) measures the bias once, still. A bias that changes afterwards
(temperature, a knock, a failing chip; MAV_CMD_INJECT_FAILURE's gyro WRONG adds 0.1 rad/s) turns the
attitude estimate at that rate, and the Madgwick correction, a slew of 2*ATT_BETA = 0.03 rad/s, cannot
follow anything faster: the estimate runs away and the vehicle with it (93 m in 20 s at 2.5 m, measured).

Why not inside the Madgwick filter. In flight its accelerometer is compensated by the position estimate's
acceleration (ATT_ACC_COMP), which is itself built on the attitude: what is left is the estimated gravity
tilted by the position filter's accelerometer-bias state, so the tilt error reaches the filter only through
that slow state. An integral (Madgwick's zeta, PX4's ATT_W_GYRO_BIAS) on that lagged signal, with no real
proportional term beside it (the step is normalised), oscillated and diverged at every gain tried (0.3-3).
So the bias is learned here, from the raw accelerometer and the magnetometer, with a PI loop of its own:

    e  = v_meas x v_est          (accelerometer: the down direction; magnetometer: heading only)
    q' = 0.5 q (x) (w - b + kp e),    b. = ki e

``kp`` and ``ki`` come from one natural frequency (ATT_W_GYRO_BIAS, rad/s) with damping 1: kp = 2 wn,
ki = wn^2. A multirotor's raw accelerometer reads the thrust axis, not gravity, while it accelerates: it is a
tilt reference only on average over a flight whose velocity comes back to where it was -- a position hold, a
closed square -- not in a sustained lean (the paper's 10 degree roll step would be learned as a bias). So the
caller learns only while a position-controlled mode holds a valid position (or the vehicle is still on the
ground) and otherwise passes ``learn=False``: the accelerometer's part is frozen and the observer takes its tilt
from the attitude it is given (``sync(q, keep_heading=True)``), while the compass goes on correcting its own
heading and learning the bias about the vertical (a compass needs no position mode); when learning resumes, the
first ``SETTLE_S`` seconds correct the attitude only (the proportional term, time constant 1/kp), so that the
attitude it was given -- the Madgwick filter's, which may be degrees off -- is not learned as a bias.
Samples whose norm is off g by more than ``accel_tol`` (a fraction) are left out of the accelerometer term.
The learned bias is clamped to ``bias_max`` (ATT_BIAS_MAX) a side.

Consistency. The observer's attitude is an independent one, locked to the raw accelerometer and the
magnetometer. When it has learned for ``TRUST_S`` seconds in a row and the Madgwick filter's attitude
tilts differently from it by more than ``REALIGN_DEG`` for ``REALIGN_S`` seconds (``inconsistent``), the caller
realigns the Madgwick filter onto it, heading too (a gyro bias runs the heading off as far as the tilt, and
realigning the tilt alone still flew the vehicle off on the wrong heading). Under ATT_ACC_COMP that filter
cannot correct a tilt error by itself in flight (the position filter's accelerometer-bias state absorbs it),
and a gyro bias that ran it 25 degrees off before being learned leaves it there, flying the vehicle away at
6 m/s (measured). A healthy flight's
difference stays within a few degrees (the square's corners lean the raw accelerometer by up to 11 degrees
for a second, which the observer follows at its time constant of 1/kp = 2 s).

Deadband. What the vehicle takes off the gyro is ``correction``: on x and y the learned bias less
``DEADBAND_RAD_S`` a side (zero within it). The Madgwick filter's accelerometer step already follows a tilt
bias smaller than that, and the raw accelerometer's wander in a hold moves the learned bias by a few mrad/s: so
a healthy gyro's tilt is not touched, and a bias beyond the slew is taken off down to what the slew can carry.
Not on z once the magnetometer has taught it (``MAG_TRUST_S`` of learning on samples with a field): the
Madgwick filter's heading correction is only the share of its normalised step that the heading error wins
against the accelerometer's noise, on the 100 Hz compass samples of the 250 Hz loop -- about 0.006 rad/s in
flight (its heading began to run off when the simulated z drift passed that) --, well under the deadband, while
the MPU-6050's z drift on a warming board (0.08 deg/s per C over 12 C) reaches 0.01-0.02 rad/s: the heading ran
25 deg off the compass in 250 s after calibration and 60 deg off uncalibrated, with this observer's own heading
within a few degrees of the compass and its z bias within ~2 mrad/s of the simulated one, never taken off. PX4's
estimators likewise take the whole learned z bias off (EKF2's delta-angle bias, attitude_estimator_q's gyro
bias). The z bias the compass teaches is low-passed at wn (a few mrad/s of wander), against which a deadband buys
nothing. Without a magnetometer the heading bias is unobservable and z keeps the deadband.

Cost: ~2 us per IMU sample, scalar floats.
"""

from __future__ import annotations

from math import acos, cos, degrees, sin, sqrt

from autopilot.core.frames import GRAVITY_M_S2, euler_from_quaternion, qmul

_INF = float("inf")
DEADBAND_RAD_S = 0.02
SETTLE_S = 2.0
TRUST_S = 3.0
REALIGN_DEG = 10.0
REALIGN_S = 1.0
# Turning about the vertical faster than TURN_RAD_S (mission and offboard yaw turns run at ~0.8 rad/s, PX4's
# MPC_YAWRAUTO_MAX), and for TURN_HOLD_S after, nothing is learned: the gyro's scale error (up to 3 % on an
# MPU-6050: 5 deg over a 180 deg turn) is then the heading error the compass sees, and learned it came back as a
# false z bias of 0.01 rad/s after every turn (offboard 90 deg yaw steps swung the heading +-4 deg, measured). The
# proportional term still pulls the heading in. A gyro fault's bias (0.1 rad/s, clamped at ATT_BIAS_MAX) stays
# under the rate and is learned.
TURN_RAD_S = 0.3
TURN_HOLD_S = 3.0
MAG_TRUST_S = 5.0  # summed over the samples that carried a field: about 12 s of a 250 Hz loop with a 100 Hz compass


class GyroBiasObserver:
    """The gyro bias (rad/s, body FRD) a PI complementary filter on the raw accelerometer and magnetometer finds."""

    def __init__(self, wn: float = 0.25, bias_max: float = 0.2, accel_tol: float = 0.15) -> None:
        self.configure(wn, bias_max, accel_tol)
        self.reset()

    def configure(self, wn: float, bias_max: float, accel_tol: float | None = None) -> None:
        """``wn`` (rad/s, 0: off) sets kp = 2 wn and ki = wn^2; ``bias_max`` (rad/s) clamps each axis."""
        self.wn = max(0.0, float(wn))
        self._kp, self._ki = 2.0 * self.wn, self.wn * self.wn
        self.bias_max = max(0.0, float(bias_max))
        if accel_tol is not None:
            self.accel_tol = float(accel_tol)
        m = self.bias_max
        b = getattr(self, "bias", (0.0, 0.0, 0.0))
        self.bias = tuple(min(max(v, -m), m) for v in b)

    def reset(self, q: tuple[float, float, float, float] | None = None) -> None:
        """Start over from attitude ``q`` (body->NED), with no bias; None: not started (``start`` later)."""
        self.bias = (0.0, 0.0, 0.0)
        self._q = q
        self._settle = SETTLE_S
        self._learnt_s = 0.0
        self._off_s = 0.0
        self._mag_learnt_s = 0.0
        self._turn_s = 0.0

    def sync(self, q: tuple[float, float, float, float], keep_heading: bool = False) -> None:
        """Take the attitude ``q`` (body->NED) as the observer's own, keeping the bias learned; settle again.
        ``keep_heading``: take only its tilt and keep this observer's own heading (which the compass goes on
        teaching while the tilt is not learned)."""
        o = self._q
        if keep_heading and o is not None:
            half = 0.5 * (euler_from_quaternion(o)[2] - euler_from_quaternion(q)[2])
            q = qmul((cos(half), 0.0, 0.0, sin(half)), q)  # turned about the world's down axis onto our heading
        self._q = q
        self._settle = SETTLE_S

    @property
    def correction(self) -> tuple[float, float, float]:
        """The bias to take off the gyro (rad/s, FRD): on x and y the learned bias beyond the deadband; on z the
        whole of it once the magnetometer has taught it for MAG_TRUST_S (else beyond the deadband too)."""
        d = DEADBAND_RAD_S
        bx, by, bz = self.bias
        return (bx - d if bx > d else bx + d if bx < -d else 0.0, by - d if by > d else by + d if by < -d else 0.0,
                bz if self._mag_learnt_s >= MAG_TRUST_S else bz - d if bz > d else bz + d if bz < -d else 0.0)

    @property
    def attitude(self) -> tuple[float, float, float, float] | None:
        """The observer's own attitude, body->NED (the magnetometer's frame)."""
        return self._q

    def inconsistent(self, q: tuple[float, float, float, float], dt: float) -> float:
        """Compare another filter's attitude ``q`` (same frame) with this one's, every sample: the angle between
        their tilts (deg) once they have differed by more than REALIGN_DEG for REALIGN_S while this one is trusted
        (learned for TRUST_S), else 0."""
        o = self._q
        if o is None or self._learnt_s < TRUST_S:
            self._off_s = 0.0
            return 0.0
        # The angle between the two down directions seen from the body (the third rows of R).
        a = (2.0 * (o[1] * o[3] - o[0] * o[2]), 2.0 * (o[0] * o[1] + o[2] * o[3]), 1.0 - 2.0 * (o[1] ** 2 + o[2] ** 2))
        b = (2.0 * (q[1] * q[3] - q[0] * q[2]), 2.0 * (q[0] * q[1] + q[2] * q[3]), 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2))
        dot = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / sqrt((a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
                                                               * (b[0] ** 2 + b[1] ** 2 + b[2] ** 2))
        angle = degrees(acos(max(-1.0, min(1.0, dot))))
        self._off_s = self._off_s + dt if angle > REALIGN_DEG else 0.0
        if self._off_s >= REALIGN_S:
            self._off_s = 0.0
            return angle
        return 0.0

    @property
    def started(self) -> bool:
        return self._q is not None

    def update(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float,
               mag: tuple[float, float, float] | None = None, learn: bool = True) -> bool:
        """One IMU sample (gyro rad/s after the ground calibration, accelerometer m/s^2, FRD); ``mag`` (any unit)
        corrects heading when given. Not ``learn``: the accelerometer neither corrects nor teaches (the caller
        gives the tilt with ``sync(q, keep_heading=True)``), the compass goes on correcting the heading and, once
        it has taught for MAG_TRUST_S, learning the bias about the vertical: a warming gyro's z drift does not
        wait for a position mode. False, and no change, for a bad sample or before ``reset(q)``."""
        if self._q is None or self.wn <= 0.0 or not dt > 0.0:
            return False
        w, x, y, z = self._q
        # Estimated down in the body: the third row of R (body->NED), i.e. R^T (0, 0, 1).
        dx = 2.0 * (x * z - w * y)
        dy = 2.0 * (w * x + y * z)
        dz = 1.0 - 2.0 * (x * x + y * y)
        ex = ey = ez = 0.0
        taught = False
        n = ax * ax + ay * ay + az * az
        if learn and n > 0.0 and abs(sqrt(n) - GRAVITY_M_S2) <= self.accel_tol * GRAVITY_M_S2:
            r = -1.0 / sqrt(n)
            mx_, my_, mz_ = ax * r, ay * r, az * r  # measured down
            ex, ey, ez = my_ * dz - mz_ * dy, mz_ * dx - mx_ * dz, mx_ * dy - my_ * dx
        if mag is not None:
            hx, hy, hz = mag
            nm = hx * hx + hy * hy + hz * hz
            if nm > 0.0:
                # The field with its down part removed (in the body) against the estimated north in the body: the
                # heading error, about the down axis only, so a bad field cannot tilt the attitude.
                r = 1.0 / sqrt(nm)
                hx, hy, hz = hx * r, hy * r, hz * r
                c = hx * dx + hy * dy + hz * dz
                px, py, pz = hx - c * dx, hy - c * dy, hz - c * dz
                # North in the body: the first row of R.
                nx = 1.0 - 2.0 * (y * y + z * z)
                ny = 2.0 * (x * y - w * z)
                nz = 2.0 * (x * z + w * y)
                h = sqrt(px * px + py * py + pz * pz)
                if h > 0.05:
                    # Magnetic north is where the horizontal field points; the filter's frame is the magnetic one.
                    s = ((py * nz - pz * ny) * dx + (pz * nx - px * nz) * dy + (px * ny - py * nx) * dz) / h
                    ex, ey, ez = ex + s * dx, ey + s * dy, ez + s * dz
                    taught = True
        if not -_INF < ex + ey + ez + gx + gy + gz < _INF:
            return False
        bx, by, bz = self.bias
        if abs((gx - bx) * dx + (gy - by) * dy + (gz - bz) * dz) > TURN_RAD_S:
            self._turn_s = TURN_HOLD_S
        elif self._turn_s > 0.0:
            self._turn_s -= dt
        if learn and self._settle > 0.0:
            self._settle -= dt
        elif self._turn_s > 0.0:
            pass
        elif learn or (taught and self._mag_learnt_s >= MAG_TRUST_S):
            # Not learn: (ex, ey, ez) is the compass's term alone, about the vertical.
            if learn:
                self._learnt_s += dt
            if taught:
                self._mag_learnt_s += dt
            ki, m = self._ki * dt, self.bias_max
            bx, by, bz = self.bias
            self.bias = (min(max(bx - ki * ex, -m), m), min(max(by - ki * ey, -m), m), min(max(bz - ki * ez, -m), m))
        bx, by, bz = self.bias
        kp = self._kp
        px, py, pz = gx - bx + kp * ex, gy - by + kp * ey, gz - bz + kp * ez
        h = 0.5 * dt
        w2 = w - h * (x * px + y * py + z * pz)
        x2 = x + h * (w * px + y * pz - z * py)
        y2 = y + h * (w * py - x * pz + z * px)
        z2 = z + h * (w * pz + x * py - y * px)
        n = 1.0 / sqrt(w2 * w2 + x2 * x2 + y2 * y2 + z2 * z2)
        self._q = (w2 * n, x2 * n, y2 * n, z2 * n)
        return True
