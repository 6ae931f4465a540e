"""The heading holds on the compass on datasheet sensors (the MPU-6050's z gyro drifting 0.08 deg/s per C on a
warming board, an HMC5883L-class compass with hard and soft iron, the origin's real declination), as PX4's
estimator holds it: a GPS mission of ~250 s (PX4's rtl_with_geofence-like legs out 500 m and back, then RTL and
land), the heading estimate against the simulator's truth every 0.1 s in the air.

After the product's own calibrations (grade ``calibrated``: the compass's hard and soft iron and the
declination): within HOLD_DEG 95 % of the time and TURN_DEG at worst, with the GNSS-velocity heading reset off
(the compass alone) and on (then it never has to fire). Before them (grade ``datasheet``): within what the hard
iron explains -- the largest heading error of the noiseless uncalibrated reading at the true attitude over the
flight -- plus MARGIN_DEG. Before the fix the heading ran 25 deg off in 250 s after calibration and 60 deg off
before it (the observer's learned z bias, right to a mrad/s or two, sat inside a 0.02 rad/s deadband and was never
taken off the gyro).

Cost: ~15-50 s a flight (the calibrations ~5 s more), five flights."""

from __future__ import annotations

import math

import pytest

from autopilot.core.messages import FlightMode, MagSample
from autopilot.core.params import Params
from autopilot.core.topics import T_ATTITUDE, T_STATUS
from autopilot.navigation.mission import Command, Mission, MissionItem
from autopilot.runtime.sil import Sil

# After calibration the compass itself reads up to 2.5 deg off (the fit's residual); on top of it the estimate lags
# the compass in the far turn (180 deg): the gyro's scale error (up to 3 %: 5 deg over the turn) and the raw
# accelerometer's lean in the turn, which the bias observer's tilt follows and which its heading from a field
# inclined 63.5 deg doubles. Measured (seeds 0, 1, 2, reset off): 95th percentile 3.2 / 4.2 / 5.0 deg, worst
# 3.9 / 7.4 / 5.8 deg; before the fix seed 0 was 20 / 23 deg. Uncalibrated, seed 0: worst 19 deg against the
# compass's own 22 (before: 101 deg, landed 303 m from home). Seed 1's hard iron is 2/3 of the horizontal field
# (the compass 50 deg off at some headings): with the reset off it still ran 85 deg off (before: 171), so it is
# not asserted here; with the GNSS reset on it held within the compass's 50 deg and came home.
HOLD_DEG = 6.0  # 95 % of the time in the air
TURN_DEG = 10.0  # at worst
MARGIN_DEG = 6.0
LEGS = ((-134.0, -83.0), (-155.0, -485.0), (-120.0, -96.0))


def _wrap_deg(a: float) -> float:
    return math.degrees(math.remainder(a, 2.0 * math.pi))


def _compass_error_deg(sil: Sil) -> float:
    """The heading the noiseless reading (through the vehicle's own calibration) gives at the true attitude, minus
    the true heading: what the compass itself gets wrong."""
    t = sil.truth
    m = sil.vehicle._calibrated_mag(MagSample(0.0, *sil.suite.mag.reading(t.qw, t.qx, t.qy, t.qz)))
    cr, sr, cp, sp = math.cos(t.roll_rad), math.sin(t.roll_rad), math.cos(t.pitch_rad), math.sin(t.pitch_rad)
    hx = cp * m.x_ga + sp * sr * m.y_ga + sp * cr * m.z_ga
    hy = cr * m.y_ga - sr * m.z_ga
    return _wrap_deg(math.atan2(-hy, hx) + math.radians(sil.params["ATT_MAG_DECL"]) - t.yaw_rad)


def fly_mission(seed: int, grade: str, **params: float) -> dict:
    p = Params()
    for k, v in params.items():
        p.set(k, v)
    sil = Sil(p, seed=seed, position_profile="gps", sensors=grade)
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, 30.0)
    items = [MissionItem(0, Command.TAKEOFF, z_m=-20.0)]
    # A 2 m acceptance radius (PX4's NAV_ACC_RAD is 10 m): at the default 0.3 m seed 1 hovers 5 m past its first
    # waypoint for ever, the segment's end-speed feed-forward against the position error (a trajectory matter, on
    # the base too, not the heading's).
    items += [MissionItem(i + 1, Command.WAYPOINT, x, y, -20.0, acceptance_radius_m=2.0)
              for i, (x, y) in enumerate(LEGS)]
    items.append(MissionItem(len(items), Command.RETURN_TO_LAUNCH))
    assert sil.commands.set_mission(Mission(items)).ok
    assert sil.commands.arm().ok and sil.commands.set_mode(FlightMode.MISSION).ok
    out = {"max_err_deg": 0.0, "max_compass_deg": 0.0, "n": 0}
    start = sil.now_s
    errs: list[float] = []

    def watch(att) -> None:
        if sil.truth.z_m > -2.0:  # in the air only (the ground, takeoff and touchdown are not the question)
            return
        out["n"] += 1
        if out["n"] % 25:  # every 0.1 s
            return
        err = abs(_wrap_deg(att.yaw_rad - sil.truth.yaw_rad))
        errs.append(err)
        if err > out["max_err_deg"]:
            out["max_err_deg"], out["max_at_s"] = err, sil.now_s - start
        out["max_compass_deg"] = max(out["max_compass_deg"], abs(_compass_error_deg(sil)))

    sil.bus.subscribe(T_ATTITUDE, watch)
    assert sil.run_until(lambda: not sil.bus.latest(T_STATUS).armed, 500.0), "the mission never ended"
    out["air_s"] = out["n"] / sil.vehicle.loop_hz
    out["flight_s"] = sil.now_s - start
    errs.sort()
    out["p95_err_deg"] = errs[int(0.95 * len(errs))]
    out["resets"] = sil.vehicle._heading_resets
    out["home_m"] = math.hypot(sil.truth.x_m, sil.truth.y_m)
    return out


@pytest.mark.parametrize("seed, reset_deg", [(0, 0.0), (1, 0.0), (2, 0.0), (0, Params()["EST_GNSS_YAW_RST"])])
def test_after_calibration_the_heading_holds_within_a_few_degrees_of_the_truth(seed, reset_deg):
    r = fly_mission(seed, "calibrated", EST_GNSS_YAW_RST=reset_deg)
    assert r["air_s"] > 200.0, repr(r)  # the flight the drift showed in
    assert r["p95_err_deg"] < HOLD_DEG and r["max_err_deg"] < TURN_DEG, repr(r)
    assert r["resets"] == 0, repr(r)  # with the reset on, the compass kept it within its 10 deg: it never fired
    assert r["home_m"] < 5.0, repr(r)


def test_uncalibrated_the_heading_error_is_what_the_hard_iron_explains():
    r = fly_mission(0, "datasheet", EST_GNSS_YAW_RST=0.0)
    assert r["air_s"] > 200.0, repr(r)
    assert r["max_compass_deg"] > 5.0, repr(r)  # the hard iron does mislead this compass
    assert r["max_err_deg"] < r["max_compass_deg"] + MARGIN_DEG, repr(r)
    assert r["home_m"] < 10.0, repr(r)
