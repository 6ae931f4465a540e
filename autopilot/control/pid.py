"""The one PID of the cascade, with the habits of flight code (ArduPilot AC_PID, PX4 RateControl).

- Derivative on the measurement, so a setpoint step gives no kick; the setpoint's own rate, when the
  caller knows it, enters as ``setpoint_rate``. The differentiated measurement goes through a
  first-order low-pass, because differentiating a gyro amplifies exactly the noise the motors shake in.
  When the caller already has the measurement's derivative (velocity for a position loop) it passes
  ``measurement_rate`` and nothing is differentiated.
- The integrator lives in output units (the running sum of ki*e*dt): changing ki in flight does not
  make the output jump, and ``i_limit`` reads in output units like PX4's MC_RR_INT_LIM.
- No wind-up: the integrator never moves in the direction that would push the output past its limit,
  nor past a limit the caller reports with ``set_saturation`` (the mixer's flags: the actuator cannot
  follow), so it is ready to act the moment the error turns.
- Non-finite input or dt <= 0 is refused: nothing changes, the last output comes back, ``rejected``
  counts it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

INF = math.inf
TWO_PI = 2.0 * math.pi
_ALPHAS_KEPT = 16  # D-filter coefficients remembered per PID (by dt; a dt that wanders widely recomputes the rest)


def clamp(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi]; a conditional, because min(max()) costs five times as much in the loop."""
    return lo if x < lo else hi if x > hi else x


class PidGains(NamedTuple):
    """One axis's gains, in that loop's output units per unit of error; ``i_limit`` in output units."""

    kp: float
    ki: float
    kd: float
    i_limit: float


@mypyc_attr(serializable=True)
class PID:
    """u = kp*e + I + kd*(setpoint_rate - d(measurement)/dt) + feedforward, clamped to [out_min, out_max]."""

    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float,
        i_limit: float,
        out_min: float = -INF,
        out_max: float = INF,
        d_cutoff_hz: float | None = None,
    ) -> None:
        self.rejected = 0  # a lifetime diagnostic: reset() keeps it
        self.reset()
        self.set_gains(kp, ki, kd, i_limit, out_min, out_max, d_cutoff_hz)

    def set_gains(
        self,
        kp: float,
        ki: float,
        kd: float,
        i_limit: float,
        out_min: float = -INF,
        out_max: float = INF,
        d_cutoff_hz: float | None = None,
    ) -> None:
        """Replace every setting (the same arguments as the constructor); the state carries over."""
        if not all(math.isfinite(g) for g in (kp, ki, kd, i_limit)) or i_limit < 0.0:
            raise ValueError(f"PID gains must be finite and i_limit >= 0: {kp!r}, {ki!r}, {kd!r}, {i_limit!r}")
        if d_cutoff_hz is not None and not d_cutoff_hz > 0.0:
            raise ValueError(f"d_cutoff_hz must be > 0 or None, got {d_cutoff_hz!r}")
        self.kp, self.ki, self.kd, self.i_limit = float(kp), float(ki), float(kd), float(i_limit)
        self.d_cutoff_hz = d_cutoff_hz
        self._alpha_dt = -1.0  # the D filter's coefficient is recomputed on the next update
        # The coefficients computed, by dt: the vehicle's dt comes from the IMU's timestamps, which differ from tick
        # to tick in the last bits (five values in a hover), so one remembered dt missed on most ticks and took an
        # exp() each time.
        self._alphas: dict[float, float] = {}
        self.set_output_limits(out_min, out_max)
        if self.ki == 0.0:
            self.i_term = 0.0  # with I switched off, a stored integral would be a constant nobody can trim
        self.i_term = clamp(self.i_term, -self.i_limit, self.i_limit)

    def set_output_limits(self, out_min: float, out_max: float) -> None:
        """Move the output clamp alone (the altitude loop's limits follow the tilt every step)."""
        if not out_min <= out_max:
            raise ValueError(f"out_min {out_min!r} must not exceed out_max {out_max!r}")
        self.out_min, self.out_max = float(out_min), float(out_max)

    def set_saturation(self, positive: bool, negative: bool) -> None:
        """Whether the actuator downstream cannot follow a larger (positive) or smaller (negative) output.

        Holds until changed or reset; the rate controller sets it every step from the mixer's flags.
        """
        self.sat_positive, self.sat_negative = bool(positive), bool(negative)

    def reset(self) -> None:
        """Forget the integral and the derivative's history: the first update after has no D spike."""
        self.i_term = 0.0
        self.p_term = 0.0
        self.d_term = 0.0
        self.ff_term = 0.0
        self.output = 0.0
        self.sat_positive = False
        self.sat_negative = False
        self._prev_measurement: float | None = None
        self._d_filtered = 0.0  # low-passed d(measurement)/dt

    def update(
        self,
        setpoint: float,
        measurement: float,
        dt: float,
        measurement_rate: float | None = None,
        setpoint_rate: float = 0.0,
        feedforward: float = 0.0,
    ) -> float:
        # NaN and inf survive addition, so one isfinite on the sum refuses any bad input (and sums that
        # overflow, which are no better) for the cost of a single call.
        total = (setpoint + measurement + dt + setpoint_rate + feedforward
                 + (0.0 if measurement_rate is None else measurement_rate))
        if not (dt > 0.0 and math.isfinite(total)):
            self.rejected += 1
            return self.output

        if measurement_rate is not None:  # tested here, not through a stored bool: mypy narrows only on the test
            d_measurement = measurement_rate
        elif self._prev_measurement is None:
            d_measurement = self._d_filtered  # nothing to differentiate yet: no spike after reset
        else:
            raw = (measurement - self._prev_measurement) / dt
            if dt != self._alpha_dt:
                alpha = self._alphas.get(dt)
                if alpha is None:
                    self._set_alpha(dt)
                else:
                    self._alpha_dt, self._alpha = dt, alpha
            d_measurement = self._d_filtered + self._alpha * (raw - self._d_filtered)
        self._d_filtered = d_measurement  # also when given, so a switch back to differentiating is smooth
        self._prev_measurement = measurement

        error = setpoint - measurement
        p = self.kp * error
        d = self.kd * (setpoint_rate - d_measurement)
        rest = p + d + feedforward
        i = self.i_term
        di = self.ki * error * dt
        # Integrate only up to the integral that puts the output on its limit, never beyond; an integral
        # already past it (P and D swung the other way) is kept, not pulled back, so the loop stays calm.
        if di > 0.0 and not self.sat_positive:
            room = self.out_max - rest
            if i < room:
                i = min(i + di, room)
        elif di < 0.0 and not self.sat_negative:
            room = self.out_min - rest
            if i > room:
                i = max(i + di, room)
        lim = self.i_limit
        if i > lim:
            i = lim
        elif i < -lim:
            i = -lim

        self.p_term, self.i_term, self.d_term, self.ff_term = p, i, d, feedforward
        out = rest + i
        if out > self.out_max:
            out = self.out_max
        elif out < self.out_min:
            out = self.out_min
        self.output = out
        return out

    def _set_alpha(self, dt: float) -> None:
        """Weight of the new sample in the D low-pass: exact for a first-order lag held over dt."""
        self._alpha_dt = dt
        self._alpha = 1.0 if self.d_cutoff_hz is None else 1.0 - math.exp(-TWO_PI * self.d_cutoff_hz * dt)
        if len(self._alphas) < _ALPHAS_KEPT:
            self._alphas[dt] = self._alpha
