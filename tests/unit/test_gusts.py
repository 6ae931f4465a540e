"""Gusts on the steady wind (autopilot/sim/wind.py): Dryden's low-altitude intensities and correlation times as a
first-order Gauss-Markov process, seeded; and the SIL hands them to JSBSim every tick."""

from __future__ import annotations

import math

import pytest

from autopilot.sim.wind import FT, GustyWind


def test_intensity_and_correlation_follow_dryden_low_altitude():
    w = GustyWind((0.0, 3.0, 0.0), seed=1, height_m=2.5)
    h_ft = 2.5 / FT
    k = 0.177 + 0.000823 * h_ft
    assert w.sigma_v_m_s == pytest.approx(0.3)  # 0.1 W20
    assert w.sigma_h_m_s == pytest.approx(0.3 / k**0.4)  # 0.59 m/s
    assert w.tau_h_s == pytest.approx(h_ft / k**1.2 * FT / 3.0)  # 6.4 s: L_u / W
    assert w.tau_v_s == pytest.approx(2.5 / 3.0)
    dt = 0.004
    east = [w.step(dt)[1] for _ in range(200_000)]  # 800 s, ~125 correlation times
    mean = sum(east) / len(east)
    sd = math.sqrt(sum((v - mean) ** 2 for v in east) / len(east))
    assert mean == pytest.approx(3.0, abs=0.15)
    assert sd == pytest.approx(w.sigma_h_m_s, rel=0.15)
    # Correlation one tau apart is exp(-1) for a first-order process.
    lag = round(w.tau_h_s / dt)
    d = [v - mean for v in east]
    rho = sum(a * b for a, b in zip(d, d[lag:], strict=False)) / (len(d) - lag) / sd**2
    assert rho == pytest.approx(math.exp(-1.0), abs=0.12)


def test_seeded_and_zero_intensity_is_the_steady_wind():
    a, b, c = (GustyWind((1.0, 2.0, 0.0), seed=s) for s in (4, 4, 5))
    sa = [a.step(0.004) for _ in range(100)]
    assert sa == [b.step(0.004) for _ in range(100)]
    assert sa != [c.step(0.004) for _ in range(100)]
    calm = GustyWind((1.0, 2.0, 0.0), seed=4, intensity=0.0)
    assert {calm.step(0.004) for _ in range(100)} == {(1.0, 2.0, 0.0)}


def test_sil_hands_the_gusts_to_jsbsim_and_no_gusts_leave_the_wind_steady():
    from autopilot.runtime.sil import Sil

    gusty = Sil(seed=0, wind_ned_m_s=(0.0, 3.0, 0.0), gusts=1.0)
    steady = Sil(seed=0, wind_ned_m_s=(0.0, 3.0, 0.0))
    seen, calm = [], []
    for _ in range(250):  # 1 s
        gusty.step()
        steady.step()
        seen.append(gusty.sim.get_property("atmosphere/wind-east-fps") * FT)
        calm.append(steady.sim.get_property("atmosphere/wind-east-fps") * FT)
    assert max(seen) - min(seen) > 0.05 and all(abs(v - 3.0) < 3.0 for v in seen)
    assert calm == pytest.approx([3.0] * len(calm), abs=1e-9)
