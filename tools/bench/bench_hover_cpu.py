"""What a vehicle at real time costs the host: process CPU over a hover, as a user runs it.

``autopilot sil`` is started as the README starts it (paced at 1x, flight log on, one MAVLink link to a
pymavlink ground station on 127.0.0.1 that sends a HEARTBEAT every second as QGroundControl does); the ground
station arms it and takes off to 2.5 m, waits until the hover has settled, then reads the process's CPU time
(user + system, from ``/proc/<pid>/stat``) over ``hover_s`` wall seconds. The figure is the share of one core; beside
it, how often the process woke up (its threads' voluntary context switches, from ``/proc/<pid>/task/*/status``: a
paced loop that sleeps until its next batch of ticks or a packet wakes ~1/``Sil.PACE_BATCH_S`` times a second).

``lockstep_cpu`` flies the same hover without pacing, in this process: the vehicle ``autopilot sil`` builds
(``cli.sil.build``, the same arguments, a UDP socket here as the ground station, a HEARTBEAT a simulated second),
CPU per simulated second. The ratio of the two is what waking in real time costs on top of the ticks themselves
(caches and a clocked-down CPU after each sleep): the one figure of the three that another load on the machine
moves less, since both are measured in the same run.

    python -m tools.bench.bench_hover_cpu [--seconds 20]      (also rows of ``python -m tools.bench``)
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
from typing import NamedTuple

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


def _wakeups(pid: int) -> int:
    """Voluntary context switches of all the process's threads so far: each is a sleep that ended."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            for line in (task / "status").read_text().splitlines():
                if line.startswith("voluntary_ctxt_switches:"):
                    total += int(line.split()[1])
        except OSError:
            pass  # a thread that ended meanwhile
    return total


class HoverCpu(NamedTuple):
    share: float  # process CPU seconds per wall second (one core = 1)
    wakeups_per_s: float  # voluntary context switches per wall second


def _wait(gcs, until, timeout_s: float, beat) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        beat()
        msg = gcs.recv_match(blocking=True, timeout=0.2)
        if msg is not None and until(msg):
            return
    raise TimeoutError(f"no answer from the vehicle within {timeout_s} s")


def hover_cpu(hover_s: float = 20.0, speed: float = 1.0) -> HoverCpu:
    """The vehicle's CPU share (of one core) and its wake-ups per second over ``hover_s`` seconds of hover after a
    take-off from a GCS."""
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
            cpu0, woke0, wall0 = _cpu_s(proc.pid), _wakeups(proc.pid), time.monotonic()
            while time.monotonic() - wall0 < hover_s:
                beat()
                gcs.recv_match(blocking=True, timeout=0.2)
            cpu1, woke1, wall1 = _cpu_s(proc.pid), _wakeups(proc.pid), time.monotonic()
            return HoverCpu((cpu1 - cpu0) / (wall1 - wall0), (woke1 - woke0) / (wall1 - wall0))
        finally:
            gcs.close()
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def lockstep_cpu(hover_s: float = 20.0) -> float:
    """CPU seconds per simulated second of the same hover flown lockstep (not paced), in this process: the vehicle
    ``autopilot sil`` builds with one ``udpout`` link to a socket here that plays the ground station (a HEARTBEAT
    every simulated second, what it sends read and dropped), armed and taken off to 2.5 m through the command
    interface, settled, then ``hover_s`` simulated seconds timed."""
    import gc

    from pymavlink.dialects.v20 import common as mavlink

    from autopilot.cli import sil as cli_sil
    from autopilot.cli.main import build_parser

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs, tempfile.TemporaryDirectory() as state:
        gcs.bind(("127.0.0.1", 0))
        gcs.setblocking(False)
        vehicle_at: list[tuple[str, int]] = []

        class _ToVehicle:
            def write(self, data: bytes) -> None:
                if vehicle_at:
                    gcs.sendto(data, vehicle_at[0])

        station = mavlink.MAVLink(_ToVehicle(), srcSystem=255, srcComponent=190)

        def second(sil) -> None:  # one simulated second, then what a station does in it
            sil.run_for(1.0)
            while True:
                try:
                    _, address = gcs.recvfrom(65536)
                except BlockingIOError:
                    break
                vehicle_at[:] = [address]
            station.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

        args = build_parser().parse_args(["sil", "--speed", "1", "--quiet", "--state-dir", state,
                                          "--mavlink", f"udpout:127.0.0.1:{gcs.getsockname()[1]}"])
        sil, parts, _steps, _say = cli_sil.build(args)
        cli_sil.freeze_built()  # as the command does before it flies
        try:
            if not sil.run_until(lambda: sil.commands.arm().ok, 30.0):
                raise TimeoutError("the vehicle never armed")
            sil.commands.takeoff(2.5)
            for _ in range(30):
                second(sil)
                if sil.truth.z_m < -2.0:
                    break
            else:
                raise TimeoutError("the take-off never reached 2 m")
            for _ in range(5):
                second(sil)
            sim0, cpu0 = sil.now_s, time.process_time()
            for _ in range(round(hover_s)):
                second(sil)
            return (time.process_time() - cpu0) / (sil.now_s - sim0)
        finally:
            parts.close()
            gc.unfreeze()  # this vehicle is garbage after it


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="hover measured, wall seconds")
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args(argv)
    print("| run | hover CPU at 1x (% of a core) | wake-ups a second | lockstep, same hover (% per simulated s) "
          "| paced / lockstep |\n|---|---|---|---|---|")
    for i in range(args.repeats):
        paced, lockstep = hover_cpu(args.seconds), lockstep_cpu(args.seconds)
        print(f"| {i} | {100.0 * paced.share:.1f} | {paced.wakeups_per_s:.0f} | {100.0 * lockstep:.1f} "
              f"| {paced.share / lockstep:.2f} |")


if __name__ == "__main__":
    main()
