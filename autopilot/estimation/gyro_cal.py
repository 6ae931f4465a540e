"""Start-up gyro-bias calibration: average the gyro over a still window, refuse the window if it moved.

The vehicle sits still for ``duration_s`` (CAL_GYRO_TIME); the mean gyro reading over that window is the
bias to subtract. Motion shows as spread: when any axis' standard deviation over the window exceeds
``max_dev`` (CAL_GYRO_MAXDEV, rad/s) the window is thrown away and a new one starts with the next
sample, and the restart is counted (so the pre-arm check can say "keep the vehicle still").
The standard deviation is the test rather than max - min: the range of pure noise grows with the number
of samples, so a range limit would refuse a still vehicle at high rates. A sample further than
``4 * max_dev`` from the running mean restarts at once rather than at the end of the window: a bump is
obvious, and waiting out the window would only delay the retry.

Pure: sample timestamps come in with the samples.
"""

from __future__ import annotations

from math import sqrt
from typing import Final

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

_INF: Final = float("inf")
# Fewer samples than this make the spread test meaningless, whatever the window's length.
MIN_SAMPLES = 10
# What ``recalibrate`` hands back for ``restore``: (bias, std) in rad/s.
GyroCalResult = tuple[tuple[float, float, float], tuple[float, float, float] | None]


@mypyc_attr(serializable=True)
class GyroCalibration:
    def __init__(self, duration_s: float = 1.0, max_dev: float = 0.05) -> None:
        self.configure(duration_s, max_dev)
        self.restarts = 0
        self.refused = 0
        self.reset()

    def configure(self, duration_s: float, max_dev: float) -> None:
        self.duration_s = max(0.0, float(duration_s))
        self.max_dev = float(max_dev)

    def reset(self) -> None:
        """Forget any result and start a new window with the next sample."""
        # Zero until known, so that a caller can subtract it from the first sample on.
        self.bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.std: tuple[float, float, float] | None = None
        self.done = False
        # Why the last window was refused ("" if none was): for the pre-arm report.
        self.refusal = ""
        self._restart()

    def recalibrate(self) -> GyroCalResult | None:
        """Start a new window, but keep correcting with the current bias until it closes. Returns the result
        it replaces ((bias, std), or None if there was none), for ``restore``."""
        previous = (self.bias, self.std) if self.done else None
        self.reset()
        if previous is not None:
            self.bias = previous[0]
        return previous

    def restore(self, result: GyroCalResult) -> None:
        """Put back a result ``recalibrate`` returned: a failed or cancelled re-calibration keeps the old one."""
        self.bias, self.std = result
        self.done = True
        self.refusal = ""

    def _restart(self) -> None:
        self._t0: float | None = None
        self._n = 0
        # Welford's running mean and sum of squared deviations: no cancellation when the bias is large.
        self._mean = [0.0, 0.0, 0.0]
        self._m2 = [0.0, 0.0, 0.0]

    def update(self, t: float, gx: float, gy: float, gz: float) -> bool:
        """Add one sample (rad/s, at time ``t`` seconds); True once the bias is known."""
        if self.done:
            return True
        s = gx + gy + gz
        if not -_INF < s < _INF:
            self.refused += 1
            return False
        if self._t0 is not None and t < self._t0:
            # Time ran backwards (a clock reset): the window means nothing any more.
            self._restart()
        if self._t0 is None:
            self._t0 = t
        n = self._n = self._n + 1
        mean, m2 = self._mean, self._m2
        jump = 4.0 * self.max_dev
        for i, g in enumerate((gx, gy, gz)):
            d = g - mean[i]
            if n > MIN_SAMPLES and abs(d) > jump:
                self._fail(f"vehicle moved: gyro {abs(d):.3f} rad/s off its mean (limit {jump:.3f})")
                return False
            mean[i] += d / n
            m2[i] += d * (g - mean[i])
        if t - self._t0 < self.duration_s or n < MIN_SAMPLES:
            return False
        std = tuple(sqrt(v / (n - 1)) for v in m2)
        if max(std) > self.max_dev:
            self._fail(f"vehicle moving: gyro std {max(std):.3f} rad/s (limit {self.max_dev:.3f})")
            return False
        self.std = (std[0], std[1], std[2])
        self.bias = (mean[0], mean[1], mean[2])
        self.done = True
        self.refusal = ""
        return True

    def _fail(self, why: str) -> None:
        self.restarts += 1
        self.refusal = why
        self._restart()
