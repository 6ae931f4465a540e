"""Shared pieces of the HIL tests: the simulator and the autopilot in one process over a real loopback socket,
subprocesses with their output read line by line, and a pymavlink ground station that flies the square.

Every wait is bounded by wall time; subprocesses are killed by whoever started them, in a finally.
"""

from __future__ import annotations

import math
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from pymavlink import mavutil

from autopilot.core.params import Params
from autopilot.hil.transport import HilSocket
from autopilot.runtime.hil import HilRunner
from autopilot.runtime.loop import LockstepLoop
from autopilot.sim.hil_simulator import HilSimulator
from tests.processes import free_ports

REPO = Path(__file__).resolve().parents[2]
AUTOPILOT = [sys.executable, "-m", "autopilot"]
# The same CLI in an interpreter where jsbsim cannot be imported: as on a Pi that only flies.
AUTOPILOT_WITHOUT_JSBSIM = [sys.executable, "-c", "import sys; sys.modules['jsbsim'] = None; "
                            "from autopilot.cli.main import main; sys.exit(main(sys.argv[1:]))"]
SQUARE = [(2.0, 2.0), (2.0, -2.0), (-2.0, -2.0), (-2.0, 2.0), (2.0, 2.0)]  # NED north, east: square.txt's
HEIGHT_M = 2.5
STEP_WAIT_S = 5.0  # wall seconds one in-process step may take on a loaded machine


class LoopbackPair(LockstepLoop):
    """HilSimulator and HilRunner in one thread over a real socket (TCP or UDP loopback), stepped alternately:
    deterministic, and it has the ``Sil``-like surface ``scenario.run`` needs."""

    def __init__(self, transport: str = "tcp", params: Params | None = None, seed: int = 0, runner_timeout_s=1.0,
                 **sim_kwargs) -> None:
        if transport == "tcp":
            listener = HilSocket.tcp_listen("127.0.0.1", 0)
            try:
                autopilot_end = HilSocket.tcp_connect("127.0.0.1", listener.getsockname()[1], timeout_s=5.0)
                sim_end = HilSocket.tcp_accept(listener, 5.0)
            finally:
                listener.close()
        else:
            autopilot_end = HilSocket.udp_bind("127.0.0.1", 0)
            sim_end = HilSocket.udp_to("127.0.0.1", autopilot_end.local_address[1])
        self.sim = HilSimulator(sim_end, seed=seed, record=True, **sim_kwargs)
        self.runner = HilRunner(autopilot_end, params or Params(), seed=seed, timeout_s=runner_timeout_s)
        self.dt_s = self.sim.dt_s
        self.vehicle, self.params, self.services = self.runner.vehicle, self.runner.params, self.runner.services
        self.bus, self.commands = self.runner.bus, self.runner.commands
        self.sim.send_step()
        self.runner.wait_for_origin(STEP_WAIT_S)
        self._finish()

    def _finish(self) -> None:
        assert self.runner.step(STEP_WAIT_S), "the autopilot got no step"
        assert self.sim.await_reply(STEP_WAIT_S), "the simulator got no answer"
        self.sim.finish_step()

    @property
    def now_s(self) -> float:
        return self.runner.now_s

    @property
    def truth(self):
        return self.sim.truth

    def step(self) -> None:
        self.sim.send_step()
        self._finish()

    def close(self) -> None:
        self.sim.connection.close()
        self.runner.connection.close()


# --- subprocesses ------------------------------------------------------------------------------------------


class Proc:
    """A subprocess whose stdout and stderr lines are read by threads into queues, searchable with a timeout."""

    def __init__(self, args: list[str], cwd: Path = REPO) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
        self.args = args
        self.p = subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.out: queue.Queue[str] = queue.Queue()
        self.err: queue.Queue[str] = queue.Queue()
        self.lines: list[str] = []  # everything read so far, both streams
        for stream, q in ((self.p.stdout, self.out), (self.p.stderr, self.err)):
            threading.Thread(target=self._pump, args=(stream, q), daemon=True).start()

    def _pump(self, stream, q) -> None:
        for line in stream:
            q.put(line.rstrip("\n"))

    def expect(self, pattern: str, timeout_s: float = 20.0, stream: str = "out") -> re.Match:
        """The first line (from now on) of ``stream`` matching ``pattern``; AssertionError after ``timeout_s``."""
        q = self.out if stream == "out" else self.err
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no line matching {pattern!r} from {' '.join(self.args)} in {timeout_s} s; "
                                     f"seen: {self.lines[-20:]}; exit code {self.p.poll()}")
            try:
                line = q.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            self.lines.append(line)
            m = re.search(pattern, line)
            if m:
                return m

    def drain(self) -> None:
        for q in (self.out, self.err):
            while True:
                try:
                    self.lines.append(q.get_nowait())
                except queue.Empty:
                    break

    def interrupt(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)

    def wait(self, timeout_s: float = 20.0) -> int:
        code = self.p.wait(timeout=timeout_s)
        time.sleep(0.05)  # the reader threads catch the last lines
        self.drain()
        return code

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    return free_ports(1, kind)[0]


# --- a pymavlink ground station -------------------------------------------------------------------------------

M = mavutil.mavlink
PX4_AUTO, PX4_AUTO_MISSION, PX4_AUTO_LOITER = 4, 4, 3


class StatusTexts:
    """STATUSTEXT reassembled: a text over 50 characters comes as chunks sharing an ``id`` (MAVLink's rule)."""

    def __init__(self) -> None:
        self.texts: list[str] = []
        self._parts: dict[int, list[str]] = {}

    def add(self, m) -> str | None:
        """The whole text once its last chunk is in, else None."""
        if m.id == 0:
            self.texts.append(m.text)
            return m.text
        parts = self._parts.setdefault(m.id, [])
        parts.append(m.text)
        if len(m.text) < 50:  # the last chunk is short (pymavlink strips its NUL)
            text = "".join(self._parts.pop(m.id))
            self.texts.append(text)
            return text
        return None


class Station:
    """pymavlink as the operator's ground station on a UDP port the vehicle sends to."""

    def __init__(self, url: str, wall_timeout_s: float = 60.0) -> None:
        self.mav = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.deadline = time.monotonic() + wall_timeout_s
        self._texts = StatusTexts()
        self.statustext = self._texts.texts
        self.reached: list[int] = []
        self.last: dict[str, object] = {}
        self._beat_s = 0.0

    def close(self) -> None:
        self.mav.close()

    def _left(self) -> float:
        left = self.deadline - time.monotonic()
        assert left > 0, f"the ground station's wall-clock budget ran out; STATUSTEXT seen: {self.statustext}"
        return left

    def recv(self, timeout_s: float = 0.2):
        if time.monotonic() - self._beat_s > 0.5:  # we are a GCS: the vehicle watches for our heartbeat
            self._beat_s = time.monotonic()
            self.mav.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        m = self.mav.recv_match(blocking=True, timeout=min(timeout_s, self._left()))
        if m is None or m.get_type() == "BAD_DATA":
            return None
        kind = m.get_type()
        self.last[kind] = m
        if kind == "STATUSTEXT":
            self._texts.add(m)
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append(m.seq)
        return m

    def until(self, predicate, timeout_s: float, what: str):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.recv()
            if m is not None and predicate(m):
                return m
        raise AssertionError(f"{what}: not within {timeout_s} s; STATUSTEXT seen: {self.statustext}")

    def command(self, command: int, *params: float, timeout_s: float = 5.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.mav.command_long_send(1, 1, command, 0, *p)
        ack = self.until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s,
                         f"COMMAND_ACK for {command}")
        return ack.result

    def heartbeat_mode(self) -> tuple[bool, int, int]:
        hb = self.last.get("HEARTBEAT")
        if hb is None:
            return False, -1, -1
        main, sub = (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF
        return bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), main, sub

    def upload_local_mission(self, points: list[tuple[float, float, float]], timeout_s: float = 10.0) -> None:
        """MISSION_COUNT, then each MISSION_ITEM_INT (MAV_FRAME_LOCAL_NED: x, y metres x 1e4, z down) as asked."""
        self.mav.mav.mission_count_send(1, 1, len(points), M.MAV_MISSION_TYPE_MISSION)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.recv()
            if m is None:
                continue
            kind = m.get_type()
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                x, y, z = points[m.seq]
                self.mav.mav.mission_item_int_send(1, 1, m.seq, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                                   0.0, 0.0, 0.0, math.nan, round(x * 1e4), round(y * 1e4), z,
                                                   M.MAV_MISSION_TYPE_MISSION)
            elif kind == "MISSION_ACK":
                assert m.type == M.MAV_MISSION_ACCEPTED, f"mission refused: {m.type}; {self.statustext}"
                return
        raise AssertionError("the mission upload did not finish")


def fly_square(station: Station, phase_s: float = 60.0) -> dict:
    """Arm, take off, fly the square as a LOCAL_NED mission in AUTO.MISSION, hold, land; returns what was seen.
    ``phase_s``: the wall budget of each phase (the pair runs at --speed max, so phases are short)."""
    station.until(lambda m: m.get_type() == "HEARTBEAT", 20.0, "the vehicle's heartbeat")
    # LOCAL_POSITION_NED at 20 Hz: its time_boot_ms (the simulator's clock) marks the mission's start and end.
    assert station.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                           50_000) == M.MAV_RESULT_ACCEPTED
    # At --speed max the 10 s pre-flight auto-disarm is under a wall second: a slow ground station must not miss it.
    # And the paper's square at the paper's 2 m/s (the table's default is PX4's 5 m/s), as tools/scenarios/square.txt.
    for name, value in (("COM_DISARM_PRFLT", 60.0), ("MPC_XY_CRUISE", 2.0)):
        station.mav.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        station.until(lambda m, name=name, value=value: m.get_type() == "PARAM_VALUE" and m.param_id == name
                      and m.param_value == value, 10.0, f"{name} set")
    end = time.monotonic() + phase_s
    while True:  # the gyro calibration takes a simulated second: until then the arm is TEMPORARILY_REJECTED
        result = station.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if result == M.MAV_RESULT_ACCEPTED:
            break
        assert time.monotonic() < end, f"arming refused ({result}); {station.statustext}"
        time.sleep(0.05)
    assert station.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_ACCEPTED  # MIS_TAKEOFF_ALT
    station.until(lambda m: m.get_type() == "HEARTBEAT" and station.heartbeat_mode()[1:] == (PX4_AUTO, PX4_AUTO_LOITER)
                  and (lp := station.last.get("LOCAL_POSITION_NED")) is not None and lp.z < -2.3,
                  phase_s, "take-off to the hold at 2.5 m")
    station.upload_local_mission([(x, y, -HEIGHT_M) for x, y in SQUARE])
    assert station.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO,
                           PX4_AUTO_MISSION) == M.MAV_RESULT_ACCEPTED
    start = station.last["LOCAL_POSITION_NED"].time_boot_ms * 1e-3
    station.until(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == len(SQUARE) - 1, phase_s,
                  "the square's last waypoint")
    done = station.last["LOCAL_POSITION_NED"].time_boot_ms * 1e-3
    # Hold the last point for three simulated seconds (the paper's position hold at the end), then land.
    station.until(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms * 1e-3 >= done + 3.0, phase_s,
                  "three seconds of hold after the square")
    land = station.last["LOCAL_POSITION_NED"].time_boot_ms * 1e-3
    assert station.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    station.until(lambda m: m.get_type() == "HEARTBEAT" and not station.heartbeat_mode()[0], phase_s,
                  "landed and disarmed")
    return {"mission_start_s": start, "mission_done_s": done, "land_s": land, "reached": list(station.reached),
            "statustext": list(station.statustext)}
