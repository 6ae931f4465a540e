"""EKF2_HGT_REF in lockstep SIL (issue 11, item 4): which height source the altitude converges to, by the truth.

With the GPS profile the fix's vertical error is a 1.5 m Gauss-Markov wander (30 s); the baro has 0.2 m of noise and
a 0.01 m/sqrt(s) drift. Baro reference (the default): the GNSS height aids through its own bias, and the altitude
holds by the truth. GNSS reference: the altitude follows the GPS error, as honest GNSS referencing does. Vision
reference with motion capture: the old filter exactly (the mocap trajectory hash did not change). Range: refused.
"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.core.messages import FlightMode, TrajectorySetpoint
from autopilot.core.params import ParamError, Params
from autopilot.runtime.sil import Sil

M = FlightMode
TAKEOFF_M = 2.5
OFFBOARD_M = 5.0


def flight(seed: int, profile: str, ref: int, hover_s: float = 30.0) -> tuple[float, float, str]:
    """Take-off to 2.5 m, ``hover_s`` in HOLD, then an offboard position setpoint 5 m up. Returns the hover's
    p95 height error and the offboard's largest (by the truth, m) and the estimator's effective reference."""
    params = Params()
    params.set("EKF2_HGT_REF", ref)
    sil = Sil(params, seed=seed, position_profile=profile)
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, 20.0), c.prearm_check().reason
    ground = -sil.truth.z_m
    assert c.arm().ok and c.takeoff(TAKEOFF_M).ok
    assert sil.run_until(lambda: c.mode.name is M.HOLD, 20.0)
    sil.run_for(3.0)  # the hand-over's sag
    heights = []
    for _ in range(round(hover_s * sil.loop_hz)):
        sil.step()
        heights.append(-sil.truth.z_m - ground)
    hover_p95 = float(np.percentile(np.abs(np.array(heights) - TAKEOFF_M), 95))
    offboard = c.modes[M.OFFBOARD]
    lp = sil.vehicle.local_position
    sp = TrajectorySetpoint(sil.now_s, lp.x_m, lp.y_m, -OFFBOARD_M, yaw_rad=sil.vehicle.attitude.yaw_rad)
    sil.services.append(lambda now: offboard.set_setpoint(sp._replace(timestamp_s=now), now))
    offboard.set_setpoint(sp, sil.now_s)
    assert c.set_mode(M.OFFBOARD).ok
    sil.run_for(10.0)  # the climb
    heights = []
    for _ in range(round(10.0 * sil.loop_hz)):
        sil.step()
        heights.append(-sil.truth.z_m)  # a local setpoint: the frame's origin counts too
    offboard_err = float(np.max(np.abs(np.array(heights) - OFFBOARD_M)))
    print(f"{profile} EKF2_HGT_REF={ref} seed {seed}: hover p95 {hover_p95:.3f} m, offboard max {offboard_err:.3f} m")
    return hover_p95, offboard_err, sil.vehicle.position_estimator.reference


@pytest.mark.parametrize("seed", range(10))
def test_baro_reference_holds_by_the_truth_whatever_the_gps_height_does(seed):
    hover_p95, offboard_err, ref = flight(seed, "gps", 0)
    assert ref == "baro"
    assert hover_p95 < 0.3  # worst of seeds 0-9: see the README
    assert offboard_err < 0.5


@pytest.mark.parametrize("seed", [0, 1])
def test_gnss_reference_follows_the_gps_height(seed):
    """The old behaviour, honestly: the altitude is the GPS's (1.4-1.6 m off on these seeds)."""
    hover_p95, offboard_err, ref = flight(seed, "gps", 1)
    assert ref == "fix"
    assert hover_p95 > 0.6 and offboard_err > 0.6


def test_vision_reference_asked_of_a_gps_vehicle_falls_back_to_the_baro():
    """PX4's fallback after vision: range (none here), then the baro: the GPS wander stays out."""
    hover_p95, offboard_err, ref = flight(0, "gps", 3, hover_s=15.0)
    assert ref == "baro"
    assert hover_p95 < 0.3 and offboard_err < 0.5


@pytest.mark.parametrize("ref, expected, bound", [(3, "fix", 0.05), (0, "baro", 0.3)])
def test_motion_capture_as_vision_reference_or_aiding_the_baro(ref, expected, bound):
    """Mocap as the reference keeps its centimetres; with the baro as reference it is as good as the baro."""
    hover_p95, offboard_err, got = flight(0, "mocap", ref, hover_s=15.0)
    assert got == expected
    assert hover_p95 < bound and offboard_err < bound + 0.05


def test_a_range_height_reference_is_refused_and_changes_nothing():
    params = Params()
    with pytest.raises(ParamError, match="no rangefinder"):
        params.set("EKF2_HGT_REF", 2)
    assert params["EKF2_HGT_REF"] == 0


def test_a_failed_baro_hands_the_reference_to_the_gnss_in_flight_and_takes_it_back_without_a_jump():
    """PX4's fallback after the baro: GNSS. The switch keeps z (the GNSS bias is frozen where it is), so the
    vehicle does not jump to the GPS's height; with the baro back, the baro is the reference again."""
    from autopilot.core import failures as F

    params = Params()
    params.set("SYS_FAILURE_EN", 1)
    sil = Sil(params, seed=0, position_profile="gps")
    c = sil.vehicle.commander
    est = sil.vehicle.position_estimator
    assert sil.run_until(lambda: c.prearm_check().ok, 20.0), c.prearm_check().reason
    assert c.arm().ok and c.takeoff(TAKEOFF_M).ok
    assert sil.run_until(lambda: c.mode.name is M.HOLD, 20.0)
    sil.run_for(5.0)
    assert est.reference == "baro" and abs(est.fix_height_bias) > 0.5  # seed 0: the GPS is ~2 m off by now
    assert sil.failures.inject(F.UNIT_BARO, F.OFF, 0).ok
    heights = []

    def fly(seconds):
        for _ in range(round(seconds * sil.loop_hz)):
            sil.step()
            heights.append(-sil.truth.z_m)

    fly(1.0)
    assert est.reference == "fix"
    fly(3.0)
    assert sil.failures.inject(F.UNIT_BARO, F.OK, 0).ok
    fly(1.5)  # a new baro origin is averaged over 0.5 s
    assert est.reference == "baro" and c.mode.name is M.HOLD
    jump = float(np.max(np.abs(np.array(heights) - TAKEOFF_M)))
    print(f"baro off 3 s and back: largest height error {jump:.3f} m")
    assert jump < 0.3
