"""The mission items PX4 accepts and MAVSDK sends: MAVSDK-Python's ``examples/mission.py`` (three fly-through
waypoints at 10 m/s, then RTL) and its MissionItem's other fields (gimbal pitch/yaw through the gimbal manager,
camera actions, loiter time as NAV_DELAY, take-off), built as MAVSDK's mission plugin builds them
(``mission_impl.cpp`` ``convert_to_int_items``), uploaded by a pymavlink ground station, downloaded back
identical, and flown to MISSION_STATE_COMPLETE."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import FlightMode
from autopilot.navigation.mission import Command
from tests.mavlink.helpers import of_type
from tests.mavlink.test_mavlink_mission import (
    Upload,
    download,
    item_int,
    mission_rig,
    on_wire,
    same_item,
    texts,
    upload,
)

M = mavlink
NAN = math.nan
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MIS = M.MAV_FRAME_MISSION
GIMBAL_FLAGS = M.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | M.GIMBAL_MANAGER_FLAGS_PITCH_LOCK

# examples/mission.py's three waypoints, 25 m up, 10 m/s, fly-through, everything else NaN / NONE.
EXAMPLE = [(47.398039859999997, 8.5455725400000002), (47.398036222362471, 8.5450146439425509),
           (47.397825620791885, 8.5450092830163271)]


class Items:
    """MAVSDK's MissionItem -> MISSION_ITEM_INT list, in its order: position, speed, gimbal, delay, camera."""

    def __init__(self) -> None:
        self.items: list = []
        self.gimbal = False

    def add(self, cmd, frame=MIS, x=0, y=0, z=NAN, p=(NAN, NAN, NAN, NAN)):
        self.items.append(item_int(len(self.items), cmd, x, y, z, *p, frame=frame, current=int(not self.items)))

    def mission_item(self, lat, lon, alt, speed=NAN, fly_through=True, gimbal_pitch=NAN, gimbal_yaw=NAN,
                     camera=None, loiter_s=NAN, takeoff=False):
        x, y = round(lat * 1e7), round(lon * 1e7)
        if takeoff:
            self.add(M.MAV_CMD_NAV_TAKEOFF, REL, x, y, alt)
        else:
            self.add(M.MAV_CMD_NAV_WAYPOINT, REL, x, y, alt, (0.0 if fly_through else 0.5,
                                                              3.0 if fly_through else 1.0, 0.0, NAN))
        if math.isfinite(speed):
            self.add(M.MAV_CMD_DO_CHANGE_SPEED, p=(1.0, speed, -1.0, 0.0))
        if math.isfinite(gimbal_pitch) or math.isfinite(gimbal_yaw):
            if not self.gimbal:
                self.add(M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, z=0.0, p=(-2.0, -2.0, -1.0, -1.0))
                self.gimbal = True
            self.add(M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, x=GIMBAL_FLAGS, z=0.0,
                     p=(gimbal_pitch, gimbal_yaw, NAN, NAN))
        if math.isfinite(loiter_s) and loiter_s > 0:
            self.add(M.MAV_CMD_NAV_DELAY, z=0.0, p=(loiter_s, -1.0, -1.0, -1.0))
        if camera == "photo":
            self.add(M.MAV_CMD_IMAGE_START_CAPTURE, p=(0.0, 0.0, 1.0, 0.0))
        elif camera == "start_video":
            self.add(M.MAV_CMD_VIDEO_START_CAPTURE, p=(0.0, 0.0, NAN, NAN))
        elif camera == "stop_video":
            self.add(M.MAV_CMD_VIDEO_STOP_CAPTURE, p=(0.0, NAN, NAN, NAN))
        elif camera == "distance":
            self.add(M.MAV_CMD_DO_SET_CAM_TRIGG_DIST, p=(5.0, 0.0, 1.0, NAN))
        return self

    def end(self, rtl: bool):
        if self.gimbal:
            self.add(M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, z=0.0, p=(-3.0, -3.0, -1.0, -1.0))
        if rtl:
            self.add(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, z=0.0)
        return self.items


def example_mission() -> list:
    items = Items()
    for lat, lon in EXAMPLE:
        items.mission_item(lat, lon, 25.0, speed=10.0)
    return items.end(rtl=True)  # set_return_to_launch_after_mission(True)


def full_mission(origin) -> list:
    here = origin.to_global(0.0, 0.0, 0.0)
    a = origin.to_global(6.0, 0.0, 0.0)
    b = origin.to_global(6.0, 6.0, 0.0)
    items = Items()
    items.mission_item(here[0], here[1], 3.0, takeoff=True)
    items.mission_item(a[0], a[1], 3.0, speed=3.0, gimbal_pitch=-45.0, gimbal_yaw=0.0, camera="start_video",
                       fly_through=False, loiter_s=1.5)
    items.mission_item(b[0], b[1], 3.0, gimbal_pitch=-90.0, camera="photo")
    items.mission_item(a[0], a[1], 3.0, camera="distance")
    items.mission_item(here[0], here[1], 3.0, camera="stop_video")
    return items.end(rtl=True)


def mission_start(rig) -> list:
    cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    answer = rig.send(cmd)
    assert [a.result for a in of_type(answer, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
    return answer


def fly_until_complete(rig, seen: list, sim_s: float) -> list:
    for _ in range(round(sim_s)):
        seen += rig.run(1.0)
        currents = of_type(seen, "MISSION_CURRENT")
        if currents and currents[-1].mission_state == M.MISSION_STATE_COMPLETE:
            return seen
    raise AssertionError(f"not MISSION_STATE_COMPLETE within {sim_s} s: {of_type(seen, 'MISSION_CURRENT')[-1:]}")


@pytest.fixture
def rig():
    r = mission_rig()
    r.ready()
    return r


def test_mavsdk_pythons_example_mission_uploads_downloads_and_flies_to_complete(rig):
    items = example_mission()
    assert [i.command for i in items] == [M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_DO_CHANGE_SPEED] * 3 + [
        M.MAV_CMD_NAV_RETURN_TO_LAUNCH]
    assert upload(rig, items).type == M.MAV_MISSION_ACCEPTED
    assert all(same_item(a, b) for a, b in zip(download(rig), on_wire(items), strict=True))
    c = rig.sil.vehicle.commander
    seen = mission_start(rig)
    assert c.mode.name is FlightMode.MISSION
    modes = []
    for _ in range(120):
        seen += rig.run(1.0)
        modes.append(c.mode.name)
        currents = of_type(seen, "MISSION_CURRENT")
        if currents[-1].mission_state == M.MISSION_STATE_COMPLETE:
            break
    last = of_type(seen, "MISSION_CURRENT")[-1]
    assert (last.seq, last.total, last.mission_state) == (6, 7, M.MISSION_STATE_COMPLETE)
    assert [r.seq for r in of_type(seen, "MISSION_ITEM_REACHED")] == list(range(7))
    assert c.mode.name is FlightMode.RTL and not c.landed  # complete as the return begins, as PX4
    peak = max(abs(m.vx) for m in of_type(seen, "GLOBAL_POSITION_INT"))
    assert peak > 400  # the 10 m/s DO_CHANGE_SPEED was flown (cm/s), not the 2 m/s MPC_XY_CRUISE
    assert rig.sil.run_until(lambda: c.landed, timeout_s=90)
    home = c.home
    truth = rig.sil.truth
    assert math.hypot(truth.x_m - home[0], truth.y_m - home[1]) < 1.5
    after = of_type(rig.run(1.5), "MISSION_CURRENT")[-1]
    assert after.mission_state == M.MISSION_STATE_COMPLETE  # and stays so once landed


def test_gimbal_camera_delay_and_takeoff_items_are_stored_and_flown_through_in_order(rig):
    items = full_mission(rig.server.origin)
    commands = [i.command for i in items]
    for cmd in (M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, M.MAV_CMD_NAV_DELAY,
                M.MAV_CMD_IMAGE_START_CAPTURE, M.MAV_CMD_VIDEO_START_CAPTURE, M.MAV_CMD_VIDEO_STOP_CAPTURE,
                M.MAV_CMD_DO_SET_CAM_TRIGG_DIST):
        assert cmd in commands
    assert upload(rig, items).type == M.MAV_MISSION_ACCEPTED
    assert all(same_item(a, b) for a, b in zip(download(rig), on_wire(items), strict=True))
    flown = rig.server.mission.mission
    assert [i.command for i in flown].count(Command.PAYLOAD) == 8  # configure x2, pitch-yaw x2, 4 camera
    delay_seq = commands.index(M.MAV_CMD_NAV_DELAY)
    assert flown[delay_seq].command is Command.DELAY and flown[delay_seq].hold_time_s == pytest.approx(1.5)
    c = rig.sil.vehicle.commander
    seen = mission_start(rig)
    holds = []  # where the vehicle is while the delay item is current
    for _ in range(90):
        seen += rig.run(0.5)
        if rig.server.mission.current_seq == delay_seq:
            holds.append((rig.sil.now_s, rig.sil.truth.x_m, rig.sil.truth.y_m))
        currents = of_type(seen, "MISSION_CURRENT")
        if currents and currents[-1].mission_state == M.MISSION_STATE_COMPLETE:
            break
    assert of_type(seen, "MISSION_CURRENT")[-1].mission_state == M.MISSION_STATE_COMPLETE
    assert [r.seq for r in of_type(seen, "MISSION_ITEM_REACHED")] == list(range(len(items)))
    assert len(holds) >= 2 and all(abs(x - 6.0) < 0.6 and abs(y) < 0.6 for _, x, y in holds)  # held at a
    assert c.mode.name is FlightMode.RTL


@pytest.mark.parametrize("bad, code, words", [
    (item_int(1, M.MAV_CMD_NAV_DELAY, p1=-1.0, p2=12.0, p3=0.0, p4=0.0, frame=MIS), M.MAV_MISSION_INVALID_PARAM1,
     "time of day"),
    (item_int(1, M.MAV_CMD_NAV_DELAY, p1=NAN, frame=MIS), M.MAV_MISSION_INVALID_PARAM1, "delay"),
    (item_int(1, M.MAV_CMD_DO_SET_ACTUATOR, p1=1.5, p2=NAN, p3=NAN, p4=NAN, frame=MIS), M.MAV_MISSION_INVALID_PARAM1,
     "actuator 1"),
    (item_int(1, M.MAV_CMD_DO_SET_ROI_LOCATION, frame=REL), M.MAV_MISSION_UNSUPPORTED, "DO_SET_ROI_LOCATION"),
])
def test_bad_payload_and_delay_items_are_refused_with_their_code(rig, bad, code, words):
    lat, lon, _ = rig.server.origin.to_global(3.0, 0.0, 0.0)
    wp = item_int(0, M.MAV_CMD_NAV_WAYPOINT, round(lat * 1e7), round(lon * 1e7), 3.0)
    up = Upload(rig, [wp, bad])
    ack = up.run()
    assert ack.type == code, M.enums["MAV_MISSION_RESULT"][ack.type].name
    assert words in texts(up.seen)
    assert len(rig.server.mission.mission) == 0


@pytest.mark.parametrize("cmd, params", [
    (M.MAV_CMD_DO_MOUNT_CONTROL, (-30.0, 0.0, 10.0, NAN)),
    (M.MAV_CMD_DO_DIGICAM_CONTROL, (0.0, 0.0, 0.0, 0.0)),
    (M.MAV_CMD_SET_CAMERA_MODE, (0.0, 1.0, NAN, NAN)),
    (M.MAV_CMD_IMAGE_STOP_CAPTURE, (0.0, NAN, NAN, NAN)),
    (M.MAV_CMD_DO_SET_ACTUATOR, (0.5, -1.0, NAN, NAN)),
])
def test_other_payload_items_are_accepted(rig, cmd, params):
    lat, lon, _ = rig.server.origin.to_global(3.0, 0.0, 0.0)
    items = [item_int(0, M.MAV_CMD_NAV_WAYPOINT, round(lat * 1e7), round(lon * 1e7), 3.0),
             item_int(1, cmd, 0, 0, 0.0, *params, frame=MIS)]
    assert upload(rig, items).type == M.MAV_MISSION_ACCEPTED
    assert rig.server.mission.mission[1].command is Command.PAYLOAD
    assert all(same_item(a, b) for a, b in zip(download(rig), on_wire(items), strict=True))
