"""``autopilot swarm 3`` as a user starts it, on free ports: a pymavlink ground station on the one GCS port hears
three PX4-identity systems, arms and takes off one by its system id while the others stay on the ground, and
``mavgcs --sysid`` flies a mission on another; each vehicle's own API port hears that vehicle only."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from tests.processes import free_ports, stop

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "tools" / "missions" / "square.plan"
COUNT = 3


def consecutive_free_ports(n: int) -> int:
    """A base port with ``base .. base+n-1`` free on 127.0.0.1 (UDP), held together while checked."""
    for _ in range(50):
        base = free_ports(1)[0]
        if base + n > 65535:
            continue
        held = []
        try:
            for port in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                held.append(s)
                s.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for s in held:
                s.close()
    raise AssertionError("no run of free UDP ports")


class Listener:
    """A pymavlink peer listening on one UDP port: the latest message of each type per system id."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                               dialect="common")
        self.latest: dict[tuple[int, str], object] = {}

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.latest[(msg.get_srcSystem(), msg.get_type())] = msg

    def wait(self, what: str, condition, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.pump(0.2)
            if condition():
                return
        raise AssertionError(f"{what}: not within {timeout_s} s; heard {sorted(self.latest)[:40]}")

    def systems(self) -> set[int]:
        return {s for (s, kind) in self.latest if kind == "HEARTBEAT"}

    def rel_alt_m(self, system: int) -> float:
        return self.latest[(system, "GLOBAL_POSITION_INT")].relative_alt * 1e-3

    def armed(self, system: int) -> bool:
        return bool(self.latest[(system, "HEARTBEAT")].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def command(self, system: int, command: int, *params: float, timeout_s: float = 10.0) -> int:
        """COMMAND_LONG to ``system``; its COMMAND_ACK's result (resent every second until answered)."""
        p = (list(params) + [0.0] * 7)[:7]
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.conn.mav.command_long_send(system, 1, command, 0, *p)
            resend = time.monotonic() + 1.0
            while time.monotonic() < resend:
                ack = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
                if ack is not None and ack.get_srcSystem() == system and ack.command == command:
                    return ack.result
        raise AssertionError(f"no COMMAND_ACK from system {system} for command {command}")

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def swarm(tmp_path):
    gcs_port = free_ports(1)[0]
    api_base, payload_base = consecutive_free_ports(COUNT), consecutive_free_ports(COUNT)
    log_path = tmp_path / "swarm.log"
    log = open(log_path, "w")  # noqa: SIM115 (closed in the teardown)
    proc = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "swarm", str(COUNT), "--speed", "2", "--profile", "mocap",
         "--sensors", "legacy", "--duration", "3000", "--state-root", str(tmp_path / "state"),
         "--gcs-port", str(gcs_port), "--api-port", str(api_base), "--payload-port", str(payload_base)],
        stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
    try:
        yield gcs_port, api_base, tmp_path, log_path
    finally:
        stop(proc)
        log.close()


def mavgcs(url: str, *args: str, cwd: Path, timeout_s: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mavlink_gcs.cli", "--url", url, "--timeout", str(timeout_s), *args],
                          capture_output=True, text=True, timeout=120, cwd=cwd)


def test_a_ground_station_tells_three_vehicles_apart_and_flies_them_one_by_one(swarm):
    gcs_port, api_base, tmp, log_path = swarm
    gcs = Listener(gcs_port)
    api = [Listener(api_base + n) for n in range(COUNT)]
    try:
        gcs.wait("heartbeats of systems 1..3 on the GCS port", lambda: gcs.systems() >= {1, 2, 3}, 60.0)
        assert gcs.systems() == {1, 2, 3}, log_path.read_text()[-2000:]
        gcs.wait("every vehicle's position", lambda: all((s, "GLOBAL_POSITION_INT") in gcs.latest for s in (1, 2, 3)),
                 10.0)
        # Spawned 3 m apart northward, each its own estimator origin: same local position, different globe.
        lats = [gcs.latest[(s, "GLOBAL_POSITION_INT")].lat * 1e-7 for s in (1, 2, 3)]
        assert 2.5 < (lats[1] - lats[0]) * 111_200 < 3.5 and 2.5 < (lats[2] - lats[1]) * 111_200 < 3.5, lats
        # Each vehicle's API port (14540+N's scheme) hears that vehicle alone.
        for n, listener in enumerate(api):
            listener.wait(f"API port of vehicle {n}", lambda lst=listener: lst.systems(), 10.0)
            assert listener.systems() == {n + 1}
        # System 2 arms and takes off; 1 and 3 stay disarmed on the ground.
        gcs.wait("system 2 ready", lambda: gcs.command(2, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                 == mavlink.MAV_RESULT_ACCEPTED, 30.0)
        gpi = gcs.latest[(2, "GLOBAL_POSITION_INT")]
        amsl_m = (gpi.alt - gpi.relative_alt) * 1e-3 + 2.5  # NAV_TAKEOFF's param 7 is AMSL: home's plus 2.5 m
        nan = float("nan")
        assert gcs.command(2, mavlink.MAV_CMD_NAV_TAKEOFF, nan, 0, 0, nan, nan, nan, amsl_m) \
            == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait("system 2 at 2.5 m", lambda: abs(gcs.rel_alt_m(2) - 2.5) < 0.3, 40.0)
        gcs.pump(1.0)
        assert gcs.armed(2) and not gcs.armed(1) and not gcs.armed(3)
        assert abs(gcs.rel_alt_m(1)) < 0.1 and abs(gcs.rel_alt_m(3)) < 0.1, (gcs.rel_alt_m(1), gcs.rel_alt_m(3))
    finally:
        gcs.close()
    # mavgcs --sysid 3 on the same GCS port: a mission to vehicle 3 only.
    url = f"udpin:127.0.0.1:{gcs_port}"
    done = mavgcs(url, "--sysid", "3", "--json", "mission", "upload", str(SQUARE), cwd=tmp)
    assert done.returncode == 0, done.stderr + log_path.read_text()[-2000:]
    down = mavgcs(url, "--sysid", "1", "--json", "mission", "download", str(tmp / "one.plan"), cwd=tmp)
    assert down.returncode == 0, down.stderr
    assert '"count": 0' in down.stdout, down.stdout  # system 1 was given nothing
    started = mavgcs(url, "--sysid", "3", "mission", "start", cwd=tmp)
    assert started.returncode == 0, started.stderr
    status = mavgcs(url, "--sysid", "3", "--json", "status", cwd=tmp)
    assert '"system": 3' in status.stdout, status.stdout
    absent = mavgcs(url, "--sysid", "7", "status", cwd=tmp, timeout_s=2.0)
    assert absent.returncode == 3 and "no vehicle heartbeat" in absent.stderr, absent.stderr  # no system 7 here
    try:
        api[2].wait("system 3 flying its mission", lambda: api[2].rel_alt_m(3) > 1.5 and api[2].armed(3), 40.0)
        api[0].pump(1.0)
        assert not api[0].armed(1) and abs(api[0].rel_alt_m(1)) < 0.1
    finally:
        for listener in api:
            listener.close()


def test_a_swarm_in_two_processes_is_one_swarm_on_one_clock(tmp_path):
    gcs_port = free_ports(1)[0]
    api_base, payload_base = consecutive_free_ports(4), consecutive_free_ports(4)
    log_path = tmp_path / "swarm.log"
    gcs = Listener(gcs_port)
    with open(log_path, "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "autopilot", "swarm", "4", "--processes", "2", "--profile", "mocap",
             "--sensors", "legacy", "--duration", "3000", "--state-root", str(tmp_path / "state"),
             "--gcs-port", str(gcs_port), "--api-port", str(api_base), "--payload-port", str(payload_base)],
            stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
        try:
            gcs.wait("systems 1..4", lambda: {(s, "ATTITUDE") for s in (1, 2, 3, 4)} <= set(gcs.latest), 60.0)
            gcs.pump(2.0)
            # One clock: the vehicles of both processes report the same time since boot (ATTITUDE streams at
            # 50 Hz, so the latest of each is within a few of its periods and a batch of the others').
            boot_s = [gcs.latest[(s, "ATTITUDE")].time_boot_ms * 1e-3 for s in (1, 2, 3, 4)]
            assert max(boot_s) - min(boot_s) < 0.15, boot_s
            assert gcs.systems() == {1, 2, 3, 4}
        finally:
            gcs.close()
            stop(proc)
    text = log_path.read_text()
    assert "4 simulated quadrotors on one clock at 1.0 x real time in 2 processes" in text, text[-2000:]
    assert "vehicles 0-1" in text and "vehicles 2-3" in text, text[-2000:]


def test_twenty_vehicles_answer_mavlink_at_once(tmp_path):
    """The issue's goal on the wire: ``autopilot swarm 20 --processes 2``; one ground station hears 20 systems and
    each answers a parameter read of its own MAV_SYS_ID (PX4's bytewise INT32 in PARAM_VALUE)."""
    import struct

    gcs_port = free_ports(1)[0]
    api_base, payload_base = consecutive_free_ports(10), consecutive_free_ports(20)
    gcs = Listener(gcs_port)
    with open(tmp_path / "swarm.log", "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "autopilot", "swarm", "20", "--processes", "2", "--profile", "mocap",
             "--sensors", "legacy", "--duration", "3000", "--state-root", str(tmp_path / "state"),
             "--gcs-port", str(gcs_port), "--api-port", str(api_base), "--payload-port", str(payload_base)],
            stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
        try:
            gcs.wait("20 systems", lambda: len(gcs.systems()) >= 20, 120.0)
            assert gcs.systems() == set(range(1, 21))
            answers: dict[int, int] = {}
            end = time.monotonic() + 30.0
            while len(answers) < 20 and time.monotonic() < end:
                for system in set(range(1, 21)) - set(answers):
                    gcs.conn.mav.param_request_read_send(system, 1, b"MAV_SYS_ID", -1)
                resend = time.monotonic() + 1.0
                while time.monotonic() < resend:
                    m = gcs.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                    if m is not None and m.param_id == "MAV_SYS_ID":
                        answers[m.get_srcSystem()] = struct.unpack("<i", struct.pack("<f", m.param_value))[0]
            assert answers == {s: s for s in range(1, 21)}
        finally:
            gcs.close()
            stop(proc)
