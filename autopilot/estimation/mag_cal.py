"""The magnetometer calibration, as PX4's commander runs it: the vehicle on each of its six sides in turn, and on
each rotated a full turn about the vertical while the magnetometer is sampled; then an ellipsoid fit.

Per side: the rest detector of the six-side accelerometer calibration, lenient as PX4's for the magnetometer (three
times the threshold, 0.5 s of rest), recognises the side; the vehicle must then turn (the gyro's integral past
0.5 rad on any axis, within five side intervals, else "timeout: no motion"), and the magnetometer is sampled for
``side_s`` seconds. From all the samples (six circles on the ellipsoid the hard and soft iron make of the field's
sphere) a least-squares quadric fit gives the centre (the hard iron, CAL_MAG0_*OFF) and a symmetric matrix that
maps the ellipsoid back onto a sphere of the same mean radius (the soft iron: CAL_MAG0_*SCALE on the diagonal,
*ODIAG off it): corrected = W (raw - offset), as PX4's.

Pure but for numpy in the one-off fit (never in the loop).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from autopilot.estimation.accel_cal import STILL_THR2, Event, SixSideCalibration, _event

if TYPE_CHECKING:
    from collections.abc import Sequence

GYRO_TURN_RAD = 0.5  # PX4's: a turn this far on any axis starts the side's sampling
MIN_SAMPLES = 30  # per side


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


class MagCalibration(SixSideCalibration):
    """Six sides with a turn on each; ``update(t, accel, gyro, mag)``. ``result`` as ``fit_ellipsoid``."""

    still_thr2 = 9.0 * STILL_THR2
    still_time_s = 0.5
    _turned: list[float]  # set when a side is recognised (_judge), mypy's declaration

    def __init__(self, side_s: float = 4.0) -> None:
        super().__init__()
        self.side_s = side_s
        self.samples: list[tuple[float, float, float]] = []

    def update(self, t: float, ax: float, ay: float, az: float, gyro: tuple[float, float, float] | None = None,
               mag: tuple[float, float, float] | None = None) -> list[Event]:
        if self.finished:
            return []
        if self._phase == "detect":
            return self._detect(t, (ax, ay, az))
        if self._phase == "turn":
            if gyro is not None:
                dt = t - self._t_prev if self._t_prev is not None else 0.0
                self._t_prev = t
                self._turned = [a + g * dt for a, g in zip(self._turned, gyro, strict=True)]
                if max(abs(a) for a in self._turned) > GYRO_TURN_RAD:
                    self._phase = "collect"
                    self._collect_start = t
                    self._side_samples: list[tuple[float, float, float]] = []
            if self._phase == "turn" and t - self._turn_start > 5.0 * self.side_s:
                self.finished = True
                return [_event("failed", detail="timeout: no motion")]
            return []
        if mag is not None:
            self._side_samples.append(mag)
        if t - self._collect_start < self.side_s:
            return []
        side = self._side
        if len(self._side_samples) < MIN_SAMPLES:
            self.finished = True
            return [_event("failed", detail=f"not enough measurements for {side} side")]
        self.samples += self._side_samples
        self.means[side] = (0.0, 0.0, 0.0)  # done (the mean means nothing for the magnetometer)
        events = [_event("progress", progress=round(100 * len(self.means) / 6)), _event("side_done", side=side)]
        if len(self.means) == 6:
            self.finished = True
            self.result = fit_ellipsoid(self.samples)
            if self.result is None:
                return events + [_event("failed", detail="the samples do not fit an ellipsoid")]
            return events + [_event("done")]
        self._detect_reset(t)
        return events + [_event("pending", sides=self.pending())]

    def _judge(self, t: float) -> list[Event]:
        events = super()._judge(t)
        if self._phase == "measure":  # recognised: instead of measuring still, ask for a turn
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
