"""Gusts on top of the steady wind: first-order Gauss-Markov turbulence with Dryden's low-altitude intensities.

MIL-F-8785C / MIL-HDBK-1797 below 1000 ft: sigma_w = 0.1 W20 (W20 the mean wind at 20 ft), sigma_u = sigma_v =
sigma_w / (0.177 + 0.000823 h)^0.4, scale lengths L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2 (h in ft).
A hovering vehicle sits in turbulence the mean wind carries past it (Taylor's frozen field), so each component's
correlation time is L / W. Dryden's spectra are first order for u (and nearly for v, w): an exact discrete
first-order step per tick, x += (1 - phi) (0 - x) + sigma sqrt(1 - phi^2) n, is that spectrum's shape.

Seeded and stepped by the SIL loop, so a run stays deterministic for its seed.
"""

from __future__ import annotations

import math
import random

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

FT = 0.3048


@mypyc_attr(serializable=True)
class GustyWind:
    """The steady ``mean_ned_m_s`` plus gusts, body-independent (NED), stepped every ``dt_s``."""

    def __init__(self, mean_ned_m_s: tuple[float, float, float], seed: int = 0, height_m: float = 2.5,
                 intensity: float = 1.0) -> None:
        """``intensity`` scales Dryden's sigmas (1: the standard's for this mean wind)."""
        self.mean = tuple(float(v) for v in mean_ned_m_s)
        speed = math.hypot(self.mean[0], self.mean[1])
        h_ft = max(height_m / FT, 10.0 / 12.0)  # the formulas hold above a few inches; take-off starts lower
        k = 0.177 + 0.000823 * h_ft
        sigma_w = 0.1 * speed * intensity  # the mean at the vehicle's height taken as W20: the wind it is flown in
        self.sigma_h_m_s = sigma_w / k**0.4
        self.sigma_v_m_s = sigma_w
        carry = max(speed, 0.5)  # m/s: below this the field is not carried past but lingers
        self.tau_h_s = h_ft / k**1.2 * FT / carry
        self.tau_v_s = h_ft * FT / carry
        self._rng = random.Random(0x6057 ^ seed)
        self._gust = [0.0, 0.0, 0.0]
        self._dt: float | None = None
        self._phi: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._drive: tuple[float, ...] = (0.0, 0.0, 0.0)

    def step(self, dt_s: float) -> tuple[float, float, float]:
        """The wind (NED m/s, where the air moves to) for the next ``dt_s``."""
        if dt_s != self._dt:
            self._dt = dt_s
            phis = []
            drives = []
            for tau, sigma in ((self.tau_h_s, self.sigma_h_m_s), (self.tau_h_s, self.sigma_h_m_s),
                               (self.tau_v_s, self.sigma_v_m_s)):
                phi = math.exp(-dt_s / tau)
                phis.append(phi)
                drives.append(sigma * math.sqrt(1.0 - phi * phi))
            self._phi, self._drive = tuple(phis), tuple(drives)
        g, gauss = self._gust, self._rng.gauss
        for i in range(3):
            g[i] = self._phi[i] * g[i] + self._drive[i] * gauss(0.0, 1.0)
        m = self.mean
        return (m[0] + g[0], m[1] + g[1], m[2] + g[2])
