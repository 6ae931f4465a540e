"""Failsafes flown in lockstep SIL: the estimate a mode needs goes away mid-flight and the vehicle must come down
near where it was, say why, and disarm. The losses are made in the simulated sensors (the flight stack meets them
as it would meet a dead mocap link or barometer), over several seeds."""

from __future__ import annotations

import math

import pytest

from autopilot.core.messages import AttitudeSetpoint, FlightMode, TrajectorySetpoint
from autopilot.core.topics import T_LOCAL_POSITION, T_STATUS
from tests.sil.test_flight_modes import Stream, hold_here, hovering

M = FlightMode
SEEDS = (0, 1, 2)


def status(sil):
    return sil.bus.latest(T_STATUS)


def fly_offboard(sil, setpoint) -> Stream:
    stream = Stream(sil, setpoint)
    assert sil.commands.set_mode(M.OFFBOARD).ok
    sil.run_for(2.0)
    assert status(sil).mode == M.OFFBOARD.value
    return stream


def drift_m(sil, x0: float, y0: float) -> float:
    return math.hypot(sil.truth.x_m - x0, sil.truth.y_m - y0)


@pytest.mark.parametrize("seed", SEEDS)
def test_offboard_position_hold_that_loses_its_position_lands_near_where_it_was(seed):
    sil = hovering(seed)
    fly_offboard(sil, hold_here(sil))  # the companion keeps streaming throughout
    x0, y0 = sil.truth.x_m, sil.truth.y_m
    sil.suite.position.sample = lambda truth: None  # the motion-capture fixes stop
    t0 = sil.now_s
    assert sil.run_until(lambda: status(sil).mode == M.LAND.value, 1.0)
    assert sil.now_s - t0 < 0.6  # the estimator's 0.5 s validity timeout, then at once
    assert "Failsafe: position lost, landing" in sil.said
    assert status(sil).intended_mode == M.OFFBOARD.value  # what was asked for, which the failsafe overrode
    assert sil.run_until(lambda: not status(sil).armed, 20.0)
    assert sil.truth.on_ground
    # Before: OFFBOARD went on flying the stale estimate, 8 m off in 10 s and 74 m in 20 s.
    assert drift_m(sil, x0, y0) < 2.5


@pytest.mark.parametrize("seed", SEEDS)
def test_offboard_attitude_with_its_own_thrust_flies_on_without_a_position(seed):
    sil = hovering(seed)
    hover = sil.params["MPC_THR_HOVER"]
    fly_offboard(sil, AttitudeSetpoint(sil.now_s, 0.0, 0.0, 0.0, 0.0, hover + 0.02))
    sil.suite.position.sample = lambda truth: None
    sil.run_for(1.5)
    assert not sil.bus.latest(T_LOCAL_POSITION).xy_valid
    assert status(sil).mode == M.OFFBOARD.value  # it needs nothing the loss took: the companion flies it


@pytest.mark.parametrize("seed", SEEDS)
def test_losing_position_and_altitude_in_hold_descends_blind_and_disarms(seed):
    sil = hovering(seed)
    x0, y0, z0 = sil.truth.x_m, sil.truth.y_m, sil.truth.z_m
    sil.suite.position.sample = lambda truth: None  # mocap gone...
    sil.suite.baro.sample = lambda truth: None  # ...and the barometer
    t0 = sil.now_s
    assert sil.run_until(lambda: status(sil).mode == M.LAND.value and not sil.bus.latest(T_LOCAL_POSITION).z_valid,
                         3.0)
    assert any(s.startswith("Failsafe: ") for s in sil.said)
    assert sil.run_until(lambda: sil.truth.on_ground, 15.0)
    touchdown_s = sil.now_s - t0
    assert sil.run_until(lambda: not status(sil).armed, 10.0), "a blind landing must still end disarmed"
    assert drift_m(sil, x0, y0) < 3.0
    assert touchdown_s < 12.0  # 2.5 m at 0.3 m/s^2 down: about 4 s after the losses are noticed
    assert z0 < -2.0


def test_an_offboard_velocity_setpoint_needs_the_position_to_enter():
    sil = hovering(0)
    sil.suite.position.sample = lambda truth: None
    assert sil.run_until(lambda: status(sil).mode == M.LAND.value, 1.0)
    Stream(sil, TrajectorySetpoint(sil.now_s, vx_m_s=1.0, vy_m_s=0.0, z_m=-2.5))
    result = sil.commands.set_mode(M.OFFBOARD)
    assert not result.ok and "no valid position estimate" in result.reason


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("how", ["velocity down", "setpoint below the ground"])
def test_an_offboard_descent_to_the_ground_is_a_landing_and_disarms(seed, how):
    sil = hovering(seed)
    lp = sil.bus.latest(T_LOCAL_POSITION)
    if how == "velocity down":
        sp = TrajectorySetpoint(sil.now_s, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.5, yaw_rad=0.0)
    else:
        sp = TrajectorySetpoint(sil.now_s, lp.x_m, lp.y_m, 0.5, yaw_rad=0.0)
    Stream(sil, sp)
    assert sil.commands.set_mode(M.OFFBOARD).ok
    x0, y0 = sil.truth.x_m, sil.truth.y_m
    assert sil.run_until(lambda: sil.truth.on_ground, 15.0)
    touchdown_s = sil.now_s
    # Before: the thrust stayed at 0.3-0.5 on the ground (above the low-thrust threshold) and it never landed.
    assert sil.run_until(lambda: status(sil).landed, 3.0)
    assert sil.now_s - touchdown_s < 2.5  # LNDMC_TRIG_TIME after the touchdown settles
    assert sil.run_until(lambda: not status(sil).armed, sil.params["COM_DISARM_LAND"] + 1.0)
    assert drift_m(sil, x0, y0) < 0.5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_gps_lost_landing_on_uncalibrated_datasheet_sensors_is_detected_and_disarms(seed):
    """PX4's test_land_on_gps_lost_during_mission, in lockstep: GPS off in a hover at 5 m, the vehicle lands on the
    baro. Its horizontal velocity is then the uncalibrated accelerometer's integral (50 mg: 1 m/s in 2 s), which
    kept the land detector from ever judging it landed (armed on the ground for minutes); now it disarms."""
    from autopilot.core import failures as F
    from autopilot.core.params import Params
    from autopilot.runtime.sil import Sil
    from tools.experiments import paper

    sil = Sil(Params(), seed=seed, position_profile="gps", sensors="datasheet")
    paper._hover(sil, 5.0, 2.0)
    sil.params.set("SYS_FAILURE_EN", 1)
    assert sil.failures.inject(F.UNIT_GPS, F.OFF, 0).ok
    assert sil.run_until(lambda: status(sil).mode == M.LAND.value, 3.0)
    assert sil.run_until(lambda: sil.truth.on_ground, 30.0)
    touchdown_s = sil.now_s
    assert sil.run_until(lambda: not status(sil).armed, 10.0), "still armed 10 s after touching down"
    # The land detector's quiet time and COM_DISARM_LAND, after the estimate's vertical speed on the ground settles:
    # with the uncalibrated baro and accelerometer it sits at -0.1..-0.23 m/s, near LNDMC_Z_VEL_MAX (0.25), and
    # each excursion restarts the quiet time. Measured touchdown -> disarmed, seeds 0-6: 4.2, 6.0, 6.8, 14.5, 7.6,
    # 6.7, 3.0 s; since the GNSS attitude compensation (issue 11) changed the hover before the loss, 8.2, 4.8, 6.8,
    # 14.1, 7.0, 4.5, 8.05 s (the vertical channel is untouched: a different draw of the same lottery).
    assert sil.now_s - touchdown_s < 9.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_healthy_vehicle_accelerating_through_gotos_declares_no_failure_and_never_realigns(seed):
    """The in-flight gyro-bias observer reads the raw accelerometer as gravity: while the vehicle accelerates into or
    out of a goto (2 m/s^2 is 11 deg of apparent tilt) it must neither learn nor judge the attitude. It did, and
    realigned a healthy attitude by 11-14 deg mid-flight (GPS profile, seeds 0-3), which then had the GPS refused."""
    from autopilot.core.params import Params
    from autopilot.core.topics import T_ANNOUNCEMENT
    from autopilot.runtime.sil import Sil
    from tools.experiments import paper

    sil = Sil(Params(), seed=seed, position_profile="gps", sensors="datasheet")
    said = []
    sil.bus.subscribe(T_ANNOUNCEMENT, lambda a: said.append(a.text))
    paper._hover(sil, 5.0, 2.0)
    for north, east in ((20.0, -10.0), (0.0, 0.0)):
        assert sil.commands.goto(north, east, -5.0).ok
        assert sil.run_until(lambda n=north, e=east: math.hypot(sil.truth.x_m - n, sil.truth.y_m - e) < 1.5, 40.0)
        sil.run_for(3.0)
    assert sil.commands.land().ok
    assert sil.run_until(lambda: not status(sil).armed, 40.0)
    # The uncalibrated compass leaves the heading ~12 deg off: the GNSS velocity may rightly reset it (EST_GNSS_YAW_RST;
    # the heading estimator's, not a failure), which says "Inflight: heading N deg off the GPS velocity's, reset".
    assert [t for t in said if t.startswith(("Inflight", "Failsafe")) and not t.startswith("Inflight: heading")] == []
