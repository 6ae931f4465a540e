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

``TiltMonitor`` (below) judges the attitude flown on against the motion capture fixes' motion instead, which holds
while the vehicle accelerates; engaged by a large error it learns a stepped bias in seconds and sets ``fault`` here,
so that the compass's term runs faster.
"""

from __future__ import annotations

from math import acos, cos, degrees, exp, sin, sqrt

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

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
# With ``fault`` set (the tilt monitor found the gyro stepped; the accelerometer's term is then off), the compass's
# term runs at FAULT_GAIN times wn: a 0.1 rad/s step about the vertical ran the heading 6 deg/s off, 45 deg before
# the compass at 0.25 rad/s had taught it; at 1 rad/s the heading stays within about 10 deg.
FAULT_GAIN = 4.0


@mypyc_attr(serializable=True)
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
        self.fault = False  # the gyro is known to have stepped (TiltMonitor engaged): see FAULT_GAIN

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
                bz if self._mag_learnt_s >= MAG_TRUST_S or self.fault else bz - d if bz > d else bz + d if bz < -d
                else 0.0)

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
        fault = self.fault
        if fault:
            pass  # a stepped gyro's bias is no scale error: learned turning or not
        elif abs((gx - bx) * dx + (gy - by) * dy + (gz - bz) * dz) > TURN_RAD_S:
            self._turn_s = TURN_HOLD_S
        elif self._turn_s > 0.0:
            self._turn_s -= dt
        if learn and self._settle > 0.0:
            self._settle -= dt
        elif self._turn_s > 0.0:
            pass
        elif learn or (taught and (self._mag_learnt_s >= MAG_TRUST_S or fault)):
            # Not learn: (ex, ey, ez) is the compass's term alone, about the vertical.
            if learn:
                self._learnt_s += dt
            if taught:
                self._mag_learnt_s += dt
            ki, m = self._ki * dt * (FAULT_GAIN * FAULT_GAIN if fault and not learn else 1.0), self.bias_max
            bx, by, bz = self.bias
            self.bias = (min(max(bx - ki * ex, -m), m), min(max(by - ki * ey, -m), m), min(max(bz - ki * ez, -m), m))
        bx, by, bz = self.bias
        kp = self._kp * (FAULT_GAIN if fault and not learn else 1.0)
        px, py, pz = gx - bx + kp * ex, gy - by + kp * ey, gz - bz + kp * ez
        h = 0.5 * dt
        w2 = w - h * (x * px + y * py + z * pz)
        x2 = x + h * (w * px + y * pz - z * py)
        y2 = y + h * (w * py - x * pz + z * px)
        z2 = z + h * (w * pz + x * py - y * px)
        n = 1.0 / sqrt(w2 * w2 + x2 * x2 + y2 * y2 + z2 * z2)
        self._q = (w2 * n, x2 * n, y2 * n, z2 * n)
        return True


# --- the attitude flown on, judged against the position fixes' motion ------------------------------------------------

MONITOR_SUB_S = 0.25  # one measurement: the mean specific force over this long against the velocity change
MONITOR_WINDOW = 4  # sub-windows judged together (1 s): a healthy flight's error stays within 3.8 deg (measured)
FAULT_DEG = 8.0  # ... for MONITOR_FAULT_HOLD judgements in a row (0.5 s): the attitude is wrong
MONITOR_FAULT_HOLD = 2
FIT_SUBS = 8  # at a detection, the error's growth fitted over the last 2 s: the bias that made it
# Engaged, each sub-window's error corrects the attitude and teaches the bias as a PI loop of natural frequency
# 0.7 rad/s, damping 1 (kp = 1.4 /s, ki = 0.49 /s^2, as ENGAGED_P = kp T and ENGAGED_I = ki T^2 per sub-window):
# fast enough to follow what is left of a step after the fit, slow enough that a sub-window's noise (2 deg) moves
# the attitude by 0.7 deg and the bias by 4 mrad/s.
ENGAGED_P = 0.35
ENGAGED_I = 0.03
# A heading error shows as a tilt error about the direction of the horizontal acceleration (``TiltMonitor._raw``):
# an uncalibrated compass 44 deg off made 8 deg of it on the square's first corner, judged a tilt error. It is a
# slow error (the compass holds it), seen by every sub-window that accelerates: its least-squares estimate, with a
# memory of HEADING_TAU_S and a prior of HEADING_PRIOR_DEG against the sub-window's noise of SUB_NOISE_DEG, is
# taken off before judging. Accelerating along one direction only, a tilt about it cannot be told from a heading
# error (it is taken for one); perpendicular to it, or once the direction changes, it is seen whole.
HEADING_TAU_S = 10.0
HEADING_PRIOR_DEG = 30.0
SUB_NOISE_DEG = 2.0
HEADING_PRIOR = (SUB_NOISE_DEG / HEADING_PRIOR_DEG) ** 2
FAIL_S = 5.0  # engaged, the error still beyond FAULT_DEG for this long: it cannot be corrected


@mypyc_attr(serializable=True)
class TiltMonitor:
    """The attitude the vehicle flies on, judged against the motion the position estimate shows, accelerating
    or not; engaged when they disagree, it corrects the attitude and learns the gyro bias that made the error.

    Why. ``GyroBiasObserver`` judges on the raw accelerometer, which reads gravity only while the vehicle does
    not accelerate, and learns at ATT_W_GYRO_BIAS (0.25 rad/s): a gyro bias step of 0.1 rad/s (MAV_CMD_INJECT_
    FAILURE's gyro WRONG) on a mission leg or in OFFBOARD ran the attitude 20-40 deg off before anything was
    judged, and the vehicle 35-163 m away. But the vehicle knows its acceleration without the attitude: the
    position estimate's velocity follows the fixes (motion capture or GPS). Over a sub-window of ``MONITOR_SUB_S``
    the velocity change Dv, minus gravity, is the mean specific force in NED; the accelerometer rotated by the
    attitude under test, averaged over the same samples, must point the same way (ArduPilot's DCM compares the
    same two vectors). The rotation between them (``d = a_est x a_meas`` over their norms; its horizontal part:
    about the vertical a single vector says nothing) is the attitude's tilt error in NED, whatever the
    acceleration. Both are means over the same samples, so a corner's jerk does not appear as an error. Measured
    in SIL (1 s windows, seed 0): 0.4-0.8 deg of noise against the truth, at most 3.8 deg in a healthy flight (the
    MAVSDK offboard velocity example's 180 deg turns at 30 deg of tilt), 2.5 deg on the paper's square.

    Watching (nominal flight), nothing is changed: the attitude and the gyro are untouched bit for bit. The last
    ``MONITOR_WINDOW`` sub-windows are judged together every sub-window; beyond ``FAULT_DEG`` for
    ``MONITOR_FAULT_HOLD`` judgements in a row the monitor engages (``detected``): a line fitted through the last
    ``FIT_SUBS`` sub-windows' errors gives the error now (the attitude is rotated by it) and its growth rate, which
    is the gyro bias seen in NED (e' = -R db): that much is taken off the gyro at once, so a step is learned in the
    2 s it took to see it. Engaged, every sub-window's error feeds a PI loop (ENGAGED_P, ENGAGED_I) on the attitude
    and the bias, for the rest of the flight. The bias about the vertical is not seen by a tilt (the compass
    teaches it, ``GyroBiasObserver``). ``failed`` says why it cannot be corrected: the bias needed is beyond
    ATT_BIAS_MAX, or the error stayed beyond FAULT_DEG for FAIL_S engaged; the caller then fails safe.

    Frames: attitude body->NED, specific force body FRD (m/s^2), velocity NED (m/s); the error and the rotation
    returned are rotation vectors in NED (rad), the bias body FRD (rad/s)."""

    def __init__(self, bias_max: float = 0.2) -> None:
        self.bias_max = max(0.0, float(bias_max))
        self.reset()

    def configure(self, bias_max: float) -> None:
        self.bias_max = max(0.0, float(bias_max))

    def reset(self) -> None:
        """Start over: not engaged, no bias, no window."""
        self.bias = (0.0, 0.0, 0.0)
        self.engaged = False
        self.detected_deg = 0.0  # the error judged when it engaged (deg); 0: never
        self.failed = ""
        self.error_deg = 0.0  # the last judgement: the tilt error over the last MONITOR_WINDOW sub-windows
        self.max_error_deg = 0.0  # the largest judged while watching (how close a healthy flight came to FAULT_DEG)
        self.heading_error_rad = 0.0  # the attitude's heading error the fixes' motion shows (rad, see _raw)
        self._uu = 0.0
        self._restart(None)
        self._subs: list[tuple[float, float, float, float, float, float, float]] = []
        self._t = 0.0
        self._over = 0
        self._bad_s = 0.0

    @property
    def idle(self) -> bool:
        """No window open (none since the last ``update`` without a velocity, or the reset): such an update would
        change nothing."""
        return self._v0 is None

    def _restart(self, v: tuple[float, float, float] | None) -> None:
        self._v0 = v
        self._sx = self._sy = self._sz = self._st = 0.0

    def update(self, q: tuple[float, float, float, float], fx: float, fy: float, fz: float, dt: float,
               v: tuple[float, float, float] | None) -> tuple[float, float] | None:
        """One IMU sample: ``q`` the attitude under test (body->NED, before this sample), ``f`` the specific force,
        ``v`` the velocity estimate at this sample's start (None: not judged now -- on the ground, no valid
        position -- and the window starts over). Returns the rotation (x, y in NED, rad) to turn the attitude by
        now, engaged, when a sub-window closes; else None."""
        if v is None or not dt > 0.0:
            self._restart(None)
            self._subs.clear()
            self._over = 0
            return None
        out = None
        if self._v0 is None:
            self._restart(v)
        elif self._st >= MONITOR_SUB_S - 0.5 * dt:
            out = self._close(q, v)
            self._restart(v)
        w, x, y, z = q
        # R f, as the position estimator rotates it.
        tx, ty, tz = 2.0 * (y * fz - z * fy), 2.0 * (z * fx - x * fz), 2.0 * (x * fy - y * fx)
        self._sx += (fx + w * tx + y * tz - z * ty) * dt
        self._sy += (fy + w * ty + z * tx - x * tz) * dt
        self._sz += (fz + w * tz + x * ty - y * tx) * dt
        self._st += dt
        self._t += dt
        return out

    @staticmethod
    def _raw(s: tuple[float, float, float, float, float, float, float], psi: float
             ) -> tuple[float, float, float, float]:
        """The horizontal rotation (NED, rad) from the estimated specific force, turned by the heading error ``psi``
        about the vertical, onto the measured one; and what a further heading error of 1 rad would make of it
        (``u``: the measured vector's horizontal direction times |a_h| / |a|)."""
        ex, ey, ez, mx, my, mz, _ = s
        c, sn = cos(psi), sin(psi)
        ex, ey = ex * c - ey * sn, ex * sn + ey * c
        ne, nm = sqrt(ex * ex + ey * ey + ez * ez), sqrt(mx * mx + my * my + mz * mz)
        if not (ne > 0.0 and nm > 0.0):
            return 0.0, 0.0, 0.0, 0.0
        k = 1.0 / (ne * nm)
        # A small heading error turns the estimated vector about the vertical: d = psi (z - a_z a) / |a|^2, whose
        # horizontal part is psi (-a_z / |a|) (a_h / |a|).
        w = -mz / (nm * nm)
        return (ey * mz - ez * my) * k, (ez * mx - ex * mz) * k, w * mx, w * my

    def _tilt(self, s: tuple[float, float, float, float, float, float, float]) -> tuple[float, float]:
        """The tilt error a sub-window (or a sum of them) shows once the heading error known is taken off (turned
        exactly: at 45 deg the small-angle part alone left 12 deg of it on a 7 m/s^2 corner)."""
        dx, dy, _, _ = self._raw(s, self.heading_error_rad)
        return dx, dy

    def _close(self, q: tuple[float, float, float, float], v: tuple[float, float, float]
               ) -> tuple[float, float] | None:
        v0 = self._v0
        assert v0 is not None  # a window is open
        T = self._st
        # Measured specific force: Dv/T - g (NED); estimated: the mean of R f. Kept as sums over T (same T).
        sub = (self._sx, self._sy, self._sz, v[0] - v0[0], v[1] - v0[1], v[2] - v0[2] - GRAVITY_M_S2 * T,
               self._t - 0.5 * T)
        subs = self._subs
        subs.append(sub)
        # The heading error, from the sub-windows that accelerated (see HEADING_TAU_S), forgetting the old.
        # (Recursive least squares with forgetting: what is left along u, weighed by how much u has been seen.)
        dx, dy, ux, uy = self._raw(sub, self.heading_error_rad)
        self._uu = self._uu * exp(-T / HEADING_TAU_S) + ux * ux + uy * uy
        self.heading_error_rad += (dx * ux + dy * uy) / (self._uu + HEADING_PRIOR)
        if len(subs) > FIT_SUBS:
            del subs[0]
        if len(subs) < MONITOR_WINDOW:
            return None
        win = subs[-MONITOR_WINDOW:]
        total = (sum([s_[0] for s_ in win]), sum([s_[1] for s_ in win]), sum([s_[2] for s_ in win]),
                 sum([s_[3] for s_ in win]), sum([s_[4] for s_ in win]), sum([s_[5] for s_ in win]), 0.0)
        ex, ey = self._tilt(total)
        self.error_deg = degrees(sqrt(ex * ex + ey * ey))
        if not self.engaged:
            self.max_error_deg = max(self.max_error_deg, self.error_deg)
        if not self.engaged:
            self._over = self._over + 1 if self.error_deg > FAULT_DEG else 0
            if self._over < MONITOR_FAULT_HOLD or len(subs) < FIT_SUBS:
                return None
            self.engaged = True
            self.detected_deg = self.error_deg
            # The error's line through the last FIT_SUBS sub-windows: its value now and its slope.
            pts = [(s_[6], *self._tilt(s_)) for s_ in subs]
            n = len(pts)
            tm = sum(p[0] for p in pts) / n
            sxx = sum((p[0] - tm) ** 2 for p in pts)
            mx_ = sum(p[1] for p in pts) / n
            my_ = sum(p[2] for p in pts) / n
            rx = sum((p[0] - tm) * (p[1] - mx_) for p in pts) / sxx
            ry = sum((p[0] - tm) * (p[1] - my_) for p in pts) / sxx
            ahead = self._t - tm
            rot = (mx_ + rx * ahead, my_ + ry * ahead)
            self._teach(q, rx, ry)
        else:
            dx, dy = self._tilt(sub)
            rot = (ENGAGED_P * dx, ENGAGED_P * dy)
            self._teach(q, ENGAGED_I / T * dx, ENGAGED_I / T * dy)  # ki e T, ki = ENGAGED_I / T^2
            self._bad_s = self._bad_s + T if self.error_deg > FAULT_DEG else 0.0
            if self._bad_s >= FAIL_S and not self.failed:
                self.failed = f"attitude {self.error_deg:.0f} deg off the position fixes' motion for {FAIL_S:.0f} s"
        # The measurements kept were made on the attitude before this rotation: shifted onto the new one (an error
        # d measured becomes d - rot), so that the next judgement and fit do not see the old error again.
        self._shift(rot)
        return rot

    def _shift(self, rot: tuple[float, float]) -> None:
        """The kept sub-windows re-expressed on the attitude turned by ``rot``: their estimated specific force turned
        by the same small rotation."""
        rx, ry = rot
        kept = []
        for ex, ey, ez, mx, my, mz, t in self._subs:
            # (rx, ry, 0) x e: the estimated vector turned by the rotation.
            kept.append((ex + ry * ez, ey - rx * ez, ez + rx * ey - ry * ex, mx, my, mz, t))
        self._subs = kept

    def turned_heading(self, delta_rad: float) -> None:
        """The attitude's heading was turned by ``delta_rad`` (a GNSS heading reset, the compass's pull): the
        heading error known is that much less, and the sub-windows kept are re-expressed on the turned attitude."""
        c, s = cos(delta_rad), sin(delta_rad)
        self._subs = [(ex * c - ey * s, ex * s + ey * c, ez, mx, my, mz, t) for ex, ey, ez, mx, my, mz, t in self._subs]
        self.heading_error_rad -= delta_rad

    def _teach(self, q: tuple[float, float, float, float], rx: float, ry: float) -> None:
        """The error grows at (rx, ry) rad/s in NED: the gyro reads R^T (-rx, -ry, .) too much; taken off."""
        w, x, y, z = q
        # R^T (-rx, -ry, 0): the first two columns of R, i.e. its first two rows transposed.
        bx = -(1.0 - 2.0 * (y * y + z * z)) * rx - 2.0 * (x * y + w * z) * ry
        by = -2.0 * (x * y - w * z) * rx - (1.0 - 2.0 * (x * x + z * z)) * ry
        bz = -2.0 * (x * z + w * y) * rx - 2.0 * (y * z - w * x) * ry
        m = self.bias_max
        ox, oy, oz = self.bias
        nx, ny, nz = ox + bx, oy + by, oz + bz
        if max(abs(nx), abs(ny), abs(nz)) > m and not self.failed:
            self.failed = f"gyro bias beyond ATT_BIAS_MAX ({max(abs(nx), abs(ny), abs(nz)):.2f} rad/s)"
        self.bias = (min(max(nx, -m), m), min(max(ny, -m), m), min(max(nz, -m), m))
