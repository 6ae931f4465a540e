"""The ground side's rig: ``autopilot sil`` in a subprocess sending to two free UDP ports, one for the
``mavgcs`` CLI (run as a subprocess, exactly as a user runs it) and one for a library monitor that records
what the vehicle reports. Every wait is bounded; the SIL is killed in the fixture's teardown."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest

from mavlink_gcs import cli
from mavlink_gcs.vehicle import connect
from tests.processes import free_ports, stop

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "tools" / "missions"
CLI_TIMEOUT_S = 120.0


class Track:
    """LOCAL_POSITION_NED as the vehicle reports it: (time_boot_s, x, y, z) for every message."""

    def __init__(self, vehicle) -> None:
        self.points: list[tuple[float, float, float, float]] = []
        self._lock = threading.Lock()
        self._unsubscribe = vehicle.subscribe("LOCAL_POSITION_NED", self._add)

    def _add(self, m) -> None:
        with self._lock:
            self.points.append((m.time_boot_ms * 1e-3, m.x, m.y, m.z))

    def since(self, t0_s: float) -> list[tuple[float, float, float, float]]:
        with self._lock:
            return [p for p in self.points if p[0] >= t0_s]

    def close(self) -> None:
        self._unsubscribe()


class Sil(SimpleNamespace):
    def mavgcs(self, *args: str, timeout_s: float = CLI_TIMEOUT_S) -> subprocess.CompletedProcess:
        """Run ``mavgcs --url <ours> ARGS`` as a subprocess; the result has .returncode, .stdout, .stderr."""
        return subprocess.run([sys.executable, "-m", "mavlink_gcs.cli", "--url", self.url, *args],
                              capture_output=True, text=True, timeout=timeout_s, cwd=self.tmp)

    def main(self, *args: str) -> subprocess.CompletedProcess:
        """The same, in this process (``mavlink_gcs.cli.main``): no interpreter start-up to pay for."""
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(["--url", self.url, *args])
            except SystemExit as e:  # argparse's usage errors
                code = e.code
        return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())

    def main_json(self, *args: str) -> dict:
        return self._json(self.main("--json", *args), args)

    def mavgcs_json(self, *args: str, timeout_s: float = CLI_TIMEOUT_S) -> dict:
        return self._json(self.mavgcs("--json", *args, timeout_s=timeout_s), args)

    def _json(self, done, args) -> dict:
        assert done.returncode == 0, f"mavgcs {' '.join(args)}: exit {done.returncode}\n{done.stderr}\n{self.log()}"
        return json.loads(done.stdout.strip().splitlines()[-1])

    def log(self) -> str:
        return "SIL log (end):\n" + self.log_path.read_text()[-3000:]


@pytest.fixture
def start_sil(tmp_path):
    """``start_sil(speed)`` -> Sil with ``url`` (for the CLI), ``monitor`` (a connected Vehicle), ``tmp``."""
    started: list[tuple[subprocess.Popen, object, object]] = []

    def start(speed: str = "max", profile: str = "mocap", *extra: str) -> Sil:
        cli_port, monitor_port = free_ports(2)
        state = tmp_path / f"state{len(started)}"
        log_path = tmp_path / f"sil{len(started)}.log"
        log = open(log_path, "w")  # noqa: SIM115 (closed in the teardown)
        proc = subprocess.Popen(
            [sys.executable, "-m", "autopilot", "sil", "--speed", speed, "--profile", profile,
             "--state-dir", str(state), "--duration", "3000",
             "--mavlink", f"udpout:127.0.0.1:{cli_port}", "--mavlink", f"udpout:127.0.0.1:{monitor_port}", *extra],
            stdout=log, stderr=subprocess.STDOUT)
        started.append((proc, log, None))
        # A generous first wait: JSBSim's start-up on a loaded CI machine; answers after that come at once.
        try:
            monitor = connect(f"udpin:127.0.0.1:{monitor_port}", timeout_s=60.0)
        except Exception as e:
            raise AssertionError(f"{e}\n" + log_path.read_text()[-3000:]) from e
        monitor.timeout_s = 15.0
        started[-1] = (proc, log, monitor)
        return Sil(url=f"udpin:127.0.0.1:{cli_port}", monitor=monitor, tmp=tmp_path, log_path=log_path, proc=proc)

    yield start
    for proc, log, monitor in started:
        if monitor is not None:
            monitor.close()
        stop(proc)
        log.close()
