"""PX4's ``test/mavsdk_tests/test_mavlink_param_validation.py``, case by case, against us over UDP loopback with
a pymavlink ground station: mission items and commands carrying a value in a parameter slot the command does not
use are refused (INVALID_PARAMn, DENIED); the same with those slots 0 or NaN are accepted."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from tests.mavlink.helpers import UdpStation, of_type

M = mavlink
NAN = math.nan
INT32_MAX = 2**31 - 1
LAT, LON, ALT = 473_977_420, 85_456_060, 50.0  # PX4's test's waypoint: 47.397 N 8.545 E, 50 m
G_INT, MIS = M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_MISSION


@pytest.fixture(scope="module")
def station():
    s = UdpStation()
    s.pump(lambda msgs: of_type(msgs, "HEARTBEAT"), sim_s=3.0)
    yield s
    s.close()


def upload(station: UdpStation, items: list) -> int:
    """The MISSION_ITEM_INT upload, as PX4's test runs it; the final MISSION_ACK's type."""
    gcs = station.gcs.mav
    gcs.mission_count_send(1, 1, len(items), 0)

    def answer(msgs):
        for m in msgs:
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                seq, cmd, frame, p, x, y, z = items[m.seq]
                gcs.mission_item_int_send(1, 1, seq, frame, cmd, int(seq == 0), 1, *p, x, y, z, 0)
            elif m.get_type() == "MISSION_ACK":
                return m
        return None

    return station.pump(answer, sim_s=5.0).type


def item(seq, cmd, frame, p1=NAN, p2=NAN, p3=NAN, p4=NAN, x=INT32_MAX, y=INT32_MAX, z=0.0):
    return seq, cmd, frame, (p1, p2, p3, p4), x, y, z


def command(station: UdpStation, cmd: int, *params: float) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    station.gcs.mav.command_long_send(1, 1, cmd, 0, *p)
    ack = station.pump(lambda msgs: next((m for m in of_type(msgs, "COMMAND_ACK") if m.command == cmd), None),
                       sim_s=2.0)
    return ack.result


@pytest.mark.parametrize("label, items, expected", [
    ("valid NAV_WAYPOINT", [item(0, M.MAV_CMD_NAV_WAYPOINT, G_INT, 0.0, 2.0, NAN, NAN, LAT, LON, ALT)],
     M.MAV_MISSION_ACCEPTED),
    ("NAV_WAYPOINT param3", [item(0, M.MAV_CMD_NAV_WAYPOINT, G_INT, 0.0, 2.0, 1.0, NAN, LAT, LON, ALT)],
     M.MAV_MISSION_INVALID_PARAM3),
    ("NAV_RTL param1", [item(0, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, G_INT, 1.0, NAN, NAN, NAN, LAT, LON, ALT)],
     M.MAV_MISSION_INVALID_PARAM1),
    ("NAV_RTL all NaN", [item(0, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, G_INT, NAN, NAN, NAN, NAN, LAT, LON, ALT)],
     M.MAV_MISSION_ACCEPTED),
    ("NAV_DELAY param5", [item(0, M.MAV_CMD_NAV_DELAY, MIS, 10.0, x=42, y=0, z=0.0)], M.MAV_MISSION_INVALID_PARAM5_X),
    ("NAV_DELAY valid", [item(0, M.MAV_CMD_NAV_DELAY, MIS, 10.0, x=0, y=0, z=0.0)], M.MAV_MISSION_ACCEPTED),
    ("NAV_TAKEOFF param2", [item(0, M.MAV_CMD_NAV_TAKEOFF, G_INT, NAN, 5.0, NAN, NAN, LAT, LON, ALT)],
     M.MAV_MISSION_INVALID_PARAM2),
])
def test_px4s_mission_upload_cases(station, label, items, expected):
    got = upload(station, items)
    assert got == expected, (label, M.enums["MAV_MISSION_RESULT"][got].name)


def test_px4s_command_cases_in_order(station):
    assert command(station, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0) != M.MAV_RESULT_DENIED
    assert command(station, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0, 1.0) == M.MAV_RESULT_DENIED
    assert command(station, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 1.0) == M.MAV_RESULT_DENIED
    assert command(station, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED  # on the ground: not DENIED
    assert command(station, M.MAV_CMD_NAV_WAYPOINT, 0.0, 2.0, 1.0, 0.0) == M.MAV_RESULT_DENIED
    texts = " ".join(m.text for m in of_type(station.drain() + station.seen, "STATUSTEXT"))
    assert "param3 is not used" in texts and "param1 is not used" in texts


def test_unused_params_nan_pass_and_the_refusal_changes_nothing(station):
    c = station.sil.vehicle.commander
    assert command(station, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 5.0) == M.MAV_RESULT_DENIED
    assert not c.armed  # refused before the command was looked at
    assert command(station, M.MAV_CMD_NAV_TAKEOFF, -1.0, 3.0, NAN, NAN, NAN, NAN, NAN) == M.MAV_RESULT_DENIED
    assert command(station, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, NAN, NAN, NAN, NAN, NAN, NAN, NAN) == M.MAV_RESULT_ACCEPTED
    assert command(station, M.MAV_CMD_NAV_WAYPOINT, 0.0, 2.0, 0.0, 0.0) == M.MAV_RESULT_DENIED  # a mission item
    assert not c.armed and c.landed
