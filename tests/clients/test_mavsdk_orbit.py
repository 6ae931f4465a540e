"""MAVSDK (v4, the native binding) flies an orbit with ``action.do_orbit`` (MAV_CMD_DO_ORBIT), as MAVSDK-Python's
``do_orbit.py`` does against PX4 SITL: take off, then round a centre given by latitude and longitude at an altitude
AMSL, 10 m radius at 2 m/s, facing the centre. Checked on MAVSDK's own telemetry: the flight mode it reads from the
HEARTBEAT (PX4's orbit is POSCTL's sub-mode ORBIT, which MAVSDK's telemetry has no name for: it says what it says
for PX4), the distance from the centre, the speed along the circle and its direction. Every await has a wall-clock
timeout."""

from __future__ import annotations

import math
import time

import pytest
from mavsdk.asyncio.plugins.action import ActionError, OrbitYawBehavior
from mavsdk.asyncio.plugins.telemetry import FlightMode

from tests.clients.test_mavsdk import ORIGIN, SPEED, Flight, _all_ok

RADIUS_M, SPEED_M_S = 10.0, 2.0


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    f = Flight(tmp_path_factory.mktemp("mavsdk_orbit"))
    yield f
    f.close()


def test_orbit_is_refused_on_the_ground(flight):
    assert flight.until(flight.telemetry.subscribe_health(), _all_ok, 30.0) is not None
    lat, lon, _ = ORIGIN.to_global(15.0, 0.0, 0.0)
    with pytest.raises(ActionError):
        flight.run(flight.action.do_orbit(RADIUS_M, SPEED_M_S, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                          lat, lon, ORIGIN.alt_m + 10.0), 10.0)


def test_do_orbit_circles_the_centre_at_its_radius_and_speed(flight):
    a, t = flight.action, flight.telemetry
    flight.run(a.set_takeoff_altitude(10.0), 5.0)
    flight.run(a.arm(), 10.0)
    flight.run(a.takeoff(), 10.0)
    assert flight.until(t.subscribe_position(), lambda p: p.relative_altitude_m > 9.5, 40.0) is not None
    north, east = 15.0, 5.0
    lat, lon, _ = ORIGIN.to_global(north, east, 0.0)
    home_amsl = flight.run(t.home(), 5.0).absolute_altitude_m
    flight.run(a.do_orbit(RADIUS_M, SPEED_M_S, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon,
                          home_amsl + 10.0), 10.0)
    # The next HEARTBEAT says it; MAVSDK reads PX4's POSCTL:ORBIT as POSCTL.
    assert flight.until(t.subscribe_flight_mode(), lambda m: m != FlightMode.TAKEOFF, 5.0) == FlightMode.POSCTL

    def offset(p):
        x, y, _ = ORIGIN.to_local(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
        return x - north, y - east

    def on_circle(p):
        dx, dy = offset(p)
        return abs(math.hypot(dx, dy) - RADIUS_M) < 1.0

    assert flight.until(t.subscribe_position(), on_circle, 30.0) is not None
    time.sleep(5.0 / SPEED)  # settle on the circle
    samples = []

    async def collect(n):
        async for p in t.subscribe_position():
            v = (await t.position_velocity_ned()).velocity
            samples.append((*offset(p), v.north_m_s, v.east_m_s, p.relative_altitude_m))
            if len(samples) >= n:
                return

    flight.run(collect(40), 60.0)
    radius_err = [abs(math.hypot(dx, dy) - RADIUS_M) for dx, dy, *_ in samples]
    # Seen through the GPS estimate MAVSDK gets (GLOBAL_POSITION_INT), not the truth: tenths of a metre of its own.
    assert sum(radius_err) / len(radius_err) < 0.8
    # The speed along the circle (the pacing's wall clock is not the vehicle's: speeds, not turns per second),
    # clockwise for a positive radius: the velocity turned +90 degrees from the centre's bearing.
    speeds = [math.hypot(vn, ve) for _, _, vn, ve, _ in samples]
    assert sum(speeds) / len(speeds) == pytest.approx(SPEED_M_S, rel=0.1)
    assert all(dx * ve - dy * vn > 0.0 for dx, dy, vn, ve, _ in samples)
    print(f"\n  MAVSDK orbit: radius error {sum(radius_err) / len(radius_err):.2f} m, speed "
          f"{sum(speeds) / len(speeds):.2f} m/s")
    assert all(abs(alt - 10.0) < 0.5 for *_, alt in samples)
    flight.run(a.return_to_launch(), 10.0)
