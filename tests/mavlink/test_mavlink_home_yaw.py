"""HOME_POSITION carries the heading the vehicle had when home was set (PX4's home yaw, in q), read by a pymavlink
ground station over UDP on 127.0.0.1; it stays the home's when the vehicle turns afterwards."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from tests.mavlink.helpers import UdpStation

M = mavlink
HEADING_RAD = math.radians(60.0)


def _yaw(q) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _home_positions(station, sim_s: float = 3.0) -> list:
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HOME_POSITION,
                                      0, 0, 0, 0, 0, 0)
    return station.pump(lambda msgs: [m for m in msgs if m.get_type() == "HOME_POSITION"] or None, sim_s)


@pytest.fixture
def station():
    s = UdpStation()
    # Parked facing 60 deg east of north from the start: JSBSim put there before the estimator's first sample.
    sim = s.sil.sim
    truth, *rest = sim.save_state()
    s.sil.sensors.truth = sim.restore_state((truth._replace(yaw_rad=HEADING_RAD), *rest))
    c = s.sil.vehicle.commander
    assert s.sil.run_until(lambda: c.prearm_check().ok, timeout_s=20)
    s.heard()
    yield s
    s.close()


def test_home_position_has_the_heading_at_arming_and_keeps_it_after_a_turn(station):
    sil, c = station.sil, station.sil.vehicle.commander
    estimate = sil.vehicle.attitude.yaw_rad
    assert estimate == pytest.approx(HEADING_RAD, abs=math.radians(5))  # the estimator sees the heading
    before = _home_positions(station)[-1]
    assert _yaw(before.q) == pytest.approx(estimate, abs=math.radians(2))  # the home it would be: heading now
    assert c.arm().ok
    at_arming = c.home_yaw_rad
    assert at_arming == pytest.approx(estimate, abs=math.radians(1))
    home = _home_positions(station)[-1]
    assert _yaw(home.q) == pytest.approx(at_arming, abs=1e-6)
    assert home.q[1] == home.q[2] == 0.0  # level, as PX4 sends it
    # Take off and turn to face south: the home's heading does not follow.
    assert c.takeoff(2.0).ok
    assert sil.run_until(lambda: c.mode.name is FlightMode.HOLD, timeout_s=15)
    assert sil.commands.goto(math.nan, math.nan, math.nan, math.pi).ok
    sil.run_for(6.0)
    assert abs(abs(sil.truth.yaw_rad) - math.pi) < math.radians(10)
    after = _home_positions(station)[-1]
    assert _yaw(after.q) == pytest.approx(at_arming, abs=1e-6)
