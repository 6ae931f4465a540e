"""Clocks and the fixed-rate scheduler.

The flight stack never reads the wall clock: it is handed a clock. ``SimClock`` advances only when the
simulator steps (lockstep SIL: deterministic, as fast as the CPU allows); ``WallClock`` follows
``time.monotonic`` on hardware. The scheduler's own cost timer is separate from the flight clock:
it measures how long a tick took to compute, which is a fact about the CPU, not about flight time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)


class Clock(Protocol):
    """What the flight stack is handed as its clock: ``SimClock`` or ``WallClock`` (or a test's own)."""

    def now(self) -> float: ...

    def sleep_until(self, t_s: float) -> None: ...


@mypyc_attr(serializable=True)
class SimClock:
    """Simulated time in seconds; advanced by whoever steps the physics."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = start_s

    def now(self) -> float:
        return self._now_s

    def advance(self, dt_s: float) -> None:
        if not dt_s >= 0.0:
            raise ValueError(f"clock can only move forward, got dt={dt_s!r}")
        self._now_s += dt_s

    def sleep_until(self, t_s: float) -> None:
        """In lockstep nothing waits: time jumps."""
        self._now_s = max(self._now_s, t_s)


class WallClock:
    """Monotonic wall time in seconds since construction."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep_until(self, t_s: float) -> None:
        delay = t_s - self.now()
        if delay > 0:
            time.sleep(delay)


@mypyc_attr(serializable=True)
class TickStats:
    """Per-tick compute time, start jitter and overruns of a fixed-rate loop."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.ticks = 0
        self.overruns = 0
        self.max_duration_s = 0.0
        self.max_jitter_s = 0.0
        self._sum_duration_s = 0.0

    def record(self, duration_s: float, jitter_s: float) -> None:
        self.ticks += 1
        self._sum_duration_s += duration_s
        if duration_s > self.max_duration_s:
            self.max_duration_s = duration_s
        jitter_s = abs(jitter_s)
        if jitter_s > self.max_jitter_s:
            self.max_jitter_s = jitter_s
        if duration_s > self.period_s:
            self.overruns += 1

    @property
    def mean_duration_s(self) -> float:
        return self._sum_duration_s / self.ticks if self.ticks else 0.0

    @property
    def load(self) -> float:
        """Mean fraction of the period spent computing."""
        return self.mean_duration_s / self.period_s


class RateGroup:
    """Runs every ``divider``-th tick of the main loop: every rate is the loop rate over an integer."""

    def __init__(self, loop_hz: float, rate_hz: float) -> None:
        divider = loop_hz / rate_hz
        if divider < 1 or abs(divider - round(divider)) > 1e-9:
            raise ValueError(f"{rate_hz} Hz is not the loop rate {loop_hz} Hz over a whole number")
        self.divider = round(divider)
        self.rate_hz = loop_hz / self.divider

    def due(self, tick: int) -> bool:
        return tick % self.divider == 0


class Scheduler:
    """A fixed-rate loop: ``run_tick(fn)`` waits for the next period on the clock, calls ``fn(tick, now)``
    and records how long it took with ``timer`` (a CPU timer, by default ``time.perf_counter``)."""

    def __init__(self, clock: Clock, loop_hz: float, timer: Callable[[], float] = time.perf_counter) -> None:
        if not (math.isfinite(loop_hz) and loop_hz > 0):
            raise ValueError(f"loop rate must be positive, got {loop_hz!r}")
        self.clock = clock
        self.loop_hz = loop_hz
        self.period_s = 1.0 / loop_hz
        self.stats = TickStats(self.period_s)
        self.tick = 0
        self._timer = timer
        self._next_s = clock.now()

    def run_tick(self, fn: Callable[[int, float], object]) -> None:
        self.clock.sleep_until(self._next_s)
        now = self.clock.now()
        jitter = now - self._next_s
        start = self._timer()
        fn(self.tick, now)
        self.stats.record(self._timer() - start, jitter)
        self.tick += 1
        self._next_s += self.period_s
        if now - self._next_s > self.period_s:
            # Fell more than a period behind (a debugger, a stalled host): skip ahead rather than
            # burst-run missed ticks; the overrun counter already says it happened.
            self._next_s = now + self.period_s
