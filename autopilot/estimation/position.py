"""Position and velocity in local NED from the accelerometer, position fixes (mocap or GPS) and the baro.

Why a Kalman filter, one per axis. A complementary filter needs its crossover tuned per sensor and cannot
learn the accelerometer bias, which a position hold feels as a steady lean; a full EKF couples attitude
in, which the Madgwick filter already owns. Per axis, the model is linear -- position, velocity and an
accelerometer bias (north, east, down), driven by the measured acceleration -- so a small Kalman filter
is exact, weighs each fix by its own accuracy (2 cm mocap or metre-level GPS with the same code), and
learns the bias. The down axis has a fourth state, the barometer's offset (baro altitude = offset - z),
whose slow random walk stands for the baro's drift: fixes pin it, and when they stop the baro carries
the altitude on.

Model (continuous time, per axis): p' = v, v' = a_meas - b + noise, b' = noise, offset' = noise, with the
noise densities ``acc_noise`` (m/s^2/sqrt(Hz)), ``acc_bias_noise`` (m/s^3/sqrt(Hz)) and ``baro_drift``
(m/sqrt(s)). The acceleration is the specific force rotated into NED plus gravity, a_ned = R f + (0, 0, g).

Cost. ``predict`` runs every IMU tick, so it only integrates the state and records it (~1 us). The
covariance is moved forward only when a measurement arrives, in one step over the whole elapsed time:
for this time-invariant model that is exact (the transition matrix and the integrated process noise
have closed forms for any interval), not an approximation. A fix costs ~25 us (mocap) to ~65 us (GPS
with velocity, 0.2 s late), a baro sample ~13 us (measured with four states on the down axis; it now carries
five, the two offsets, whichever the reference: a frozen one has a zero covariance row).

Delay. A fix is valid at its ``timestamp_s`` (minus ``pos_delay_s``), earlier than it arrives. The filter
keeps a short history of its predicted states, compares the fix with the state at that time, and updates
as a Kalman filter at that time. Because the model is linear, the correction found for that past state
moves the present state by exactly the transition over the delay (no re-run of the IMU samples), and it
moves the recorded history the same way, so that the next fix, valid before this one arrived, sees a
consistent past. Measurements are assumed to arrive in the order of their validity times, per source.
The down axis hears two sources: when the (current) baro has moved its covariance past an older fix's
time, that fix is weighed with the later covariance, a small approximation.

Height reference (EKF2_HGT_REF, as PX4's EKF2). The down axis has two offset states: the baro offset
``o`` (baro altitude = o - z) and the fix height bias ``g`` (a GNSS or vision fix's z = z + g). The
reference source defines z and has no bias state of its own: its offset is frozen (no random walk, its
covariance row zeroed), while the other source aids through its own slowly walking offset, so that its
slow error (a GNSS height wandering by metres over a minute) goes into its bias and not into z.
Baro reference: ``o`` frozen, ``g`` walks (``gnss_bias_noise`` or ``vision_bias_noise``). GNSS or vision
reference: ``g`` frozen (at zero from the start: the old filter exactly), ``o`` walks (``baro_drift``).
The reference's origin is taken over a short window (``origin_s``) of baro samples averaged, so that one
sample's noise does not shift the frame; until then, from cold, z fixes wait (they would put their own
error into the frame). Fallback when the reference source is absent (no sample for ``timeout_s``), in
PX4's order (checkHeightSensorRefFallback; no rangefinder here): baro -> GNSS/vision; GNSS -> baro ->
vision; vision -> baro -> GNSS. A fix of the wrong kind (vision with EKF2_HGT_REF=1, GNSS with 3) counts as
its own kind, so it comes after the baro. Switching keeps z continuous: the new reference's offset is
frozen at its present value (the baro's after a new origin window if the baro was away); when the
preferred source is back it becomes the reference again the same way.

Validity. ``xy_valid`` and ``z_valid`` say a fix (or, for z, the baro) was accepted within ``timeout_s``.
The first fix after a lapse *without fixes* is taken whole (its position uncertainty is blown up first), so
that a moved mocap origin or a GPS that wandered while lost is not gated out forever; with the baro as the
reference it is the fix's height bias that is blown up, so the altitude does not jump to the fix.

Refusal, reset and failure (PX4's EKF2). Fix positions are gated at ``gate`` (EKF2_GPS_P_GATE) and their
velocities at ``vel_gate`` (EKF2_GPS_V_GATE), in sigmas of the innovation's variance. Fixes that keep arriving
but are refused are dead-reckoned through, the horizontal estimate still valid, for ``reset_s`` (EST_FIX_RESET_S);
then the horizontal position and velocity are reset onto the fix (EKF2's resetHorizontalPositionToGnss and
resetVelocityToGnss after its reset timeout), since the GNSS is the only absolute reference there is. Before,
such a source was declared failed for the flight: with a heading off and the accelerometer turned the wrong way
at a turn, the GPS was lost for good and the vehicle landed 460 m from home on dead reckoning. A fix further off
than ``reset_m`` (EST_FIX_RESET_M) when the reset is due is not a drift a dead reckoning of ``reset_s`` can have
made: it is declared failed (``failures`` says which and why) and not fused again until ``revive`` -- taking it
would move the estimate onto a GPS 100 km off (MAV_CMD_INJECT_FAILURE's GPS WRONG) and the vehicle would fly
there; refusing it, the horizontal estimate lapses and the commander's failsafe lands. A baro refused for
``timeout_s`` is declared failed.
``fail(source, why)`` lets a check outside the filter (a stuck sensor) declare the same.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque
from math import sqrt
from operator import itemgetter
from typing import TYPE_CHECKING, Final, TypedDict

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.frames import GRAVITY_M_S2
from autopilot.core.messages import BaroSample, LocalPosition, PositionFix, make

if TYPE_CHECKING:
    from autopilot.core.params import Params

G: Final = GRAVITY_M_S2
_INF: Final = float("inf")
# Initial variances: position unknown, vehicle about still, bias up to an uncalibrated MPU-6050's.
_P0 = (1e4, 1.0, 0.3**2)
# Floor for a fix's own accuracy: a sensor claiming zero error would make the filter singular.
_MIN_SIGMA: Final = 1e-3
# Measurement rows, as (state index, coefficient): position, velocity, baro altitude = offset - z, a fix's
# height = z + its bias.
_H_POS: Final = ((0, 1.0),)
_H_VEL = ((1, 1.0),)
_H_BARO = ((0, -1.0), (3, 1.0))
_H_FIX_Z = ((0, 1.0), (4, 1.0))
# EKF2_HGT_REF values; RANGE is refused (no rangefinder).
HGT_BARO, HGT_GNSS, HGT_RANGE, HGT_VISION = 0, 1, 2, 3
# The effective reference: the barometer or the position fix (GNSS or vision, whichever is fitted).
REF_BARO: Final = "baro"
REF_FIX: Final = "fix"
# Fewest baro samples averaged into a new origin, whatever origin_s says.
_ORIGIN_MIN_SAMPLES = 5


@mypyc_attr(serializable=True)
class _Axis:
    """State and covariance of one axis: position, velocity, accel bias (and on z the baro offset and the
    fix's height bias).

    The state moves with every ``predict``; ``P`` is valid at time ``t_cov`` and moves only when needed.
    """

    __slots__ = ("p", "v", "b", "o", "g", "P", "t_cov")

    def __init__(self, n: int) -> None:
        self.p = self.v = self.b = self.o = self.g = 0.0
        self.P = [[0.0] * n for _ in range(n)]
        for i in range(3):
            self.P[i][i] = _P0[i]
        if n > 3:
            self.P[3][3] = _P0[0]
        # The fix's height bias starts frozen at zero (P row zero): it is a state only while it aids.
        self.t_cov: float | None = None

    def freeze(self, k: int) -> None:
        """State k becomes a constant: no uncertainty, so no update moves it (a reference's offset)."""
        P = self.P
        for j in range(len(P)):
            P[k][j] = P[j][k] = 0.0

    def propagate(self, t: float, qa: float, qb: float, qo: float, qg: float = 0.0) -> None:
        """Move P to time t: P = F P F^T + Q over the elapsed time (never backwards)."""
        if self.t_cov is None:
            self.t_cov = t
            return
        T = t - self.t_cov
        if T <= 0.0:
            return
        self.t_cov = t
        P = self.P
        c = -0.5 * T * T
        # F acts on p and v only: p += T v - T^2/2 b, v -= T b; F P F^T written out on the symmetric
        # entries (this runs three times per fix, so the loops are unrolled).
        r0, r1, r2 = P[0], P[1], P[2]
        p00, p01, p02, p11, p12, p22 = r0[0], r0[1], r0[2], r1[1], r1[2], r2[2]
        a00 = p00 + T * p01 + c * p02
        a01 = p01 + T * p11 + c * p12
        a02 = p02 + T * p12 + c * p22
        a11 = p11 - T * p12
        a12 = p12 - T * p22
        T2 = T * T
        T3 = T2 * T
        n00 = a00 + T * a01 + c * a02 + qa * T3 / 3.0 + qb * T3 * T2 / 20.0
        n01 = a01 - T * a02 + qa * T2 / 2.0 + qb * T2 * T2 / 8.0
        n02 = a02 - qb * T3 / 6.0
        n11 = a11 - T * a12 + qa * T + qb * T3 / 3.0
        n12 = a12 - qb * T2 / 2.0
        n22 = p22 + qb * T
        r0[0], r0[1], r0[2] = n00, n01, n02
        r1[0], r1[1], r1[2] = n01, n11, n12
        r2[0], r2[1], r2[2] = n02, n12, n22
        if len(P) > 3:
            # The offsets are random walks, outside F: only their cross terms with p and v move.
            for k, q in ((3, qo), (4, qg)):
                rk = P[k]
                p0k, p1k, p2k = rk[0], rk[1], rk[2]
                rk[0] = r0[k] = p0k + T * p1k + c * p2k
                rk[1] = r1[k] = p1k - T * p2k
                rk[k] += q * T

    def update(self, h: tuple[tuple[int, float], ...], y: float, r: float, gate: float) -> list[float] | None:
        """Scalar Kalman update: measurement row h as (index, coefficient) pairs, innovation y, noise
        variance r. Returns the state correction, or None (and no change) when y is beyond ``gate`` sigmas.
        """
        P = self.P
        if len(h) == 1 and h[0][1] == 1.0:
            # One state measured directly (position or velocity): P h is a column, h P h^T one entry.
            j = h[0][0]
            ph = [row[j] for row in P]
            s = ph[j] + r
        elif len(h) == 2:
            # Two states (the baro's offset - z, a fix's z + bias): sum() written out, the same additions in the same
            # order (sum starts from 0: 0.0 + the first term).
            (j0, c0), (j1, c1) = h
            ph = [0.0 + row[j0] * c0 + row[j1] * c1 for row in P]
            s = 0.0 + ph[j0] * c0 + ph[j1] * c1 + r
        else:
            ph = [sum([row[j] * c for j, c in h]) for row in P]
            s = sum([ph[j] * c for j, c in h]) + r
        if y * y > gate * gate * s:
            return None
        inv = 1.0 / s
        k = [v * inv for v in ph]
        for row, ki in zip(P, k, strict=True):
            for j, b_ in enumerate(ph):
                row[j] -= ki * b_
        return [ki * y for ki in k]

    def inflate_position(self, var: float, with_offset: bool) -> None:
        """Forget where the axis is (and, with_offset, move the baro offset along with it)."""
        P = self.P
        P[0][0] += var
        if with_offset:
            # Common-mode: z and the offset are unknown together, their difference (the baro) is not.
            P[0][3] += var
            P[3][0] += var
            P[3][3] += var


class EstimatorConfig(TypedDict):
    """``config_from_params``'s keyword arguments (a TypedDict, so that ``**`` of it is checked)."""

    acc_noise: float
    acc_bias_noise: float
    pos_noise: float
    baro_noise: float
    pos_delay_s: float
    use_baro: bool
    hgt_ref: int
    gnss_bias_noise: float
    vision_bias_noise: float
    gate: float
    vel_gate: float
    reset_s: float
    reset_m: float


def config_from_params(p: Params) -> EstimatorConfig:
    """The constructor's (and ``configure``'s) keyword arguments from the parameter table."""
    return EstimatorConfig(acc_noise=p["EST_ACC_NOISE"], acc_bias_noise=p["EST_ACC_BIAS_NS"],
                           pos_noise=p["EST_POS_NOISE"], baro_noise=p["EST_BARO_NOISE"],
                           pos_delay_s=p["EST_POS_DELAY"], use_baro=bool(p["EST_USE_BARO"]),
                           hgt_ref=int(p["EKF2_HGT_REF"]), gnss_bias_noise=p["EST_GNSS_HB_NS"],
                           vision_bias_noise=p["EST_EV_HB_NS"], gate=p["EKF2_GPS_P_GATE"],
                           vel_gate=p["EKF2_GPS_V_GATE"], reset_s=p["EST_FIX_RESET_S"],
                           reset_m=p["EST_FIX_RESET_M"])


@mypyc_attr(serializable=True)
class PositionEstimator:
    """Per-axis Kalman filter on position, velocity and accelerometer bias, with delayed fixes."""

    def __init__(self, acc_noise: float = 0.35, acc_bias_noise: float = 0.01, pos_noise: float = 0.0,
                 baro_noise: float = 0.5, pos_delay_s: float = 0.0, use_baro: bool = True, vel_noise: float = 0.3,
                 baro_drift: float = 0.02, timeout_s: float = 0.5, history_s: float = 0.5, gate: float = 5.0,
                 hgt_ref: int = HGT_BARO, gnss_bias_noise: float = 0.13, vision_bias_noise: float = 0.005,
                 origin_s: float = 0.5, vel_gate: float = 5.0, reset_s: float = 1.0, reset_m: float = 20.0) -> None:
        """Noises are one-sigma: ``acc_noise`` EST_ACC_NOISE, ``acc_bias_noise`` EST_ACC_BIAS_NS,
        ``pos_noise`` EST_POS_NOISE (m; 0: trust each fix's own h_acc/v_acc), ``baro_noise`` EST_BARO_NOISE
        (m), ``pos_delay_s`` EST_POS_DELAY (s, added to what the fix's timestamp says), ``use_baro``
        EST_USE_BARO; ``vel_noise`` (m/s) for fixes that carry velocity; ``timeout_s`` for the validity
        flags; ``history_s`` bounds the delay that can be compensated (at least
        ``pos_delay_s`` + 0.25 s is kept); ``gate`` is the innovation gate in
        sigmas; ``hgt_ref`` EKF2_HGT_REF (0 baro, 1 GNSS, 3 vision); ``gnss_bias_noise`` EST_GNSS_HB_NS and
        ``vision_bias_noise`` EST_EV_HB_NS (m/sqrt(s)), the fix height bias's random walk when the baro is the
        reference; ``origin_s`` the baro averaging window of a new baro reference; ``gate`` EKF2_GPS_P_GATE (fix
        positions and the baro) and ``vel_gate`` EKF2_GPS_V_GATE (fix velocities), in sigmas of the innovation;
        ``reset_s`` EST_FIX_RESET_S and ``reset_m`` EST_FIX_RESET_M, the reset onto refused fixes."""
        self.origin_s = float(origin_s)
        self.configure(acc_noise, acc_bias_noise, pos_noise, baro_noise, pos_delay_s, use_baro, vel_noise,
                       baro_drift, timeout_s, history_s, gate, hgt_ref, gnss_bias_noise, vision_bias_noise,
                       vel_gate, reset_s, reset_m)
        self.reset()

    @classmethod
    def from_params(cls, params: Params) -> PositionEstimator:
        """The plug-in factory (slot position_estimator, name kalman): EST_*, EKF2_HGT_REF from the table."""
        return cls(**config_from_params(params))

    def params_updated(self, params: Params) -> None:
        self.configure(**config_from_params(params))

    def configure(self, acc_noise: float, acc_bias_noise: float, pos_noise: float, baro_noise: float,
                  pos_delay_s: float, use_baro: bool, vel_noise: float | None = None, baro_drift: float | None = None,
                  timeout_s: float | None = None, history_s: float | None = None, gate: float | None = None,
                  hgt_ref: int | None = None, gnss_bias_noise: float | None = None,
                  vision_bias_noise: float | None = None, vel_gate: float | None = None,
                  reset_s: float | None = None, reset_m: float | None = None) -> None:
        """Change the tuning, keeping the state. The arguments without a parameter in the table keep
        their current values when left out."""
        self._qa = acc_noise * acc_noise
        self._qb = acc_bias_noise * acc_bias_noise
        self.pos_noise = float(pos_noise)
        self._r_baro = max(baro_noise, _MIN_SIGMA) ** 2
        self.pos_delay_s = float(pos_delay_s)
        self.use_baro = bool(use_baro)
        if vel_noise is not None:
            self._r_vel = max(vel_noise, _MIN_SIGMA) ** 2
        if baro_drift is not None:
            self._qo = baro_drift * baro_drift
        if timeout_s is not None:
            self.timeout_s = float(timeout_s)
        if history_s is not None:
            self.history_s = float(history_s)
        if gate is not None:
            self.gate = float(gate)
        if vel_gate is not None:
            self.vel_gate = float(vel_gate)
        if reset_s is not None:
            self.reset_s = float(reset_s)
        if reset_m is not None:
            self.reset_m = float(reset_m)
        if hgt_ref is not None:
            if int(hgt_ref) not in (HGT_BARO, HGT_GNSS, HGT_VISION):
                raise ValueError(f"hgt_ref must be 0 (baro), 1 (GNSS) or 3 (vision), got {hgt_ref!r}")
            # A change acts at the next measurement, through the same switch as a fallback.
            self.hgt_ref = int(hgt_ref)
        if gnss_bias_noise is not None:
            self._qg_gnss = gnss_bias_noise * gnss_bias_noise
        if vision_bias_noise is not None:
            self._qg_vision = vision_bias_noise * vision_bias_noise
        # The history must reach back past the configured delay, whatever history_s says.
        self._keep_s = max(self.history_s, self.pos_delay_s + 0.25)

    def reset(self) -> None:
        """Back to knowing nothing: no position, no fixes, no history."""
        self._x, self._y, self._z = _Axis(3), _Axis(3), _Axis(5)
        self._acc = (0.0, 0.0, 0.0)
        self._t: float | None = None
        # (t, px, py, pz, vx, vy, vz) after each predict, oldest first.
        self._hist: deque[tuple[float, ...]] = deque()
        self._t_xy = self._t_zfix = self._t_baro = -_INF
        self._baro_ready = False
        # Height reference: the effective one (None until a measurement), the kind of fix (None until one
        # arrives), when each source last delivered a usable sample, the origin window, z known at all.
        self.reference: str | None = None
        self._fix_kind: int | None = None
        self._t_first = self._t_baro_seen = self._t_fix_seen = -_INF
        self._window: list[float] | None = None  # [sum of alt + z, count, start time] while averaging
        self._z_known = False
        # Which offset walks: the baro's while the fix is the reference, the fix's while the baro is (and its
        # origin is set). Looked up at each use, so that a tuning change acts at once.
        self._o_walks = True
        self._g_walks = False
        self.revive()
        self.refused = 0  # bad samples
        self.rejected = 0  # fix or baro components outside the innovation gate
        self.resets = 0  # horizontal resets onto fixes refused for reset_s
        self.late = 0  # measurements older than the history

    def revive(self) -> None:
        """Trust every source again (a new flight): what failed is tried again, a lapsed axis taken whole."""
        self.failures: dict[str, str] = {}  # source ("fix", "baro") -> why it was declared failed
        self._t_fix_seen = self._t_baro_seen = -_INF
        self._fix_rej_since = self._baro_rej_since = _INF

    def fail(self, source: str, why: str) -> None:
        """Declare ``source`` ("fix" or "baro") failed: not fused until ``revive``."""
        self.failures.setdefault(source, why)

    def _refused_too_long(self, source: str, accepted: bool, now: float) -> bool:
        """Track an arriving measurement's fate; True once it has been refused for ``timeout_s`` in a row."""
        attr = "_fix_rej_since" if source == "fix" else "_baro_rej_since"
        if accepted:
            setattr(self, attr, _INF)
            return False
        since = min(getattr(self, attr), now)
        setattr(self, attr, since)
        if now - since >= self.timeout_s:
            self.fail(source, f"rejected for {now - since:.1f} s")
            return True
        return False

    # --- prediction ------------------------------------------------------------------------------

    def predict(self, t: float, fx: float, fy: float, fz: float, q: tuple[float, float, float, float],
                dt: float) -> bool:
        """Integrate one IMU step ending at time ``t``: specific force (m/s^2, FRD; level at rest it reads
        (0, 0, -9.81)) and the attitude body->NED (w, x, y, z). False, and no change, for a bad sample."""
        w, x, y, z = q
        # R f via the quaternion: f + 2w (u x f) + 2 u x (u x f), with u the vector part.
        tx = 2.0 * (y * fz - z * fy)
        ty = 2.0 * (z * fx - x * fz)
        tz = 2.0 * (x * fy - y * fx)
        an = fx + w * tx + y * tz - z * ty
        ae = fy + w * ty + z * tx - x * tz
        ad = fz + w * tz + x * ty - y * tx + G
        if not (-_INF < an + ae + ad + t < _INF and 0.0 < dt < _INF) or (self._t is not None and t < self._t):
            self.refused += 1
            return False
        X, Y, Z = self._x, self._y, self._z
        an -= X.b
        ae -= Y.b
        ad -= Z.b
        X.p += (X.v + 0.5 * an * dt) * dt
        X.v += an * dt
        Y.p += (Y.v + 0.5 * ae * dt) * dt
        Y.v += ae * dt
        Z.p += (Z.v + 0.5 * ad * dt) * dt
        Z.v += ad * dt
        self._acc = (an, ae, ad)
        self._t = t
        h = self._hist
        h.append((t, X.p, Y.p, Z.p, X.v, Y.v, Z.v))
        while h[0][0] < t - self._keep_s:
            h.popleft()
        return True

    # --- measurements ----------------------------------------------------------------------------

    def fuse_position(self, fix: PositionFix, now: float) -> bool:
        """Fuse a position fix (and its velocity, where not NaN). True if any of it was used."""
        if self.pos_noise > 0.0:
            sh = sv = self.pos_noise
        else:
            sh, sv = fix.h_acc_m, fix.v_acc_m
        if not -_INF < fix.x_m + fix.y_m + fix.z_m + fix.timestamp_s + sh + sv < _INF:
            self.refused += 1
            return False
        if "fix" in self.failures:
            return False
        if now - self._t_fix_seen > self.timeout_s:
            self._fix_rej_since = _INF  # a lapse: what comes after it is a new start, taken whole
        self._t_fix_seen = now
        past = self._at(fix.timestamp_s - self.pos_delay_s)
        if past is None:
            return False
        tm, px, py, pz, vx, vy, vz = past
        rh = max(sh, _MIN_SIGMA) ** 2
        rv = max(sv, _MIN_SIGMA) ** 2
        vel = (fix.vx_m_s, fix.vy_m_s, fix.vz_m_s)
        has_vel = -_INF < vel[0] + vel[1] + vel[2] < _INF
        self._fix_kind = HGT_GNSS if fix.num_sats > 0 else HGT_VISION
        self._t_fix_seen = now
        self._choose_reference(now)
        fresh_xy = now - self._t_xy <= self.timeout_s
        fresh_z = now - self._t_zfix <= self.timeout_s
        # Fixes arriving but refused: the estimate dead-reckons (and stays valid) for reset_s, then resets onto them.
        refusing = self._fix_rej_since < _INF
        yx, yy = fix.x_m - px, fix.y_m - py
        reset = refusing and now - self._fix_rej_since >= self.reset_s
        if reset and yx * yx + yy * yy > self.reset_m * self.reset_m:
            # Further off than a dead reckoning of reset_s can have erred (PX4's GPS WRONG is 100 km): the source
            # is wrong, not the estimate. Taking it would have the vehicle fly after it.
            self.fail("fix", f"rejected for {now - self._fix_rej_since:.1f} s, {sqrt(yx * yx + yy * yy):.0f} m off")
            return False
        dx: list[float] | None
        dy: list[float] | None
        if reset:
            dx, dy = self._reset_xy(tm, yx, yy, fix.vx_m_s - vx if has_vel else None,
                                    fix.vy_m_s - vy if has_vel else None, rh)
            self.resets += 1
        else:
            dx, dy = self._correct_xy(tm, yx, yy, rh, fresh_xy or refusing)
        Z = self._z
        yz = fix.z_m - pz - Z.g
        if self.reference == REF_BARO and not self._z_known:
            dz = None  # from cold the baro's origin comes first: the fix would put its own error in the frame
        elif self.reference == REF_BARO and self._window is None:
            if fresh_z:
                dz = self._correct(Z, tm, _H_FIX_Z, yz, rv)
            else:
                # New or back after a lapse: its bias takes the difference whole; z stays where the baro says.
                Z.propagate(tm, self._qa, self._qb, *self._offset_noise())
                Z.P[4][4] += max(1e4, 100.0 * yz * yz)
                dz = Z.update(_H_FIX_Z, yz, rv, _INF)
        else:
            # The fix is the reference (or carries z while a new baro origin is averaged): its bias frozen.
            dz = self._correct(Z, tm, _H_POS, yz, rv, fresh_z, True)
        if dz is not None:
            self._z_known = True
        # Validity follows the position alone: accepted velocity must not keep a gated-out position "valid".
        if dx is not None and dy is not None:
            self._t_xy = now
        if dx is not None and dy is not None:
            self._fix_rej_since = _INF
        else:
            self._fix_rej_since = min(self._fix_rej_since, now)
        if dz is not None:
            self._t_zfix = now
        if has_vel:
            # Sequential updates at one time: the second sees the state after the first (after a reset, the
            # horizontal velocities are the fix's already).
            g = self.vel_gate
            if not reset:
                dx = self._add(dx, self._correct(self._x, tm, _H_VEL, vel[0] - vx - _v(dx), self._r_vel, gate=g))
                dy = self._add(dy, self._correct(self._y, tm, _H_VEL, vel[1] - vy - _v(dy), self._r_vel, gate=g))
            dz = self._add(dz, self._correct(self._z, tm, _H_VEL, vel[2] - vz - _v(dz), self._r_vel, gate=g))
        self._apply(tm, dx, dy, dz)
        return dx is not None or dy is not None or dz is not None

    def fuse_baro(self, sample: BaroSample, now: float) -> bool:
        """Fuse a barometric altitude (m above sea level; the offset to local z is learned)."""
        if not self.use_baro or "baro" in self.failures:
            return False
        if not -_INF < sample.alt_m + sample.timestamp_s < _INF:
            self.refused += 1
            return False
        if now - self._t_baro_seen > self.timeout_s:
            self._baro_rej_since = _INF
        self._t_baro_seen = now
        past = self._at(sample.timestamp_s)
        if past is None:
            return False
        self._t_baro_seen = now
        self._choose_reference(now)
        tm, pz = past[0], past[3]
        Z = self._z
        w = self._window
        if w is not None:
            # A new baro reference: its origin is the mean over the window, then frozen.
            if w[1] == 0:
                w[2] = tm
            w[0] += sample.alt_m + pz
            w[1] += 1
            if w[1] >= _ORIGIN_MIN_SAMPLES and tm - w[2] >= self.origin_s:
                Z.propagate(tm, self._qa, self._qb, *self._offset_noise())
                Z.o = w[0] / w[1]
                Z.freeze(3)
                if not self._z_known:
                    # The origin is where z is now, as well as the window's mean knows it (not the 1e4 of cold:
                    # the next sample alone would then set z, its noise and all).
                    P = Z.P
                    for j in range(1, len(P)):
                        P[0][j] = P[j][0] = 0.0
                    P[0][0] = self._r_baro / w[1]
                    self._z_known = True
                self._window = None
                self._baro_ready = True
                self._g_walks = True
            return False
        if not self._baro_ready:
            Z.propagate(tm, self._qa, self._qb, *self._offset_noise())
            # The offset is whatever makes this sample agree with the current z, and as uncertain as z.
            Z.o = sample.alt_m + pz
            P = Z.P
            for j in range(len(P)):
                if j != 3:
                    P[3][j] = P[j][3] = P[0][j]
            P[3][3] = P[0][0] + self._r_baro
            self._baro_ready = True
            self._t_baro = now
            return True
        d = self._correct(Z, tm, _H_BARO, sample.alt_m - (Z.o - pz), self._r_baro)
        self._apply(tm, None, None, d)
        self._refused_too_long("baro", d is not None, now)
        if d is None:
            return False
        self._t_baro = now
        if self.reference == REF_BARO:
            self._z_known = True  # the baro defines z; aiding, it knows only the offset's difference with z
        return True

    # --- height reference ------------------------------------------------------------------------

    def _offset_noise(self) -> tuple[float, float]:
        """The random-walk densities (squared) of the baro offset and of the fix's height bias, now."""
        qg = (self._qg_gnss if self._fix_kind == HGT_GNSS else self._qg_vision) if self._g_walks else 0.0
        return (self._qo if self._o_walks else 0.0), qg

    def _preferred(self) -> str | None:
        """The reference EKF2_HGT_REF asks for among the sources fitted; None: not known yet (GNSS or
        vision asked for, no fix seen to tell which kind this vehicle has)."""
        if not self.use_baro:
            return REF_FIX
        if self.hgt_ref == HGT_BARO:
            return REF_BARO
        if self._fix_kind is None:
            return None
        # PX4's fallback lists put the baro right after GNSS, and after vision (range absent): a fix of the
        # other kind comes last.
        return REF_FIX if self._fix_kind == self.hgt_ref else REF_BARO

    def _choose_reference(self, now: float) -> None:
        """The preferred reference if its source is delivering, else the other one if that is."""
        if self._t_first == -_INF:
            self._t_first = now
        pref = self._preferred()
        if pref is None:
            want = REF_FIX  # the old filter until the first fix says which kind it is
        else:
            # A source never seen still counts for a first timeout_s: the other may just have spoken first.
            starting = now - self._t_first <= self.timeout_s
            baro_ok = self.use_baro and (now - self._t_baro_seen <= self.timeout_s
                                         or (starting and self._t_baro_seen == -_INF))
            fix_ok = now - self._t_fix_seen <= self.timeout_s or (starting and self._t_fix_seen == -_INF)
            ok, other_ok = (baro_ok, fix_ok) if pref == REF_BARO else (fix_ok, baro_ok)
            want = pref if ok or not other_ok else (REF_FIX if pref == REF_BARO else REF_BARO)
        if want != self.reference:
            self._switch(want, now)

    def _switch(self, ref: str, now: float) -> None:
        """Make ``ref`` the reference: its offset frozen where it is, the other's offset walking."""
        Z = self._z
        self.reference = ref
        if ref == REF_FIX:
            self._window = None
            Z.freeze(4)
            self._o_walks, self._g_walks = True, False
            return
        self._o_walks = False
        if self._z_known and self._baro_ready and now - self._t_baro <= self.timeout_s:
            # The baro is being fused: its offset is known relative to z, so it can simply stop walking.
            Z.freeze(3)
            self._g_walks = True
        else:
            # From cold or after the baro was away: a new origin from a window of samples; the fix's bias
            # stays frozen until then, so a known z carries on from the fix.
            self._window = [0.0, 0, now]
            self._baro_ready = False
            self._t_baro = -_INF  # not fused until the origin is set: it no longer makes z valid
            self._g_walks = False

    def _at(self, tm: float) -> tuple[float, ...] | None:
        """The recorded state at time tm, interpolated; the latest if tm is newer; None if too old."""
        h = self._hist
        if not h:
            return None  # nothing predicted yet: the attitude is not known, so neither is the motion
        last = h[-1]
        if tm >= last[0]:
            return last
        i = bisect_right(h, tm, key=_time)
        if i == 0:
            self.late += 1
            return None
        a, b = h[i - 1], h[i]
        f = (tm - a[0]) / (b[0] - a[0])
        return (tm, *(u + f * (w - u) for u, w in zip(a[1:], b[1:], strict=True)))

    def _correct(self, ax: _Axis, tm: float, hrow: tuple[tuple[int, float], ...], y: float, r: float,
                 fresh: bool = True, with_offset: bool = False, gate: float | None = None) -> list[float] | None:
        """Kalman update of one axis at time tm (``gate`` sigmas, default the position gate); a stale axis first
        forgets its position, ungated."""
        ax.propagate(tm, self._qa, self._qb, *self._offset_noise())
        if fresh:
            d = ax.update(hrow, y, r, self.gate if gate is None else gate)
            if d is None:
                self.rejected += 1
            return d
        ax.inflate_position(max(1e4, 100.0 * y * y), with_offset and self._baro_ready)
        return ax.update(hrow, y, r, _INF)

    def _correct_xy(self, tm: float, yx: float, yy: float, r: float, fresh: bool
                    ) -> tuple[list[float] | None, list[float] | None]:
        """Both horizontal axes. North and east share their model, noises and fix times, so their
        covariances are equal unless a gate once refused one of them: then one gain serves both (this
        runs at the fix rate, and halving it is a third of the estimator's cost)."""
        X, Y = self._x, self._y
        if not (fresh and X.t_cov == Y.t_cov and X.P == Y.P):
            return (self._correct(X, tm, _H_POS, yx, r, fresh, False),
                    self._correct(Y, tm, _H_POS, yy, r, fresh, False))
        X.propagate(tm, self._qa, self._qb, self._qo)
        P = X.P
        ph = [row[0] for row in P]
        s = ph[0] + r
        limit = self.gate * self.gate * s
        if yx * yx > limit or yy * yy > limit:
            Y.propagate(tm, self._qa, self._qb, self._qo)
            return (self._correct(X, tm, _H_POS, yx, r, fresh, False),
                    self._correct(Y, tm, _H_POS, yy, r, fresh, False))
        k = [v / s for v in ph]
        for row, ki in zip(P, k, strict=True):
            for j, b_ in enumerate(ph):
                row[j] -= ki * b_
        Y.P = [list(row) for row in P]
        Y.t_cov = X.t_cov
        return [ki * yx for ki in k], [ki * yy for ki in k]

    def _reset_xy(self, tm: float, yx: float, yy: float, yvx: float | None, yvy: float | None,
                  r: float) -> tuple[list[float], list[float]]:
        """PX4's resetHorizontalPositionToGnss and resetVelocityToGnss: at time tm the horizontal position (and,
        where the fix has it, the velocity) becomes the fix's, as uncertain as the fix; the accelerometer bias keeps
        its estimate. Returns the corrections for ``_apply``."""
        out = []
        for ax, yp, yv in ((self._x, yx, yvx), (self._y, yy, yvy)):
            ax.propagate(tm, self._qa, self._qb, *self._offset_noise())
            P = ax.P
            for k in ((0, 1) if yv is not None else (0,)):
                for j in range(len(P)):
                    P[k][j] = P[j][k] = 0.0
            P[0][0] = r
            if yv is not None:
                P[1][1] = self._r_vel
            out.append([yp, 0.0 if yv is None else yv, 0.0])
        return out[0], out[1]

    @staticmethod
    def _add(a: list[float] | None, b: list[float] | None) -> list[float] | None:
        if a is None:
            return b
        if b is None:
            return a
        return [u + w for u, w in zip(a, b, strict=True)]

    def _apply(self, tm: float, dx: list[float] | None, dy: list[float] | None, dz: list[float] | None) -> None:
        """Carry corrections found at time tm to the present state and to the history after tm."""
        t_now = self._t
        assert t_now is not None  # corrections come after a predict: a fix finds no history before one
        for ax, d in ((self._x, dx), (self._y, dy), (self._z, dz)):
            if d is not None:
                tau = t_now - tm
                ax.p += d[0] + tau * d[1] - 0.5 * tau * tau * d[2]
                ax.v += d[1] - tau * d[2]
                ax.b += d[2]
                if len(d) > 3:
                    ax.o += d[3]
                    ax.g += d[4]
        h = self._hist
        zero = (0.0, 0.0, 0.0)
        ex, ey, ez = dx or zero, dy or zero, dz or zero
        # From the entry before tm (the interpolation used it) to the newest.
        for i in range(max(0, bisect_right(h, tm, key=_time) - 1), len(h)):
            e = h[i]
            tau = e[0] - tm
            c = 0.5 * tau * tau
            h[i] = (e[0],
                    e[1] + ex[0] + tau * ex[1] - c * ex[2], e[2] + ey[0] + tau * ey[1] - c * ey[2],
                    e[3] + ez[0] + tau * ez[1] - c * ez[2],
                    e[4] + ex[1] - tau * ex[2], e[5] + ey[1] - tau * ey[2], e[6] + ez[1] - tau * ez[2])

    # --- output ----------------------------------------------------------------------------------

    def output(self, now: float) -> LocalPosition:
        """The estimate at ``now``: the last predicted state, carried forward by its velocity."""
        X, Y, Z = self._x, self._y, self._z
        tau = 0.0 if self._t is None else min(max(now - self._t, 0.0), 0.1)
        baro_fresh = self.use_baro and now - self._t_baro <= self.timeout_s
        ax, ay, az = self._acc
        return make(LocalPosition, (
            now,
            X.p + X.v * tau, Y.p + Y.v * tau, Z.p + Z.v * tau,
            X.v, Y.v, Z.v,
            ax, ay, az,
            now - self._t_xy <= self.timeout_s or self._dead_reckoning(now),
            now - self._t_zfix <= self.timeout_s or baro_fresh,
        ))

    def _dead_reckoning(self, now: float) -> bool:
        """Fixes keep arriving, refused for less than reset_s: the estimate is carried by the accelerometer until
        they are taken by a reset (PX4's dead reckoning, valid up to EKF2_NOAID_TOUT)."""
        since = self._fix_rej_since
        return (since < _INF and "fix" not in self.failures and now - self._t_fix_seen <= self.timeout_s
                and now - since < self.reset_s + self.timeout_s)

    @property
    def accel_bias(self) -> tuple[float, float, float]:
        """Estimated accelerometer bias in NED, m/s^2 (what the accelerometer reads too much)."""
        return (self._x.b, self._y.b, self._z.b)

    @property
    def baro_offset(self) -> float:
        """Baro altitude (m) at local z = 0."""
        return self._z.o

    @property
    def fix_height_bias(self) -> float:
        """What the position fix's z reads too much (m, down); stays 0 while the fix is the reference."""
        return self._z.g

    def forget_accel_bias_xy(self) -> None:
        """The attitude was realigned: the horizontal accelerometer bias learned held the old attitude's error
        (g times its tilt), so it is unknown again and relearned from the fixes."""
        for ax in (self._x, self._y):
            ax.b = 0.0
            P = ax.P
            for j in range(len(P)):
                P[2][j] = P[j][2] = 0.0
            P[2][2] = _P0[2]

    def sigmas(self) -> tuple[float, float, float]:
        """One-sigma position uncertainty (north, east, down) as of the last measurement."""
        return (sqrt(self._x.P[0][0]), sqrt(self._y.P[0][0]), sqrt(self._z.P[0][0]))


# The history's bisect key, an entry's time: itemgetter, C, so that a bisect makes no Python call per comparison.
_time: Final = itemgetter(0)


def _v(d: list[float] | None) -> float:
    return 0.0 if d is None else d[1]
