"""The mission protocol, driven with bytes (every path, every refusal, loss and timeouts on simulated time),
then end to end over UDP loopback with pymavlink as the ground station: the paper's square uploaded,
downloaded back, flown in lockstep SIL and watched through MISSION_ITEM_REACHED and MISSION_CURRENT."""

from __future__ import annotations

import json
import math
import random
import time
from collections import Counter
from pathlib import Path

import pytest
from pymavlink import mavwp
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.frames import GeoOrigin
from autopilot.core.messages import FlightMode
from autopilot.mavlink.server import MavlinkServer
from autopilot.mavlink.services import mission as ms
from autopilot.navigation.mission import Command
from autopilot.runtime.assemble import flight_logger
from autopilot.runtime.sil import Sil
from tests.mavlink.helpers import UNIX_TIME_S, BytesGcs, MemoryTransport, Rig, UdpStation, of_type

M = mavlink
NAN = math.nan
GCS = (255, 190)
ALT_M = 2.5  # the paper's square is flown 2.5 m up
SQUARE_EN = [(2.0, 2.0), (-2.0, 2.0), (-2.0, -2.0), (2.0, -2.0), (2.0, 2.0)]  # the seed's (x east, y north)
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WALL_TIMEOUT_S = 10.0


def mission_rig(state_dir=None) -> Rig:
    """With a state directory, the mission file is kept there and each flight logged under ``log`` (as the CLI
    assembles a vehicle)."""
    sil = Sil(seed=0)
    transport = MemoryTransport()
    flight_log = None if state_dir is None else flight_logger(sil, Path(state_dir) / "log", lambda: UNIX_TIME_S)
    server = MavlinkServer(sil.bus, sil.commands, sil.params, sil.origin, transport=transport,
                           unix_time_s=lambda: UNIX_TIME_S, raise_errors=True, state_dir=state_dir,
                           flight_log=flight_log)
    sil.services.append(server.poll)
    return Rig(sil=sil, server=server, transport=transport, gcs=BytesGcs(), echoed=[])


@pytest.fixture
def rig() -> Rig:
    r = mission_rig()
    r.ready()
    return r


def item_int(seq, command, x=0, y=0, z=0.0, p1=0.0, p2=0.0, p3=0.0, p4=0.0, frame=REL, mission_type=0, current=0):
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, current, 1, p1, p2, p3, p4, x, y, z,
                                              mission_type)


def square_items(origin: GeoOrigin) -> list:
    """Take-off and land "here" (lat/lon 0, as QGroundControl sends them), the square's five corners between."""
    items = [item_int(0, M.MAV_CMD_NAV_TAKEOFF, z=ALT_M, p4=NAN)]
    for east, north in SQUARE_EN:
        lat, lon, _ = origin.to_global(north, east, 0.0)
        items.append(item_int(len(items), M.MAV_CMD_NAV_WAYPOINT, round(lat * 1e7), round(lon * 1e7), ALT_M, p4=NAN))
    items.append(item_int(len(items), M.MAV_CMD_NAV_LAND, p4=NAN))
    return items


def waypoints(origin: GeoOrigin, n: int) -> list:
    out = []
    for seq in range(n):
        lat, lon, _ = origin.to_global(float(seq % 20), float(seq // 20), 0.0)
        out.append(item_int(seq, M.MAV_CMD_NAV_WAYPOINT, round(lat * 1e7), round(lon * 1e7), 3.0, p1=0.5, p2=0.4))
    return out


def count(n: int, mission_type: int = 0):
    return M.MAVLink_mission_count_message(1, 1, n, mission_type)


def acks(msgs) -> list:
    return of_type(msgs, "MISSION_ACK")


def requests(msgs) -> list:
    return [m for m in msgs if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]


def texts(msgs) -> str:
    """Every STATUSTEXT, a long one's chunks joined again."""
    out: list[str] = []
    last_id = 0
    for t in of_type(msgs, "STATUSTEXT"):
        if t.id and t.id == last_id:
            out[-1] += t.text
        else:
            out.append(t.text)
        last_id = t.id
    return " | ".join(out)


def deliver(rig: Rig, msgs) -> list:
    for msg in msgs:
        rig.transport.inbox.append((0, rig.gcs.encode(msg)))
    return rig.step()


class Upload:
    """The ground station's side of an upload, in bytes: answer each request with its item, lose what
    ``drop(kind, seq, n)`` says (kind "request": our n-th request for seq never arrives; "item": our answer
    to it is lost). Records when each request came (simulated time)."""

    def __init__(self, rig: Rig, items: list, drop=lambda kind, seq, n: False) -> None:
        self.rig, self.items, self.drop = rig, items, drop
        self.asked: Counter[int] = Counter()
        self.times: dict[int, list[float]] = {}
        self.seen: list = []

    def run(self, sim_s: float = 10.0, start: bool = True):
        out = deliver(self.rig, [count(len(self.items))]) if start else self.rig.step()
        for _ in range(round(sim_s * self.rig.sil.loop_hz)):
            self.seen.extend(out)
            answers = []
            for m in out:
                if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    self.asked[m.seq] += 1
                    self.times.setdefault(m.seq, []).append(self.rig.sil.now_s)
                    n = self.asked[m.seq]
                    if not self.drop("request", m.seq, n) and not self.drop("item", m.seq, n):
                        answers.append(self.items[m.seq])
                elif m.get_type() == "MISSION_ACK":
                    return m
            out = deliver(self.rig, answers)
        raise AssertionError(f"no MISSION_ACK within {sim_s} s simulated")


def upload(rig: Rig, items: list, **kwargs):
    return Upload(rig, items, **kwargs).run()


def download(rig: Rig, as_int: bool = True) -> list:
    answer = rig.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    counts = of_type(answer, "MISSION_COUNT")
    assert len(counts) == 1 and (counts[0].target_system, counts[0].target_component) == GCS
    got = []
    for seq in range(counts[0].count):
        build = M.MAVLink_mission_request_int_message if as_int else M.MAVLink_mission_request_message
        items = of_type(rig.send(build(1, 1, seq, 0)), "MISSION_ITEM_INT" if as_int else "MISSION_ITEM")
        assert [i.seq for i in items] == [seq]
        got.append(items[0])
    rig.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, 0))
    return got


_FIELDS = ("frame", "command", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z", "mission_type")


_CODEC = BytesGcs()


def on_wire(items: list) -> list:
    """The items as the vehicle received them (float32 parameters)."""
    return _CODEC.decode([_CODEC.encode(i) for i in items])


def same_item(a, b) -> bool:
    """Field by field (NaN equals NaN); ``current`` is the vehicle's to say on download."""
    for name in _FIELDS:
        u, v = getattr(a, name), getattr(b, name)
        if not (u == v or (isinstance(u, float) and math.isnan(u) and math.isnan(v))):
            return False
    return a.seq == b.seq


def origin_of(rig: Rig) -> GeoOrigin:
    return rig.server.origin


# --- upload and download ------------------------------------------------------------------------------------


def test_the_square_uploads_converts_to_ned_and_downloads_identical(rig):
    items = square_items(origin_of(rig))
    up = Upload(rig, items)
    ack = up.run()
    assert (ack.type, ack.mission_type, ack.target_system, ack.target_component) == (0, 0, *GCS)
    # One MISSION_REQUEST_INT per item, in order, addressed to the uploader.
    reqs = requests(up.seen)
    assert [r.seq for r in reqs] == list(range(len(items)))
    assert {r.get_type() for r in reqs} == {"MISSION_REQUEST_INT"}
    assert all((r.target_system, r.target_component, r.mission_type) == (*GCS, 0) for r in reqs)
    assert "Mission accepted: 7 items" in texts(up.seen)

    mission = rig.sil.vehicle.commander.modes[FlightMode.MISSION].runner.mission
    home_z = rig.sil.vehicle.local_position.z_m  # not armed yet: home is where it stands (to the mm)
    takeoff, *corners, land = mission.items
    assert takeoff.command is Command.TAKEOFF and math.isnan(takeoff.x_m) and math.isnan(takeoff.y_m)
    assert takeoff.z_m == pytest.approx(home_z - ALT_M, abs=0.01) and math.isnan(takeoff.yaw_rad)
    for item, (east, north) in zip(corners, SQUARE_EN, strict=True):
        assert item.command is Command.WAYPOINT
        # 1e-7 degree is 1.1 cm of latitude: that is the wire's resolution.
        assert (item.x_m, item.y_m) == pytest.approx((north, east), abs=0.012)
        assert item.z_m == pytest.approx(home_z - ALT_M, abs=0.01)
        assert math.isnan(item.acceptance_radius_m) and item.hold_time_s == 0.0  # param 0: the default
    assert land.command is Command.LAND and math.isnan(land.x_m)

    back = download(rig)
    assert all(same_item(a, b) for a, b in zip(back, on_wire(items), strict=True))
    assert [b.current for b in back] == [1, 0, 0, 0, 0, 0, 0]  # item 0 is the current one
    assert rig.server.mission._transfer is None  # the GCS's ACK closed the download


def test_a_legacy_mission_item_upload_and_both_downloads(rig):
    """pymavlink's MAVWPLoader holds MISSION_ITEMs (float degrees): the vehicle takes them and switches its
    requests to MISSION_REQUEST, as PX4; a download answers each request in its own kind."""
    origin = origin_of(rig)
    loader = mavwp.MAVWPLoader(target_system=1, target_component=1)
    lat, lon, _ = origin.to_global(3.0, -1.0, 0.0)
    loader.add_latlonalt(lat, lon, 4.0)  # MAV_FRAME_GLOBAL_RELATIVE_ALT, NAV_WAYPOINT
    loader.add(M.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_LOITER_TIME, 0, 1,
                                              5.0, 0, 0, 0, lat, lon, origin.alt_m + 6.0, 0))
    loader.add(M.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 1,
                                              0, 0, 0, 0, 0, 0, 0, 0))
    items = [loader.wp(i) for i in range(loader.count())]
    up = Upload(rig, items)
    assert up.run().type == M.MAV_MISSION_ACCEPTED
    assert [r.get_type() for r in requests(up.seen)] == ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_REQUEST"]
    wp, loiter, rtl = rig.server.mission.mission.items
    assert (wp.x_m, wp.y_m) == pytest.approx((3.0, -1.0), abs=0.5)  # float32 degrees: ~0.4 m resolution
    assert loiter.z_m == pytest.approx(-6.0, abs=1e-4) and loiter.hold_time_s == 5.0  # AMSL, from the origin's
    assert rtl.command is Command.RETURN_TO_LAUNCH

    sent = on_wire(items)
    legacy = download(rig, as_int=False)
    assert all(same_item(a, b) for a, b in zip(legacy, sent, strict=True))
    ints = download(rig, as_int=True)
    assert [i.x for i in ints[:2]] == [round(sent[0].x * 1e7)] * 2  # the same places, now in 1e-7 degrees
    assert ints[2].frame == M.MAV_FRAME_MISSION and ints[2].command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH


def test_local_ned_and_do_change_speed_items(rig):
    items = [
        item_int(0, M.MAV_CMD_NAV_TAKEOFF, z=-3.0, frame=M.MAV_FRAME_LOCAL_NED),
        item_int(1, M.MAV_CMD_NAV_WAYPOINT, 15000, -20000, -3.0, p1=2.0, p2=0.5, p4=90.0,
                 frame=M.MAV_FRAME_LOCAL_NED),  # x, y in 1e-4 m
        item_int(2, M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=1.5, frame=M.MAV_FRAME_MISSION),
        item_int(3, M.MAV_CMD_NAV_LOITER_UNLIM, p4=NAN),  # lat/lon 0: loiter where it is then
    ]
    assert upload(rig, items).type == M.MAV_MISSION_ACCEPTED
    takeoff, wp, speed, loiter = rig.server.mission.mission.items
    assert takeoff.z_m == -3.0
    assert (wp.x_m, wp.y_m, wp.z_m) == (1.5, -2.0, -3.0)
    assert (wp.hold_time_s, wp.acceptance_radius_m) == (2.0, 0.5) and wp.yaw_rad == pytest.approx(math.pi / 2)
    assert speed.command is Command.CHANGE_SPEED and speed.speed_m_s == 1.5
    assert loiter.command is Command.LOITER_UNLIM and math.isnan(loiter.x_m) and math.isnan(loiter.z_m)
    assert all(same_item(a, b) for a, b in zip(download(rig), on_wire(items), strict=True))


# --- refusals: the right code, and the old mission stays ---------------------------------------------------

_WP = M.MAV_CMD_NAV_WAYPOINT
LAT, LON = 473977419, 85455938  # near PX4 SITL's origin, 1e-7 degrees


@pytest.mark.parametrize("bad, code, words", [
    (item_int(1, _WP, LAT, LON, 3.0, frame=M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME, "frame"),
    (item_int(1, _WP, LAT, LON, 3.0, frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT), M.MAV_MISSION_UNSUPPORTED_FRAME,
     "TERRAIN"),
    (item_int(1, _WP, LAT, LON, 3.0, frame=M.MAV_FRAME_MISSION), M.MAV_MISSION_UNSUPPORTED_FRAME, "position frame"),
    (item_int(1, M.MAV_CMD_NAV_LOITER_TURNS, LAT, LON, 3.0), M.MAV_MISSION_UNSUPPORTED, "LOITER_TURNS"),
    (item_int(1, M.MAV_CMD_DO_GRIPPER, p1=1.0, frame=M.MAV_FRAME_MISSION), M.MAV_MISSION_UNSUPPORTED, "DO_GRIPPER"),
    (item_int(1, M.MAV_CMD_DO_JUMP, p1=3.0, p2=1.0, frame=M.MAV_FRAME_MISSION), M.MAV_MISSION_INVALID_PARAM1,
     "jump target 3 is not an item of the 3-item mission"),
    (item_int(1, _WP, LAT, LON, 3.0, p1=-1.0), M.MAV_MISSION_INVALID_PARAM1, "hold time"),
    (item_int(1, _WP, LAT, LON, 3.0, p2=-0.5), M.MAV_MISSION_INVALID_PARAM2, "acceptance radius"),
    (item_int(1, _WP, LAT, LON, 3.0, p4=math.inf), M.MAV_MISSION_INVALID_PARAM4, "yaw"),
    (item_int(1, _WP, 910_000_000, LON, 3.0), M.MAV_MISSION_INVALID_PARAM5_X, "latitude"),
    (item_int(1, _WP, LAT, 1_810_000_000, 3.0), M.MAV_MISSION_INVALID_PARAM6_Y, "longitude"),
    (item_int(1, _WP, 0, 0, 3.0), M.MAV_MISSION_INVALID_PARAM5_X, "north of the origin"),  # null island
    (item_int(1, _WP, LAT, LON + 2_000_000, 3.0), M.MAV_MISSION_INVALID_PARAM6_Y, "east of the origin"),
    (item_int(1, _WP, LAT, LON, NAN), M.MAV_MISSION_INVALID_PARAM7, "altitude"),
    (M.MAVLink_mission_item_message(1, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, _WP, 0, 1, 0, 0, 0, 0, NAN, 8.5, 3.0),
     M.MAV_MISSION_INVALID_PARAM5_X, "latitude"),
    (item_int(1, M.MAV_CMD_NAV_TAKEOFF, z=0.0), M.MAV_MISSION_INVALID_PARAM7, "not above home"),
    (item_int(1, M.MAV_CMD_NAV_LOITER_TIME, p1=NAN), M.MAV_MISSION_INVALID_PARAM1, "loiter time"),
    (item_int(1, M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=-1.0, frame=M.MAV_FRAME_MISSION),
     M.MAV_MISSION_INVALID_PARAM2, "speed"),
    (item_int(1, M.MAV_CMD_DO_CHANGE_SPEED, p1=2.0, p2=1.0, frame=M.MAV_FRAME_MISSION),
     M.MAV_MISSION_INVALID_PARAM1, "speed type"),
    (item_int(5, _WP, LAT, LON, 3.0), M.MAV_MISSION_INVALID_SEQUENCE, "item 5 of a 3-item"),
    (item_int(1, _WP, LAT, LON, 3.0, mission_type=M.MAV_MISSION_TYPE_FENCE), M.MAV_MISSION_ERROR, "mission type"),
])
def test_a_bad_item_is_refused_with_its_code_and_the_old_mission_stays(tmp_path, bad, code, words):
    rig = mission_rig(tmp_path)
    rig.ready()
    square = square_items(origin_of(rig))
    assert upload(rig, square).type == M.MAV_MISSION_ACCEPTED
    before_items, before_file = rig.server.mission.mission.items, (tmp_path / "mission.json").read_bytes()
    up = Upload(rig, [item_int(0, _WP, LAT, LON, 3.0), bad, item_int(2, _WP, LAT, LON, 4.0)])
    ack = up.run()
    assert ack.type == code, M.enums["MAV_MISSION_RESULT"][ack.type].name
    assert words in texts(up.seen)
    assert rig.server.mission.mission.items == before_items
    assert (tmp_path / "mission.json").read_bytes() == before_file
    assert rig.server.mission._transfer is None  # an error ends the upload
    assert all(same_item(a, b) for a, b in zip(download(rig), on_wire(square), strict=True))


def test_too_many_items_is_no_space(rig):
    answer = rig.send(count(ms.MAX_ITEMS + 1))
    assert [a.type for a in acks(answer)] == [M.MAV_MISSION_NO_SPACE] and not requests(answer)


def test_fence_and_rally_are_kept_apart_from_the_mission(rig):
    """Was: fence and rally refused UNSUPPORTED. Now each type is its own plan (test_mavlink_fence_rally.py
    tests them): none stored downloads as count 0, and clearing one leaves the mission."""
    assert upload(rig, square_items(origin_of(rig))).type == M.MAV_MISSION_ACCEPTED
    for kind in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        counts = of_type(rig.send(M.MAVLink_mission_request_list_message(1, 1, kind)), "MISSION_COUNT")
        assert [(c.count, c.mission_type) for c in counts] == [(0, kind)]
        answer = rig.send(M.MAVLink_mission_clear_all_message(1, 1, kind))
        assert [(a.type, a.mission_type) for a in acks(answer)] == [(M.MAV_MISSION_ACCEPTED, kind)]
    assert len(rig.server.mission.mission) == 7


def test_an_item_with_no_upload_in_progress_is_an_error(rig):
    answer = rig.send(item_int(0, _WP, LAT, LON, 3.0))
    assert [a.type for a in acks(answer)] == [M.MAV_MISSION_ERROR] and "no upload" in texts(answer)


# --- sequence, restarts, partners ----------------------------------------------------------------------------


def test_out_of_sequence_items_re_request_the_expected_one_and_duplicates_are_dropped(rig):
    items = waypoints(origin_of(rig), 4)
    assert [r.seq for r in requests(rig.send(count(4)))] == [0]
    assert [r.seq for r in requests(rig.send(items[0]))] == [1]
    assert requests(rig.send(items[0])) == []  # a late duplicate: its answer already came
    assert [r.seq for r in requests(rig.send(items[2]))] == [1]  # 1 went missing: asked again at once
    assert [r.seq for r in requests(rig.send(items[1]))] == [2]
    assert [r.seq for r in requests(rig.send(items[2]))] == [3]
    assert [a.type for a in acks(rig.send(items[3]))] == [M.MAV_MISSION_ACCEPTED]
    assert len(rig.server.mission.mission) == 4


def test_a_new_count_restarts_the_upload(rig):
    origin = origin_of(rig)
    first, second = waypoints(origin, 5), square_items(origin)
    rig.send(count(5))
    rig.send(first[0])
    answer = rig.send(first[1])
    assert [r.seq for r in requests(answer)] == [2]
    up = Upload(rig, second)
    assert up.run().type == M.MAV_MISSION_ACCEPTED
    assert requests(up.seen)[0].seq == 0
    assert [i.command for i in rig.server.mission.mission] == [Command.TAKEOFF] + [Command.WAYPOINT] * 5 + [
        Command.LAND]


def test_another_ground_station_is_refused_while_an_upload_runs(rig):
    other = BytesGcs(system=254, component=190)
    items = waypoints(origin_of(rig), 3)
    rig.send(count(3))
    rig.send(items[0])
    for msg in (count(2), M.MAVLink_mission_request_list_message(1, 1, 0), M.MAVLink_mission_clear_all_message(1, 1, 0),
                items[1]):
        rig.transport.inbox.append((1, other.encode(msg)))
        answer = rig.step()
        assert [(a.type, a.target_system) for a in acks(answer)] == [(M.MAV_MISSION_ERROR, 254)]
        assert "busy" in texts(answer)
    assert [r.seq for r in requests(rig.send(items[1]))] == [2]
    assert [a.type for a in acks(rig.send(items[2]))] == [M.MAV_MISSION_ACCEPTED]


def test_the_gcs_can_cancel_an_upload(rig):
    assert upload(rig, square_items(origin_of(rig))).type == M.MAV_MISSION_ACCEPTED
    items = waypoints(origin_of(rig), 3)
    rig.send(count(3))
    rig.send(items[0])
    rig.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, 0))
    assert requests(rig.run(1.0)) == []  # no more re-requests
    assert len(rig.server.mission.mission) == 7


# --- loss and timeouts (simulated time) --------------------------------------------------------------------


def test_lost_requests_and_items_are_re_requested_after_250_ms(rig):
    items = waypoints(origin_of(rig), 8)
    lose = {("request", 2, 1), ("request", 2, 2), ("request", 2, 3), ("item", 5, 1)}
    up = Upload(rig, items, drop=lambda kind, seq, n: (kind, seq, n) in lose)
    t0 = rig.sil.now_s
    assert up.run().type == M.MAV_MISSION_ACCEPTED
    assert up.asked[2] == 4 and up.asked[5] == 2 and all(up.asked[s] == 1 for s in (0, 1, 3, 4, 6, 7))
    gaps = [b - a for a, b in zip(up.times[2], up.times[2][1:], strict=False)]
    assert all(g == pytest.approx(ms.RETRY_S, abs=rig.sil.dt_s + 1e-9) for g in gaps)
    assert rig.sil.now_s - t0 < 4 * ms.RETRY_S + 0.2  # four retries' worth, and a tick an item
    assert len(rig.server.mission.mission) == 8


def test_a_lossy_link_still_completes_within_the_retry_budget(rig):
    rnd = random.Random(7)
    losses = []

    def drop(kind, seq, n):
        lost = rnd.random() < 0.3
        losses.append(lost)
        return lost

    items = waypoints(origin_of(rig), 40)
    up = Upload(rig, items, drop=drop)
    assert up.run(sim_s=30.0).type == M.MAV_MISSION_ACCEPTED
    assert sum(losses) >= 10  # the link really lost a third
    assert sum(up.asked.values()) == len(items) + sum(losses)
    assert all(same_item(a, b) for a, b in zip(download(rig), on_wire(items), strict=True))


def test_a_lost_final_ack_is_sent_again_for_the_repeated_last_item(rig):
    items = waypoints(origin_of(rig), 3)
    assert upload(rig, items).type == M.MAV_MISSION_ACCEPTED
    answer = rig.send(items[2])  # the GCS never saw the ACK and sends its last item again
    assert [a.type for a in acks(answer)] == [M.MAV_MISSION_ACCEPTED]
    assert len(rig.server.mission.mission) == 3


def test_a_silent_partner_times_out_after_5_s_and_the_old_mission_stays(rig):
    square = square_items(origin_of(rig))
    assert upload(rig, square).type == M.MAV_MISSION_ACCEPTED
    items = waypoints(origin_of(rig), 3)
    rig.send(count(3))
    rig.send(items[0])
    quiet = rig.run(ms.TIMEOUT_S + 0.5)
    asked = [r.seq for r in requests(quiet)]
    assert set(asked) == {1} and len(asked) == pytest.approx(ms.TIMEOUT_S / ms.RETRY_S, abs=1)
    assert "operation timeout" in texts(quiet)
    assert requests(rig.run(1.0)) == []
    assert [a.type for a in acks(rig.send(items[1]))] == [M.MAV_MISSION_ERROR]  # too late: no upload now
    assert all(same_item(a, b) for a, b in zip(download(rig), on_wire(square), strict=True))


# --- clear, current, progress, start ----------------------------------------------------------------------------


def test_clear_all_and_an_empty_upload_empty_the_mission(rig):
    for clear in (M.MAVLink_mission_clear_all_message(1, 1, 0), M.MAVLink_mission_clear_all_message(1, 1, 255),
                  count(0)):
        assert upload(rig, waypoints(origin_of(rig), 2)).type == M.MAV_MISSION_ACCEPTED
        answer = rig.send(clear)
        assert [(a.type, a.target_system) for a in acks(answer)] == [(M.MAV_MISSION_ACCEPTED, 255)]
        assert len(rig.server.mission.mission) == 0
        cur = of_type(answer + rig.step(), "MISSION_CURRENT")[-1]
        assert (cur.total, cur.mission_state) == (65535, M.MISSION_STATE_NO_MISSION)
        assert of_type(rig.send(M.MAVLink_mission_request_list_message(1, 1, 0)), "MISSION_COUNT")[0].count == 0


def test_mission_current_streams_at_1_hz_and_set_current_moves_it(rig):
    assert upload(rig, square_items(origin_of(rig))).type == M.MAV_MISSION_ACCEPTED
    currents = of_type(rig.run(3.0), "MISSION_CURRENT")
    assert len(currents) == 3
    assert {(c.seq, c.total, c.mission_state, c.mission_mode) for c in currents} == {
        (0, 7, M.MISSION_STATE_NOT_STARTED, 2)}
    answer = rig.send(M.MAVLink_mission_set_current_message(1, 1, 3))
    assert [c.seq for c in of_type(answer, "MISSION_CURRENT")] == [3]
    answer = rig.send(M.MAVLink_mission_set_current_message(1, 1, 7))
    assert "not in the mission" in texts(answer) and rig.server.mission.current_seq == 3
    cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 5, 0, 0, 0, 0, 0, 0)
    answer = rig.send(cmd)
    assert [a.result for a in of_type(answer, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
    assert [c.seq for c in of_type(answer, "MISSION_CURRENT")] == [5]
    cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 9, 0, 0, 0, 0, 0, 0)
    assert [a.result for a in of_type(rig.send(cmd), "COMMAND_ACK")] == [M.MAV_RESULT_FAILED]


def test_mission_start_without_a_mission_is_denied(rig):
    cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    answer = rig.send(cmd)
    assert [a.result for a in of_type(answer, "COMMAND_ACK")] == [M.MAV_RESULT_DENIED]
    assert "no mission" in texts(answer) and not rig.sil.vehicle.commander.armed


def test_mission_start_arms_and_flies_reporting_each_item_reached(rig):
    assert upload(rig, square_items(origin_of(rig))).type == M.MAV_MISSION_ACCEPTED
    c = rig.sil.vehicle.commander
    cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    answer = rig.send(cmd)
    assert [a.result for a in of_type(answer, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
    assert c.armed and c.mode.name is FlightMode.MISSION
    seen = answer
    for _ in range(60):
        seen += rig.run(1.0)
        if 6 in [r.seq for r in of_type(seen, "MISSION_ITEM_REACHED")]:
            break
    assert [r.seq for r in of_type(seen, "MISSION_ITEM_REACHED")] == list(range(7))
    last = of_type(seen + rig.run(1.1), "MISSION_CURRENT")[-1]
    assert (last.seq, last.total, last.mission_state) == (6, 7, M.MISSION_STATE_COMPLETE)
    assert c.landed


def test_clearing_the_mission_in_flight_holds_where_the_vehicle_is(rig):
    c = rig.sil.vehicle.commander
    assert upload(rig, square_items(origin_of(rig))).type == M.MAV_MISSION_ACCEPTED
    assert c.arm().ok and c.set_mode(FlightMode.MISSION).ok
    assert rig.sil.run_until(lambda: rig.server.mission.current_seq >= 2, timeout_s=20)
    rig.take()
    answer = rig.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
    assert [a.type for a in acks(answer)] == [M.MAV_MISSION_ACCEPTED]
    assert c.mode.name is FlightMode.HOLD
    here = (rig.sil.truth.x_m, rig.sil.truth.y_m)
    rig.run(3.0)
    assert math.dist(here, (rig.sil.truth.x_m, rig.sil.truth.y_m)) < 0.5 and not c.landed


def test_relative_altitudes_follow_home_when_arming_sets_it(rig):
    assert upload(rig, square_items(origin_of(rig))).type == M.MAV_MISSION_ACCEPTED
    svc = rig.server.mission
    before = svc.mission[1].z_m
    c = rig.sil.vehicle.commander
    assert c.arm().ok
    c.home = (c.home[0], c.home[1], c.home[2] - 1.0)  # as if armed standing on a 1 m platform
    rig.sil.commands.set_mission_current(2)
    rig.step()
    assert svc.mission[1].z_m == pytest.approx(before - 1.0, abs=0.01)
    assert svc.current_seq == 2  # converting again kept the current item


# --- persistence -------------------------------------------------------------------------------------------------


def test_the_mission_survives_a_restart(tmp_path):
    first = mission_rig(tmp_path)
    first.ready()
    square = square_items(origin_of(first))
    assert upload(first, square).type == M.MAV_MISSION_ACCEPTED
    doc = json.loads((tmp_path / "mission.json").read_text())
    assert doc["format"] == ms.FILE_FORMAT and len(doc["items"]) == 7
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically: no temporary left behind

    second = mission_rig(tmp_path)
    second.ready()
    assert [i.command for i in second.server.mission.mission] == [i.command for i in first.server.mission.mission]
    assert all(same_item(a, b) for a, b in zip(download(second), on_wire(square), strict=True))
    assert rig_cleared(second) and json.loads((tmp_path / "mission.json").read_text())["items"] == []
    assert len(mission_rig(tmp_path).server.mission.mission) == 0


def rig_cleared(rig: Rig) -> bool:
    return [a.type for a in acks(rig.send(M.MAVLink_mission_clear_all_message(1, 1, 0)))] == [0]


def test_a_damaged_mission_file_is_reported_and_not_flown(tmp_path):
    (tmp_path / "mission.json").write_text('{"format": "pyquad-mission", "version": 1, "items": [{"frame": 6}]}')
    rig = mission_rig(tmp_path)
    assert len(rig.server.mission.mission) == 0
    assert "not loaded" in texts(rig.step())


# --- end to end over UDP loopback with pymavlink ---------------------------------------------------------------


class Station(UdpStation):
    """pymavlink's mavutil as the ground station on an ephemeral UDP port; lockstep SIL stepped here."""

    def upload(self, items: list):
        mav = self.gcs.mav
        mav.mission_count_send(1, 1, len(items), 0)

        def serve(msgs):
            for m in msgs:
                if m.get_type() == "MISSION_REQUEST_INT":
                    mav.send(items[m.seq])
                elif m.get_type() == "MISSION_ACK":
                    return m
            return None

        return self.pump(serve, sim_s=10.0)

    def download(self) -> list:
        mav = self.gcs.mav
        got: dict[int, object] = {}
        mav.mission_request_list_send(1, 1, 0)

        def pull(msgs):
            for m in msgs:
                if m.get_type() == "MISSION_COUNT":
                    got["count"] = m.count
                elif m.get_type() == "MISSION_ITEM_INT":
                    got[m.seq] = m
                else:
                    continue
                if len(got) - 1 == got["count"]:
                    mav.mission_ack_send(1, 1, 0, 0)
                    return True
                mav.mission_request_int_send(1, 1, len(got) - 1, 0)
            return False

        self.pump(pull, sim_s=10.0)
        return [got[i] for i in range(got["count"])]


@pytest.fixture(scope="module")
def station():
    s = Station()
    yield s
    s.close()


def test_udp_a_500_item_upload_and_download(station, capsys):
    station.sil.step()
    assert station.gcs.wait_heartbeat(timeout=2.0) is not None
    items = waypoints(station.server.origin, 500)
    for _ in range(2):  # the first run warms the caches; the second is measured
        start = time.perf_counter()
        ack = station.upload(items)
        upload_s = time.perf_counter() - start
        assert ack.type == M.MAV_MISSION_ACCEPTED
    start = time.perf_counter()
    back = station.download()
    download_s = time.perf_counter() - start
    assert all(same_item(a, b) for a, b in zip(back, on_wire(items), strict=True))
    with capsys.disabled():
        print(f"\n  500-item mission over UDP loopback, lockstep: upload {upload_s * 1e3:.0f} ms, "
              f"download {download_s * 1e3:.0f} ms")


def test_udp_the_square_uploaded_downloaded_and_flown(station):
    sil, gcs = station.sil, station.gcs
    station.heard()  # run alone (-k), nothing before it has given pymavlink's udpin an address to send to
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    items = square_items(station.server.origin)
    assert station.upload(items).type == M.MAV_MISSION_ACCEPTED
    back = station.download()
    assert all(same_item(a, b) for a, b in zip(back, on_wire(items), strict=True))

    gcs.arducopter_arm()
    station.pump(lambda msgs: any(m.get_type() == "COMMAND_ACK" and m.result == 0 for m in msgs), sim_s=1.0)
    gcs.set_mode("MISSION")  # pymavlink's PX4 table: DO_SET_MODE, AUTO / MISSION
    ack = station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "COMMAND_ACK"), None), sim_s=1.0)
    assert (ack.command, ack.result) == (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED)

    reached: list[int] = []
    current: list[int] = []

    def progress(msgs):
        reached.extend(m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED")
        current.extend(m.seq for m in msgs if m.get_type() == "MISSION_CURRENT")
        return 6 in reached

    station.pump(progress, sim_s=60.0)
    assert reached == list(range(7))
    assert current == sorted(current) and set(current) == set(range(7))  # it moved forward through every item
    assert station.pump(lambda msgs: not c.armed, sim_s=10.0)  # landed, then disarmed
    pos = sil.truth
    assert math.hypot(pos.x_m - 2.0, pos.y_m - 2.0) < 0.5  # it landed at the square's last corner
