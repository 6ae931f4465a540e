"""What a vehicle at real time costs the host: process CPU over a hover, as a user runs it.

``autopilot sil`` is started as the README starts it (paced at 1x, flight log on, one MAVLink link to a
pymavlink ground station on 127.0.0.1 that sends a HEARTBEAT every second as QGroundControl does); the ground
station arms it and takes off to 2.5 m, waits until the hover has settled, then reads the process's CPU time
(user + system, from ``/proc/<pid>/stat``) over ``hover_s`` wall seconds. The figure is the share of one core.

    python -m tools.bench.bench_hover_cpu [--seconds 20]      (also a row of ``python -m tools.bench``)
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[2]
TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of the process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS_PER_S


def _wait(gcs, until, timeout_s: float, beat) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        beat()
        msg = gcs.recv_match(blocking=True, timeout=0.2)
        if msg is not None and until(msg):
            return
    raise TimeoutError(f"no answer from the vehicle within {timeout_s} s")


def hover_cpu(hover_s: float = 20.0, speed: float = 1.0) -> float:
    """The vehicle's CPU share (of one core) over ``hover_s`` seconds of hover after a take-off from a GCS."""
    port = _free_udp_port()
    with tempfile.TemporaryDirectory() as state:
        proc = subprocess.Popen(
            [sys.executable, "-m", "autopilot", "sil", "--speed", str(speed), "--quiet", "--state-dir", state,
             "--mavlink", f"udpout:127.0.0.1:{port}"],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        next_beat = [0.0]

        def beat() -> None:
            if time.monotonic() >= next_beat[0]:
                gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_beat[0] = time.monotonic() + 1.0

        try:
            _wait(gcs, lambda m: m.get_type() == "HEARTBEAT", 30.0, beat)
            armed = False
            end = time.monotonic() + 30.0
            while not armed:  # the arm is refused until the gyro calibration is done (~1 s)
                if time.monotonic() > end:
                    raise TimeoutError("the vehicle never armed")
                gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
                armed = ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
                beat()
            gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, *[float("nan")] * 7)
            _wait(gcs, lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -2.0, 30.0 / speed, beat)
            settle_end = time.monotonic() + 5.0 / speed
            while time.monotonic() < settle_end:
                beat()
                gcs.recv_match(blocking=True, timeout=0.2)
            cpu0, wall0 = _cpu_s(proc.pid), time.monotonic()
            while time.monotonic() - wall0 < hover_s:
                beat()
                gcs.recv_match(blocking=True, timeout=0.2)
            return (_cpu_s(proc.pid) - cpu0) / (time.monotonic() - wall0)
        finally:
            gcs.close()
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="hover measured, wall seconds")
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args(argv)
    shares = [hover_cpu(args.seconds) for _ in range(args.repeats)]
    print("| run | hover CPU at 1x (% of a core) |\n|---|---|")
    for i, share in enumerate(shares):
        print(f"| {i} | {100.0 * share:.1f} |")


if __name__ == "__main__":
    main()
