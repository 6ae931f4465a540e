"""``mavgcs watch``: the live attitude view (the paper's rviz plugin, in a terminal).

    mavgcs watch [--hz 20] [--no-color] [--once] [--duration S]

``AttitudeFeed`` turns MAVLink messages into the renderer's ``ViewState`` (``horizon`` draws it); it works
on messages from a plain pymavlink connection or from a ``Vehicle`` subscription alike. The live loop
draws at a fixed rate, decoupled from message arrival, on the alternate screen: cursor home and the
whole frame overwritten in one write (never a clear-screen), inside a synchronized-update bracket
(DEC mode 2026) where the terminal knows it. The terminal is restored (cursor shown, alternate screen
left, wrap and echo back) on the end of --duration, ``q``, Ctrl-C, SIGTERM and on any exception.

Without a terminal on stdout (a pipe, a file) it prints plain frames one after another at 1 Hz (or
``--hz`` if lower), at $COLUMNS x $LINES or 80x24. ``--once`` prints one frame without the alternate
screen and exits, after waiting (up to ``--timeout``) for the vehicle's attitude. With the global
``--json`` each frame is ``{"ok": true, "view": {ViewState's fields}}`` on one line instead (NaN and
infinity as null), at ``--hz``.

The view listens only, but ``Vehicle`` sends the GCS heartbeat every ground station sends, so the vehicle
sees a ground station while it runs (and a lost one after it stops, as with closing QGroundControl).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import math
import os
import select
import shutil
import signal
import struct
import sys
import termios
import threading
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink

from mavlink_gcs import horizon, modes
from mavlink_gcs.cli_options import add_global_options, positive_number
from mavlink_gcs.horizon import STALE_S, ViewState

M = mavlink
EXIT_OK = 0  # usage errors (2) and no vehicle (3) are the CLI's, from argparse and VehicleTimeout
DEFAULT_HZ = 20.0
PLAIN_HZ = 1.0  # frames a second when stdout is not a terminal
ALTITUDE_GRACE_S = 2.0  # --once: after the attitude, wait this long for an altitude too

# Terminal control sequences (ECMA-48 / DEC private modes as xterm implements them).
ALT_SCREEN_ON, ALT_SCREEN_OFF = "\x1b[?1049h", "\x1b[?1049l"
CURSOR_HIDE, CURSOR_SHOW = "\x1b[?25l", "\x1b[?25h"
WRAP_OFF, WRAP_ON = "\x1b[?7l", "\x1b[?7h"
SYNC_BEGIN, SYNC_END = "\x1b[?2026h", "\x1b[?2026l"
HOME = "\x1b[H"
RESET = "\x1b[0m"


class AttitudeFeed:
    """What the view shows, from one vehicle's messages. ``handle(msg, now_s)`` for each message (any
    thread), ``state(now_s)`` for a consistent snapshot; ``now_s`` is any monotonic clock in seconds.

    Locks on to the first autopilot HEARTBEAT's (system, component) and ignores everyone else (other
    ground stations, a camera's heartbeat). Altitude is above home, from GLOBAL_POSITION_INT, else
    LOCAL_POSITION_NED (-z) when the former has gone quiet; climb from VFR_HUD, else either of those.
    """

    def __init__(self, stale_s: float = STALE_S) -> None:
        self.stale_s = stale_s
        self.source: tuple[int, int] | None = None
        self._lock = threading.Lock()
        self._last_s = -math.inf
        self._attitude: tuple[float, float, float] | None = None
        self._attitude_s = -math.inf
        self._mode, self._armed = "", None
        self._alt: dict[str, tuple[float, float]] = {}  # message type -> (alt above home m, when)
        self._climb: dict[str, tuple[float, float]] = {}  # message type -> (climb m/s up, when)

    def handle(self, msg, now_s: float) -> None:
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        with self._lock:
            if self.source is None:
                if kind != "HEARTBEAT" or msg.type == M.MAV_TYPE_GCS or msg.autopilot == M.MAV_AUTOPILOT_INVALID:
                    return
                self.source = src
            if src != self.source:
                return
            self._last_s = now_s
            if kind == "HEARTBEAT":
                self._armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                self._mode = (modes.name_of(msg.custom_mode) if msg.autopilot == M.MAV_AUTOPILOT_PX4
                              else mavutil.mode_string_v10(msg))
            elif kind == "ATTITUDE":
                self._attitude, self._attitude_s = (msg.roll, msg.pitch, msg.yaw), now_s
            elif kind == "GLOBAL_POSITION_INT":
                self._alt[kind] = (msg.relative_alt * 1e-3, now_s)
                self._climb[kind] = (-msg.vz * 1e-2, now_s)
            elif kind == "LOCAL_POSITION_NED":
                self._alt[kind] = (-msg.z, now_s)
                self._climb[kind] = (-msg.vz, now_s)
            elif kind == "VFR_HUD":
                self._climb[kind] = (msg.climb, now_s)

    def _pick(self, values: dict[str, tuple[float, float]], order: tuple[str, ...], now_s: float) -> float:
        """The first source in ``order`` heard within stale_s; else the freshest; NaN if none."""
        for kind in order:
            if kind in values and now_s - values[kind][1] <= self.stale_s:
                return values[kind][0]
        return max(values.values(), key=lambda v: v[1])[0] if values else math.nan

    def state(self, now_s: float) -> ViewState:
        with self._lock:
            roll, pitch, yaw = self._attitude or (math.nan, math.nan, math.nan)
            return ViewState(
                roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
                alt_rel_m=self._pick(self._alt, ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"), now_s),
                climb_m_s=self._pick(self._climb, ("VFR_HUD", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"), now_s),
                mode=self._mode, armed=self._armed,
                link_age_s=now_s - self._last_s, attitude_age_s=now_s - self._attitude_s)

    @property
    def has_attitude(self) -> bool:
        return self._attitude is not None

    @property
    def has_altitude(self) -> bool:
        return bool(self._alt)


# --- the terminal ---
def color_depth(no_color: bool, env=os.environ) -> int:
    """0, 16 or 256: none for --no-color, $NO_COLOR (no-color.org) or TERM=dumb."""
    term = env.get("TERM", "")
    if no_color or "NO_COLOR" in env or term in ("", "dumb"):
        return 0
    return 256 if "256color" in term or env.get("COLORTERM", "") in ("truecolor", "24bit") else 16


def terminal_geometry(fd: int) -> tuple[int, int, float]:
    """(cols, rows, cell aspect) of the terminal on ``fd``: the aspect from the pixel size when the terminal
    reports one (many report 0), else horizon.ASPECT."""
    try:
        rows, cols, xpix, ypix = struct.unpack("HHHH", fcntl.ioctl(fd, termios.TIOCGWINSZ, b"\0" * 8))
    except OSError:
        cols, rows = shutil.get_terminal_size((80, 24))
        return cols, rows, horizon.ASPECT
    aspect = horizon.ASPECT
    if xpix and ypix and cols and rows:
        aspect = min(3.0, max(1.0, (ypix / rows) / (xpix / cols)))
    return cols or 80, rows or 24, aspect


def frame_bytes(lines: list[str]) -> bytes:
    """One frame for a terminal: synchronized update, cursor home, every row overwritten."""
    return (SYNC_BEGIN + HOME + "\r\n".join(lines) + RESET + SYNC_END).encode()


class Screen:
    """The alternate screen for the live view, cursor hidden, no line wrap, keys unechoed; all put back on
    leaving, whatever the reason. ``key(timeout_s)`` waits for a key press (None after the timeout)."""

    def __init__(self, out, stdin_fd: int | None) -> None:
        self.out = out  # a binary stream
        self.stdin_fd = stdin_fd if stdin_fd is not None and os.isatty(stdin_fd) else None
        self._saved_tty = None
        self._saved_term = None

    def __enter__(self) -> Screen:
        if self.stdin_fd is not None:
            self._saved_tty = termios.tcgetattr(self.stdin_fd)
            raw = termios.tcgetattr(self.stdin_fd)
            raw[3] &= ~(termios.ECHO | termios.ICANON)  # keep ISIG: Ctrl-C still interrupts
            raw[6][termios.VMIN], raw[6][termios.VTIME] = 0, 0
            termios.tcsetattr(self.stdin_fd, termios.TCSANOW, raw)
        self._saved_term = signal.signal(signal.SIGTERM, _terminate)
        try:
            self.write((ALT_SCREEN_ON + CURSOR_HIDE + WRAP_OFF).encode())
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        with contextlib.suppress(OSError, ValueError):  # a hung-up terminal cannot be restored
            self.write((RESET + WRAP_ON + CURSOR_SHOW + ALT_SCREEN_OFF).encode())
        if self._saved_tty is not None:
            with contextlib.suppress(termios.error, OSError):
                termios.tcsetattr(self.stdin_fd, termios.TCSANOW, self._saved_tty)
        if self._saved_term is not None:
            signal.signal(signal.SIGTERM, self._saved_term)

    def write(self, data: bytes) -> None:
        self.out.write(data)
        self.out.flush()

    def key(self, timeout_s: float) -> str | None:
        if self.stdin_fd is None:
            time.sleep(max(0.0, timeout_s))
            return None
        ready, _, _ = select.select([self.stdin_fd], [], [], max(0.0, timeout_s))
        if not ready:
            return None
        data = os.read(self.stdin_fd, 64)
        return data.decode(errors="replace") if data else None


def _terminate(signum, frame) -> None:
    raise SystemExit(EXIT_OK)


# --- the loops ---
class Ticker:
    """A fixed frame rate on a monotonic clock: ``wait_s(now)`` until the next frame; a late frame
    is not caught up (frames are skipped, never drawn in a burst)."""

    def __init__(self, hz: float, now_s: float) -> None:
        self.period_s = 1.0 / hz
        self.next_s = now_s

    def due(self, now_s: float) -> bool:
        if now_s < self.next_s:
            return False
        self.next_s += self.period_s
        if self.next_s <= now_s:
            self.next_s = now_s + self.period_s
        return True

    def wait_s(self, now_s: float) -> float:
        return max(0.0, self.next_s - now_s)


def run_live(feed: AttitudeFeed, out, stdin_fd: int | None, hz: float, color: int, duration_s: float | None,
             clock=time.monotonic) -> int:
    """Draw at ``hz`` on the terminal behind ``out`` (a binary stream with fileno) until the duration
    ends, ``q`` is pressed or Ctrl-C."""
    fd = out.fileno()
    start = clock()
    end = start + duration_s if duration_s else math.inf
    ticker = Ticker(hz, start)
    try:
        with Screen(out, stdin_fd) as screen:
            while True:
                now = clock()
                if now >= end:
                    return EXIT_OK
                if ticker.due(now):
                    cols, rows, aspect = terminal_geometry(fd)
                    screen.write(frame_bytes(horizon.render(feed.state(now), cols, rows, color=color,
                                                            aspect=aspect)))
                keys = screen.key(min(ticker.wait_s(clock()), end - clock()))
                if keys and any(k in keys for k in "qQ"):
                    return EXIT_OK
    except KeyboardInterrupt:
        return EXIT_OK


def run_plain(feed: AttitudeFeed, out, hz: float, duration_s: float | None, as_json: bool,
              clock=time.monotonic) -> int:
    """Frames (or JSON lines) one after another on a pipe or file, at min(hz, 1 Hz) for frames."""
    cols, rows = _pipe_size()
    start = clock()
    end = start + duration_s if duration_s else math.inf
    ticker = Ticker(hz if as_json else min(hz, PLAIN_HZ), start)
    try:
        while True:
            now = clock()
            if now >= end:
                return EXIT_OK
            if ticker.due(now):
                out.write(_plain(feed.state(now), cols, rows, as_json).encode())
                out.flush()
            time.sleep(min(ticker.wait_s(clock()), max(0.0, end - clock())))
    except KeyboardInterrupt:
        return EXIT_OK
    except BrokenPipeError:  # `mavgcs watch | head`: the reader has gone, which is not an error
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), out.fileno())
        return EXIT_OK


def _plain(state: ViewState, cols: int, rows: int, as_json: bool, color: int = 0,
           aspect: float = horizon.ASPECT) -> str:
    if as_json:  # as every mavgcs --json result: {"ok": true, ...}
        view = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in state._asdict().items()}
        return json.dumps({"ok": True, "view": view}) + "\n"
    lines = horizon.render(state, cols, rows, color=color, aspect=aspect)
    return "\n".join(line if color else line.rstrip() for line in lines) + "\n\n"


def wait_for_data(feed: AttitudeFeed, timeout_s: float, clock=time.monotonic) -> None:
    """--once: until the attitude is in (and an altitude, or ALTITUDE_GRACE_S more), at most timeout_s."""
    deadline = clock() + timeout_s
    attitude_at = None
    while clock() < deadline:
        if feed.has_attitude:
            attitude_at = attitude_at if attitude_at is not None else clock()
            if feed.has_altitude or clock() - attitude_at >= ALTITUDE_GRACE_S:
                return
        time.sleep(0.02)


# --- the command ---
def _hz(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 1.0 <= value <= 60.0:
        raise argparse.ArgumentTypeError(f"--hz must be a number from 1 to 60, got {text!r}")
    return value


def register(subparsers) -> None:
    p = subparsers.add_parser("watch", help="live attitude view: artificial horizon, heading, altitude, mode",
                              description="Live attitude view: an artificial horizon with heading, altitude, "
                                          "climb rate, flight mode and arming state. q or Ctrl-C quits.")
    p.add_argument("--hz", type=_hz, default=DEFAULT_HZ, help=f"frames per second, 1 to 60 (default {DEFAULT_HZ:g})")
    p.add_argument("--no-color", action="store_true", help="plain ASCII, no ANSI colours (also: $NO_COLOR)")
    p.add_argument("--once", action="store_true", help="print one frame (no alternate screen) and exit")
    p.add_argument("--duration", type=positive_number, metavar="S", help="stop after S seconds")
    add_global_options(p, suppress=True)  # --url, --timeout, --json after the command too
    p.set_defaults(func=handler)


def handler(args) -> int:
    """``mavgcs watch``. A vehicle that is not heard raises VehicleTimeout (exit 3) to the CLI."""
    from mavlink_gcs.vehicle import connect

    out = sys.stdout.buffer
    on_tty = out.isatty()
    waiting = sys.stderr.isatty() and not args.once
    if waiting:
        print(f"mavgcs watch: waiting up to {args.timeout:g} s for a heartbeat on {args.url} ...", end="",
              file=sys.stderr, flush=True)
    try:
        vehicle = connect(args.url, args.timeout, target_system=getattr(args, "sysid", None))
    except KeyboardInterrupt:  # given up waiting: as quitting the view, not an error
        return EXIT_OK
    finally:
        if waiting:
            print("\r\x1b[K", end="", file=sys.stderr, flush=True)  # the line has done its job
    feed = AttitudeFeed()
    try:
        # connect() has heard the vehicle: start from its latest messages, then follow the stream.
        now = time.monotonic()
        for kind in ("HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "VFR_HUD"):
            msg = vehicle.latest(kind)
            if msg is not None:
                feed.handle(msg, now)
        vehicle.subscribe(None, lambda m: feed.handle(m, time.monotonic()))
        if args.once:
            wait_for_data(feed, args.timeout)
            color = 0 if args.json or not on_tty else color_depth(args.no_color)
            cols, rows, aspect = terminal_geometry(out.fileno()) if on_tty else (*_pipe_size(), horizon.ASPECT)
            out.write(_plain(feed.state(time.monotonic()), cols, rows, args.json, color, aspect).encode())
            out.flush()
            return EXIT_OK
        if args.json or not on_tty:
            return run_plain(feed, out, args.hz, args.duration, args.json)
        return run_live(feed, out, sys.stdin.fileno() if sys.stdin else None, args.hz,
                        color_depth(args.no_color), args.duration)
    except KeyboardInterrupt:  # --once waiting for the attitude, or a pipe's stream
        return EXIT_OK
    finally:
        vehicle.close()


def _pipe_size() -> tuple[int, int]:
    """$COLUMNS x $LINES if set, else 80x24 (shutil's fallback when stdout is no terminal)."""
    cols, rows = shutil.get_terminal_size((80, 24))
    return cols, rows
