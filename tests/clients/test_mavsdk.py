"""MAVSDK (the `mavsdk` package, v4: the native C++ library through ctypes) flies the vehicle over UDP loopback.

``autopilot sil`` runs in a subprocess, paced (MAVSDK's timeouts and retries are wall-clock), sending to a
free port MAVSDK listens on. One flight, in order: connect, health, arm, take-off, goto, land; take-off
again, mission upload / download / start / progress; offboard; RTL; last, landed, a gyro calibration.
Every await has a wall-clock timeout.
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.calibration import CalibrationAsync, CalibrationResult
from mavsdk.asyncio.plugins.log_files import LogFilesAsync, LogFilesResult
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

from autopilot.core.frames import GeoOrigin
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN
from tests.clients.mavsdk_session import MavsdkSil

# Times real time: MAVSDK's command timeouts are wall-clock, so faster pacing trades margin for speed.
SPEED = 2.0
ORIGIN = GeoOrigin(*PX4_SITL_ORIGIN)
TAKEOFF_ALT_M = 2.5  # MIS_TAKEOFF_ALT's default


class Flight(MavsdkSil):
    """The SIL subprocess, one event loop for the module, and MAVSDK's plugins on the one system."""

    def __init__(self, tmp) -> None:
        # --profile gps: MAVSDK's global-position health reads SYS_STATUS's GPS bit, which mocap honestly lacks.
        super().__init__(tmp, ["--speed", str(SPEED), "--profile", "gps", "--duration", "600"])
        system = self.system
        self.action = ActionAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.mission = MissionAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)
        self.log_files = LogFilesAsync(system)
        self.calibration = CalibrationAsync(system)

    def local(self):
        return self.run(self.telemetry.position_velocity_ned(), 5.0).position


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    f = Flight(tmp_path_factory.mktemp("mavsdk"))
    yield f
    f.close()


def _all_ok(h) -> bool:
    return all((h.is_gyrometer_calibration_ok, h.is_accelerometer_calibration_ok, h.is_magnetometer_calibration_ok,
                h.is_local_position_ok, h.is_global_position_ok, h.is_home_position_ok, h.is_armable))


def test_mavsdk_sees_a_px4_quadrotor_whose_health_becomes_all_ok(flight, capsys):
    from mavsdk.asyncio import Autopilot, Vehicle

    assert flight.run(flight.system.autopilot_type(), 2.0) == Autopilot.PX4
    assert flight.run(flight.system.vehicle_type(), 2.0) == Vehicle.MULTICOPTER
    start = time.monotonic()
    health = flight.until(flight.telemetry.subscribe_health(), _all_ok, 20.0)
    assert health is not None and _all_ok(health)
    assert flight.run(flight.telemetry.health_all_ok(), 2.0) is True
    assert flight.run(flight.telemetry.flight_mode(), 2.0) == FlightMode.HOLD
    assert flight.run(flight.telemetry.landed_state(), 2.0) == LandedState.ON_GROUND
    home = flight.run(flight.telemetry.home(), 2.0)
    assert (home.latitude_deg, home.longitude_deg) == pytest.approx(PX4_SITL_ORIGIN[:2], abs=1e-5)
    with capsys.disabled():
        print(f"\n  MAVSDK health all ok {time.monotonic() - start:.1f} s after connecting")


def test_arm_and_take_off_to_the_takeoff_altitude(flight):
    assert flight.run(flight.action.get_takeoff_altitude(), 5.0) == pytest.approx(TAKEOFF_ALT_M)
    flight.run(flight.action.arm(), 10.0)
    assert flight.until(flight.telemetry.subscribe_armed(), bool, 5.0)
    flight.run(flight.action.takeoff(), 10.0)
    assert flight.until(flight.telemetry.subscribe_in_air(), bool, 10.0)
    pos = flight.until(flight.telemetry.subscribe_position(),
                       lambda p: abs(p.relative_altitude_m - TAKEOFF_ALT_M) < 0.2, 20.0)
    assert pos is not None
    assert flight.until(flight.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 20.0)


def test_goto_a_global_location(flight):
    home = flight.run(flight.telemetry.home(), 2.0)
    lat, lon, _ = ORIGIN.to_global(3.0, -2.0, 0.0)
    flight.run(flight.action.goto_location(lat, lon, home.absolute_altitude_m + 3.0, 90.0), 10.0)

    def arrived(p) -> bool:
        north, east, _ = ORIGIN.to_local(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
        return math.hypot(north - 3.0, east + 2.0) < 0.3 and abs(p.relative_altitude_m - 3.0) < 0.3

    assert flight.until(flight.telemetry.subscribe_position(), arrived, 30.0) is not None
    settled = flight.until(flight.telemetry.subscribe_velocity_ned(),
                           lambda v: math.hypot(v.north_m_s, v.east_m_s, v.down_m_s) < 0.15, 15.0)
    assert settled is not None
    heading = flight.run(flight.telemetry.heading(), 2.0)
    assert math.remainder(heading.heading_deg - 90.0, 360.0) == pytest.approx(0.0, abs=5.0)


def test_ground_truth_on_request_is_where_the_vehicle_hovers(flight):
    flight.run(flight.telemetry.set_rate_ground_truth(10.0), 5.0)  # SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION)
    truth = flight.until(flight.telemetry.subscribe_ground_truth(), lambda t: t.latitude_deg != 0.0, 5.0)
    assert truth is not None
    north, east, down = ORIGIN.to_local(truth.latitude_deg, truth.longitude_deg, truth.absolute_altitude_m)
    assert math.hypot(north - 3.0, east + 2.0) < 0.5  # the simulator's truth, not the estimate: near it
    # Height above the simulated ground (the origin's altitude): the GNSS-profile estimate's altitude error (about
    # a metre or two at this seed) is in the estimate, not here, so only "flying, a few metres up".
    assert 1.5 < -down < 8.0


def test_land_and_disarm(flight):
    flight.run(flight.action.land(), 10.0)
    assert flight.until(flight.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, 5.0)
    assert flight.until(flight.telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 30.0)
    assert flight.until(flight.telemetry.subscribe_armed(), lambda armed: not armed, 20.0) is not None
    p = flight.local()
    assert math.hypot(p.north_m - 3.0, p.east_m + 2.0) < 1.0  # where it was, give or take the GPS drift


def _waypoint(north: float, east: float, height: float) -> MissionItem:
    lat, lon, _ = ORIGIN.to_global(north, east, 0.0)
    return MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=height, speed_m_s=2.0,
                       is_fly_through=True, acceptance_radius_m=0.5)


MISSION = [(0.0, 0.0, 3.0), (4.0, 0.0, 3.0), (4.0, 4.0, 3.0), (0.0, 4.0, 3.0)]


def test_mavsdk_pythons_example_mission_and_camera_gimbal_items_upload_and_download(flight):
    nan = float("nan")
    example = [MissionItem(lat, lon, 25, 10, True, nan, nan, MissionItem.CameraAction.NONE, nan, nan, nan, nan, nan)
               for lat, lon in ((47.398039859999997, 8.5455725400000002), (47.398036222362471, 8.5450146439425509),
                                (47.397825620791885, 8.5450092830163271))]  # examples/mission.py's three
    lat, lon, _ = ORIGIN.to_global(5.0, 0.0, 0.0)
    payload = MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=4.0, speed_m_s=3.0,
                          is_fly_through=False, gimbal_pitch_deg=-45.0, gimbal_yaw_deg=10.0,
                          camera_action=MissionItem.CameraAction.TAKE_PHOTO, loiter_time_s=2.0)
    try:
        flight.run(flight.mission.set_return_to_launch_after_mission(True), 5.0)
        for items in (example, example + [payload]):
            flight.run(flight.mission.upload_mission(MissionPlan(items)), 15.0)  # raises MissionError if refused
            got = flight.run(flight.mission.download_mission(), 15.0).mission_items
            assert len(got) == len(items)
            for g, i in zip(got, items, strict=True):
                assert (g.latitude_deg, g.longitude_deg) == pytest.approx((i.latitude_deg, i.longitude_deg), abs=1e-7)
            assert all(g.speed_m_s == pytest.approx(i.speed_m_s) for g, i in zip(got, items, strict=True))
            assert flight.run(flight.mission.get_return_to_launch_after_mission(), 5.0) is True
        last = got[-1]
        assert (last.gimbal_pitch_deg, last.gimbal_yaw_deg) == pytest.approx((-45.0, 10.0))
        assert last.camera_action == MissionItem.CameraAction.TAKE_PHOTO
        assert last.loiter_time_s == pytest.approx(2.0)
    finally:
        flight.run(flight.mission.set_return_to_launch_after_mission(False), 5.0)


def test_mission_upload_and_download_agree(flight):
    flight.run(flight.mission.upload_mission(MissionPlan([_waypoint(*w) for w in MISSION])), 15.0)
    got = flight.run(flight.mission.download_mission(), 15.0)
    assert len(got.mission_items) == len(MISSION)
    for item, (north, east, height) in zip(got.mission_items, MISSION, strict=True):
        n, e, _ = ORIGIN.to_local(item.latitude_deg, item.longitude_deg, ORIGIN.alt_m)
        assert (n, e) == pytest.approx((north, east), abs=0.05)
        assert item.relative_altitude_m == pytest.approx(height, abs=0.01)


def test_mission_flies_with_progress_from_the_ground(flight):
    # Landed in LAND, where arming is refused as PX4 refuses it (mode_req_prevent_arming): back to HOLD first.
    flight.run(flight.action.hold(), 10.0)
    flight.run(flight.action.arm(), 10.0)
    flight.run(flight.mission.start_mission(), 10.0)
    assert flight.until(flight.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.MISSION, 5.0)
    seen: list[int] = []

    def finished(progress) -> bool:
        seen.append(progress.current)
        return progress.current == progress.total == len(MISSION)

    assert flight.until(flight.mission.subscribe_mission_progress(), finished, 60.0) is not None
    assert flight.run(flight.mission.is_mission_finished(), 5.0) is True
    assert seen == sorted(seen) and len(set(seen)) >= 2  # it moved through the items
    # Heights are above home, and home moved to where it armed (as PX4's does), so compare in global terms.
    p = flight.run(flight.telemetry.position(), 5.0)
    north, east, _ = ORIGIN.to_local(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
    assert math.hypot(north - 0.0, east - 4.0) < 0.7 and p.relative_altitude_m == pytest.approx(3.0, abs=0.5)


def test_offboard_position_setpoints(flight):
    here = flight.local()
    # PX4 refuses offboard until setpoints stream; MAVSDK's start() checks one was set. Start where it is.
    flight.run(flight.offboard.set_position_ned(PositionNedYaw(here.north_m, here.east_m, here.down_m, 0.0)), 5.0)
    flight.run(flight.offboard.start(), 10.0)
    assert flight.until(flight.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5.0)
    target = (2.0, 1.0, here.down_m - 1.0)
    flight.run(flight.offboard.set_position_ned(PositionNedYaw(*target, 0.0)), 5.0)

    def there(pv) -> bool:
        p = pv.position
        return math.dist((p.north_m, p.east_m, p.down_m), target) < 0.3

    # MAVSDK resends the last setpoint itself (20 Hz), so offboard does not time out while we wait.
    assert flight.until(flight.telemetry.subscribe_position_velocity_ned(), there, 30.0) is not None
    assert flight.run(flight.offboard.is_active(), 2.0) is True
    flight.run(flight.offboard.stop(), 10.0)
    assert flight.until(flight.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5.0)


# How far the landed estimate may be from home. RTL flies the *estimate* to home (set from the estimate when it
# armed) and LAND holds it there, so at touchdown the two differ by the position loop's error (~0.1 m); what
# moves the estimate afterwards is the GPS profile's error (autopilot/sim/sensors.py GPS: Gauss-Markov 0.6 m per
# axis, tau 30 s), which the estimator follows while the vehicle sits still. Over dt its change has a sigma of
# 0.6 * sqrt(2 * (1 - exp(-dt / 30))) per axis: 0.33 m after 5 s (what reading after the disarm saw: 0.88 m in
# CI, a 2-D Rayleigh tail of 11 % beyond 0.7 m), 0.26 m after 3 s, touchdown to ON_GROUND (LNDMC_TRIG_TIME 1 s
# and the thrust ramp) plus the read, both simulated at SPEED 2. 1.2 m is 4.6 of those sigmas (a 3e-5 tail), and
# still far short of where the return began (the offboard target, (2, 1): 3.2 m from home at (3, -2)).
LANDED_AT_HOME_M = 1.2


def test_return_to_launch_lands_at_home(flight):
    start = flight.local()
    flight.run(flight.action.return_to_launch(), 10.0)
    assert flight.until(flight.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH, 5.0)
    assert flight.until(flight.telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 60.0)
    p = flight.run(flight.telemetry.position(), 5.0)  # the latest estimate MAVSDK has: as ON_GROUND is seen
    assert flight.until(flight.telemetry.subscribe_armed(), lambda armed: not armed, 20.0) is not None
    home = flight.run(flight.telemetry.home(), 2.0)
    north, east, _ = ORIGIN.to_local(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
    home_north, home_east, _ = ORIGIN.to_local(home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
    assert math.hypot(home_north - 3.0, home_east + 2.0) < 1.0  # set where it armed last, after the first landing
    # The return began far enough from home that landing where it began could not pass for landing at home
    # (3.2 m, less home's own drift when it was set: test_land_and_disarm allows it 1 m).
    assert math.hypot(start.north_m - home_north, start.east_m - home_east) > 2 * LANDED_AT_HOME_M
    assert math.hypot(north - home_north, east - home_east) < LANDED_AT_HOME_M


def test_action_settings_are_parameters_and_speed_a_command(flight):
    """MAVSDK's action settings write PX4's parameters (MIS_TAKEOFF_ALT, RTL_RETURN_ALT); set_current_speed is
    DO_CHANGE_SPEED; an out-of-range one is refused and changes nothing."""
    a = flight.action
    flight.run(a.set_takeoff_altitude(3.5), 5.0)
    assert flight.run(a.get_takeoff_altitude(), 5.0) == pytest.approx(3.5)
    flight.run(a.set_return_to_launch_altitude(7.0), 5.0)
    assert flight.run(a.get_return_to_launch_altitude(), 5.0) == pytest.approx(7.0)
    flight.run(a.set_current_speed(1.5), 5.0)
    assert flight.run(flight.param.get_param_float("MPC_XY_CRUISE"), 5.0) == pytest.approx(1.5)
    with pytest.raises(ActionError):
        flight.run(a.set_takeoff_altitude(1000.0), 5.0)  # MIS_TAKEOFF_ALT's range ends at 100 m
    assert flight.run(a.get_takeoff_altitude(), 5.0) == pytest.approx(3.5)


def test_flight_logs_list_and_download_over_the_log_protocol(flight, tmp_path):
    """MAVSDK's log_files plugin (LOG_REQUEST_LIST / LOG_REQUEST_DATA, as QGroundControl): every flight of this
    module left a ULog; the newest downloads byte for byte as the vehicle wrote it."""
    entries = flight.run(flight.log_files.get_entries(), 20.0)
    on_disk = sorted((flight.state_dir / "log").rglob("*.ulg"))
    assert len(entries) == len(on_disk) >= 1
    assert [e.size_bytes for e in entries] == [f.stat().st_size for f in on_disk]
    target = tmp_path / "newest.ulg"

    async def download():
        last = None
        async for result, _progress in flight.log_files.download_log_file(entries[-1], str(target)):
            last = result
        return last

    assert flight.run(download(), 60.0) in (LogFilesResult.SUCCESS, None)
    assert target.read_bytes() == on_disk[-1].read_bytes()


def test_gyro_calibration_reports_progress_and_succeeds(flight):
    """MAVSDK's calibrate_gyro(), as QGroundControl's sensor page: PREFLIGHT_CALIBRATION param1 = 1, ACKed at
    once, then PX4's "[cal]" STATUSTEXTs, which MAVSDK turns into progress from 0 to 1 and then success.
    Landed and disarmed since the return; afterwards SYS_STATUS says the gyro is healthy again."""
    assert flight.until(flight.telemetry.subscribe_armed(), lambda armed: not armed, 5.0) is not None

    async def calibrate():
        return [(result, data) async for result, data in flight.calibration.calibrate_gyro()]

    steps = flight.run(calibrate(), 20.0)
    assert steps[-1][0] == CalibrationResult.SUCCESS
    assert all(result == CalibrationResult.NEXT for result, _ in steps[:-1])
    progress = [data.progress for _, data in steps[:-1] if data.has_progress]
    assert progress[0] == 0.0 and progress[-1] == pytest.approx(1.0)
    assert progress == sorted(progress) and len(set(progress)) == 11  # 0, 0.1, ... 1: the window filling

    async def gyro_ok():  # polled: the bit may come back before a subscription would start
        while not (await flight.telemetry.health()).is_gyrometer_calibration_ok:
            await asyncio.sleep(0.1)
        return True

    assert flight.run(gyro_ok(), 10.0)


def test_failure_injection_after_enabling_it_through_the_param_plugin(flight):
    """PX4's failure tests set SYS_FAILURE_EN with the param plugin, then inject: MAVSDK's failure plugin keeps its
    own copy of SYS_FAILURE_EN, learnt only from a PARAM_VALUE it did not ask for (PX4 announces every change), so
    without the vehicle's announcement of the set it refuses the injection itself (DISABLED, nothing sent)."""
    from mavsdk.asyncio.plugins.failure import FailureAsync, FailureError, FailureType, FailureUnit

    failure = FailureAsync(flight.system)
    flight.run(flight.param.set_param_int("SYS_FAILURE_EN", 0), 5.0)
    time.sleep(0.5)
    with pytest.raises(FailureError):  # disabled: refused
        flight.run(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0), 5.0)
    flight.run(flight.param.set_param_int("SYS_FAILURE_EN", 1), 5.0)
    time.sleep(0.5)
    flight.run(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0), 5.0)

    async def gps_lost():
        while (await flight.telemetry.health()).is_global_position_ok:
            await asyncio.sleep(0.1)
        return True

    assert flight.run(gps_lost(), 10.0)
    flight.run(failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0), 5.0)
    flight.run(flight.param.set_param_int("SYS_FAILURE_EN", 0), 5.0)
