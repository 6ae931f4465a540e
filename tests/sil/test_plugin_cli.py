"""``--plugin SLOT=NAME`` and ``--plugins FILE`` through the real command line: a plug-in that cannot fly is refused
at start with one line on stderr and exit code 1 (sil, hil, run: before a simulator is dialled or a chip touched);
one that can flies the square, is told at boot, and is in the flight log."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "tools" / "scenarios" / "square.txt"


def autopilot(args, tmp_path, extra_path: Path | None = None, timeout_s: float = 120.0):
    env = dict(os.environ)
    paths = [str(extra_path)] if extra_path else []
    env["PYTHONPATH"] = os.pathsep.join([*paths, str(REPO), env.get("PYTHONPATH", "")])
    env["XDG_STATE_HOME"] = str(tmp_path / "xdg")
    return subprocess.run([sys.executable, "-m", "autopilot", *args], capture_output=True, text=True, env=env,
                          timeout=timeout_s, cwd=tmp_path)


def sil_args(tmp_path, *plugin_args):
    return ["sil", "--no-mavlink", "--state-dir", str(tmp_path / "state"), "--scenario", str(SQUARE), "--speed",
            "max", "--profile", "mocap", "--sensors", "legacy", *plugin_args]


def one_line_refusal(r, *expected: str) -> str:
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert "Traceback" not in r.stderr and "scenario done" not in r.stdout
    return lines[0]


@pytest.fixture
def broken(tmp_path) -> Path:
    """A package as pip would install it (module + dist-info with entry points) that registers broken plug-ins,
    and a ``vqf`` that does not import (what a machine without the package gives)."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "broken_plugins.py").write_text(textwrap.dedent('''
        class NotAnEstimator:
            def __init__(self, params):
                pass
    '''))
    info = site / "broken_plugins-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugins\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[pyquad.attitude_estimator]\nwrong = broken_plugins:NotAnEstimator\n"
                                           "gone = not_installed_anywhere:Estimator\n")
    (site / "vqf").mkdir()
    (site / "vqf" / "__init__.py").write_text("raise ImportError('No module named vqf')\n")
    return site


def test_unknown_names_and_slots_are_refused_in_one_line(tmp_path):
    line = one_line_refusal(autopilot(sil_args(tmp_path, "--plugin", "attitude_estimator=madgwik"), tmp_path),
                            "autopilot: no attitude_estimator plug-in named 'madgwik'", "installed: madgwick")
    assert "mahony" in line and "vqf" in line
    one_line_refusal(autopilot(sil_args(tmp_path, "--plugin", "estimator=mahony"), tmp_path),
                     "no plug-in slot 'estimator'")
    f = tmp_path / "p.toml"
    f.write_text('[plugins]\nattitude_controller = "quaternion"\n')
    one_line_refusal(autopilot(sil_args(tmp_path, "--plugins", str(f)), tmp_path),
                     "no attitude_controller plug-in named 'quaternion'", "euler, quat")
    assert not (tmp_path / "state" / "log").exists()  # refused before anything started


def test_broken_plugins_and_a_missing_vqf_are_refused_in_one_line(tmp_path, broken):
    one_line_refusal(autopilot(sil_args(tmp_path, "--plugin", "attitude_estimator=wrong"), tmp_path, broken),
                     "plug-in attitude_estimator=NotAnEstimator: NotAnEstimator is not a AttitudeEstimator (missing ")
    one_line_refusal(autopilot(sil_args(tmp_path, "--plugin", "attitude_estimator=gone"), tmp_path, broken),
                     "attitude_estimator=gone", "does not load", "not_installed_anywhere")
    one_line_refusal(autopilot(sil_args(tmp_path, "--plugin", "attitude_estimator=vqf"), tmp_path, broken),
                     "attitude_estimator=vqf needs the vqf package", "pip install 'pyquad-autopilot[research]'")


def test_hil_and_run_refuse_before_touching_anything(tmp_path):
    # HIL would dial the simulator (and retry until it listens): refused first, at once.
    r = autopilot(["hil", "--sim", "tcp:127.0.0.1:9", "--no-mavlink", "--state-dir", str(tmp_path / "s"),
                   "--plugin", "mixer=hexa"], tmp_path, timeout_s=30.0)
    one_line_refusal(r, "no mixer plug-in named 'hexa'", "quad_x")
    assert "connecting" not in r.stdout
    # The Pi: before the I2C bus is opened (here there is none: that error would be another line).
    r = autopilot(["run", "--no-mavlink", "--state-dir", str(tmp_path / "h"), "--plugin", "rate_controller=lqr"],
                  tmp_path, timeout_s=30.0)
    one_line_refusal(r, "autopilot run: no rate_controller plug-in named 'lqr'", "pid")


def test_plugins_fly_the_square_and_are_told_at_boot_and_logged(tmp_path):
    pyulog = pytest.importorskip("pyulog")
    pytest.importorskip("vqf")
    f = tmp_path / "plugins.toml"
    f.write_text('[plugins]\nattitude_estimator = "mahony"\nattitude_controller = "quat"\n')
    r = autopilot(sil_args(tmp_path, "--plugins", str(f), "--plugin", "attitude_estimator=vqf"), tmp_path,
                  timeout_s=300.0)
    assert r.returncode == 0, r.stderr
    first = r.stdout.splitlines()[:2]
    assert first[0].endswith("] Plug-in attitude_estimator: vqf") and first[1].endswith("attitude_controller: quat")
    m = re.search(r"scenario done at [\d.]+ s: position N (-?[\d.]+) E (-?[\d.]+) D (-?[\d.]+) m", r.stdout)
    assert m, r.stdout[-2000:]
    n, e, d = map(float, m.groups())
    assert abs(n - 2.0) < 0.3 and abs(e - 2.0) < 0.3 and abs(d) < 0.05  # landed on the square's last corner
    logs = sorted((tmp_path / "state" / "log").rglob("*.ulg"))
    assert len(logs) == 1
    info = pyulog.ULog(str(logs[0])).msg_info_dict  # the log starts at arming, after the boot line: INFO has it
    assert info["sys_plugins"] == ("attitude_estimator=vqf,position_estimator=kalman,rate_controller=pid,"
                                   "attitude_controller=quat,position_controller=pid,mixer=quad_x")
    # The default set says nothing about plug-ins.
    r = autopilot(sil_args(tmp_path / "x"), tmp_path, timeout_s=300.0)
    assert r.returncode == 0 and "Plug-in" not in r.stdout


def test_the_choice_reaches_a_ground_station_as_statustext(tmp_path):
    """A pymavlink peer listening where ``--mavlink`` sends: the boot line arrives whole in one STATUSTEXT."""
    from pymavlink import mavutil

    from tests.processes import free_udp_port, stop

    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    env = dict(os.environ, XDG_STATE_HOME=str(tmp_path / "xdg"),
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-m", "autopilot", "sil", "--mavlink", f"udpout:127.0.0.1:{port}",
                             "--state-dir", str(tmp_path / "state"), "--duration", "20", "--quiet",
                             "--plugin", "attitude_controller=quat"], env=env, cwd=tmp_path)
    try:
        texts = []
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and "Plug-in attitude_controller: quat" not in texts:
            msg = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=1.0)
            if msg is not None:
                texts.append(msg.text)
        assert "Plug-in attitude_controller: quat" in texts, texts
    finally:
        stop(proc)
        gcs.close()
