"""MAVProxy (the ``MAVProxy`` package, headless: no map, no console) flies the paper's square from a QGC WPL file.

``autopilot sil`` runs in a subprocess, paced, sending to two free ports: MAVProxy's master link and a
pymavlink monitor that reads what the vehicle reports (MISSION_ITEM_REACHED, GLOBAL_POSITION_INT) without
depending on MAVProxy's printing. MAVProxy is driven as an operator would, one command a line on its stdin:
``wp load`` a QGC WPL 110 file (take-off, then the square), ``arm throttle``, then PX4's AUTO.MISSION by
``long DO_SET_MODE`` (``mode MISSION`` fails inside MAVProxy 1.8.75 for PX4: see the test). Every wait is
bounded by a wall-clock timeout.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from autopilot.core.frames import GeoOrigin
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN
from tests.processes import free_udp_port, stop

SPEED = 2.0  # times real time: MAVProxy's retries and timeouts are wall-clock
ORIGIN = GeoOrigin(*PX4_SITL_ORIGIN)
HEIGHT_M = 2.5
SQUARE_XY = [(2.0, 2.0), (-2.0, 2.0), (-2.0, -2.0), (2.0, -2.0), (2.0, 2.0)]  # the paper's seeds: x east, y north
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3


def _write_plan(path) -> int:
    """A QGC WPL 110 file: take-off where it stands, then the square; returns the item count."""
    rows = [(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 0.0, 0.0)]
    for x, y in SQUARE_XY:
        lat, lon, _ = ORIGIN.to_global(y, x, 0.0)  # NED north = y, east = x
        rows.append((mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 0.5, lat, lon))  # p2: acceptance radius m
    lines = ["QGC WPL 110"]
    for i, (command, hold_s, radius_m, lat, lon) in enumerate(rows):
        fields = [i, 1 if i == 0 else 0, MAV_FRAME_GLOBAL_RELATIVE_ALT, command, hold_s, radius_m, 0.0, 0.0,
                  f"{lat:.8f}", f"{lon:.8f}", HEIGHT_M, 1]
        lines.append("\t".join(str(f) for f in fields))
    path.write_text("\n".join(lines) + "\n")
    return len(rows)


class Monitor:
    """A pymavlink link read on its own thread, so the socket is drained while the test waits on MAVProxy."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254)
        self.reached: list[int] = []
        self.position = None
        self.armed = False
        self.custom_mode = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(type=["MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT", "HEARTBEAT"],
                                     blocking=True, timeout=0.2)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "MISSION_ITEM_REACHED":
                self.reached.append(m.seq)
            elif kind == "GLOBAL_POSITION_INT":
                self.position = m
            elif m.get_srcSystem() == 1:
                self.armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.custom_mode = m.custom_mode

    def local(self) -> tuple[float, float, float]:
        """(north m, east m, height above home m) of the last GLOBAL_POSITION_INT."""
        p = self.position
        north, east, _ = ORIGIN.to_local_int(p.lat, p.lon, p.alt)
        return north, east, p.relative_alt * 1e-3

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.conn.close()


class MavProxy:
    """MAVProxy as a subprocess: commands written to stdin, every output line queued by a reader thread."""

    def __init__(self, port: int, tmp, modules: str = "link,wp,param,arm,mode,cmdlong,misc") -> None:
        # The script pip installed beside this interpreter (the venv's), not whatever PATH finds first: on a
        # machine with pyenv that is a bash shim, which python cannot run.
        beside = Path(sys.executable).parent / "mavproxy.py"
        exe = str(beside) if beside.exists() else shutil.which("mavproxy.py")
        assert exe is not None, "mavproxy.py not installed (pip install MAVProxy)"
        env = dict(os.environ, PYTHONUNBUFFERED="1", TERM="dumb")
        env.pop("DISPLAY", None)  # headless: no wx console or map
        self.proc = subprocess.Popen(
            [sys.executable, exe, f"--master=udpin:127.0.0.1:{port}", "--no-state", "--default-modules", modules],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
            cwd=tmp, env=env,
        )
        self.lines: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._queue.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float) -> re.Match | None:
        """The match of the first new output line that ``pattern`` (a regex) is found in within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._queue.get(timeout=left)
            except queue.Empty:
                break
            self.lines.append(line)
            if found := re.search(pattern, line):
                return found
        return None

    def output(self) -> str:
        return "\n".join(self.lines[-60:])

    def close(self) -> None:
        with contextlib.suppress(BrokenPipeError, OSError):  # it may have exited already
            self.send("exit")
            self.proc.stdin.close()  # its input loop waits for a line, or EOF, before it sees the exit
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._reader.join(timeout=5)


def _until(condition, timeout_s: float, step_s: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(step_s)
    return condition()


@pytest.fixture
def sil(tmp_path):
    gcs_port, monitor_port = free_udp_port(), free_udp_port()
    log_path = tmp_path / "sil.log"
    log = open(log_path, "w")  # noqa: SIM115 (closed below)
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from autopilot.cli.main import main; sys.exit(main())", "sil",
         "--speed", str(SPEED), "--profile", "gps", "--state-dir", str(tmp_path), "--duration", "400",
         "--mavlink", f"udpout:127.0.0.1:{gcs_port}", "--mavlink", f"udpout:127.0.0.1:{monitor_port}"],
        stdout=log, stderr=subprocess.STDOUT,
    )
    monitor = Monitor(monitor_port)
    yield gcs_port, monitor, log_path
    monitor.close()
    stop(proc)
    log.close()


def test_mavproxy_loads_a_qgc_wpl_file_arms_and_flies_the_square_in_mission_mode(sil, tmp_path, capsys):
    gcs_port, monitor, log_path = sil
    plan = tmp_path / "square.waypoints"
    count = _write_plan(plan)
    start = time.monotonic()
    mp = MavProxy(gcs_port, tmp_path)
    try:
        def why() -> str:
            return f"MAVProxy said:\n{mp.output()}\nSIL log:\n{log_path.read_text()[-2000:]}"

        assert mp.expect("Detected vehicle 1:1", 20.0), why()
        mp.send(f"wp load {plan}")
        assert mp.expect(f"Loaded {count} waypoints from", 5.0), why()
        assert mp.expect(f"Sent all {count} waypoints", 15.0), why()
        assert mp.expect("Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 10.0), why()
        uploaded = time.monotonic()

        # Read back: MAVProxy downloads the mission and prints "command frame lat lon alt p1=.. p2=.." a line.
        mp.send("wp list")
        assert mp.expect(f"Requesting {count} waypoints", 10.0), why()
        written = [line.split("\t") for line in plan.read_text().splitlines()[1:]]
        for fields in written:
            item = mp.expect(r"(\d+) (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) p1=", 10.0)
            assert item, why()
            assert (int(item[1]), int(item[2])) == (int(fields[3]), int(fields[2]))
            # MAVProxy sends MISSION_ITEM_INT, truncating degrees x 1e7: within 1e-7 deg (1 cm) of the file.
            assert float(item[3]) == pytest.approx(float(fields[8]), abs=1.5e-7)
            assert float(item[4]) == pytest.approx(float(fields[9]), abs=1.5e-7)
            assert float(item[5]) == pytest.approx(HEIGHT_M)

        # Arming is TEMPORARILY_REJECTED until gyro calibration and the GPS estimate are ready: ask again.
        for _ in range(20):
            mp.send("arm throttle")
            if _until(lambda: monitor.armed, 1.5):
                break
        assert monitor.armed, why()
        # MAVProxy 1.8.75's `mode MISSION` hands pymavlink's PX4 mode tuple to set_mode ("required argument is
        # not a float"), so send what it would have: DO_SET_MODE, custom mode AUTO (4) . MISSION (4).
        mp.send("long DO_SET_MODE 1 4 4")
        assert mp.expect("MISSION>", 10.0), why()  # MAVProxy's prompt names the mode the vehicle reports
        in_mission = time.monotonic()

        assert _until(lambda: set(monitor.reached) >= set(range(count)), 70.0), (
            f"reached {monitor.reached} of {count}\n{why()}")
        flown = time.monotonic()
        assert monitor.reached == sorted(monitor.reached)  # in order, none skipped back
        # The last item is reported as it is reached, at speed, before the next GLOBAL_POSITION_INT: then it stops
        # there, and holds (PX4 loiters at the last item of a mission that does not land).
        last_x, last_y = SQUARE_XY[-1]

        def at_last_item() -> bool:
            north, east, height = monitor.local()
            return math.hypot(north - last_y, east - last_x) < 0.5 and abs(height - HEIGHT_M) < 0.5

        assert _until(at_last_item, 15.0), (monitor.local(), why())
        assert monitor.armed  # still flying: PX4 holds at the last item when a mission ends without a land
    finally:
        mp.close()
    with capsys.disabled():  # wall-clock, at --speed 2
        print(f"\n  MAVProxy: uploaded {uploaded - start:.1f} s after start, "
              f"mission flown in {flown - in_mission:.1f} s")


def test_mavproxy_takeoff_3_climbs_to_the_minimum_take_off_altitude_as_px4(sil, tmp_path):
    """MAVProxy's ``takeoff 3`` sends COMMAND_LONG NAV_TAKEOFF with param7 3, which PX4 reads as 3 m AMSL: far below
    home, so PX4's navigator raises it to MIS_TAKEOFF_ALT (2.5 m) and says so; we do the same."""
    gcs_port, monitor, log_path = sil
    mp = MavProxy(gcs_port, tmp_path)
    try:
        def why() -> str:
            return f"MAVProxy said:\n{mp.output()}\nSIL log:\n{log_path.read_text()[-2000:]}"

        assert mp.expect("Detected vehicle 1:1", 20.0), why()
        for _ in range(20):  # TEMPORARILY_REJECTED until the gyro calibration and the GPS estimate are ready
            mp.send("arm throttle")
            if _until(lambda: monitor.armed, 1.5):
                break
        assert monitor.armed, why()
        mp.send("takeoff 3")
        assert mp.expect(r"Using minimum takeoff altitude: 2\.50 m", 10.0), why()
        assert _until(lambda: monitor.position is not None and monitor.local()[2] > 2.2, 20.0), why()
        _until(lambda: False, 3.0)  # hold a moment
        assert monitor.local()[2] == pytest.approx(2.5, abs=0.3), why()
    finally:
        mp.close()
