"""End to end: `autopilot sil --speed max` flies a short flight commanded over UDP; the log is downloaded over
a link that loses datagrams (gaps re-requested), is the file on the vehicle's disk, and `mavgcs plot` draws
the track that was flown."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as M
from pyulog import ULog

from autopilot.core.frames import GeoOrigin
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN
from mavlink_gcs import cli, logs
from mavlink_gcs.plot import FIGURES, plot_log
from tests.processes import stop

WALL_S = 30.0
DROP_EVERY = 20  # LOG_DATA datagrams: every 20th is lost on the way (5 %)


class LossyRelay:
    """Forwards UDP between the vehicle and the ground station, dropping every DROP_EVERY-th LOG_DATA."""

    def __init__(self, gcs_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.gcs = ("127.0.0.1", gcs_port)
        self.vehicle = None
        self.log_data = self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            if addr[1] == self.gcs[1]:
                if self.vehicle is not None:
                    self.sock.sendto(data, self.vehicle)
                continue
            self.vehicle = addr
            if data[:1] == b"\xfd" and int.from_bytes(data[7:10], "little") == M.MAVLINK_MSG_ID_LOG_DATA:
                self.log_data += 1
                if self.log_data % DROP_EVERY == 0:
                    self.dropped += 1
                    continue
            self.sock.sendto(data, self.gcs)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()


@pytest.fixture
def flight(tmp_path):
    """A vehicle process, a relay, and a pymavlink ground station behind it."""
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190,
                                     dialect="development")
    gcs_port = gcs.port.getsockname()[1]
    relay = LossyRelay(gcs_port)
    state = tmp_path / "state"
    proc = subprocess.Popen([sys.executable, "-m", "autopilot", "sil", "--speed", "max", "--quiet",
                             "--mavlink", f"udpout:127.0.0.1:{relay.port}", "--state-dir", str(state)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        yield gcs, gcs_port, relay, state
    finally:
        gcs.close()
        stop(proc)
        relay.close()


def _command(gcs, command: int, *params: float, frame: int | None = None) -> None:
    """COMMAND_LONG (COMMAND_INT with ``frame``: params 5, 6 degrees) until ACCEPTED; a refusal while the
    vehicle gets ready (gyro calibration, the take-off still climbing) is retried."""
    deadline = time.monotonic() + WALL_S
    last = None
    while time.monotonic() < deadline:
        if frame is None:
            gcs.mav.command_long_send(1, 1, command, 0, *params)
        else:
            p = list(params)
            gcs.mav.command_int_send(1, 1, frame, command, 0, 0, *p[:4], round(p[4] * 1e7), round(p[5] * 1e7), p[6])
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == command:
            if ack.result == M.MAV_RESULT_ACCEPTED:
                return
            last = ack
            time.sleep(0.05)
    raise AssertionError(f"command {command} not accepted within {WALL_S} s (last answer {last})")


class _Watch:
    """The last HEARTBEAT and LOCAL_POSITION_NED seen, for waits that say where the vehicle was."""

    def __init__(self, gcs) -> None:
        self.gcs, self.heartbeat, self.position = gcs, None, None

    def wait(self, predicate, what: str):
        deadline = time.monotonic() + WALL_S
        while time.monotonic() < deadline:
            msg = self.gcs.recv_match(blocking=True, timeout=0.5)
            if msg is None or msg.get_srcSystem() != 1:
                continue
            if msg.get_type() == "HEARTBEAT":
                self.heartbeat = msg
            elif msg.get_type() == "LOCAL_POSITION_NED":
                self.position = msg
            if predicate(msg):
                return msg
        hb, pos = self.heartbeat, self.position
        raise AssertionError(f"{what}: not within {WALL_S} s; last mode {hb and hb.custom_mode:#x}, armed "
                             f"{hb and bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)}, position "
                             f"{pos and (round(pos.x, 2), round(pos.y, 2), round(pos.z, 2))}")


def test_fly_download_over_a_lossy_link_and_plot(flight, tmp_path, capsys):
    gcs, gcs_port, relay, state = flight
    assert gcs.wait_heartbeat(timeout=WALL_S) is not None
    watch, nan = _Watch(gcs), math.nan
    _command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, 0, 0, 0, 0, 0)
    _command(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan)
    watch.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -2.2, "take-off")
    lat, lon, _ = GeoOrigin(*PX4_SITL_ORIGIN).to_global(3.0, 2.0, 0.0)
    _command(gcs, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, nan, lat, lon, nan, frame=M.MAV_FRAME_GLOBAL)
    watch.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and math.hypot(m.x - 3.0, m.y - 2.0) < 0.3, "goto")
    _command(gcs, M.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)
    watch.wait(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
               "landing and disarming")

    on_disk = sorted((state / "log").glob("*/*.ulg"))
    assert len(on_disk) == 1
    entries = logs.list_logs(gcs)
    assert [(e.id, e.num_logs, e.size) for e in entries] == [(0, 1, on_disk[0].stat().st_size)]

    # The library over the bare pymavlink connection, through the lossy relay.
    got = logs.download(gcs, 0, tmp_path / "lib.ulg", entries[0].size, timeout_s=10)
    assert (tmp_path / "lib.ulg").read_bytes() == on_disk[0].read_bytes()
    assert relay.dropped > 0 and got.requests > math.ceil(got.size / logs.WINDOW_BYTES)  # gaps asked again
    gcs.close()

    # The CLI (mavgcs's own Vehicle and reader thread), as a user runs it.
    url = ["--url", f"udpin:127.0.0.1:{gcs_port}", "--timeout", "10"]
    assert cli.main([*url, "--json", "logs", "list"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [(r["id"], r["size"]) for r in listed["logs"]] == [(0, entries[0].size)]
    out = tmp_path / "cli.ulg"
    assert cli.main([*url, "logs", "download", "latest", "-o", str(out)]) == 0
    assert out.read_bytes() == on_disk[0].read_bytes()
    capsys.readouterr()
    assert cli.main([*url, "logs", "download", "7"]) == 1  # no such log: refused, one line on stderr
    assert "no log 7" in capsys.readouterr().err

    plots = tmp_path / "plots"
    assert cli.main(["plot", str(out), "-o", str(plots)]) == 0
    for name in FIGURES:
        png = plots / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    drawn = plot_log(out, tmp_path / "again").data["track"]
    truth = ULog(str(on_disk[0])).get_dataset("sim_truth").data
    np.testing.assert_array_equal(drawn["x_m"], truth["x_m"].astype(float))
    np.testing.assert_array_equal(drawn["y_m"], truth["y_m"].astype(float))
    # Where it flew to and landed (3.6 m from where it took off): the estimate, on the default GPS profile, drifts
    # with the receiver's Gauss-Markov error (0.6 m a side, tau 30 s) during the descent and after; 0.51 m was seen.
    assert math.hypot(drawn["x_m"][-1] - 3.0, drawn["y_m"][-1] - 2.0) < 1.0

    tlog = on_disk[0].with_suffix(".tlog")
    conn = mavutil.mavlink_connection(str(tlog), dialect="development")
    stamps = {"HEARTBEAT": [], "ATTITUDE": []}
    while (m := conn.recv_match(type=list(stamps))) is not None:
        stamps[m.get_type()].append(m._timestamp)
    conn.close()
    assert all(len(v) > 3 and v == sorted(v) for v in stamps.values())
