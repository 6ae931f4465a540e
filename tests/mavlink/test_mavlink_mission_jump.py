"""DO_JUMP and COMPONENT_ARM_DISARM mission items end to end: a pymavlink ground station over UDP loopback
uploads PX4's test_multicopter_mission_do_jump mission (legs shortened to 4 m), downloads it back identical, and
the lockstep SIL flies it: the items reached in PX4's order, the loop repeated the given number of times,
MISSION_CURRENT never on the jump; a MISSION_SET_CURRENT onto the jump mid-flight resolves it and the mission
still lands and disarms (PX4's regression test); a mission disarm in the air is refused and the motors run on."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.navigation.mission import Command
from tests.mavlink.test_mavlink_mission import Station, item_int, on_wire, same_item

M = mavlink
NAN = math.nan
MIS = M.MAV_FRAME_MISSION
ALT_M = 3.0
LEG_M = 4.0
INT32_MAX = 2**31 - 1


def jump_items(origin, repeats: int) -> list:
    def at(seq, cmd, north, east, alt=ALT_M):
        lat, lon, _ = origin.to_global(north, east, 0.0)
        return item_int(seq, cmd, round(lat * 1e7), round(lon * 1e7), alt)

    return [at(0, M.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0), at(1, M.MAV_CMD_NAV_WAYPOINT, LEG_M, 0.0),
            at(2, M.MAV_CMD_NAV_WAYPOINT, LEG_M, LEG_M),
            item_int(3, M.MAV_CMD_DO_JUMP, p1=1.0, p2=float(repeats), frame=MIS),
            at(4, M.MAV_CMD_NAV_WAYPOINT, 0.0, LEG_M), at(5, M.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0)]


@pytest.fixture
def station():
    s = Station()
    c = s.sil.vehicle.commander
    assert s.sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    s.sil.step()
    assert s.gcs.wait_heartbeat(timeout=2.0) is not None  # pymavlink answers the address it last heard from
    yield s
    s.close()


def start(station) -> None:
    gcs = station.gcs
    gcs.arducopter_arm()
    station.pump(lambda msgs: any(m.get_type() == "COMMAND_ACK" and m.result == 0 for m in msgs), sim_s=1.0)
    gcs.set_mode("MISSION")
    ack = station.pump(lambda msgs: next((m for m in msgs if m.get_type() == "COMMAND_ACK"), None), sim_s=1.0)
    assert (ack.command, ack.result) == (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED)


class Progress:
    def __init__(self) -> None:
        self.reached: list[int] = []
        self.current: list[int] = []
        self.texts: list[str] = []

    def __call__(self, msgs) -> None:
        for m in msgs:
            kind = m.get_type()
            if kind == "MISSION_ITEM_REACHED":
                self.reached.append(m.seq)
            elif kind == "MISSION_CURRENT" and (not self.current or self.current[-1] != m.seq):
                self.current.append(m.seq)
            elif kind == "STATUSTEXT":
                self.texts.append(m.text)


@pytest.mark.parametrize("repeats", [1, 2])
def test_udp_a_do_jump_mission_uploads_downloads_and_flies_its_loop_repeats_times(station, repeats):
    sil = station.sil
    c = sil.vehicle.commander
    items = jump_items(station.server.origin, repeats)
    assert station.upload(items).type == M.MAV_MISSION_ACCEPTED
    assert all(same_item(a, b) for a, b in zip(station.download(), on_wire(items), strict=True))
    flown = station.server.mission.mission
    assert (flown[3].command, flown[3].jump_seq, flown[3].repeat_count) == (Command.JUMP, 1, repeats)
    start(station)
    seen = Progress()
    corners = []  # the truth when each item is reached: the loop flown, not only counted

    def progress(msgs):
        n = len(seen.reached)
        seen(msgs)
        if len(seen.reached) > n:
            corners.append((seen.reached[-1], sil.truth.x_m, sil.truth.y_m))
        return not c.armed

    station.pump(progress, sim_s=40.0 + 20.0 * repeats)
    assert seen.reached == [0] + [1, 2] * (repeats + 1) + [4, 5]
    assert 3 not in seen.current  # MISSION_CURRENT shows the jump's target, as PX4
    assert seen.current[:2] == [0, 1] and seen.current.count(1) == repeats + 1
    home = c.home
    want = {1: (LEG_M, 0.0), 2: (LEG_M, LEG_M), 4: (0.0, LEG_M)}
    for seq, x, y in corners:
        if seq in want:
            assert math.hypot(x - home[0] - want[seq][0], y - home[1] - want[seq][1]) < 1.0, (seq, x, y)
    assert math.hypot(sil.truth.x_m - home[0], sil.truth.y_m - home[1]) < 1.0  # landed at item 5, home


def test_udp_mission_set_current_onto_the_jump_resolves_it_and_the_mission_still_lands(station):
    """PX4's test_external_set_current_onto_do_jump: a single MISSION_SET_CURRENT naming the jump mid-mission."""
    sil = station.sil
    c = sil.vehicle.commander
    assert station.upload(jump_items(station.server.origin, 1)).type == M.MAV_MISSION_ACCEPTED
    start(station)
    seen = Progress()

    def at_2(msgs):
        seen(msgs)
        return seen.current and seen.current[-1] >= 2

    station.pump(at_2, sim_s=30.0)
    station.gcs.mav.mission_set_current_send(1, 1, 3)
    answer = []

    def answered(msgs):
        seen(msgs)
        answer.extend(m.seq for m in msgs if m.get_type() == "MISSION_CURRENT")
        return answer

    station.pump(answered, sim_s=1.0)
    assert answer[0] == 1  # the jump resolved at once to its target, the one repeat used
    station.pump(lambda msgs: seen(msgs) or not c.armed, sim_s=60.0)
    assert 3 not in seen.current
    # 0, 1 and maybe 2 before the jump was set current; then 1, 2, the jump exhausted, 4, 5.
    assert seen.reached[-4:] == [1, 2, 4, 5] and seen.reached.count(1) == 2
    assert not c.armed and c.landed


def test_udp_arm_disarm_items_are_accepted_a_disarm_in_the_air_is_refused_one_landed_disarms(station):
    """PX4's test_mission_global_frame_arm_disarm_accepted item (global frame, x/y INT32_MAX, z NaN), then a disarm
    in the air and one after the landing (COM_DISARM_LAND 0: the landing alone does not disarm)."""
    sil = station.sil
    c = sil.vehicle.commander
    sil.params.set("COM_DISARM_LAND", 0.0)  # no auto-disarm: only the item can disarm
    origin = station.server.origin
    lat, lon, _ = origin.to_global(3.0, 0.0, 0.0)
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [item_int(0, M.MAV_CMD_NAV_TAKEOFF, z=ALT_M),
             item_int(1, M.MAV_CMD_COMPONENT_ARM_DISARM, INT32_MAX, INT32_MAX, NAN, p1=1.0, frame=rel),
             item_int(2, M.MAV_CMD_NAV_WAYPOINT, round(lat * 1e7), round(lon * 1e7), ALT_M),
             item_int(3, M.MAV_CMD_COMPONENT_ARM_DISARM, p1=0.0, frame=MIS),
             item_int(4, M.MAV_CMD_NAV_LAND),
             item_int(5, M.MAV_CMD_COMPONENT_ARM_DISARM, p1=0.0, frame=MIS)]
    assert station.upload(items).type == M.MAV_MISSION_ACCEPTED
    assert all(same_item(a, b) for a, b in zip(station.download(), on_wire(items), strict=True))
    assert [i.arm for i in station.server.mission.mission if i.command is Command.ARM_DISARM] == [True, False, False]
    start(station)
    seen = Progress()
    after = []  # (height, armed) each step once item 3, the disarm in the air, was passed

    def progress(msgs):
        seen(msgs)
        if 3 in seen.reached:
            after.append((-sil.truth.z_m, c.armed))
        return not c.armed

    station.pump(progress, sim_s=40.0)
    station.pump(lambda msgs: seen(msgs) or 5 in seen.reached, sim_s=1.0)  # its MISSION_ITEM_REACHED follows
    assert seen.reached == [0, 1, 2, 3, 4, 5]
    assert "Disarming denied: not landed" in seen.texts  # item 3, in the air
    assert "Disarmed by the mission" in seen.texts  # item 5, on the ground
    assert after[0][0] > ALT_M - 0.5  # item 3 was passed up there
    assert all(armed for height, armed in after if height > 0.2)  # the motors ran on down to the ground
    assert not c.armed and c.landed and -sil.truth.z_m < 0.1
