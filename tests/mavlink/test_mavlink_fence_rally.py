"""Geofence and rally plans over the mission protocol, driven with pymavlink bytes on the lockstep SIL: upload,
download and clear for both types, every refusal with its MISSION_ACK code and the stored plan unchanged (in the
vehicle and on disk), the vertex count rounded as PX4 stores it, persistence across a restart (and a bad file
booting without it), and the capability bits QGroundControl looks for."""

from __future__ import annotations

import json
import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from autopilot.mavlink.services import mission as ms
from autopilot.navigation.geofence import Circle, Polygon, RallyPoint
from tests.mavlink.helpers import of_type
from tests.mavlink.test_mavlink_mission import acks, deliver, mission_rig, on_wire, same_item, square_items, texts
from tests.mavlink.test_mavlink_mission import upload as upload_mission

M = mavlink
NAN = math.nan
FENCE, RALLY, MISSION = M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY, M.MAV_MISSION_TYPE_MISSION
G = M.MAV_FRAME_GLOBAL_INT
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
INC, EXC = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CINC, CEXC = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY_POINT = M.MAV_CMD_NAV_RALLY_POINT


@pytest.fixture
def rig(tmp_path):
    r = mission_rig(tmp_path)
    r.ready()
    return r


def item(rig, seq, command, north_m, east_m, p1=0.0, z=0.0, frame=G, mission_type=FENCE):
    lat, lon, _ = rig.server.origin.to_global(north_m, east_m, 0.0)
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, int(seq == 0), 0, p1, 0.0, 0.0, 0.0,
                                              round(lat * 1e7), round(lon * 1e7), z, mission_type)


def renumber(items):
    for seq, i in enumerate(items):
        i.seq = seq
    return items


def fence_items(rig):
    """A 100 m inclusion square, an exclusion triangle and an exclusion circle in it, a return point."""
    square = [(-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0)]
    triangle = [(20.0, 20.0), (30.0, 20.0), (25.0, 30.0)]
    items = [item(rig, 0, INC, n, e, 4.0) for n, e in square]
    items += [item(rig, 0, EXC, n, e, 3.0) for n, e in triangle]
    items.append(item(rig, 0, CEXC, -20.0, 10.0, 5.0))
    items.append(item(rig, 0, CINC, 0.0, 0.0, 80.0))
    items.append(item(rig, 0, M.MAV_CMD_NAV_FENCE_RETURN_POINT, 1.0, 2.0, 0.0, 10.0))
    return renumber(items)


def rally_items(rig):
    return renumber([item(rig, 0, RALLY_POINT, 30.0, 0.0, z=10.0, frame=REL, mission_type=RALLY),
                     item(rig, 0, RALLY_POINT, -40.0, 25.0, z=15.0, frame=REL, mission_type=RALLY)])


def upload(rig, items, mission_type=FENCE, sim_s=5.0):
    """The ground station's side: MISSION_COUNT, each request answered; returns (the ACK, all seen)."""
    seen = []
    out = deliver(rig, [M.MAVLink_mission_count_message(1, 1, len(items), mission_type)])
    for _ in range(round(sim_s * rig.sil.loop_hz)):
        seen.extend(out)
        answers = []
        for m in out:
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                assert m.mission_type == mission_type
                answers.append(items[m.seq])
            elif m.get_type() == "MISSION_ACK":
                return m, seen
        out = deliver(rig, answers)
    raise AssertionError("no MISSION_ACK")


def download(rig, mission_type=FENCE):
    counts = of_type(rig.send(M.MAVLink_mission_request_list_message(1, 1, mission_type)), "MISSION_COUNT")
    assert [c.mission_type for c in counts] == [mission_type]
    got = []
    for seq in range(counts[0].count):
        (one,) = of_type(rig.send(M.MAVLink_mission_request_int_message(1, 1, seq, mission_type)), "MISSION_ITEM_INT")
        assert (one.seq, one.mission_type) == (seq, mission_type)
        got.append(one)
    rig.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, mission_type))
    return got


def same(got, sent) -> bool:
    return len(got) == len(sent) and all(same_item(a, b) for a, b in zip(got, on_wire(sent), strict=True))


# --- round trips ---------------------------------------------------------------------------------------------


def test_a_fence_uploads_reaches_the_commander_in_local_ned_and_downloads_identical(rig):
    items = fence_items(rig)
    ack, seen = upload(rig, items)
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, FENCE)
    assert "Geofence accepted: 2 polygons, 2 circles" in texts(seen)
    fence = rig.sil.vehicle.commander.geofence
    square, triangle, zone, outer = fence.shapes
    assert isinstance(square, Polygon) and square.inclusion and len(square.vertices) == 4
    assert square.vertices[1] == pytest.approx((50.0, -50.0), abs=0.02)  # 1e-7 deg is 1 cm
    assert isinstance(triangle, Polygon) and not triangle.inclusion
    assert zone == pytest.approx(Circle(-20.0, 10.0, 5.0, False), abs=0.02) and not zone.inclusion
    assert isinstance(outer, Circle) and outer.inclusion and outer.radius_m == 80.0
    assert same(download(rig), items)
    assert len(download(rig, MISSION)) == 0  # the mission is another plan


def test_rally_points_upload_reach_the_return_mode_and_download_identical(rig):
    items = rally_items(rig)
    ack, seen = upload(rig, items, RALLY)
    assert (ack.type, ack.mission_type) == (M.MAV_MISSION_ACCEPTED, RALLY)
    assert "Rally points accepted: 2 points" in texts(seen)
    rtl = rig.sil.vehicle.commander.modes[FlightMode.RTL]
    home_z = rig.sil.vehicle.local_position.z_m
    (a, b) = rtl.rally_points
    assert a == pytest.approx(RallyPoint(30.0, 0.0, home_z - 10.0), abs=0.02)
    assert b == pytest.approx(RallyPoint(-40.0, 25.0, home_z - 15.0), abs=0.02)
    assert same(download(rig, RALLY), items)


def test_an_empty_circle_at_0_0_as_mavsdks_geofence_example_sends_is_kept_and_contains_nothing(rig):
    """MAVSDK's examples/geofence.py sends, beside its polygon, ``Circle(Point(0, 0), 0, INCLUSION)`` "if you don't
    want to set the circular geofence": PX4 takes it; 5000 km from the origin, radius 0, it can contain nothing."""
    square = [item(rig, 0, INC, n, e, 4.0) for n, e in ((-10, -10), (10, -10), (10, 10), (-10, 10))]
    nowhere = M.MAVLink_mission_item_int_message(1, 1, 4, G, CINC, 0, 0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0, FENCE)
    items = renumber([*square, nowhere])
    ack, _ = upload(rig, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    (polygon,) = rig.sil.vehicle.commander.geofence.shapes  # the polygon alone is the fence
    assert isinstance(polygon, Polygon) and polygon.inclusion
    assert same(download(rig), items)


def test_the_vertex_count_is_rounded_to_the_nearest_and_stored_so(rig):
    for count in (2.5, 3.4):
        triangle = renumber([item(rig, 0, INC, n, e, count) for n, e in ((0, 0), (40, 0), (0, 40))])
        assert upload(rig, triangle)[0].type == M.MAV_MISSION_ACCEPTED
        assert [i.param1 for i in download(rig)] == [3.0, 3.0, 3.0], count


# --- refusals: the code, and the plan as it was ------------------------------------------------------------

# (what to upload instead of the good fence, given the rig; the code; words in the STATUSTEXT)
BAD = {
    "waypoint in a fence": (lambda r: [item(r, 0, M.MAV_CMD_NAV_WAYPOINT, 0, 0)], M.MAV_MISSION_UNSUPPORTED,
                            "not a fence item"),
    "rally point in a fence": (lambda r: [item(r, 0, RALLY_POINT, 0, 0)], M.MAV_MISSION_UNSUPPORTED, "not a fence"),
    "local frame": (lambda r: [item(r, 0, CINC, 0, 0, 10.0, frame=M.MAV_FRAME_LOCAL_NED)],
                    M.MAV_MISSION_UNSUPPORTED_FRAME, "frame"),
    "mission frame": (lambda r: [item(r, 0, CINC, 0, 0, 10.0, frame=M.MAV_FRAME_MISSION)],
                      M.MAV_MISSION_UNSUPPORTED_FRAME, "frame"),
    "radius -5": (lambda r: [item(r, 0, CEXC, 0, 0, -5.0)], M.MAV_MISSION_INVALID_PARAM1, "radius"),
    "radius NaN": (lambda r: [item(r, 0, CEXC, 0, 0, NAN)], M.MAV_MISSION_INVALID_PARAM1, "radius"),
    **{f"vertex count {c}": (lambda r, c=c: triangle(r, c), M.MAV_MISSION_INVALID_PARAM1, "vertex count")
       for c in (2.0, 4.0, NAN, math.inf, -1.0, 64.5, 65536.0)},
    "vertex count changes": (lambda r: triangle(r, 3.0, changed={"param1": 4.0}), M.MAV_MISSION_INVALID_PARAM1,
                             "the polygon's is 3"),
    "command changes mid-polygon": (lambda r: triangle(r, 3.0, changed={"command": EXC}), M.MAV_MISSION_INVALID,
                                    "polygon begun"),
    "circle mid-polygon": (lambda r: [*triangle(r, 3.0)[:1], item(r, 1, CINC, 0, 0, 9.0), *triangle(r, 3.0)[2:]],
                           M.MAV_MISSION_INVALID, "polygon begun"),
    "two return points": (lambda r: [item(r, 0, M.MAV_CMD_NAV_FENCE_RETURN_POINT, 0, 0),
                                     item(r, 1, M.MAV_CMD_NAV_FENCE_RETURN_POINT, 1, 1)],
                          M.MAV_MISSION_INVALID, "second return point"),
    "latitude 91": (lambda r: [M.MAVLink_mission_item_int_message(1, 1, 0, G, CINC, 1, 0, 5.0, 0, 0, 0, 910_000_000,
                                                                  85_000_000, 0.0, FENCE)],
                    M.MAV_MISSION_INVALID_PARAM5_X, "latitude"),
    "mission item in a fence upload": (lambda r: [item(r, 0, CINC, 0, 0, 9.0, mission_type=MISSION)],
                                       M.MAV_MISSION_ERROR, "mission type"),
}


def triangle(rig, count, changed=None):
    items = renumber([item(rig, 0, INC, n, e, count) for n, e in ((0, 0), (40, 0), (0, 40))])
    for k, v in (changed or {}).items():
        setattr(items[1], k, v)
    return items


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_fence_is_refused_with_its_code_and_the_stored_fence_stays(rig, tmp_path, case):
    good = fence_items(rig)
    assert upload(rig, good)[0].type == M.MAV_MISSION_ACCEPTED
    before, before_file = rig.sil.vehicle.commander.geofence, (tmp_path / "fence.json").read_bytes()
    build, code, words = BAD[case]
    ack, seen = upload(rig, renumber(build(rig)))
    assert (ack.type, ack.mission_type) == (code, FENCE), M.enums["MAV_MISSION_RESULT"][ack.type].name
    assert words in texts(seen)
    assert rig.sil.vehicle.commander.geofence == before
    assert (tmp_path / "fence.json").read_bytes() == before_file
    assert same(download(rig), good)
    # The next upload starts without what the refused one left unfinished.
    assert upload(rig, triangle(rig, 3.0))[0].type == M.MAV_MISSION_ACCEPTED


@pytest.mark.parametrize("bad, code", [
    (lambda r: item(r, 0, CINC, 0, 0, 5.0, mission_type=RALLY), M.MAV_MISSION_UNSUPPORTED),
    (lambda r: item(r, 0, M.MAV_CMD_NAV_WAYPOINT, 0, 0, mission_type=RALLY), M.MAV_MISSION_UNSUPPORTED),
    (lambda r: item(r, 0, RALLY_POINT, 0, 0, frame=M.MAV_FRAME_LOCAL_NED, mission_type=RALLY),
     M.MAV_MISSION_UNSUPPORTED_FRAME),
    (lambda r: item(r, 0, RALLY_POINT, 0, 0, z=NAN, frame=REL, mission_type=RALLY), M.MAV_MISSION_INVALID_PARAM7),
])
def test_a_bad_rally_point_is_refused_and_the_stored_ones_stay(rig, tmp_path, bad, code):
    good = rally_items(rig)
    assert upload(rig, good, RALLY)[0].type == M.MAV_MISSION_ACCEPTED
    before = rig.sil.vehicle.commander.modes[FlightMode.RTL].rally_points
    before_file = (tmp_path / "rally.json").read_bytes()
    ack, _ = upload(rig, [good[0], renumber([bad(rig), bad(rig)])[1]], RALLY)
    assert (ack.type, ack.mission_type) == (code, RALLY)
    assert rig.sil.vehicle.commander.modes[FlightMode.RTL].rally_points == before
    assert (tmp_path / "rally.json").read_bytes() == before_file
    assert same(download(rig, RALLY), good)


def test_too_many_fence_or_rally_items_is_no_space(rig):
    for kind, limit in ((FENCE, ms.MAX_FENCE_ITEMS), (RALLY, ms.MAX_RALLY_ITEMS)):
        answer = rig.send(M.MAVLink_mission_count_message(1, 1, limit + 1, kind))
        assert [(a.type, a.mission_type) for a in acks(answer)] == [(M.MAV_MISSION_NO_SPACE, kind)]
        assert not of_type(answer, "MISSION_REQUEST_INT")


# --- clear ------------------------------------------------------------------------------------------------


def test_clearing_one_type_leaves_the_others_and_all_clears_all_three(rig, tmp_path):
    square = square_items(rig.server.origin)
    assert upload_mission(rig, square).type == M.MAV_MISSION_ACCEPTED
    assert upload(rig, fence_items(rig))[0].type == M.MAV_MISSION_ACCEPTED
    assert upload(rig, rally_items(rig), RALLY)[0].type == M.MAV_MISSION_ACCEPTED
    c = rig.sil.vehicle.commander

    answer = rig.send(M.MAVLink_mission_clear_all_message(1, 1, FENCE))
    assert [(a.type, a.mission_type) for a in acks(answer)] == [(M.MAV_MISSION_ACCEPTED, FENCE)]
    assert len(c.geofence) == 0 and download(rig) == []
    assert len(c.modes[FlightMode.RTL].rally_points) == 2 and len(c.modes[FlightMode.MISSION].runner.mission) == 7
    assert json.loads((tmp_path / "fence.json").read_text())["items"] == []

    assert upload(rig, fence_items(rig))[0].type == M.MAV_MISSION_ACCEPTED
    answer = rig.send(M.MAVLink_mission_count_message(1, 1, 0, RALLY))  # count 0 clears, as for a mission
    assert [(a.type, a.mission_type) for a in acks(answer)] == [(M.MAV_MISSION_ACCEPTED, RALLY)]
    assert c.modes[FlightMode.RTL].rally_points == () and len(c.geofence) == 4

    answer = rig.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert [(a.type, a.mission_type) for a in acks(answer)] == [(M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_ALL)]
    assert len(c.geofence) == 0 and len(c.modes[FlightMode.MISSION].runner.mission) == 0
    assert [len(download(rig, k)) for k in (MISSION, FENCE, RALLY)] == [0, 0, 0]


def test_another_partners_fence_upload_is_refused_while_one_is_under_way(rig):
    out = rig.send(M.MAVLink_mission_count_message(1, 1, 4, FENCE))
    assert of_type(out, "MISSION_REQUEST_INT")
    other = type(rig.gcs)(system=254, component=190)
    rig.transport.inbox.append((0, other.encode(M.MAVLink_mission_count_message(1, 1, 2, RALLY))))
    answer = rig.step()
    refused = [a for a in acks(answer) if a.target_system == 254]
    assert [(a.type, a.mission_type) for a in refused] == [(M.MAV_MISSION_ERROR, RALLY)]


# --- persistence -------------------------------------------------------------------------------------------


def test_fence_and_rally_survive_a_restart(tmp_path):
    rig = mission_rig(tmp_path)
    rig.ready()
    fence, rally = fence_items(rig), rally_items(rig)
    assert upload(rig, fence)[0].type == M.MAV_MISSION_ACCEPTED
    assert upload(rig, rally, RALLY)[0].type == M.MAV_MISSION_ACCEPTED
    shapes = rig.sil.vehicle.commander.geofence
    rig.server.close()

    again = mission_rig(tmp_path)
    again.ready()
    c = again.sil.vehicle.commander
    assert c.geofence == shapes and len(c.modes[FlightMode.RTL].rally_points) == 2
    assert same(download(again, FENCE), fence) and same(download(again, RALLY), rally)


@pytest.mark.parametrize("content", ["{not json", json.dumps({"format": "pyquad-fence", "version": 1,
                                                              "items": [{"frame": 6}]}),
                                     json.dumps({"format": "pyquad-mission", "version": 1, "items": []})])
def test_a_bad_fence_file_boots_without_a_fence_and_says_so(tmp_path, content):
    (tmp_path / "fence.json").write_text(content)
    rig = mission_rig(tmp_path)
    assert f"Geofence in {tmp_path / 'fence.json'} not loaded" in texts(rig.step())
    assert len(rig.sil.vehicle.commander.geofence) == 0 and rig.server.mission.plans[FENCE] == ()
    rig.ready()  # and it boots: ready to arm


def test_autopilot_version_claims_fence_and_rally(rig):
    answer = rig.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                     M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    (v,) = of_type(answer, "AUTOPILOT_VERSION")
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    assert v.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY


# --- end to end: an uploaded fence acts in flight, and the ground station hears why ---------------------------


def test_a_fence_uploaded_in_flight_that_leaves_the_vehicle_outside_returns_it_and_says_so(rig):
    sil, c = rig.sil, rig.sil.vehicle.commander
    sil.params.set("GF_ACTION", 3)
    sil.params.set("COM_FAIL_ACT_T", 0.0)  # return at the breach, without COM_FAIL_ACT_T's Hold first
    assert c.arm().ok and c.takeoff(2.5).ok
    assert sil.run_until(lambda: c.mode.name is FlightMode.HOLD and not c.landed, 20.0)
    rig.take()
    here = sil.vehicle.local_position
    far = renumber([item(rig, 0, CINC, here.x_m + 60.0, here.y_m, 20.0)])  # 40 m outside it
    ack, seen = upload(rig, far)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    seen += rig.run(0.5)
    alarms = [t for t in of_type(seen, "STATUSTEXT") if t.text.startswith("Geofence exceeded")]
    assert len(alarms) == 1 and alarms[0].severity == M.MAV_SEVERITY_CRITICAL
    # Longer than one STATUSTEXT: sent in chunks (MAVLink 2's id / chunk_seq), joined here as a GCS does.
    assert "Geofence exceeded: 40.0 m outside the inclusion zone, RTL" in texts(seen)
    assert c.mode.name is FlightMode.RTL
