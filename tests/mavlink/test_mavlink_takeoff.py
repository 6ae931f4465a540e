"""NAV_TAKEOFF as PX4's navigator reads it, from a pymavlink ground station over UDP on 127.0.0.1: an altitude lower
than MIS_TAKEOFF_ALT above home is raised to it ("Using minimum takeoff altitude: 2.50 m", CRITICAL when more than
10 cm lower: MAVProxy's ``takeoff 3`` is 3 m AMSL), and COMMAND_INT in LOCAL_NED (z down from the local origin,
x/y in 1e4 m as the spec's COMMAND_INT fields say)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from autopilot.mavlink.services.commands import Command
from tests.mavlink.helpers import UdpStation

M = mavlink
NAN = math.nan


@pytest.fixture
def station():
    s = UdpStation()
    c = s.sil.vehicle.commander
    assert s.sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    s.heard()
    yield s
    s.close()


def _ack(station, command: int, sim_s: float = 1.0):
    return station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "COMMAND_ACK"
                                           and m.command == command), None), sim_s)


def _texts(station) -> list[tuple[int, str]]:
    return [(m.severity, m.text) for m in station.seen if m.get_type() == "STATUSTEXT"]


def _climb(station) -> float:
    """Arm, fly the take-off until it holds, settle; the true height above the ground it left (m)."""
    c = station.sil.vehicle.commander
    assert c.arm().ok
    station.pump(lambda msgs: c.mode.name is FlightMode.HOLD, 20.0)
    station.sil.run_for(3.0)
    return -station.sil.truth.z_m


def test_mavproxy_takeoff_3_is_3_m_amsl_and_climbs_to_the_minimum(station):
    # What MAVProxy's "takeoff 3" sends: COMMAND_LONG, param7 = 3 (PX4 reads COMMAND_LONG altitudes as AMSL).
    station.gcs.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 3.0)
    assert _ack(station, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
    station.sil.run_for(0.2)  # the STATUSTEXT leaves with the ACK or just after it
    station.drain()
    assert (M.MAV_SEVERITY_CRITICAL, "Using minimum takeoff altitude: 2.50 m") in _texts(station)
    assert station.sil.vehicle.commander.modes[FlightMode.TAKEOFF].altitude_m == 2.5
    assert _climb(station) == pytest.approx(2.5, abs=0.25)


def test_a_relative_take_off_below_the_minimum_is_raised_and_one_above_is_kept(station):
    takeoff = station.sil.vehicle.commander.modes[FlightMode.TAKEOFF]
    for asked, flown, complains in ((1.5, 2.5, True), (2.45, 2.5, False), (4.0, 4.0, False)):
        station.seen.clear()
        station.gcs.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0,
                                         NAN, NAN, NAN, NAN, 0, 0, asked)
        assert _ack(station, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
        station.sil.run_for(0.2)
        station.drain()
        assert takeoff.altitude_m == pytest.approx(flown)
        said = any("minimum takeoff altitude" in text for _, text in _texts(station))
        assert said is complains, (asked, _texts(station))
    # The minimum is MIS_TAKEOFF_ALT: lowered, a 1.5 m take-off is flown as asked.
    station.sil.params.set("MIS_TAKEOFF_ALT", 1.0)
    station.gcs.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0,
                                     NAN, NAN, NAN, NAN, 0, 0, 1.5)
    assert _ack(station, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
    assert takeoff.altitude_m == pytest.approx(1.5)
    assert _climb(station) == pytest.approx(1.5, abs=0.25)


def test_command_int_take_off_in_local_ned_reads_z_down_from_the_origin(station):
    # 4 m up: z = -4 in LOCAL_NED (home is where the estimator started, z ~ 0); x/y unused by a take-off.
    station.gcs.mav.command_int_send(1, 1, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_TAKEOFF, 0, 0, NAN, NAN, NAN, NAN,
                                     0, 0, -4.0)
    assert _ack(station, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_ACCEPTED
    # Before arming there is no home: the height is from where the estimate stands (z within mm of the origin).
    assert station.sil.vehicle.commander.modes[FlightMode.TAKEOFF].altitude_m == pytest.approx(4.0, abs=0.01)
    assert _climb(station) == pytest.approx(4.0, abs=0.3)


def test_a_take_off_in_a_frame_we_do_not_read_is_denied_and_changes_nothing(station):
    takeoff = station.sil.vehicle.commander.modes[FlightMode.TAKEOFF]
    before = takeoff.altitude_m
    station.gcs.mav.command_int_send(1, 1, M.MAV_FRAME_BODY_FRD, M.MAV_CMD_NAV_TAKEOFF, 0, 0, NAN, NAN, NAN, NAN,
                                     0, 0, -4.0)
    assert _ack(station, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_DENIED
    station.sil.run_for(0.2)  # the STATUSTEXT leaves with the ACK or just after it
    station.drain()
    assert any("frame 12 not supported" in text for _, text in _texts(station))
    assert station.sil.vehicle.commander.mode.name is not FlightMode.TAKEOFF
    assert takeoff.altitude_m == before or (math.isnan(before) and math.isnan(takeoff.altitude_m))


def test_command_int_local_x_y_are_1e4_metres_global_ones_1e7_degrees():
    local = M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                                          12_345, -20_000, -3.0)
    glob = M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0,
                                         473_977_420, 85_455_940, 491.0)
    for msg in (local, glob):
        msg.pack(M.MAVLink(None, srcSystem=255, srcComponent=190))  # source ids, as received
    assert Command.from_message(local).params[4:] == pytest.approx((1.2345, -2.0, -3.0))
    assert Command.from_message(glob).params[4:] == pytest.approx((47.397742, 8.545594, 491.0))
