"""``mavgcs watch`` as a user runs it: in a real pseudo-terminal of a fixed size, fed over UDP loopback by a
pymavlink vehicle with a known attitude, and by the real ``autopilot sil``; then as a pipe, once, as JSON,
and without a vehicle."""

from __future__ import annotations

import fcntl
import json
import math
import os
import signal
import struct
import subprocess
import sys
import termios

import pytest

from mavlink_gcs import attitude_view as av
from mavlink_gcs import horizon
from mavlink_gcs.horizon import layout
from tests.gcs_view.pty_rig import FakeVehicle, PtyWatch, frames, free_udp_port, watch_command

COLS, ROWS = 100, 30
POSCTL = 3 << 16
LINE_CHARS = "-/\\|"


def horizon_row(lines: list[str], lay, col: int) -> int:
    """The horizon's row in ``col``: sky above it, ground below (see the renderer's tests)."""
    top, bottom = lay.area_top + horizon.SCALE_ROWS, lay.area_top + lay.area_rows
    column = [line[col] for line in lines]
    rows = [r for r in range(top, bottom - 1) if column[r] in LINE_CHARS
            and column[r - 1] == horizon.SKY and column[r + 1] == horizon.GROUND]
    assert len(rows) == 1, f"column {col}: {''.join(column)!r}"
    return rows[0]


def attitude_frames(data: bytes) -> list[list[str]]:
    """Complete frames of the asked size that show an attitude (the first may come before one arrives)."""
    return [f for f in frames(data) if len(f) == ROWS and all(len(line) == COLS for line in f)
            and "ROLL ---" not in f[-1]]


@pytest.fixture
def fake_vehicle_view():
    port = free_udp_port()
    view = PtyWatch(watch_command(f"udpin:127.0.0.1:{port}", timeout_s=10), COLS, ROWS)
    vehicle = FakeVehicle(port, roll_deg=20, pitch_deg=-5, yaw_deg=90, alt_rel_m=12.3, climb_m_s=0.5,
                          custom_mode=POSCTL, armed=True)
    vehicle.start()  # after the child is spawned: no fork while this thread runs
    try:
        yield view
    finally:
        vehicle.stop()
        view.close()


def test_the_live_view_draws_the_horizon_of_the_attitude_it_is_sent(fake_vehicle_view):
    view = fake_vehicle_view
    assert view.read_until(lambda d: len(attitude_frames(d)) >= 3, 20), view.data[-2000:]
    lines = attitude_frames(bytes(view.data))[-1]
    lay = layout(COLS, ROWS)
    # roll 20 (right wing down), pitch -5 (nose down): the horizon's right side up, and above the centre
    roll, pitch = math.radians(20), -5.0
    for col in (5, 15, 85, 90):
        x = col - lay.centre_col
        expected = lay.centre_row + pitch * lay.rows_per_pitch_deg / math.cos(roll) - x * math.tan(roll) / 2.0
        assert abs(horizon_row(lines, lay, col) - expected) <= 0.5 + 1e-9, (col, expected, "\n".join(lines))
    assert horizon_row(lines, lay, 90) < horizon_row(lines, lay, 10)
    assert lines[0].startswith(" Position") and "ARMED" in lines[0] and "DISARMED" not in lines[0]
    for text in ("ALT 12.3 m", "VS +0.5 m/s", "HDG 090", "ROLL +20.0 deg", "PITCH -5.0 deg"):
        assert text in lines[-1]
    assert lines[lay.labels_row][lay.centre_col] == "E" and "[090]" in lines[lay.tape_row]
    assert "\x1b[0;48;5;25;" in view.data.decode(errors="replace")  # TERM=xterm-256color: blue sky


def test_frames_overwrite_in_place_and_ctrl_c_restores_the_terminal(fake_vehicle_view):
    view = fake_vehicle_view
    assert view.read_until(lambda d: len(attitude_frames(d)) >= 3, 20)
    view.send("\x03")  # Ctrl-C, through the terminal's line discipline
    assert view.finish(10) == 0, view.stderr()
    text = view.data.decode(errors="replace")
    assert text.startswith(av.ALT_SCREEN_ON) and av.CURSOR_HIDE in text[:40]
    assert text.count(av.HOME) >= 3 and "\x1b[2J" not in text and "\x1b[J" not in text
    assert text.count(av.SYNC_BEGIN + av.HOME) == text.count(av.HOME)  # every frame starts at the home position
    tail = text[text.rindex(av.SYNC_END):]
    assert av.CURSOR_SHOW in tail and av.ALT_SCREEN_OFF in tail and av.WRAP_ON in tail
    assert tail.index(av.CURSOR_SHOW) < tail.index(av.ALT_SCREEN_OFF)


@pytest.mark.parametrize("how", ["q", "sigterm"])
def test_q_and_sigterm_also_restore_the_terminal(fake_vehicle_view, how):
    view = fake_vehicle_view
    assert view.read_until(lambda d: len(attitude_frames(d)) >= 1, 20)
    if how == "q":
        view.send("q")
    else:
        view.proc.send_signal(signal.SIGTERM)
    assert view.finish(10) == 0, view.stderr()
    tail = view.data.decode(errors="replace")[-200:]
    assert av.CURSOR_SHOW in tail and tail.rstrip().endswith(av.ALT_SCREEN_OFF)


def test_a_resized_terminal_gets_frames_of_the_new_size(fake_vehicle_view):
    view = fake_vehicle_view
    assert view.read_until(lambda d: len(attitude_frames(d)) >= 1, 20)
    fcntl.ioctl(view.master, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    assert view.read_until(lambda d: any(len(f) == 24 and len(f[0]) == 80 for f in frames(d)), 10)


def test_against_the_real_autopilot_sil_hold_disarmed_level(tmp_path):
    port = free_udp_port()
    sil = subprocess.Popen([sys.executable, "-m", "autopilot", "sil", "--speed", "2", "--mavlink",
                            f"udpout:127.0.0.1:{port}", "--state-dir", str(tmp_path), "--quiet"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    view = None
    try:
        view = PtyWatch(watch_command(f"udpin:127.0.0.1:{port}", "--no-color", timeout_s=15), COLS, ROWS)
        assert view.read_until(lambda d: len(attitude_frames(d)) >= 3, 30), view.data[-2000:]
        lines = attitude_frames(bytes(view.data))[-1]
        lay = layout(COLS, ROWS)
        assert lines[0].startswith(" Hold") and "DISARMED" in lines[0]  # PX4's AUTO.LOITER, as QGC names it
        rows = {horizon_row(lines, lay, col) for col in (3, 12, 88, 96)}
        assert rows <= {lay.centre_row - 1, lay.centre_row, lay.centre_row + 1}, "\n".join(lines)  # level
        assert "\x1b[0;4" not in view.data.decode(errors="replace")  # --no-color: no backgrounds
    finally:
        if view is not None:
            view.close()
        sil.kill()
        sil.wait(timeout=10)


def _run(args: list[str], timeout_s: float = 20) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout_s, env=_plain_env())


def _plain_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    return {**env, "TERM": "xterm-256color"}


def test_a_pipe_gets_plain_frames_once_or_as_json():
    port = free_udp_port()
    vehicle = FakeVehicle(port, roll_deg=-10, pitch_deg=3, yaw_deg=180, alt_rel_m=2.0, climb_m_s=0.0,
                          custom_mode=POSCTL, armed=False).start()
    try:
        url = f"udpin:127.0.0.1:{port}"
        once = _run(watch_command(url, "--once", timeout_s=10))
        assert once.returncode == 0, once.stderr
        assert "\x1b" not in once.stdout  # not a terminal: no escapes at all
        lines = once.stdout.split("\n")
        assert lines[0].startswith(" Position") and "DISARMED" in lines[0]
        assert "ROLL -10.0 deg" in once.stdout and "PITCH +3.0 deg" in once.stdout and "[180]" in once.stdout
        stream = _run(watch_command(url, "--duration", "2.5", timeout_s=10))
        assert stream.returncode == 0, stream.stderr
        assert stream.stdout.count(" Position") >= 2 and "\x1b" not in stream.stdout  # 1 Hz frames
        as_json = _run(watch_command(url, "--once", "--json", timeout_s=10))
        assert as_json.returncode == 0, as_json.stderr
        data = json.loads(as_json.stdout)
        assert data["ok"] is True and data["view"]["mode"] == "Position" and data["view"]["armed"] is False
        assert math.degrees(data["view"]["roll_rad"]) == pytest.approx(-10, abs=1e-3)
        assert data["view"]["alt_rel_m"] == 2.0
    finally:
        vehicle.stop()


def test_no_vehicle_is_exit_3_and_bad_options_exit_2():
    none = _run(watch_command(f"udpin:127.0.0.1:{free_udp_port()}", "--once", timeout_s=0.5))
    assert none.returncode == 3 and "heartbeat" in none.stderr and none.stdout == ""
    for bad in (["--hz", "0"], ["--hz", "fast"], ["--duration", "-1"]):
        r = _run([sys.executable, "-m", "mavlink_gcs.cli", "watch", *bad])
        assert r.returncode == 2 and r.stderr.strip(), (bad, r.stderr)
