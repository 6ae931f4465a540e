"""The commander driven with synthetic inputs: pre-arm checks, mode entry rules, take-off, landing,
auto-disarm and failsafes. A kinematic 'vehicle' follows the z setpoint where a flight is needed."""

from __future__ import annotations

import math

import pytest

from autopilot.commander import Commander, Health
from autopilot.core.messages import (
    AttitudeEstimate,
    AttitudeSetpoint,
    FlightMode,
    LocalPosition,
    ManualControl,
    TrajectorySetpoint,
)
from autopilot.core.params import Params
from autopilot.navigation.mission import Command, Mission, MissionItem

DT = 1.0 / 64  # exact in binary, so elapsed times compare exactly
HOVER = Params()["MPC_THR_HOVER"]
M = FlightMode


class Rig:
    """A Commander with healthy sensors, and a vehicle state the test moves by hand or by setpoint."""

    def __init__(self, **param_values) -> None:
        self.params = Params()
        self.params.set_many(param_values)
        self.c = Commander(self.params)
        self.c.health_source = lambda: Health(attitude_ok=True, imu_ok=True)
        self.t = 0.0
        self.x = self.y = self.z = self.vz = self.az = 0.0
        self.xy_valid = self.z_valid = True
        self.manual: ManualControl | None = None
        self.stick_time_fresh = True  # re-stamp the sticks every tick, as a transmitter does
        self.thrust = 0.0
        self.out = None

    def tick_inputs(self) -> tuple[AttitudeEstimate, LocalPosition, ManualControl | None]:
        att = AttitudeEstimate(self.t, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        pos = LocalPosition(self.t, self.x, self.y, self.z, 0.0, 0.0, self.vz, az_m_s2=self.az,
                            xy_valid=self.xy_valid, z_valid=self.z_valid)
        if self.manual is not None and self.stick_time_fresh:
            self.manual = self.manual._replace(timestamp_s=self.t)
        return att, pos, self.manual

    def tick(self, follow: bool = False):
        """One update; with ``follow`` the vehicle flies the z setpoint it is given (on the ground at z = 0)."""
        self.out = out = self.c.update(self.t, *self.tick_inputs(), self.thrust, DT)
        if follow:
            traj = out.trajectory if out is not None else None
            if traj is not None and math.isfinite(traj.z_m):
                self.vz = (min(traj.z_m, 0.0) - self.z) / DT
                self.z = min(traj.z_m, 0.0)
            else:
                self.vz = 0.0
            on_ground = self.z >= 0.0
            # On the ground the controller winds thrust down; in the air it hovers.
            self.thrust = 0.1 if on_ground else HOVER
            if on_ground:
                self.vz = 0.0
        self.t += DT
        return out

    def run(self, seconds: float, follow: bool = False, until=None) -> bool:
        for _ in range(round(seconds / DT)):
            if until is not None and until():
                return True
            self.tick(follow)
        return until() if until is not None else True

    def fly_to_hold(self, altitude_m: float = 1.5) -> None:
        """Arm, take off and wait until the finished take-off hands over to HOLD."""
        self.tick()
        assert self.c.arm().ok
        assert self.c.takeoff(altitude_m).ok
        assert self.run(10.0, follow=True, until=lambda: self.c.mode.name is M.HOLD)
        assert not self.c.landed


# --- pre-arm checks -----------------------------------------------------------------------------------


def test_nothing_is_possible_before_the_first_estimate():
    c = Commander(Params())
    r = c.arm()
    assert (r.ok, r.temporary) == (False, True)
    assert "no sensor data" in r.reason
    r = c.set_mode(M.STABILIZED)
    assert not r.ok and "not ready" in r.reason
    assert not c.armed


@pytest.mark.parametrize(
    ("health", "words"),
    [
        (Health(attitude_ok=True, imu_ok=False, reason="no samples"), "Preflight Fail: IMU no samples"),
        (Health(attitude_ok=False, imu_ok=True, reason="gyro calibrating"),
         "Preflight Fail: attitude gyro calibrating"),
        (Health(), "Preflight Fail: IMU not healthy"),
    ],
)
def test_unhealthy_sensors_refuse_arming_with_the_reason(health, words):
    rig = Rig()
    rig.c.health_source = lambda: health
    rig.tick()
    r = rig.c.arm()
    assert not r.ok and r.reason == words and r.temporary
    assert not rig.c.armed
    status = rig.c.status(rig.t)
    assert (status.prearm_ok, status.prearm_reason) == (False, words)


def test_hold_needs_a_position_to_arm():
    rig = Rig()
    rig.xy_valid = False
    rig.tick()
    r = rig.c.arm()
    assert not r.ok and r.reason == "Preflight Fail: HOLD: no valid position estimate"
    rig.xy_valid = True
    rig.tick()
    assert rig.c.arm().ok


def test_arming_is_not_allowed_in_land():
    rig = Rig()
    rig.tick()
    assert rig.c.set_mode(M.LAND).ok
    r = rig.c.arm()
    assert not r.ok and "arming not allowed in LAND" in r.reason and not r.temporary


def test_manual_throttle_modes_need_the_throttle_low_to_arm():
    rig = Rig()
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.5)
    rig.tick()
    assert rig.c.set_mode(M.STABILIZED).ok
    r = rig.c.arm()
    assert not r.ok and r.reason == "Preflight Fail: throttle not low"
    rig.manual = rig.manual._replace(throttle=0.0)
    rig.tick()
    assert rig.c.arm().ok


def test_force_arm_skips_the_checks():
    rig = Rig()
    rig.c.health_source = Health
    rig.tick()
    assert not rig.c.arm().ok
    assert rig.c.arm(force=True).ok and rig.c.armed


def test_arming_sets_home_and_announces():
    rig = Rig()
    rig.x, rig.y, rig.z = 3.0, -1.0, -0.2
    rig.tick()
    assert rig.c.arm().ok
    assert rig.c.home == (3.0, -1.0, -0.2)
    assert "Armed" in rig.c.messages
    status = rig.c.status(rig.t)
    assert status.armed and status.landed and status.mode == "HOLD" and status.prearm_ok
    assert rig.c.arm().ok  # arming again is not an error


def test_disarm_on_the_ground_but_not_in_flight_unless_forced():
    rig = Rig()
    rig.fly_to_hold()
    r = rig.c.disarm()
    assert not r.ok and "in flight" in r.reason and rig.c.armed
    assert rig.c.disarm(force=True).ok and not rig.c.armed
    assert rig.tick() is None  # disarmed: no demand on the cascade


# --- mode entry rules ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mode", "setup", "reason", "temporary"),
    [
        (M.POSITION, {"xy_valid": False}, "POSITION: no valid position estimate", True),
        (M.HOLD, {"xy_valid": False}, "HOLD: no valid position estimate", True),
        (M.FOLLOW_TARGET, {"xy_valid": False}, "FOLLOW_TARGET: no valid position estimate", True),
        (M.ALTITUDE, {"z_valid": False}, "ALTITUDE: no valid altitude estimate", True),
        (M.OFFBOARD, {"z_valid": False}, "OFFBOARD: no valid altitude estimate", True),
        (M.STABILIZED, {}, "STABILIZED: no stick input (MANUAL_CONTROL)", True),
        (M.ACRO, {}, "ACRO: no stick input (MANUAL_CONTROL)", True),
        (M.MISSION, {}, "MISSION: no mission uploaded", False),
    ],
)
def test_entry_rules_refuse_with_reason(mode, setup, reason, temporary):
    rig = Rig()
    rig.tick()
    start = M.ALTITUDE if mode is M.HOLD else M.HOLD  # asking for the present mode is always fine
    assert rig.c.set_mode(start).ok
    for k, v in setup.items():
        setattr(rig, k, v)
    rig.tick()
    r = rig.c.set_mode(mode)
    assert (r.ok, r.reason, r.temporary) == (False, reason, temporary)
    assert rig.c.mode.name is start


def test_stale_sticks_do_not_count():
    rig = Rig()
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.0)
    rig.stick_time_fresh = False
    rig.run(1.5)
    assert not rig.c.set_mode(M.STABILIZED).ok


def test_sticks_count_at_once_for_the_next_request():
    rig = Rig()
    rig.tick()
    assert not rig.c.set_mode(M.ACRO).ok
    rig.c.set_manual(ManualControl(rig.t, 0.0, 0.0, 0.0, 0.0))
    assert rig.c.set_mode(M.ACRO).ok
    assert rig.c.status(rig.t).mode == "ACRO"
    assert "Mode ACRO" in rig.c.messages


def test_mission_mode_needs_an_uploaded_mission():
    rig = Rig()
    rig.tick()
    rig.c.modes[M.MISSION].set_mission(Mission([MissionItem(0, Command.WAYPOINT, 1.0, 0.0, -2.0)]))
    assert rig.c.set_mode(M.MISSION).ok


def test_altitude_hold_switch_only_in_stick_modes():
    rig = Rig()
    rig.tick()
    r = rig.c.set_altitude_hold(True)
    assert not r.ok and "not HOLD" in r.reason
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.0)
    rig.tick()
    assert rig.c.set_mode(M.STABILIZED).ok
    rig.z_valid = False
    rig.tick()
    assert not rig.c.set_altitude_hold(True).ok
    rig.z_valid = True
    rig.tick()
    assert rig.c.set_altitude_hold(True).ok
    assert rig.c.status(rig.t).altitude_hold
    assert not rig.c.mode.manual_throttle


# --- take-off, goto, landing ------------------------------------------------------------------------------


def test_takeoff_selected_before_arming_waits_for_arming_and_is_refused_in_the_air():
    rig = Rig()
    rig.tick()
    r = rig.c.takeoff(1.5)
    assert r.ok and rig.c.mode.name is M.TAKEOFF and not rig.c.armed  # as PX4: arming starts the climb
    assert rig.c.prearm_check().ok  # arming is allowed in TAKEOFF
    assert rig.c.set_mode(M.HOLD).ok
    rig.fly_to_hold()
    r = rig.c.takeoff(3.0)
    assert not r.ok and "on the ground" in r.reason
    assert rig.c.mode.name is M.HOLD


def test_takeoff_refuses_a_non_positive_altitude():
    rig = Rig()
    rig.tick()
    rig.c.arm()
    for alt in (0.0, -2.0):
        r = rig.c.takeoff(alt)
        assert not r.ok and "positive" in r.reason
    assert rig.c.mode.name is M.HOLD


@pytest.mark.parametrize(("altitude", "expected_z"), [(1.5, -1.5), (math.nan, -2.5)])
def test_takeoff_climbs_to_the_altitude_above_home_then_holds(altitude, expected_z):
    rig = Rig()
    rig.fly_to_hold(altitude)
    assert rig.z == pytest.approx(expected_z, abs=0.15)
    assert list(rig.c.messages)[-2:] == ["Mode TAKEOFF", "Mode HOLD"]
    out = rig.tick(follow=True)
    assert out.trajectory.z_m == pytest.approx(rig.z, abs=0.01)


def test_goto_needs_flight_and_finite_targets():
    rig = Rig()
    rig.tick()
    rig.c.arm()
    assert not rig.c.goto(1.0, 2.0, -2.0).ok  # armed but on the ground
    rig.fly_to_hold()
    assert not rig.c.goto(math.inf, 0.0, -2.0).ok
    assert rig.c.goto(1.0, 2.0, math.nan).ok
    out = rig.tick()
    sp = out.trajectory
    assert (sp.x_m, sp.y_m) == (1.0, 2.0)
    assert sp.z_m == pytest.approx(-1.5, abs=0.15)  # NaN keeps the held altitude


def test_landing_then_auto_disarm_after_com_disarm_land():
    rig = Rig(COM_DISARM_LAND=2.0, LNDMC_TRIG_TIME=1.0)
    rig.fly_to_hold()
    assert rig.c.set_mode(M.LAND).ok
    assert rig.run(10.0, follow=True, until=lambda: rig.c.landed)
    t_landed = rig.t
    assert rig.c.armed
    assert rig.run(3.0, follow=True, until=lambda: not rig.c.armed)
    assert rig.t - t_landed == pytest.approx(2.0, abs=2 * DT)
    assert rig.c.messages[-1] == "Disarmed: landed"
    assert rig.tick() is None


def test_auto_disarm_when_armed_on_the_ground_without_taking_off():
    rig = Rig(COM_DISARM_PRFLT=5.0)
    rig.tick()
    rig.c.arm()
    t_armed = rig.t
    assert rig.run(6.0, until=lambda: not rig.c.armed)
    assert rig.t - t_armed == pytest.approx(5.0, abs=2 * DT)
    assert rig.c.messages[-1] == "Disarmed: no takeoff"


def test_preflight_disarm_zero_means_never():
    rig = Rig(COM_DISARM_PRFLT=0.0)
    rig.tick()
    rig.c.arm()
    rig.run(15.0)
    assert rig.c.armed


# --- failsafes --------------------------------------------------------------------------------------------


def test_position_loss_in_flight_lands_blind():
    rig = Rig()
    rig.fly_to_hold()
    rig.xy_valid = False
    out = rig.tick(follow=True)
    assert rig.c.mode.name is M.LAND
    assert "Failsafe: position lost, landing" in rig.c.messages
    assert math.isnan(out.trajectory.x_m) and math.isnan(out.trajectory.y_m)
    assert out.trajectory.vz_m_s > 0  # descending (NED)


def test_stick_loss_in_flight_falls_back_to_hold():
    rig = Rig()
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.5)
    rig.fly_to_hold()
    assert rig.c.set_mode(M.STABILIZED).ok
    rig.run(2.0)
    assert rig.c.mode.name is M.STABILIZED  # fresh sticks: nothing happens
    rig.stick_time_fresh = False
    assert rig.run(2.0, until=lambda: rig.c.mode.name is not M.STABILIZED)
    assert rig.c.mode.name is M.HOLD
    assert "Failsafe: stick input lost, HOLD" in rig.c.messages


def test_stick_loss_without_position_lands():
    rig = Rig()
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.5)
    rig.fly_to_hold()
    assert rig.c.set_mode(M.STABILIZED).ok
    rig.xy_valid = False
    rig.stick_time_fresh = False
    assert rig.run(2.0, until=lambda: rig.c.mode.name is not M.STABILIZED)
    assert rig.c.mode.name is M.LAND
    assert "Failsafe: stick input lost, LAND" in rig.c.messages


def test_stick_loss_on_the_ground_is_no_failsafe():
    rig = Rig()
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.0)
    rig.tick()
    assert rig.c.set_mode(M.STABILIZED).ok
    assert rig.c.arm().ok
    rig.stick_time_fresh = False
    rig.run(2.0)
    assert rig.c.mode.name is M.STABILIZED


# --- offboard: setpoints first, and the loss failsafe --------------------------------------------------


def _stream(rig: Rig, seconds: float, horizontal: bool = True) -> None:
    """Fly ``seconds`` with an offboard setpoint (hold here; without ``horizontal`` only the altitude) sent every
    tick, as a companion computer does."""
    offboard = rig.c.modes[M.OFFBOARD]
    for _ in range(round(seconds / DT)):
        x, y = (rig.x, rig.y) if horizontal else (math.nan, math.nan)
        offboard.set_setpoint(TrajectorySetpoint(rig.t, x, y, rig.z), rig.t)
        rig.tick(follow=True)


def test_offboard_can_be_entered_only_while_setpoints_stream():
    rig = Rig()
    rig.tick()
    r = rig.c.set_mode(M.OFFBOARD)
    assert (r.ok, r.reason, r.temporary) == (False, "OFFBOARD: no offboard setpoints (stream them first)", True)
    rig.c.modes[M.OFFBOARD].set_setpoint(TrajectorySetpoint(rig.t, 0.0, 0.0, 0.0), rig.t)
    rig.run(1.5)  # the one setpoint is now older than COM_OF_LOSS_T (1 s)
    assert not rig.c.set_mode(M.OFFBOARD).ok
    _stream(rig, 0.5)
    assert rig.c.set_mode(M.OFFBOARD).ok and rig.c.intended is M.OFFBOARD


def test_offboard_loss_falls_back_to_hold_after_com_of_loss_t():
    rig = Rig()
    rig.fly_to_hold()
    _stream(rig, 0.5)
    assert rig.c.set_mode(M.OFFBOARD).ok
    _stream(rig, 3.0)
    assert rig.c.mode.name is M.OFFBOARD  # streaming: nothing happens
    last_setpoint_s = rig.t - DT
    assert rig.run(3.0, follow=True, until=lambda: rig.c.mode.name is not M.OFFBOARD)
    lost_after_s = rig.t - DT - last_setpoint_s
    assert 1.0 < lost_after_s <= 1.0 + DT  # the first tick past COM_OF_LOSS_T
    assert rig.c.mode.name is M.HOLD and "Failsafe: offboard setpoints lost, HOLD" in rig.c.messages
    assert rig.c.intended is M.OFFBOARD  # what was asked for, which the failsafe overrode


@pytest.mark.parametrize(
    ("action", "sticks", "xy_valid", "expected"),
    [
        (0, False, True, M.HOLD),  # Position needs sticks ("when RC is available"): none, so hold
        (0, True, True, M.POSITION),
        (1, True, True, M.ALTITUDE),
        (2, True, True, M.STABILIZED),
        (3, False, True, M.RTL),
        (4, False, True, M.LAND),
        (5, False, True, M.HOLD),
        (5, False, False, M.LAND),  # no position to hold
        (3, False, False, M.LAND),
    ],
)
def test_offboard_loss_goes_where_com_obl_rc_act_says(action, sticks, xy_valid, expected):
    rig = Rig(COM_OBL_RC_ACT=action, COM_OF_LOSS_T=0.5)
    if sticks:
        rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.5)
    rig.fly_to_hold()
    # Without a position, an altitude-only stream: a horizontal one would lose its position first (that failsafe
    # is tested below); here the question is where the offboard loss goes with no position to hold.
    _stream(rig, 0.5, horizontal=xy_valid)
    assert rig.c.set_mode(M.OFFBOARD).ok
    rig.xy_valid = xy_valid
    assert rig.run(2.0, follow=True, until=lambda: rig.c.mode.name is not M.OFFBOARD)
    assert rig.c.mode.name is expected
    assert f"Failsafe: offboard setpoints lost, {expected.value}" in rig.c.messages


def test_offboard_loss_on_the_ground_lands_which_disarms():
    rig = Rig(COM_OBL_RC_ACT=3)  # even a Return would only climb away
    rig.tick()
    _stream(rig, 0.2)
    assert rig.c.set_mode(M.OFFBOARD).ok and rig.c.arm().ok
    assert rig.run(2.0, until=lambda: rig.c.mode.name is not M.OFFBOARD)
    assert rig.c.mode.name is M.LAND


# --- ground-station link loss (COM_DL_LOSS_T, NAV_DLL_ACT) ----------------------------------------------


def _fly_with_gcs(rig: Rig, seconds: float, gcs_until: float) -> None:
    """Fly ``seconds`` while the MAVLink side feeds the link check; the GCS was last heard at ``gcs_until``
    (heartbeats at every tick up to then)."""
    for _ in range(round(seconds / DT)):
        rig.c.gcs_link(rig.t, min(rig.t, gcs_until))
        rig.tick(follow=True)


@pytest.mark.parametrize("action, expected", [(1, M.HOLD), (2, M.RTL), (3, M.LAND)])
def test_gcs_link_loss_switches_as_nav_dll_act_says_after_com_dl_loss_t(action, expected):
    rig = Rig(NAV_DLL_ACT=action, COM_DL_LOSS_T=5.0)
    rig.fly_to_hold()
    rig.manual = ManualControl(rig.t, 0.0, 0.0, 0.0, 0.5)
    assert rig.c.set_mode(M.POSITION).ok  # a mode the failsafe must leave, whichever the action
    heard = rig.t
    _fly_with_gcs(rig, 4.9, gcs_until=heard)
    assert rig.c.mode.name is M.POSITION  # silent for less than COM_DL_LOSS_T: nothing yet
    _fly_with_gcs(rig, 0.2, gcs_until=heard)
    assert rig.c.mode.name is expected
    assert f"Failsafe: data link lost, {expected.value}" in rig.c.messages
    assert rig.c.intended is M.POSITION  # a failsafe, not the pilot's choice


def test_gcs_link_loss_disabled_by_default_only_announces():
    rig = Rig()
    assert rig.params["NAV_DLL_ACT"] == 0 and rig.params["COM_DL_LOSS_T"] == 10.0  # PX4's defaults
    rig.fly_to_hold()
    _fly_with_gcs(rig, 11.0, gcs_until=rig.t)
    assert rig.c.mode.name is M.HOLD
    assert "Data link lost" in rig.c.messages
    assert not any(m.startswith("Failsafe") for m in rig.c.messages)


def test_no_gcs_ever_heard_means_no_link_to_lose():
    rig = Rig(NAV_DLL_ACT=2)
    rig.fly_to_hold()
    _fly_with_gcs(rig, 20.0, gcs_until=math.nan)
    assert rig.c.mode.name is M.HOLD and "Data link lost" not in rig.c.messages


def test_gcs_link_loss_acts_once_and_the_pilot_may_switch_back():
    rig = Rig(NAV_DLL_ACT=2, COM_DL_LOSS_T=5.0)
    rig.fly_to_hold()
    heard = rig.t
    _fly_with_gcs(rig, 5.5, gcs_until=heard)
    assert rig.c.mode.name is M.RTL
    assert rig.c.set_mode(M.HOLD).ok  # e.g. from a script on another link
    _fly_with_gcs(rig, 2.0, gcs_until=heard)
    assert rig.c.mode.name is M.HOLD  # the same loss does not fire again
    _fly_with_gcs(rig, 1.0, gcs_until=math.inf)  # heard again: regained, the mode stays
    assert rig.c.mode.name is M.HOLD and "Data link regained" in rig.c.messages
    heard = rig.t
    _fly_with_gcs(rig, 5.5, gcs_until=heard)  # a new loss acts again
    assert rig.c.mode.name is M.RTL


def test_gcs_link_loss_while_disarmed_changes_nothing():
    rig = Rig(NAV_DLL_ACT=2, COM_DL_LOSS_T=5.0)
    rig.tick()
    _fly_with_gcs(rig, 6.0, gcs_until=0.0)
    assert not rig.c.armed and rig.c.mode.name is M.HOLD
    assert "Data link lost" in rig.c.messages


def test_gcs_link_loss_without_a_position_lands():
    rig = Rig(NAV_DLL_ACT=1, COM_DL_LOSS_T=5.0)
    rig.fly_to_hold()
    rig.manual = ManualControl(rig.t, 0.0, 0.0, 0.0, 0.5)
    rig.xy_valid = False
    rig.tick(follow=True)  # the position-loss failsafe lands first; make it a stick mode instead
    assert rig.c.set_mode(M.ALTITUDE).ok
    heard = rig.t
    _fly_with_gcs(rig, 5.5, gcs_until=heard)
    assert rig.c.mode.name is M.LAND and "Failsafe: data link lost, LAND" in rig.c.messages


# --- declared needs: every mode's estimate losses (COM_POSCTL_NAVL), blind descent, battery ---------------------


@pytest.mark.parametrize(("setpoint", "expected", "why"), [
    (lambda r: TrajectorySetpoint(r.t, r.x, r.y, r.z), M.LAND, "Failsafe: position lost, landing"),
    (lambda r: TrajectorySetpoint(r.t, vx_m_s=1.0, vy_m_s=0.0, z_m=r.z), M.LAND, "Failsafe: position lost, landing"),
    # An altitude-only or an attitude-with-thrust setpoint does not need the horizontal position: it flies on.
    (lambda r: TrajectorySetpoint(r.t, z_m=r.z), M.OFFBOARD, None),
    (lambda r: AttitudeSetpoint(r.t, 0.0, 0.0, 0.0, 0.0, HOVER), M.OFFBOARD, None),
])
def test_offboard_needs_what_its_setpoint_flies(setpoint, expected, why):
    rig = Rig()
    rig.fly_to_hold()
    offboard = rig.c.modes[M.OFFBOARD]
    for _ in range(10):
        offboard.set_setpoint(setpoint(rig), rig.t)
        rig.tick(follow=True)
    assert rig.c.set_mode(M.OFFBOARD).ok
    rig.xy_valid = False
    for _ in range(20):
        offboard.set_setpoint(setpoint(rig), rig.t)  # the stream goes on: only the position is gone
        rig.tick(follow=True)
    assert rig.c.mode.name is expected
    if why is not None:
        assert why in rig.c.messages and rig.c.intended is M.OFFBOARD


def test_offboard_with_a_position_setpoint_cannot_be_entered_without_a_position():
    rig = Rig()
    rig.fly_to_hold()
    rig.xy_valid = False
    rig.tick(follow=True)  # HOLD loses its position: Land
    assert rig.c.mode.name is M.LAND
    rig.c.modes[M.OFFBOARD].set_setpoint(TrajectorySetpoint(rig.t, 1.0, 2.0, -1.5), rig.t)
    result = rig.c.set_mode(M.OFFBOARD)
    assert not result.ok and "no valid position estimate" in result.reason


@pytest.mark.parametrize("mode", [M.HOLD, M.MISSION, M.RTL, M.OFFBOARD])
def test_altitude_lost_descends_blind_in_every_mode_that_needs_it(mode):
    rig = Rig()
    rig.fly_to_hold()
    if mode is M.MISSION:
        rig.c.modes[M.MISSION].set_mission(Mission([MissionItem(0, Command.WAYPOINT, 5.0, 0.0, -1.5)]))
    if mode is M.OFFBOARD:
        rig.c.modes[M.OFFBOARD].set_setpoint(TrajectorySetpoint(rig.t, rig.x, rig.y, rig.z), rig.t)
    if mode is M.RTL:
        rig.c.set_home(10.0, 0.0, 0.0)
    assert rig.c.set_mode(mode).ok
    rig.z_valid = False
    rig.tick()
    assert rig.c.mode.name is M.LAND
    assert f"Failsafe: altitude lost, {M.LAND.value}" in rig.c.messages
    out = rig.tick()
    # Blind: level, a thrust a little under hover, no trajectory for the altitude loop.
    assert out.trajectory is None and out.attitude.roll_rad == 0.0 and out.attitude.pitch_rad == 0.0
    assert 0.9 * rig.params["MPC_THR_HOVER"] < out.attitude.thrust < rig.params["MPC_THR_HOVER"]


def test_a_blind_descent_cuts_the_thrust_once_it_stops_sinking():
    rig = Rig()
    rig.fly_to_hold()
    rig.z_valid = False
    rig.tick()
    assert rig.c.mode.name is M.LAND
    rig.vz, rig.az = 1.2, 0.3  # sinking, and still speeding up: in the air
    rig.run(2.0)
    assert rig.out.attitude.thrust > 0.5
    rig.az = 0.0  # the ground holds it (the speed, the accelerometer's integral, may not have seen the jolt)
    rig.run(rig.params["LNDMC_TRIG_TIME"] + 0.5)
    assert rig.out.attitude.thrust == 0.0


@pytest.mark.parametrize(("navl", "sticks", "expected"), [
    (0, True, M.ALTITUDE), (1, True, M.LAND), (0, False, M.LAND)])
def test_position_lost_in_position_mode_follows_com_posctl_navl(navl, sticks, expected):
    # NAV_RCL_ACT 0: the sticks' own loss does nothing here (else, as PX4, it would Return: test_commander_motor_rc).
    rig = Rig(COM_POSCTL_NAVL=navl, NAV_RCL_ACT=0)
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.5)
    rig.fly_to_hold()
    assert rig.c.set_mode(M.POSITION).ok
    if not sticks:
        rig.stick_time_fresh = False
        rig.run(1.5, follow=True)  # the sticks go stale; centred, POSITION holds on without them
        assert rig.c.mode.name is M.POSITION
    rig.xy_valid = False
    rig.tick(follow=True)
    assert rig.c.mode.name is expected


def test_altitude_lost_on_live_sticks_falls_back_to_stabilized():
    rig = Rig()
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.5)
    rig.fly_to_hold()
    assert rig.c.set_mode(M.ALTITUDE).ok
    rig.z_valid = False
    rig.tick()
    assert rig.c.mode.name is M.STABILIZED and "Failsafe: altitude lost, STABILIZED" in rig.c.messages


@pytest.mark.parametrize(("action", "at_critical", "at_emergency"), [
    (0, M.HOLD, M.HOLD), (2, M.LAND, M.LAND), (3, M.RTL, M.LAND)])
def test_battery_levels_are_announced_once_and_act_as_com_low_bat_act_says(action, at_critical, at_emergency):
    rig = Rig(COM_LOW_BAT_ACT=action)
    rig.fly_to_hold()
    rig.c.set_home(20.0, 0.0, 0.0)  # somewhere to return to
    for remaining, level in ((0.12, "low"), (0.06, "critical"), (0.04, "emergency")):
        rig.c.set_battery(remaining)
        rig.run(0.2, follow=True)
        said = [m for m in rig.c.messages if "battery" in m.lower()]
        assert any(level in m for m in said), said
        assert rig.c.mode.name is {"low": M.HOLD, "critical": at_critical, "emergency": at_emergency}[level]
    assert sum("battery low" in m.lower() for m in rig.c.messages) == 1


def test_after_an_automatic_landing_the_vehicle_can_arm_and_take_off_again_as_px4():
    rig = Rig()
    rig.fly_to_hold()
    assert rig.c.set_mode(M.LAND).ok
    assert rig.run(30.0, follow=True, until=lambda: not rig.c.armed)
    # PX4 goes back to the last mode chosen that allows arming (Land, Return, Take-off do not): here HOLD.
    assert rig.c.mode.name is M.HOLD
    rig.tick(follow=True)
    assert rig.c.arm().ok and rig.c.takeoff(2.0).ok
    assert rig.run(10.0, follow=True, until=lambda: rig.c.mode.name is M.HOLD and not rig.c.landed)


def test_after_a_failsafe_landing_it_goes_back_to_the_mode_the_pilot_had_chosen():
    rig = Rig()
    rig.manual = ManualControl(0.0, 0.0, 0.0, 0.0, 0.5)
    rig.fly_to_hold()
    assert rig.c.set_mode(M.POSITION).ok
    rig.manual = None  # the sticks go away for good: POSITION holds on, then the position goes too
    rig.xy_valid = False
    rig.tick(follow=True)
    assert rig.c.mode.name is M.LAND
    assert rig.run(30.0, follow=True, until=lambda: not rig.c.armed)
    assert rig.c.mode.name is M.POSITION
