"""``mavgcs`` against a real ``autopilot sil`` over UDP loopback: the paper's square flown from a WPL file and a
.plan, malformed files refused with their line and nothing uploaded, parameters, exit codes.

Flights are paced at ``FLY_SPEED`` x real time rather than ``--speed max``: the vehicle's offboard-loss and
mission-protocol timeouts run on its own clock, and at max speed (~25x here) a ground-station process starved
of CPU for a few tens of milliseconds on a busy CI machine would look lost. Tests without flight use max.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as M

from autopilot.core.frames import GeoOrigin
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN
from mavlink_gcs import mission_files as mf
from tests.gcs.conftest import MISSIONS, Sil, Track
from tests.gcs.test_mission_files import SQUARE_NED, same_items
from tests.processes import free_udp_port

FLY_SPEED = "4"
HEIGHT_M = 2.5
CORNER_TOLERANCE_M = 0.6  # the files' acceptance radius (0.5 m) is where the vehicle may turn for the next
TRACK_TOLERANCE_M = 0.4  # the paper's position accuracy


def _distance_to_segment(p, a, b) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    t = max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / (ax * ax + ay * ay)))
    return math.hypot(p[0] - a[0] - t * ax, p[1] - a[1] - t * ay)


def check_square(track: list[tuple[float, float, float, float]]) -> dict:
    """The flown track against the square: each corner passed in order within CORNER_TOLERANCE_M, and from the
    closest pass of the first corner to that of the last, every position within TRACK_TOLERANCE_M of the
    square's sides and 0.3 m of its height."""
    corners = [(n, e) for n, e, _ in SQUARE_NED]

    def distance(i: int, corner) -> float:
        return math.hypot(track[i][1] - corner[0], track[i][2] - corner[1])

    passes, index = [], 0
    for corner in corners:
        near = [i for i in range(index, len(track)) if distance(i, corner) <= CORNER_TOLERANCE_M]
        assert near, f"corner {corner} never within {CORNER_TOLERANCE_M} m after position {index}"
        first = near[0]
        stay = [first]
        while stay[-1] + 1 < len(track) and distance(stay[-1] + 1, corner) <= CORNER_TOLERANCE_M:
            stay.append(stay[-1] + 1)
        index = min(stay, key=lambda i: distance(i, corner))  # the closest pass
        passes.append(index)
    legs = list(zip(corners, corners[1:], strict=False))
    on_square = track[passes[0]:passes[-1] + 1]
    off = max(min(_distance_to_segment((x, y), a, b) for a, b in legs) for _, x, y, _ in on_square)
    height_error = max(abs(-z - HEIGHT_M) for _, _, _, z in on_square)
    assert off <= TRACK_TOLERANCE_M, f"the track strays {off:.2f} m from the square"
    assert height_error <= 0.3, f"height off by {height_error:.2f} m"
    return {"corner_m": max(distance(i, c) for i, c in zip(passes, corners, strict=True)), "off_m": off,
            "height_m": height_error, "points": len(on_square)}


def vehicle_now_s(vehicle) -> float:
    return vehicle.attitude(wait=True).time_boot_s


def test_cli_flies_the_papers_square_from_a_wpl_file_then_from_a_plan(start_sil, tmp_path, capsys):
    # The paper's accuracy on the datasheet sensors after the vehicle's own ground calibrations (run at start).
    sil = start_sil(FLY_SPEED, "mocap", "--sensors", "calibrated")
    sil.monitor.set_message_rate("LOCAL_POSITION_NED", 20.0)
    track = Track(sil.monitor)
    figures = {}
    try:
        for name in ("square.waypoints", "square.plan"):
            t0 = vehicle_now_s(sil.monitor)
            result = sil.mavgcs_json("mission", "fly", str(MISSIONS / name))
            assert result["reached"] == list(range(6)), sil.log()  # take-off + 5 corners, in order
            assert result["landed"] is False  # a mission without a landing ends holding at the last item
            figures[name] = check_square(track.since(t0))
            status = sil.mavgcs_json("status")["status"]
            assert status["armed"] and status["landed_state"] == "IN_AIR"
        # What the vehicle holds is the .plan's mission, exactly: read it back in both formats.
        for out in ("back.plan", "back.waypoints"):
            sil.mavgcs_json("mission", "download", str(tmp_path / out))
            assert same_items(mf.read(tmp_path / out).items, mf.read(MISSIONS / "square.plan").items)
        landed = sil.mavgcs_json("land")
        assert landed["landed"] is True
    finally:
        track.close()
    with capsys.disabled():
        for name, f in figures.items():
            print(f"\n  {name}: worst corner {f['corner_m']:.2f} m, off the square {f['off_m']:.2f} m, "
                  f"height {f['height_m']:.2f} m ({f['points']} positions)")


BAD_FILES = {
    "bad.waypoints": ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1\n"
                      "1\t0\t3\t16\t0\t0.5\t0\t0\t47.39776\t8.5456205\t2.5\t1\n"
                      "2\t0\t3\t16\t0\t0.5\t0\t0\t47.39776\t8.5456205\n", 4),
    "bad.plan": (mf.plan_text(mf.read(MISSIONS / "square.plan").items).replace('"command": 16', '"command": "16"', 1),
                 0),  # line filled in below: where item 2's command is
    "bad.csv": ("north,east,up\n2,2,2.5\n2,-2,2.5\n-2,-2\n", 4),
    "bad.yaml": ("axes: north,east,up\npoints:\n  - [2, 2, 2.5]\n  - [2, -2, up]\n", 4),
}


def test_malformed_files_of_each_format_are_refused_with_their_line_and_change_nothing(start_sil, tmp_path):
    sil = start_sil("max")
    assert sil.mavgcs_json("mission", "upload", str(MISSIONS / "square.csv"))["count"] == 5
    good = tmp_path / "good.csv"
    sil.mavgcs_json("mission", "download", str(good))
    for name, (text, line) in BAD_FILES.items():
        path = tmp_path / name
        path.write_text(text)
        if name == "bad.plan":
            line = next(i for i, row in enumerate(text.splitlines(), 1) if '"command": "16"' in row)
        done = sil.mavgcs("mission", "upload", str(path))
        assert done.returncode == 2, (name, done.stderr)
        assert done.stderr.startswith(f"mavgcs: {path}:{line}: "), done.stderr
        assert len(done.stderr.strip().splitlines()) == 1 and done.stdout == ""
        done = sil.main("mission", "fly", str(path))  # nor flown
        assert done.returncode == 2 and f"{path}:{line}:" in done.stderr
    # A file that parses but holds an item the vehicle refuses: MISSION_ACK's code, and the line of that item.
    refused = tmp_path / "refused.waypoints"
    refused.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1\n"
                       "1\t0\t1\t16\t0\t0\t0\t0\t2\t2\t-2.5\t1\n"
                       f"2\t0\t3\t{M.MAV_CMD_NAV_TAKEOFF}\t0\t0\t0\t0\t0\t0\t-5\t1\n")
    done = sil.mavgcs("mission", "upload", str(refused))
    assert done.returncode == 1, done.stderr
    assert done.stderr.startswith(f"mavgcs: {refused}:4: the vehicle refused item 1: MAV_MISSION_INVALID_PARAM7"), \
        done.stderr
    back = tmp_path / "back.csv"
    sil.mavgcs_json("mission", "download", str(back))
    assert back.read_text() == good.read_text()  # the vehicle's mission is the good one still
    assert [(it.x, it.y, it.z) for it in mf.read(back).items] == SQUARE_NED


def test_params_modes_and_exit_codes(start_sil, tmp_path):
    """In-process (cli.main), as the subprocess tests above already run the real console entry."""
    sil = start_sil("max")
    status = sil.main_json("status")
    assert status["status"]["mode"] == "Hold" and status["status"]["autopilot"] == "PX4"
    assert sil.main_json("params", "set", "MPC_XY_CRUISE", "3.5")["value"] == 3.5
    assert sil.main_json("params", "get", "MPC_XY_CRUISE")["value"] == 3.5
    assert sil.monitor.get_param("MPC_XY_CRUISE").value == 3.5  # the vehicle holds it, seen on another link
    listed = sil.main_json("params", "list")["params"]
    assert listed["MPC_XY_CRUISE"] == 3.5 and len(listed) > 20

    saved = tmp_path / "vehicle.params"
    assert sil.main_json("params", "save", str(saved))["count"] == len(listed)
    text = saved.read_text()
    assert "\tMPC_XY_CRUISE\t3.5\t9\n" in text
    saved.write_text(text.replace("\tMPC_XY_CRUISE\t3.5\t", "\tMPC_XY_CRUISE\t4.25\t"))
    assert sil.main_json("params", "load", str(saved))["changed"] == ["MPC_XY_CRUISE"]
    assert sil.monitor.get_param("MPC_XY_CRUISE").value == 4.25

    def fails(code: int, *args: str, words: str) -> None:
        done = sil.main(*args)
        assert done.returncode == code, (args, done.returncode, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1 and words in done.stderr, done.stderr

    fails(1, "params", "set", "MPC_XY_CRUISE", "1e6", words="REFUSED")
    fails(1, "params", "get", "NO_SUCH_PARAM", words="DOES_NOT_EXIST")
    rtl = sil.main("rtl")  # on the ground a return is accepted and does nothing, as PX4's
    assert rtl.returncode == 0, rtl.stderr
    fails(2, "mode", "Circle", words="unknown flight mode 'Circle'")
    fails(2, "mission", "upload", str(tmp_path / "missing.plan"), words="missing.plan: cannot read")
    fails(2, "takeoff", "-3", words="must be positive")
    unknown = tmp_path / "unknown.params"
    unknown.write_text(text.replace("MPC_XY_CRUISE", "NOT_ON_VEHICLE"))
    fails(2, "params", "load", str(unknown), words="NOT_ON_VEHICLE: the vehicle has no such parameter")
    assert sil.monitor.get_param("MPC_XY_CRUISE").value == 4.25  # the refused load set nothing
    done = sil.main("--json", "mode", "Circle")
    assert '"ok": false' in done.stdout and '"exit_code": 2' in done.stdout

    assert sil.main_json("mode", "Position")["mode"] == "Position"
    assert sil.main_json("arm")["armed"] is True
    assert sil.main_json("disarm")["armed"] is False


def test_no_vehicle_is_exit_code_3(tmp_path):
    rig = Sil(url=f"udpin:127.0.0.1:{free_udp_port()}", tmp=tmp_path)
    done = rig.mavgcs("--timeout", "0.5", "status", timeout_s=30)
    assert done.returncode == 3
    assert done.stderr.strip() == f"mavgcs: no vehicle heartbeat on {rig.url} within 0.5 s"


def test_the_papers_modes_from_the_library_and_the_cli(start_sil):
    sil = start_sil(FLY_SPEED)
    v = sil.monitor
    v.set_message_rate("ATTITUDE", 50.0)
    v.takeoff(HEIGHT_M)
    heading = math.degrees(v.attitude(wait=True).yaw_rad)

    att = v.fly_angles(10.0, 0.0, heading, None, 3.0)  # thrust None: the vehicle holds its altitude
    roll, pitch, _ = att.degrees()
    assert roll == pytest.approx(10.0, abs=1.0) and pitch == pytest.approx(0.0, abs=1.0)
    assert v.status().mode == "Hold"  # handed back afterwards
    att = v.fly_angles(0.0, -8.0, heading, None, 3.0)
    roll, pitch, _ = att.degrees()
    assert roll == pytest.approx(0.0, abs=1.0) and pitch == pytest.approx(-8.0, abs=1.0)

    att = v.fly_rates(0.0, 0.0, 30.0, None, 3.0)
    assert math.degrees(att.yawspeed_rad_s) == pytest.approx(30.0, abs=3.0)
    assert abs(math.degrees(att.rollspeed_rad_s)) < 3.0 and abs(math.degrees(att.pitchspeed_rad_s)) < 3.0

    lp = v.hold_position(2.0, 2.0, -HEIGHT_M, duration_s=2.0)  # the paper's position hold, (0, 0) -> (2, 2)
    assert math.dist((lp.x_m, lp.y_m, lp.z_m), (2.0, 2.0, -HEIGHT_M)) <= 0.3

    held = sil.mavgcs_json("hold", "-1", "1", "-3", "--for", "1")["local_position"]
    assert math.dist((held["x_m"], held["y_m"], held["z_m"]), (-1.0, 1.0, -3.0)) <= 0.3
    tilted = sil.mavgcs_json("angles", "0", "6", str(heading), "hold", "--for", "3")["attitude"]
    assert math.degrees(tilted["pitch_rad"]) == pytest.approx(6.0, abs=1.0)
    assert sil.mavgcs_json("status")["status"]["mode"] == "Hold"


def test_library_mission_transfer_progress_and_clear(start_sil):
    sil = start_sil("max")
    v = sil.monitor
    points = [(0.5 * i, -0.25 * i, -2.0 - 0.0625 * (i % 8)) for i in range(60)]  # exact in float32
    items = mf.points_to_items(points, acceptance_radius_m=0.75)
    sent: list[tuple[int, int]] = []
    v.upload_mission(items, progress=lambda done, total: sent.append((done, total)))
    assert sent[-1] == (60, 60) and [d for d, _ in sent] == sorted(d for d, _ in sent)
    got: list[tuple[int, int]] = []
    back = v.download_mission(progress=lambda done, total: got.append((done, total)))
    assert got == [(i, 60) for i in range(1, 61)]
    assert same_items(back, items)  # x, y travel as 1e-4 m integers, z and the params as float32
    v.clear_mission()
    assert v.download_mission() == []

    # Local points sent as global coordinates (--global), as a PX4 vehicle needs them: the same square.
    assert sil.main_json("mission", "upload", "--global", str(MISSIONS / "square.csv"))["count"] == 5
    origin = GeoOrigin(*PX4_SITL_ORIGIN)
    home = v.home()
    for it, (n, e, d) in zip(v.download_mission(), SQUARE_NED, strict=True):
        assert (it.command, it.frame) == (M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
        north, east, _ = origin.to_local(it.x, it.y, origin.alt_m)
        assert (north, east) == pytest.approx((n, e), abs=0.02)
        assert it.z == pytest.approx(home.z_m - d, abs=0.05)  # before arming, home follows the estimate
