"""The magnetometer calibration, as PX4's commander runs it: the vehicle on each of its six sides in turn, and on
each rotated a full turn about the vertical while the magnetometer is sampled; then an ellipsoid fit.

Per side: the rest detector of the six-side accelerometer calibration, lenient as PX4's for the magnetometer (three
times the threshold, 0.5 s of rest), recognises the side; the vehicle must then turn (the gyro's integral past
0.5 rad on any axis, within five side intervals, else "timeout: no motion"), and the magnetometer is sampled for
``side_s`` seconds. From all the samples (six circles on the ellipsoid the hard and soft iron make of the field's
sphere) a least-squares quadric fit gives the centre (the hard iron, CAL_MAG0_*OFF) and a symmetric matrix that
maps the ellipsoid back onto a sphere of the same mean radius (the soft iron: CAL_MAG0_*SCALE on the diagonal,
*ODIAG off it): corrected = W (raw - offset), as PX4's.

The turns also measure the gyro's sensitivity, which the MPU-6050 leaves within +-3 % and no other calibration of
ours or PX4's touches (a rate loop holds the measured rate, so a roll-rate step flies 3 % off the command, and an
attitude integrated through a fast step lands that far off the truth). On each side the (bias-corrected) gyro is
integrated through the sampling, and once the fit has made the compass a sphere, the angle the calibrated field
turned about the gyro's rotation axis is a second, independent measure of the same turn: the slope of the gyro's
angle against the compass's, fitted over the side's samples (so a hand that turns unevenly or not quite a full
circle does not matter), is that axis' scale error. The axis a side measures is the one its rotation is about (the
vertical: x on back / front, y on left / right, z on up / down); both sides of an axis are averaged
(``gyro_scales``, stored as CAL_GYRO0_*SCALE: corrected = (raw - bias) * scale). A side turned less than
``MIN_GYRO_TURN_RAD`` measures nothing, and an axis without a side keeps its present scale.

The turns measure the accelerometer too: each is about the vertical, so the gyro's integral over it lies along the
vertical in the gyro's axes, and the accelerometer still on that side (before and after the turn, where the gyro
reads rest) reads the same vertical in its own axes. Over the six sides one least-squares map between the two gives
the accelerometer's cross-axis terms and misalignment relative to the gyro (``fit_accel_alignment``), which the
six-side fit cannot see: their z-into-x/y part the level horizon had taken for a board tilt of up to a degree and
turned the gyro and the compass by (on a chip square on the airframe). Stored as CAL_ACC0_M* (corrected = K c),
with the level's tilt split: the accelerometer's part in K, what is left the board's (vehicle.py). Measured
against the gyro, not the airframe: what both chips share (the gyro's own cross-axis terms) stays.

Pure but for numpy in the one-off fit (never in the loop).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.estimation.accel_cal import STILL_THR2, Event, SixSideCalibration, _event

GYRO_TURN_RAD = 0.5  # PX4's: a turn this far on any axis starts the side's sampling
MIN_SAMPLES = 30  # per side
MIN_GYRO_TURN_RAD = math.pi  # a side's compass turn must be this long to measure the gyro's scale on it
GYRO_SCALE_LIMIT = 0.1  # a measured scale further than this from 1 is not the chip's (+-3 %): not stored


def fit_ellipsoid(points: Sequence[tuple[float, float, float]]
                  ) -> tuple[tuple[float, float, float], tuple[float, ...]] | None:
    """((x, y, z offset), (xx, yy, zz, xy, xz, yz) of the symmetric correction W)), or None if the points do not
    span an ellipsoid."""
    p = np.asarray(points, dtype=float)
    if len(p) < 9:
        return None
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    # a x^2 + b y^2 + c z^2 + 2d xy + 2e xz + 2f yz + 2g x + 2h y + 2i z = 1
    d = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    v, *_ = np.linalg.lstsq(d, np.ones(len(p)), rcond=None)
    m = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    try:
        centre = -np.linalg.solve(m, v[6:9])
    except np.linalg.LinAlgError:
        return None
    k = 1.0 + centre @ m @ centre
    if not k > 0.0:
        return None
    m = m / k  # (r - c)^T m (r - c) = 1
    w, vec = np.linalg.eigh(m)
    if not np.all(w > 0.0):
        return None
    radius = float(np.prod(1.0 / np.sqrt(w)) ** (1.0 / 3.0))  # the ellipsoid's mean radius: kept, in gauss
    corr = vec @ np.diag(np.sqrt(w) * radius) @ vec.T
    offsets = (float(centre[0]), float(centre[1]), float(centre[2]))
    return offsets, (float(corr[0, 0]), float(corr[1, 1]), float(corr[2, 2]), float(corr[0, 1]), float(corr[0, 2]),
                     float(corr[1, 2]))


Vec3 = tuple[float, float, float]
TurnSample = tuple[float, Vec3, Vec3]  # (t s, the gyro's integral rad xyz, the raw mag xyz) at a mag sample
Offsets = Sequence[float]  # x, y, z (any sequence: the compiled build checks the declared type)
Corr = Sequence[float]  # xx, yy, zz, xy, xz, yz of the soft-iron matrix (fit_ellipsoid's)
Turn = tuple[int, float, npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]

SIDE_AXIS = {"back": 0, "front": 0, "left": 1, "right": 1, "up": 2, "down": 2}  # the body axis a side turns about
MAX_AXIS_OFF = math.cos(math.radians(20.0))  # a turn further than this from the side's axis is not measured


def _turn_side(records: Sequence[TurnSample], offsets: Offsets, corr: Corr, side: str) -> Turn | None:
    """One side's turn, [(t, gyro integral xyz, raw mag xyz)], as rows of the scale fit: (axis, sign, t, compass
    angle, gyro angle about the axis) arrays; None if the turn is not one about the side's axis or too short."""
    t = np.array([r[0] for r in records], dtype=float)
    g = np.array([r[1] for r in records], dtype=float)
    m = np.array([r[2] for r in records], dtype=float)
    span = g[-1] - g[0]
    turned = float(np.linalg.norm(span))
    if not turned > 0.0:
        return None
    axis = span / turned  # the rotation axis as the gyro sees it
    i = SIDE_AXIS[side]
    # A hand still setting the airframe on its side while it turns it: not a turn about one axis.
    if not abs(axis[i]) >= MAX_AXIS_OFF or int(np.argmax(np.abs(axis))) != i:
        return None
    xx, yy, zz, xy, xz, yz = corr
    w = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    b = (m - np.asarray(offsets)) @ w.T  # the calibrated field
    # The compass's own rotation axis: the field traces a circle about it (b . axis constant), so it is the normal of
    # the plane through the samples. Not the gyro's axis, which its cross-axis terms tilt by a degree or so: the
    # field's large component along the axis (the inclination) would then wobble the angle by degrees through a turn.
    c_axis = np.linalg.svd(b - b.mean(axis=0), full_matrices=False)[2][2]
    c_axis = c_axis if c_axis @ axis > 0.0 else -c_axis
    h = b - np.outer(b @ c_axis, c_axis)  # its part across the rotation axis, which the turn rotates
    # A right-handed frame across the axis, and the field's angle in it, unwrapped: the compass's turn.
    e1 = np.cross(c_axis, [1.0, 0.0, 0.0] if abs(c_axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(c_axis, e1)
    # The field is fixed in the world; seen from the body turning +theta about ``axis`` it turns -theta.
    compass = -np.unwrap(np.arctan2(h @ e2, h @ e1))
    if not abs(compass[-1] - compass[0]) >= MIN_GYRO_TURN_RAD:
        return None
    return i, float(np.sign(axis[i])), t - t[0], compass, g @ axis


def fit_gyro_scales(sides: Sequence[Sequence[TurnSample]], offsets: Offsets, corr: Corr, names: Sequence[str]
                    ) -> tuple[float | None, float | None, float | None]:
    """Per gyro axis, the correction (1 / measured scale) from the sides' turns, or None where no side measured it
    (or what it measured is not a chip's sensitivity error).

    Per axis one least-squares fit over its sides: gyro angle = scale * compass angle + sign * bias * t + a constant
    per side. The bias is what the gyro's calibration has left (the board has warmed since it: tenths of a deg/s,
    0.5 % of a turn at 90 deg/s); it reads with the turn on one side and against it on the opposite one, so with
    both sides it is told from the scale; with one side it is taken as zero."""
    rows: list[list[tuple[float, npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]]] = [
        [], [], []]
    for records, side in zip(sides, names, strict=True):
        if len(records) >= MIN_SAMPLES and (r := _turn_side(records, offsets, corr, side)) is not None:
            rows[r[0]].append(r[1:])
    out: list[float | None] = []
    for turns in rows:
        if not turns:
            out.append(None)
            continue
        with_bias = len({sign for sign, *_ in turns}) == 2
        n = sum(len(c) for _, _, c, _ in turns)
        cols = 1 + (1 if with_bias else 0) + len(turns)
        a, y, row = np.zeros((n, cols)), np.zeros(n), 0
        for k, (sign, t, compass, gyro) in enumerate(turns):
            rows_k = slice(row, row + len(t))
            a[rows_k, 0] = compass
            if with_bias:
                a[rows_k, 1] = sign * t
            a[rows_k, cols - len(turns) + k] = 1.0
            y[rows_k] = gyro
            row += len(t)
        solution, *_ = np.linalg.lstsq(a, y, rcond=None)
        scale = float(solution[0])
        correction = 1.0 / scale if scale > 0.0 else math.inf
        out.append(correction if abs(correction - 1.0) <= GYRO_SCALE_LIMIT else None)
    return out[0], out[1], out[2]


STILL_RATE_RAD_S = 0.05  # the gyro below this: the accelerometer's sample is one of the side at rest
MIN_STILL_SAMPLES = 20  # per side, for its vertical
ALIGN_LIMIT = 0.1  # an alignment term beyond this (6 deg) is not the chip's (+-2 % cross-axis): not stored
# A side whose turn is further than this from the vertical its accelerometer read is not a turn about the vertical
# (the level side, recognised on its legs before the hands took it, "turns" while they set it on the next side).
MAX_TURN_OFF_VERTICAL = math.cos(math.radians(5.0))


def _direction_map(src: npt.NDArray[np.float64], dst: npt.NDArray[np.float64]) -> npt.NDArray[np.float64] | None:
    """The off-diagonal terms of the least-squares map M with M src_i along dst_i over the sides (src_i any length;
    dst_i oriented along src_i: a turn's sense does not matter), or None when the sides are not about three axes or
    a term is beyond what a chip has. The diagonal is left out: a direction says nothing of scales."""
    if len(src) < 3 or len(src) != len(dst):
        return None
    norms_s = np.linalg.norm(src, axis=1)
    norms_d = np.linalg.norm(dst, axis=1)
    if not (np.all(norms_s > 0.0) and np.all(norms_d > 0.0)):
        return None
    if np.linalg.matrix_rank(src, tol=0.3 * float(norms_s.max())) < 3:
        return None  # the turns are not about three different axes
    u = dst / norms_d[:, None]
    u *= np.sign(np.sum(u * src, axis=1))[:, None]
    mt, *_ = np.linalg.lstsq(src, u * norms_s[:, None], rcond=None)  # src @ M^T = |src| u
    off: npt.NDArray[np.float64] = mt.T - np.diag(np.diag(mt.T))
    return off if bool(np.all(np.abs(off) <= ALIGN_LIMIT)) else None


def _correction(off: npt.NDArray[np.float64]) -> tuple[float, ...]:
    """(I + off)^-1 with ones on its diagonal (the scales stay the other calibrations'), row-major."""
    k = np.linalg.inv(np.eye(3) + off)
    k = k - np.diag(np.diag(k)) + np.eye(3)
    return tuple(float(x) for x in k.ravel())


def _sym(m: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    return 0.5 * (m + m.T)


def fit_accel_alignment(spans: Sequence[Sequence[float]], verticals: Sequence[Sequence[float]],
                        axes: Sequence[Sequence[float]] | None = None) -> tuple[float, ...] | None:
    """The accelerometer's correction from the sides' turns: K (row-major 3x3, ones on the diagonal) that maps it
    into the gyro's axes, or None when the sides do not span the three axes (or the fit is not a chip's).

    Each side turns about the vertical: the gyro's integral over the turn (``spans``, rad) lies along it in the
    gyro's axes, and the accelerometer at rest on that side (``verticals``, its mean specific force) reads it in
    its own. One least-squares map D (gyro axes -> accelerometer axes) over the sides: its off-diagonal terms are
    the difference of the two chips' cross-axis terms (to first order). A gyro bias left over adds the same vector
    to both sides of an axis, whose turns are opposite in the body: it cancels between them.

    With ``axes``, the turns' axes as the calibrated compass saw them (its field's circle's normal, oriented along
    the gyro's turn): the compass, made a sphere by a symmetric W, is the airframe's axes up to a rotation, so
    the symmetric part of the accelerometer's map from them is its own cross-axis error, which is taken out too
    (``fit_gyro_alignment`` takes out the gyro's); the rotation between accelerometer and gyro stays D's (a
    rotation of the compass, e.g. an external one mounted askew, cancels in D and in the symmetric parts). Without,
    K = (I + D)^-1: the accelerometer takes the gyro's cross-axis errors, which both then share."""
    s = np.asarray(spans, dtype=float)
    d = _direction_map(s, np.asarray(verticals, dtype=float))
    if d is None:
        return None
    if axes is not None:
        m_ac = _direction_map(np.asarray(axes, dtype=float), np.asarray(verticals, dtype=float))
        m_gc = _direction_map(np.asarray(axes, dtype=float), s)
        if m_ac is not None and m_gc is not None:
            d = _sym(m_ac) + (d - _sym(d))  # its own symmetric error, and D's rotation into the gyro's axes
    return _correction(d)


def fit_gyro_alignment(spans: Sequence[Sequence[float]], axes: Sequence[Sequence[float]]) -> tuple[float, ...] | None:
    """The gyro's correction (row-major, ones on the diagonal) for its symmetric cross-axis terms, from its turns'
    integrals against the compass's axes of the same turns (see fit_accel_alignment), or None. Its rotation part is
    not taken: it is the compass's mounting as much as the gyro's, and the level horizon takes the tilt out."""
    m = _direction_map(np.asarray(axes, dtype=float), np.asarray(spans, dtype=float))
    return None if m is None else _correction(_sym(m))


def compass_axis(records: Sequence[TurnSample], offsets: Offsets, corr: Corr) -> Vec3 | None:
    """A side's turn axis as the calibrated compass saw it: the normal of the plane its samples' circle lies in,
    oriented along the gyro's integral over the turn; None if it turned too little to tell."""
    if len(records) < MIN_SAMPLES:
        return None
    span = np.asarray(records[-1][1], dtype=float) - np.asarray(records[0][1], dtype=float)
    if not float(np.linalg.norm(span)) >= MIN_GYRO_TURN_RAD:
        return None
    xx, yy, zz, xy, xz, yz = corr
    w = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    b = (np.array([r[2] for r in records], dtype=float) - np.asarray(offsets)) @ w.T
    c = np.linalg.svd(b - b.mean(axis=0), full_matrices=False)[2][2]
    c = c if c @ span > 0.0 else -c
    return (float(c[0]), float(c[1]), float(c[2]))


@mypyc_attr(serializable=True)
class MagCalibration(SixSideCalibration):
    """Six sides with a turn on each; ``update(t, accel, gyro, mag)``. ``result`` as ``fit_ellipsoid``."""

    still_thr2 = 9.0 * STILL_THR2
    still_time_s = 0.5
    _turned: list[float]  # set when a side is recognised (_judge), mypy's declaration

    def __init__(self, side_s: float = 4.0) -> None:
        super().__init__()
        self.side_s = side_s
        self.samples: list[tuple[float, float, float]] = []
        self.turns: list[list[TurnSample]] = []  # per side: (t, the gyro's integral, the raw mag) at each mag sample
        self.turn_sides: list[str] = []  # the side each of ``turns`` was on
        self.gyro_scales: tuple[float | None, float | None, float | None] = (None, None, None)
        # Per side: the accelerometer's sum and count while the gyro reads rest (before and after the turn: the
        # turn's centripetal acceleration where the chip is off the axis must not tilt it), for its vertical.
        self.verticals: list[tuple[float, float, float]] = []
        self.accel_alignment: tuple[float, ...] | None = None  # fit_accel_alignment's, once done
        self.gyro_alignment: tuple[float, ...] | None = None  # fit_gyro_alignment's
        self._still_sum = [0.0, 0.0, 0.0]
        self._still_n = 0

    def update(self, t: float, ax: float, ay: float, az: float, gyro: tuple[float, float, float] | None = None,
               mag: tuple[float, float, float] | None = None) -> list[Event]:
        if self.finished:
            return []
        if self._phase == "detect":
            return self._detect(t, (ax, ay, az))
        if gyro is not None and max(abs(g) for g in gyro) < STILL_RATE_RAD_S:
            ss = self._still_sum
            ss[0] += ax
            ss[1] += ay
            ss[2] += az
            self._still_n += 1
        if self._phase == "turn":
            if gyro is not None:
                dt = t - self._t_prev if self._t_prev is not None else 0.0
                self._t_prev = t
                self._turned = [a + g * dt for a, g in zip(self._turned, gyro, strict=True)]
                if max(abs(a) for a in self._turned) > GYRO_TURN_RAD:
                    self._phase = "collect"
                    self._collect_start = t
                    self._side_samples: list[tuple[float, float, float]] = []
                    self._side_turn: list[TurnSample] = []  # the gyro's integral from the side's start
                    self._gyro_angle = (0.0, 0.0, 0.0)
            if self._phase == "turn" and t - self._turn_start > 5.0 * self.side_s:
                self.finished = True
                return [_event("failed", detail="timeout: no motion")]
            return []
        if gyro is not None:
            dt = t - self._t_prev if self._t_prev is not None else 0.0
            self._t_prev = t
            a = self._gyro_angle
            self._gyro_angle = (a[0] + gyro[0] * dt, a[1] + gyro[1] * dt, a[2] + gyro[2] * dt)
        if mag is not None:
            self._side_samples.append(mag)
            self._side_turn.append((t, self._gyro_angle, mag))
        if t - self._collect_start < self.side_s:
            return []
        side = self._side
        if len(self._side_samples) < MIN_SAMPLES:
            self.finished = True
            return [_event("failed", detail=f"not enough measurements for {side} side")]
        self.samples += self._side_samples
        self.turns.append(self._side_turn)
        self.turn_sides.append(side)
        n = self._still_n
        self.verticals.append((math.nan, math.nan, math.nan) if n < MIN_STILL_SAMPLES else
                              (self._still_sum[0] / n, self._still_sum[1] / n, self._still_sum[2] / n))
        self.means[side] = (0.0, 0.0, 0.0)  # done (the mean means nothing for the magnetometer)
        events = [_event("progress", progress=round(100 * len(self.means) / 6)), _event("side_done", side=side)]
        if len(self.means) == 6:
            self.finished = True
            self.result = fit_ellipsoid(self.samples)
            if self.result is None:
                return events + [_event("failed", detail="the samples do not fit an ellipsoid")]
            self.gyro_scales = fit_gyro_scales(self.turns, *self.result, self.turn_sides)
            self.accel_alignment, self.gyro_alignment = self._alignment()
            return events + [_event("done")]
        self._detect_reset(t)
        return events + [_event("pending", sides=self.pending())]

    def _alignment(self) -> tuple[tuple[float, ...] | None, tuple[float, ...] | None]:
        """(accelerometer, gyro) corrections over the sides that have a turn about the vertical their accelerometer
        read; each None when not measured."""
        spans: list[Vec3] = []
        verticals: list[Vec3] = []
        axes: list[Vec3 | None] = []
        assert self.result is not None  # the ellipsoid, fitted before
        offsets, corr = self.result
        for records, vertical in zip(self.turns, self.verticals, strict=True):
            if len(records) >= 2 and all(math.isfinite(c) for c in vertical):
                g0, g1 = records[0][1], records[-1][1]
                span = (g1[0] - g0[0], g1[1] - g0[1], g1[2] - g0[2])
                cos = abs(sum(a * b for a, b in zip(span, vertical, strict=True))) / (
                    math.hypot(*span) * math.hypot(*vertical) or math.inf)
                if cos >= MAX_TURN_OFF_VERTICAL:
                    spans.append(span)
                    verticals.append(vertical)
                    axes.append(compass_axis(records, offsets, corr))
        compass: list[Vec3] | None = [a for a in axes if a is not None]
        if compass is not None and len(compass) != len(axes):
            compass = None  # a side the compass could not tell: the gyro's axes are the reference
        accel = fit_accel_alignment(spans, verticals, compass)
        gyro = None if compass is None or accel is None else fit_gyro_alignment(spans, compass)
        return accel, gyro

    def _judge(self, t: float) -> list[Event]:
        events = super()._judge(t)
        if self._phase == "measure":  # recognised: instead of measuring still, ask for a turn
            self._still_sum = [0.0, 0.0, 0.0]
            self._still_n = 0
            self._phase = "turn"
            self._turn_start = t
            self._t_prev = t
            self._turned = [0.0, 0.0, 0.0]
            events = [events[0], _event("rotate", side=self._side, detail=f"{self.side_s:.1f}")]
        return events


def heading_check(offsets: Sequence[float], corr: Sequence[float]) -> bool:
    """A sanity bound on a fit before it is stored: offsets within 1 gauss, the correction within 50 %."""
    xx, yy, zz, xy, xz, yz = corr
    return (all(abs(o) < 1.0 for o in offsets) and all(0.5 < s < 1.5 for s in (xx, yy, zz))
            and all(abs(o) < 0.5 for o in (xy, xz, yz)) and math.isfinite(sum(corr)))
