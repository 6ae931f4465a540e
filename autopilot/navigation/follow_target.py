"""The follow-target estimate: where the target is now, smoothed and predicted from its fixes.

As PX4's follow-target estimator does (its behaviour, not its code): position fixes and velocity fixes are
fused into a position-and-velocity estimate per axis, and between fixes the estimate is predicted forward
with its velocity, so a target reported once a second is still followed smoothly. A velocity alone moves
the estimate only once a position has been fused (there is nothing to integrate from before); a target
not heard of for ``timeout_s`` is lost, and the next position starts the estimate afresh.

The fusion is an alpha-beta filter with gains set by time constants, so it behaves alike at 1 Hz and at
50 Hz: ``responsiveness`` (FLW_TGT_RS, 0..1) makes the position time constant 0.2 s (0) to 5.2 s (1), and
the velocity follows the position residuals with the critically damped beta of an alpha three times slower. A measured
velocity is blended in with the same weight. Vertical: z is smoothed alike, NaN while no fix gave one.

A pure class: numbers in, numbers out, the caller's clock.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

NAN = math.nan
TARGET_TIMEOUT_S = 3.0  # no fix for this long: the target is lost
VELOCITY_LAG = 3.0
MAX_DT_S = 2.0  # a gap longer than this between fixes is not trusted to differentiate positions over


class TargetEstimate(NamedTuple):
    """The target now, local NED."""

    x_m: float
    y_m: float
    z_m: float  # NaN when no fix carried an altitude
    vx_m_s: float
    vy_m_s: float
    vz_m_s: float


@mypyc_attr(serializable=True)
class TargetFilter:
    def __init__(self, responsiveness: float = 0.1, timeout_s: float = TARGET_TIMEOUT_S) -> None:
        self.timeout_s = timeout_s
        self.set_responsiveness(responsiveness)
        self.reset()

    def set_responsiveness(self, responsiveness: float) -> None:
        self.tau_s = 0.2 + 5.0 * min(max(responsiveness, 0.0), 1.0)

    def reset(self) -> None:
        self.t_s = NAN  # when the state below was valid
        self.last_fix_s = NAN  # when a fix last arrived (position or velocity)
        self.pos = [NAN, NAN, NAN]
        self.vel = [0.0, 0.0, 0.0]
        self.positions = 0  # position fixes fused since the last reset

    @property
    def has_position(self) -> bool:
        return self.positions > 0

    def lost(self, now_s: float) -> bool:
        """No usable estimate: never a position, or nothing heard for ``timeout_s``."""
        return not self.has_position or not now_s - self.last_fix_s <= self.timeout_s

    def _predict(self, now_s: float) -> None:
        dt = now_s - self.t_s
        if dt > 0.0:
            for i in range(3):
                if math.isfinite(self.pos[i]):
                    self.pos[i] += self.vel[i] * dt
            self.t_s = now_s

    def update(self, now_s: float, x_m: float, y_m: float, z_m: float, vx_m_s: float, vy_m_s: float,
               vz_m_s: float) -> None:
        """A fix at ``now_s``: position (x, y together; z alone) and velocity (vx, vy together; vz alone), NaN
        where not given."""
        if self.has_position and self.lost(now_s):
            self.reset()  # a lost target starts again from its next position, with no stale velocity
        has_xy = math.isfinite(x_m) and math.isfinite(y_m)
        has_vxy = math.isfinite(vx_m_s) and math.isfinite(vy_m_s)
        if not self.has_position:
            if not has_xy:
                return  # a velocity with no position to integrate it from: nothing to do yet
            self.pos = [x_m, y_m, z_m if math.isfinite(z_m) else NAN]
            self.vel = [vx_m_s if has_vxy else 0.0, vy_m_s if has_vxy else 0.0,
                        vz_m_s if math.isfinite(vz_m_s) else 0.0]
            self.t_s = self.last_fix_s = now_s
            self.positions = 1
            return
        dt = min(max(now_s - self.last_fix_s, 0.0), MAX_DT_S)
        self._predict(now_s)
        self.last_fix_s = now_s
        alpha = 1.0 - math.exp(-dt / self.tau_s) if dt > 0.0 else 0.0
        # The velocity learnt from positions is slower than the position (VELOCITY_LAG times its time constant):
        # differencing 1 m noise a second apart would swing it by metres per second otherwise.
        alpha_v = 1.0 - math.exp(-dt / (VELOCITY_LAG * self.tau_s)) if dt > 0.0 else 0.0
        beta = alpha_v * alpha_v / (2.0 - alpha_v)
        measured = ((x_m, vx_m_s, has_xy, has_vxy), (y_m, vy_m_s, has_xy, has_vxy),
                    (z_m, vz_m_s, math.isfinite(z_m), math.isfinite(vz_m_s)))
        for i, (p, v, has_p, has_v) in enumerate(measured):
            if has_p:
                if not math.isfinite(self.pos[i]):
                    self.pos[i] = p  # the first altitude
                else:
                    residual = p - self.pos[i]
                    self.pos[i] += alpha * residual
                    if dt > 0.0 and not has_v:
                        self.vel[i] += beta * residual / dt
            if has_v:
                self.vel[i] += alpha * (v - self.vel[i]) if dt > 0.0 else 0.0
        if has_xy:
            self.positions += 1

    def estimate(self, now_s: float) -> TargetEstimate | None:
        """The target predicted to ``now_s``; None while lost."""
        if self.lost(now_s):
            return None
        dt = max(now_s - self.t_s, 0.0)
        x, y, z = (p + v * dt if math.isfinite(p) else NAN for p, v in zip(self.pos, self.vel, strict=True))
        return TargetEstimate(x, y, z, *self.vel)
