"""Mission file formats: round trips, the example files, and malformed files refused at the right line."""

from __future__ import annotations

import json
import math

import pytest
from pymavlink.dialects.v20 import development as M

from autopilot.core.frames import GeoOrigin
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN
from mavlink_gcs import mission_files as mf
from mavlink_gcs.errors import FileFormatError, UsageError
from mavlink_gcs.mission_protocol import MissionItem
from tests.gcs.conftest import MISSIONS

NAN = math.nan
SQUARE_NED = [(2.0, 2.0, -2.5), (2.0, -2.0, -2.5), (-2.0, -2.0, -2.5), (-2.0, 2.0, -2.5), (2.0, 2.0, -2.5)]
HOME = (47.397742, 8.545594, 488.0)


def same_items(a: list[MissionItem], b: list[MissionItem]) -> bool:
    """Equal field by field, NaN equal to NaN."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            if not (u == v or (isinstance(u, float) and math.isnan(u) and math.isnan(v))):
                return False
    return True


def sample_items() -> list[MissionItem]:
    return [
        MissionItem(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0, 0, 0, NAN, 0, 0, 2.5),
        MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 1.5, 0.5, 0, 90.0, 47.3977599, 8.5456205,
                    2.5),
        MissionItem(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, 1, 3.5, -1, 0, 0, 0, 0),
        MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_LOCAL_NED, 0, 0, 0, NAN, -2.0, 1.25, -3.0, autocontinue=False),
        MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, 1, 2, 0, 0, 0, 0, 0),
        MissionItem(M.MAV_CMD_NAV_LAND, M.MAV_FRAME_GLOBAL, 0, 0, 0, NAN, 0, 0, 488.0),
    ]


@pytest.mark.parametrize("suffix", [".waypoints", ".txt", ".plan"])
def test_wpl_and_plan_round_trip_every_field_and_the_home(tmp_path, suffix):
    path = tmp_path / f"m{suffix}"
    mf.write(path, sample_items(), HOME)
    plan = mf.read(path)
    assert same_items(plan.items, sample_items())
    assert plan.home == HOME
    assert len(plan.lines) == len(plan.items) and plan.lines == sorted(plan.lines)
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic write left no temp file


def test_plan_file_is_qgroundcontrol_json_with_do_jump_ids(tmp_path):
    path = tmp_path / "m.plan"
    mf.write(path, sample_items(), HOME)
    doc = json.loads(path.read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and doc["mission"]["version"] == 2
    items = doc["mission"]["items"]
    assert [i["type"] for i in items] == ["SimpleItem"] * 6
    assert [i["doJumpId"] for i in items] == [1, 2, 3, 4, 5, 6]
    assert items[4]["params"][0] == 2  # DO_JUMP to item 1 (0-based) is doJumpId 2 in the file
    assert items[0]["params"][3] is None  # NaN is null, as QGroundControl writes it
    assert doc["mission"]["plannedHomePosition"] == list(HOME)


def test_wpl_line_zero_is_the_home_not_an_item(tmp_path):
    path = tmp_path / "m.waypoints"
    path.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.1\t8.2\t400\t1\n"
                    "1\t0\t3\t16\t0\t0\t0\t0\t47.2\t8.3\t10\t1\n")
    plan = mf.read(path)
    assert plan.home == (47.1, 8.2, 400.0)
    assert plan.items == [MissionItem(16, 3, 0, 0, 0, 0, 47.2, 8.3, 10.0)]
    assert plan.lines == [3]
    # QGC WPL 120 has no home line: every line is an item.
    path.write_text("QGC WPL 120\n0 0 3 16 0 0 0 0 47.2 8.3 10 1\n")
    assert mf.read(path).items == [MissionItem(16, 3, 0, 0, 0, 0, 47.2, 8.3, 10.0)]


def test_the_example_files_are_the_papers_square():
    origin = GeoOrigin(*PX4_SITL_ORIGIN)
    for name in ("square.waypoints", "square.plan"):
        plan = mf.read(MISSIONS / name)
        assert plan.items[0].command == M.MAV_CMD_NAV_TAKEOFF and plan.items[0].z == 2.5
        corners = []
        for it in plan.items[1:]:
            assert (it.command, it.frame) == (M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
            north, east, _ = origin.to_local(it.x, it.y, origin.alt_m)
            corners.append((north, east, -it.z))
        for got, want in zip(corners, SQUARE_NED, strict=True):
            assert got == pytest.approx(want, abs=0.02)
    points = mf.read(MISSIONS / "square.csv")
    assert [(it.x, it.y, it.z) for it in points.items] == SQUARE_NED
    assert {(it.command, it.frame) for it in points.items} == {(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_LOCAL_NED)}


@pytest.mark.parametrize("header, rows", [
    ("", "2,2,-2.5\n1,0.5,-3"), ("x,y,z", "2,2,-2.5\n1,0.5,-3"), ("north,east,down", "2,2,-2.5\n1,0.5,-3"),
    ("north,east,up", "2,2,2.5\n1,0.5,3"), ("east,north,up", "2,2,2.5\n0.5,1,3"),
    ("North, East, Up", " 2 , 2 , 2.5 \n1,0.5,3  # a trailing comment"),
])
def test_csv_axes_all_give_the_same_ned_points(tmp_path, header, rows):
    path = tmp_path / "p.csv"
    path.write_text(f"# a comment line\n{header}\n{rows}\n")
    plan = mf.read(path)
    assert [(it.x, it.y, it.z) for it in plan.items] == [(2.0, 2.0, -2.5), (1.0, 0.5, -3.0)]


def test_yaml_points_in_every_spelling(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("axes: east,north,up\npoints:\n  - [2, 1, 2.5]\n  - {north: 3, east: 4, down: -5}\n")
    assert [(it.x, it.y, it.z) for it in mf.read(path).items] == [(1.0, 2.0, -2.5), (3.0, 4.0, -5.0)]
    path = tmp_path / "p.yml"
    path.write_text("- [1, 2, -3]\n- [4, 5, -6]\n")
    plan = mf.read(path)
    assert [(it.x, it.y, it.z) for it in plan.items] == [(1.0, 2.0, -3.0), (4.0, 5.0, -6.0)]
    assert plan.lines == [1, 2]


@pytest.mark.parametrize("suffix", [".csv", ".yaml"])
def test_points_round_trip(tmp_path, suffix):
    items = mf.points_to_items(SQUARE_NED + [(0.125, -1e-3, -10.0)])
    path = tmp_path / f"p{suffix}"
    mf.write(path, items)
    assert same_items(mf.read(path).items, items)


def test_points_files_refuse_a_mission_they_cannot_hold(tmp_path):
    with pytest.raises(UsageError, match="save this mission as .plan"):
        mf.write(tmp_path / "p.csv", sample_items())
    assert not (tmp_path / "p.csv").exists()


def test_an_unknown_extension_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="unknown mission file type '.kml'"):
        mf.read(tmp_path / "m.kml")


WPL = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.1\t8.2\t400\t1\n1\t0\t3\t16\t0\t0\t0\t0\t47.2\t8.3\t10\t1\n"
PLAN_ITEM = '{"autoContinue": true, "command": 16, "doJumpId": 1, "frame": 3, ' \
            '"params": [0, 0, 0, null, 47.2, 8.3, 10], "type": "SimpleItem"}'


def plan_doc(*items: str) -> str:
    body = ",\n".join(f"      {it}" for it in items)
    return ('{\n  "fileType": "Plan",\n  "version": 1,\n  "mission": {\n    "version": 2,\n'
            '    "plannedHomePosition": [47.1, 8.2, 400],\n    "items": [\n' + body + "\n    ]\n  }\n}\n")


# (file name, content, line of the error, words the message must contain)
MALFORMED = [
    ("bad.waypoints", "QGC WPL 999\n" + WPL.split("\n", 1)[1], 1, "QGC WPL 110"),
    ("bad.waypoints", WPL + "2\t0\t3\t16\t0\t0\t0\t47.2\t8.3\t10\t1\n", 4, "12 fields"),
    ("bad.waypoints", WPL + "2\t0\t3\t16\t0\t0\t0\t0\t47.2\tEAST\t10\t1\n", 4, "not a number"),
    ("bad.waypoints", WPL + "3\t0\t3\t16\t0\t0\t0\t0\t47.2\t8.3\t10\t1\n", 4, "index 3, expected 2"),
    ("bad.waypoints", WPL + "2\t0\t3\t16\t0\t0\t0\t0\t97.2\t8.3\t10\t1\n", 4, "latitude 97.2"),
    ("bad.txt", WPL + "\n2\t0\t3\t99999\t0\t0\t0\t0\t47.2\t8.3\t10\t1\n", 5, "unknown command 99999"),
    ("bad.waypoints", WPL + "2\t0\t77\t16\t0\t0\t0\t0\t47.2\t8.3\t10\t1\n", 4, "unknown frame 77"),
    ("bad.plan", plan_doc(PLAN_ITEM, PLAN_ITEM.replace("null", "nul")), 9, "not JSON"),
    ("bad.plan", plan_doc(PLAN_ITEM, PLAN_ITEM, PLAN_ITEM.replace("0, 0, 0, null, ", "0, 0, null, ")), 10,
     "params must be a list of 7"),
    ("bad.plan", plan_doc(PLAN_ITEM, PLAN_ITEM.replace('"frame": 3', '"frame": "3"')), 9, "frame must be an integer"),
    ("bad.plan", plan_doc(PLAN_ITEM, '{"type": "ComplexItem", "complexItemType": "survey"}'), 9, '"survey" items'),
    ("bad.plan", plan_doc(PLAN_ITEM, PLAN_ITEM.replace("47.2, 8.3", "47.2, 188.3")), 9, "longitude 188.3"),
    ("bad.plan", plan_doc(PLAN_ITEM).replace('"Plan"', '"Mission"'), 2, 'fileType must be "Plan"'),
    ("bad.csv", "north,east,up\n2,2,2.5\n2,-2\n", 3, "expected 3 values"),
    ("bad.csv", "north,east,up\n2,2,2.5\n\n2,two,2.5\n", 4, "not a number"),
    ("bad.csv", "# comment\nnorth,west,up\n2,2,2.5\n", 2, "axes 'north,west,up' not understood"),
    ("bad.csv", "2,2,-2.5\n2,inf,-2.5\n", 2, "must be a finite number"),
    ("bad.yaml", "points:\n  - [2, 2, -2.5]\n  - [2, 2, -2.5\n  - [1, 1, 1]\n", 4, "not YAML"),
    ("bad.yaml", "points:\n  - [2, 2, -2.5]\n  - [2, 2]\n", 3, "a point is"),
    ("bad.yml", "axes: north,east,up\npoints:\n  - [2, 2, 2.5]\n  - {north: 1, east: x, up: 1}\n", 4,
     "east must be a finite number"),
    ("bad.yaml", "axes: north,east,up\nwaypoints:\n  - [2, 2, 2.5]\n", 2, "unknown key 'waypoints'"),
]


@pytest.mark.parametrize("name, text, line, words", MALFORMED, ids=[f"{m[0]}:{m[2]}:{m[3]}" for m in MALFORMED])
def test_malformed_files_are_refused_with_file_and_line(tmp_path, name, text, line, words):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(FileFormatError) as e:
        mf.read(path)
    assert e.value.line == line, str(e.value)
    assert e.value.path == str(path)
    assert str(e.value).startswith(f"{path}:{line}: ")
    assert words in str(e.value)


def test_a_plan_error_names_the_line_of_the_offending_value_in_qgcs_layout(tmp_path):
    """QGroundControl writes one parameter a line: the error points at the parameter, not just the item."""
    path = tmp_path / "m.plan"
    mf.write(path, sample_items(), HOME)
    lines = path.read_text().splitlines()
    at = lines.index("                    47.3977599,")  # item 2's latitude
    lines[at] = "                    97.3977599,"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(FileFormatError, match="latitude 97.3977599") as e:
        mf.read(path)
    assert e.value.line == at + 1
    lines[at] = '                    "north",'
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(FileFormatError, match="param5 must be a number") as e:
        mf.read(path)
    assert e.value.line == at + 1
