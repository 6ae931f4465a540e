"""When a periodic message is due, on the simulated (or wall) clock the services are ticked with."""

from __future__ import annotations

import math

# Tick times are sums of floats, and so are due times: allow them to miss each other by this much.
TOLERANCE_S = 1e-6


class Periodic:
    """Due every ``period_s`` from the first call on, keeping the phase (the average rate is exact
    whatever the tick rate); after a stall it restarts from then instead of sending a burst.
    A period of 0 or less, or infinite, is never due."""

    __slots__ = ("period_s", "_next_s")

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._next_s = -math.inf

    def set_period(self, period_s: float) -> None:
        self.period_s = period_s
        self._next_s = -math.inf  # a new rate starts now

    @property
    def next_s(self) -> float:
        """When it is next due (-inf: at the next call; inf: never)."""
        return self._next_s if 0.0 < self.period_s < math.inf else math.inf

    def due(self, now_s: float) -> bool:
        period = self.period_s
        if not 0.0 < period < math.inf or now_s < self._next_s - TOLERANCE_S:
            return False
        self._next_s += period
        if self._next_s <= now_s + TOLERANCE_S:
            self._next_s = now_s + period
        return True
