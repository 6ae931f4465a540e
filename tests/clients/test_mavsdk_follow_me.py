"""MAVSDK's FollowMe plugin (mavsdk 4.1) flies PX4's Follow Target on the vehicle, as PX4's own
test_multicopter_follow_me.py does: ``set_config`` writes FLW_TGT_*, ``start`` switches to AUTO.FOLLOW_TARGET,
``set_target_location`` streams FOLLOW_TARGET. In one flight: a velocity alone (no position: the vehicle must not
move), then a position-only target driving north followed from behind, then position and velocity with the follow
angle changed to the target's right. ``autopilot sil`` runs paced in a subprocess; every await has a wall timeout.
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio.plugins.follow_me import Config, FollowMeAsync, TargetLocation
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode

from tests.clients.test_mavsdk import ORIGIN, SPEED, Flight, _all_ok

HEIGHT_M = 10.0
DISTANCE_M = 8.0
TARGET_SPEED_M_S = 2.0


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    f = Flight(tmp_path_factory.mktemp("mavsdk_follow"))
    f.follow_me = FollowMeAsync(f.system)
    f.param = ParamAsync(f.system)
    yield f
    f.close()


def config(angle_deg: float) -> Config:
    return Config(follow_height_m=HEIGHT_M, follow_distance_m=DISTANCE_M, responsiveness=0.1,
                  altitude_mode=Config.FollowAltitudeMode.CONSTANT, max_tangential_vel_m_s=8.0,
                  follow_angle_deg=angle_deg)


def target(north: float, east: float, velocity=(math.nan, math.nan, math.nan)) -> TargetLocation:
    lat, lon, alt = ORIGIN.to_global(north, east, 0.0) if math.isfinite(north) else (math.nan,) * 3
    return TargetLocation(latitude_deg=lat, longitude_deg=lon, absolute_altitude_m=alt, velocity_x_m_s=velocity[0],
                          velocity_y_m_s=velocity[1], velocity_z_m_s=velocity[2])


def test_take_off_to_the_follow_height(flight):
    assert flight.until(flight.telemetry.subscribe_health(), _all_ok, 60.0) is not None
    flight.run(flight.action.set_takeoff_altitude(HEIGHT_M), 5.0)
    flight.run(flight.action.arm(), 10.0)
    flight.run(flight.action.takeoff(), 10.0)
    assert flight.until(flight.telemetry.subscribe_position(),
                        lambda p: abs(p.relative_altitude_m - HEIGHT_M) < 0.5, 40.0) is not None
    assert flight.until(flight.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 20.0)


def test_set_config_writes_the_flw_tgt_parameters(flight):
    flight.run(flight.follow_me.set_config(config(180.0)), 10.0)  # raises FollowMeError on SET_CONFIG_FAILED
    assert flight.run(flight.param.get_param_float("FLW_TGT_DST"), 5.0) == pytest.approx(DISTANCE_M)
    assert flight.run(flight.param.get_param_float("FLW_TGT_HT"), 5.0) == pytest.approx(HEIGHT_M)
    assert flight.run(flight.param.get_param_float("FLW_TGT_FA"), 5.0) == pytest.approx(180.0)


def test_start_and_a_velocity_alone_does_not_move_the_vehicle(flight):
    flight.run(flight.follow_me.start(), 10.0)
    assert flight.until(flight.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.FOLLOW_ME, 5.0)
    # MAVSDK's FollowMe turns active on a FOLLOW_TARGET heartbeat in its own handler, which may run after the
    # telemetry's mode reached us (seen once in CI with the machine loaded): asked again until the next heartbeat.
    assert flight.run(_active_within(flight, 2.0 / SPEED), 5.0)
    start = flight.local()

    async def stream():
        for _ in range(10):
            await flight.follow_me.set_target_location(target(math.nan, math.nan, (2.0, 1.0, 0.5)))
            await asyncio.sleep(1.0 / SPEED)

    flight.run(stream(), 30.0)
    now = flight.local()
    assert math.hypot(now.north_m - start.north_m, now.east_m - start.east_m) < 1.5


async def _active_within(flight, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while not await flight.follow_me.is_active():
        if time.monotonic() > end:
            return False
        await asyncio.sleep(0.05)
    return True


def _follow(flight, with_velocity: bool, seconds: int, start_north: float, start_east: float, t0: int = 0):
    """Stream a target driving north at 2 m/s from (start_north, start_east), 1 Hz simulated; the last offset
    (vehicle - target, north and east) by the vehicle's own estimate."""

    async def stream():
        offset = None
        for k in range(seconds):
            north = start_north + TARGET_SPEED_M_S * k
            velocity = (TARGET_SPEED_M_S, 0.0, 0.0) if with_velocity else (math.nan,) * 3
            await flight.follow_me.set_target_location(target(north, start_east, velocity))
            pos = (await flight.telemetry.position_velocity_ned()).position
            offset = (pos.north_m - north, pos.east_m - start_east)
            await asyncio.sleep(1.0 / SPEED)
        return offset, start_north + TARGET_SPEED_M_S * seconds

    return flight.run(stream(), seconds / SPEED + 30.0)


def test_a_position_only_target_is_followed_from_behind(flight):
    here = flight.local()
    flight.east0 = here.east_m
    (dn, de), flight.north_end = _follow(flight, False, 25, here.north_m, here.east_m)
    assert abs(dn + DISTANCE_M) < 2.5 and abs(de) < 2.5, (dn, de)  # 8 m behind (south of) a northbound target


def test_position_and_velocity_with_the_angle_changed_to_the_right(flight):
    flight.run(flight.follow_me.set_config(config(90.0)), 10.0)
    (dn, de), _ = _follow(flight, True, 20, flight.north_end, flight.east0)
    assert abs(dn) < 2.5 and abs(de - DISTANCE_M) < 2.5, (dn, de)  # 8 m east: the right of a northbound target
    alt = flight.run(flight.telemetry.position(), 5.0).relative_altitude_m
    assert abs(alt - HEIGHT_M) < 1.0


def test_stop_holds_and_the_vehicle_lands(flight):
    flight.run(flight.follow_me.stop(), 10.0)
    assert flight.until(flight.telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5.0)
    flight.run(flight.action.land(), 10.0)
    assert flight.until(flight.telemetry.subscribe_armed(), lambda armed: not armed, 60.0) is not None
