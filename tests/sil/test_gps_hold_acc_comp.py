"""A GPS position hold holds its own estimate (issue 11). Under ATT_ACC_COMP the accelerometer had the position
filter's acceleration removed before Madgwick; built on the attitude filter's own rotation, that cancels the
accelerometer (f - R^T (R f + g - b) = R^T (b - g)), so with GPS's noisy fixes the tilt was held only by the slowly
learned bias: the pitch error wandered +-3.5 deg with a 13 s period (seed 44) and the vehicle swung 0.76 m about its
own estimate over the hold's last 5 s (seed 21; motion capture: under 0.06 m). Under GNSS the horizontal part removed
is now the fixes' own (FixAcceleration): 0.21 m. The calibrated grade on the experiments' GPS world; about 10 s."""

from __future__ import annotations

import numpy as np

from autopilot.estimation.linear_accel import FixAcceleration
from tools.experiments import paper
from tools.experiments import seeds as S

SEED = 21


def test_a_gps_position_hold_holds_its_estimate_within_0_3_m_over_the_last_5_s():
    cfg = next(c for c in S.MAIN if c.name == "gps")
    sil = S.calibrated_sil(SEED, cfg)
    assert sil.params["ATT_ACC_COMP"] == 1  # the compensation is on: this is its flight, not plain Madgwick's
    flight = paper.run_position_hold(seed=SEED, profile=cfg.profile, sensors=S.GRADE,
                                     setup=paper.Setup(params=cfg.params, sil=sil))
    t, s = flight.t, flight.series
    t0, t1 = flight.hold
    last = (t >= t1 - 5.0) & (t <= t1)
    assert last.sum() > 100  # the window was recorded
    off = np.hypot(s["x_estimate"] - s["x_setpoint"], s["y_estimate"] - s["y_setpoint"])[last]
    assert off.max() < 0.3, off.max()  # m; 0.76 with the filter's own acceleration removed
    assert flight.figures["steady_state_error"] < 1.5  # m, truth vs setpoint (1.22): the GPS error on top


def test_the_fixes_acceleration_is_the_slope_of_their_velocity_and_lapses_without_fresh_ones():
    fa = FixAcceleration(window_s=1.0, stale_s=0.5)
    for k in range(2):
        fa.add(0.1 * k, 0.0, 0.0, 0.1 * k + 0.15)
    assert fa.acceleration(0.3) is None  # two fixes: no slope yet
    for k in range(2, 20):  # 10 Hz, 0.15 s late, accelerating 1.5 m/s^2 north and -0.5 east
        t = 0.1 * k
        fa.add(t, 1.5 * t, 2.0 - 0.5 * t, t + 0.15)
    a = fa.acceleration(2.06)
    assert a is not None
    assert abs(a[0] - 1.5) < 1e-9 and abs(a[1] + 0.5) < 1e-9
    assert fa.acceleration(2.05 + 0.51) is None  # the last fix arrived at 2.05: stale after 0.5 s
    fa.add(2.0, float("nan"), 0.0, 2.1)  # a fix without velocity starts over
    assert fa.acceleration(2.1) is None
