"""The flight logger: one ULog per flight with every topic on the vehicle's bus, and a .tlog beside it.

When (``SDLOG_MODE``, PX4's): 0 from arming to disarming, 1 from boot until the first disarming (then as
0), 2 from boot until ``close()``, -1 never. Arming is seen on ``vehicle_status``, published at the
position-loop rate, so a log starts within one position-loop period (20 ms at 50 Hz) of the arming.

What: every topic of ``TOPICS`` (the vehicle's, the loop's timing, the simulator's truth in SIL) and any
other NamedTuple topic on the bus when the log starts; at the start the latest message of each, then the
messages published, each stamped with its own ``timestamp_s``, at the topic's rate in ``INTERVALS_S`` (PX4's
logger has the same per-topic intervals, ``logged_topics.cpp``): the raw sensor samples, the status, the
loop's timing and the events at every message, the estimates, setpoints and outputs the cascade makes every
tick at 100 or 50 Hz. Also the parameters (and their changes), the commander's announcements as ULog LOGGING
lines, and the mission's waypoints (again when the mission changes), as the topic ``mission_item``.

How: messages are encoded as they are published into a buffer that goes to the file every ``chunk_bytes``
or ``flush_s`` of flight time, whichever comes first (a SYNC marker each time); the header and definitions
are written when the log opens, and the whole is fsynced when it closes (not at the opening: an SD card's
fsync can take tens of milliseconds, and that is the arming tick). The file is written in place, not
atomically: whatever happens, the file on disk is the log's definitions and then whole messages (maybe a
cut last one), which every ULog reader reads up to that point; a crash loses the unflushed buffer, at most
``flush_s``. A failed write ends that log with a STATUSTEXT and never stops the loop; the next arming tries
again.

Time: the vehicle clock (the messages' own timestamps) in the ULog; the UTC of the log's start from the
injected ``unix_time_s`` for its file name, and for the .tlog's timestamps, which are that UTC plus the
vehicle-clock time since the start (so a lockstep run faster than real time still gets increasing stamps).
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
from collections import Counter
from collections.abc import Callable, Hashable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, NamedTuple

import autopilot
from autopilot.core.failures import T_FAILURE, FailureInjected
from autopilot.core.messages import (
    Announcement,
    AttitudeEstimate,
    AttitudeSetpoint,
    BaroSample,
    ImuSample,
    LocalPosition,
    LoopTiming,
    MagSample,
    ManualControl,
    MotorOutputs,
    PositionFix,
    RateSetpoint,
    TorqueSetpoint,
    TrajectorySetpoint,
    VehicleStatus,
    VehicleTruth,
)
from autopilot.core.topics import (
    T_ANNOUNCEMENT,
    T_ATTITUDE,
    T_ATTITUDE_SP,
    T_BARO,
    T_BATTERY,
    T_IMU,
    T_LOCAL_POSITION,
    T_LOOP_TIMING,
    T_MAG,
    T_MANUAL,
    T_MISSION_PLAN,
    T_MOTORS,
    T_POSITION_FIX,
    T_RATE_SP,
    T_STATUS,
    T_TORQUE_SP,
    T_TRAJECTORY_SP,
    T_TRUTH,
)
from autopilot.flightlog import ulog_writer as ulog
from autopilot.flightlog.store import TLOG_SUFFIX, LogStore
from autopilot.flightlog.tlog import TlogEncoder

if TYPE_CHECKING:
    from autopilot.core.bus import Bus
    from autopilot.core.params import Params

T_MISSION = "mission_item"


class MissionWaypoint(NamedTuple):
    """One mission item as flown: local NED metres (NaN where the item has no position)."""

    timestamp_s: float
    seq: int
    x_m: float
    y_m: float
    z_m: float
    command: str


TOPICS: dict[str, type] = {
    T_IMU: ImuSample,
    T_MAG: MagSample,
    T_BARO: BaroSample,
    T_POSITION_FIX: PositionFix,
    T_ATTITUDE: AttitudeEstimate,
    T_LOCAL_POSITION: LocalPosition,
    T_STATUS: VehicleStatus,
    T_TRAJECTORY_SP: TrajectorySetpoint,
    T_ATTITUDE_SP: AttitudeSetpoint,
    T_RATE_SP: RateSetpoint,
    T_TORQUE_SP: TorqueSetpoint,
    T_MOTORS: MotorOutputs,
    T_MANUAL: ManualControl,
    T_LOOP_TIMING: LoopTiming,
    T_TRUTH: VehicleTruth,
    T_MISSION: MissionWaypoint,
    T_FAILURE: FailureInjected,
}

# A topic's shortest interval between two logged messages, seconds of its own timestamps (0 or absent: every
# message), as PX4's logger's add_topic(name, interval_ms). Every message of: the raw sensor samples as they
# arrived (the IMU as PX4's sensor_combined; an estimator replay needs them all), the status (on change and at the
# position-loop rate), the loop's timing (the summary's tick count, its worst compute time and overruns are about
# every tick), and the events (mission items, failures, the pilot's sticks). At 100 Hz what the attitude and rate
# loops are judged by (PX4: attitude 20 Hz, rate setpoint and torque 50 Hz, SITL's ground truth 100 Hz): the
# estimate, the setpoints, the motors, the truth; at 50 Hz the position loop's rate (its estimate and setpoint;
# PX4 10 and 5 Hz), the battery at 5 Hz (PX4's 200 ms). The square flight's log then holds 5.7 messages a tick
# instead of every one published (11.8), and is half the size (3.6 instead of 7.7 MB a minute).
INTERVALS_S: dict[str, float] = {
    T_ATTITUDE: 0.01,
    T_ATTITUDE_SP: 0.01,
    T_RATE_SP: 0.01,
    T_TORQUE_SP: 0.01,
    T_MOTORS: 0.01,
    T_TRUTH: 0.01,
    T_LOCAL_POSITION: 0.02,
    T_TRAJECTORY_SP: 0.02,
    T_BATTERY: 0.2,
}
# Timestamps are sums of float tick periods: a message due "now" may read a hair early.
_DUE_TOLERANCE_S = 1e-6

CHUNK_BYTES = 64 * 1024
FLUSH_S = 1.0
OFF, ARMED, BOOT_UNTIL_DISARM, BOOT_UNTIL_SHUTDOWN = -1, 0, 1, 2


def _is_message(value: object) -> bool:
    fields: tuple[str, ...] = getattr(type(value), "_fields", ())
    return isinstance(value, tuple) and bool(fields) and fields[0] == "timestamp_s"


class _OpenLog:
    """One log being written. The bus callbacks of a log write only into its own buffers, so a callback
    still running after the close (the bus finishes a publish with the subscribers it started with) writes
    into a dead log, never into the next one."""

    def __init__(self, path: Path, start_s: float, unix_start_us: int | None) -> None:
        self.path = path
        self.tlog_path = path.with_suffix(TLOG_SUFFIX)
        self.start_s = start_s
        self.unix_start_us = unix_start_us
        self.file = open(path, "xb")  # noqa: SIM115 (held open for the flight)
        self.tlog_file: BinaryIO | None = None
        self.buf = bytearray()
        self.tlog_buf = bytearray()
        self.last_flush_s = start_s
        self.unsubscribe: list[Callable[[], None]] = []
        self.mission_ref: object = None  # the mission plan last logged (compared by identity)
        self.encoders: dict[str, Callable[[tuple[Any, ...]], bytes]] = {}
        self.appenders: dict[str, Callable[[bytearray, tuple[Any, ...]], None]] = {}  # the same bytes, for the bus
        # ... and what they pack with, for the bus callbacks that pack in place themselves (None: a string format)
        self.packers: dict[str, tuple[bytes, int, Callable[..., None]] | None] = {}
        self.closed = False

    def unix_us(self, now_s: float) -> int:
        base = self.unix_start_us if self.unix_start_us is not None else round(self.start_s * 1e6)
        return base + round((now_s - self.start_s) * 1e6)

    def flush(self, fsync: bool = False) -> None:
        if self.closed:
            return
        if self.buf:
            self.file.write(self.buf)
            self.buf.clear()
        self.file.flush()
        if self.tlog_buf:
            if self.tlog_file is None:
                self.tlog_file = open(self.tlog_path, "xb")  # noqa: SIM115
            self.tlog_file.write(self.tlog_buf)
            self.tlog_buf.clear()
        if self.tlog_file is not None:
            self.tlog_file.flush()
        if fsync:
            os.fsync(self.file.fileno())
            if self.tlog_file is not None:
                os.fsync(self.tlog_file.fileno())

    def abandon(self) -> None:
        """After a failed write: stop and let go of the files; what is on disk stays readable."""
        for unsubscribe in self.unsubscribe:
            unsubscribe()
        self.unsubscribe = []
        self.closed = True
        for f in (self.file, self.tlog_file):
            if f is not None:
                with contextlib.suppress(OSError):
                    f.close()

    def close(self) -> None:
        for unsubscribe in self.unsubscribe:
            unsubscribe()
        self.unsubscribe = []
        try:
            self.flush(fsync=True)
        finally:
            self.closed = True
            self.file.close()
            if self.tlog_file is not None:
                self.tlog_file.close()


class FlightLogger:
    def __init__(
        self,
        bus: Bus,
        params: Params,
        root: str | Path,
        unix_time_s: Callable[[], float] | None = None,
        info: dict[str, Any] | None = None,
        say: Callable[[str, int], None] | None = None,
        topics: dict[str, type] | None = None,
        chunk_bytes: int = CHUNK_BYTES,
        flush_s: float = FLUSH_S,
        intervals_s: dict[str, float] | None = None,
    ) -> None:
        """``root`` is the log directory (``<state_dir>/log``). ``unix_time_s`` gives UTC (None: unknown,
        logs are named by session). The mission's items (``MissionItem``: seq, command, x_m, y_m, z_m) come from
        ``mission_plan`` on the bus. ``info`` adds or overrides ULog INFO keys: ``{key: value}`` or ``{key: (value,
        ulog_type)}``. ``say(text, severity)`` tells the operator when a log fails. ``intervals_s``: each topic's
        shortest interval between logged messages (default ``INTERVALS_S``; ``{}``: every message)."""
        self.bus = bus
        self.params = params
        self.store = LogStore(root)
        self.unix_time_s = unix_time_s
        self.say = say
        self.topics = dict(TOPICS if topics is None else topics)
        self.intervals_s = dict(INTERVALS_S if intervals_s is None else intervals_s)
        self.chunk_bytes = chunk_bytes
        self.flush_s = flush_s
        self.info = {
            "sys_name": "pyquad",
            "ver_sw": autopilot.__version__,
            "sys_os_name": platform.system(),
            "sys_os_ver": platform.release(),
            "sys_toolchain": platform.python_implementation(),
            "sys_toolchain_ver": platform.python_version(),
            "sys_mcu": platform.machine(),
            "time_ref_utc": (0, "int32_t"),
            **(info or {}),
        }
        self.formats: dict[str, ulog.TopicFormat] = {}
        self.dropped: Counter[str] = Counter()  # messages that could not be encoded, by topic
        self.error = ""  # why the last log failed, "" if none did
        self.logs_written: list[Path] = []
        self._open: _OpenLog | None = None
        self._session: Path | None = None
        self._booted = False
        self._armed = False
        self._tlog = TlogEncoder()
        self._unsubscribe_status = bus.subscribe(T_STATUS, self._on_status)
        bus.subscribe(T_ANNOUNCEMENT, self._on_announcement)
        params.subscribe(self._on_param)

    # --- state ---
    @property
    def path(self) -> Path | None:
        """The log being written, None when not logging."""
        return self._open.path if self._open is not None else None

    @property
    def active(self) -> bool:
        return self._open is not None

    # --- when ---
    def _on_status(self, status: VehicleStatus) -> None:
        mode = int(self.params["SDLOG_MODE"])
        now_s = status.timestamp_s
        was_armed, self._armed = self._armed, bool(status.armed)
        booting, self._booted = not self._booted, True
        log = self._open
        if log is not None:
            if mode == OFF or (was_armed and not self._armed and mode in (ARMED, BOOT_UNTIL_DISARM)):
                self._append(log, self._encode(log, T_STATUS, status))
                self.stop()
                return
            self._check_mission(log, now_s)
            if now_s - log.last_flush_s >= self.flush_s:
                log.buf.extend(ulog.sync())
                self._flush(log, now_s)
            return
        if mode == OFF:
            return
        if (self._armed and not was_armed) or (booting and mode in (BOOT_UNTIL_DISARM, BOOT_UNTIL_SHUTDOWN)):
            self.start(now_s)

    def start(self, now_s: float) -> Path | None:
        """Open a new log now (``now_s`` on the vehicle clock); None if it could not be opened."""
        if self._open is not None:
            self.stop()
        try:
            self._open = log = self._create(now_s)
        except OSError as e:
            self._fail(f"cannot start a log in {self.store.root}: {e}")
            return None
        for name, append in log.appenders.items():
            if name != T_MISSION:  # written by the logger itself, not a bus topic
                log.unsubscribe.append(self.bus.subscribe(name, self._writer(log, name, append, log.packers.get(name))))
        self.logs_written.append(log.path)
        return log.path

    def stop(self) -> Path | None:
        """Close the log being written (everything flushed and fsynced); returns its path."""
        log, self._open = self._open, None
        if log is None:
            return None
        try:
            log.close()
        except OSError as e:
            self._fail(f"{log.path}: {e}")
        return log.path

    def close(self) -> None:
        """The vehicle is shutting down: close the log and stop listening."""
        self.stop()
        self._unsubscribe_status()

    # --- writing ---
    def _create(self, now_s: float) -> _OpenLog:
        utc_s = self.unix_time_s() if self.unix_time_s is not None else None
        utc_s = utc_s if utc_s is not None and math.isfinite(utc_s) and utc_s > 0 else None
        path = self.store.new_path(utc_s, self._session)
        if utc_s is None:
            self._session = path.parent
        path.parent.mkdir(parents=True, exist_ok=True)
        self.store.prune(int(self.params["SDLOG_DIRS_MAX"]), keep=path)
        self._update_formats()
        log = _OpenLog(path, now_s, round(utc_s * 1e6) if utc_s is not None else None)
        try:
            log.file.write(self._definitions(now_s, utc_s))
            for msg_id, fmt in enumerate(self.formats.values()):
                log.file.write(ulog.add_logged(fmt.name, msg_id))
                log.encoders[fmt.name] = fmt.encoder(msg_id)
                log.appenders[fmt.name] = fmt.appender(msg_id)
                log.packers[fmt.name] = fmt.packer(msg_id)
            for name in self.formats:
                latest = self.bus.latest(name)
                if latest is not None:
                    self._append(log, self._encode(log, name, latest))
            self._check_mission(log, now_s)
            log.flush()
        except BaseException:
            log.abandon()
            raise
        return log

    def _update_formats(self) -> None:
        """Formats for every known topic, and for any message topic on the bus nobody told us about."""
        wanted = dict(self.topics)
        for name in self.bus.topics():
            value = self.bus.latest(name)
            if name not in wanted and _is_message(value):
                wanted[name] = type(value)
        for name, message_type in wanted.items():
            if name not in self.formats or self.formats[name].message_type is not message_type:
                try:
                    self.formats[name] = ulog.TopicFormat(name, message_type)
                except (TypeError, ValueError):
                    self.dropped[name] += 1  # a topic whose type cannot be logged

    def _definitions(self, now_s: float, utc_s: float | None) -> bytes:
        out = bytearray(ulog.file_header(round(max(now_s, 0.0) * 1e6)) + ulog.flag_bits())
        values = {**self.info, "utc_start_us": (round(utc_s * 1e6) if utc_s is not None else 0, "uint64_t")}
        for key, value in values.items():
            value, ulog_type = value if isinstance(value, tuple) else (value, None)
            out += ulog.info(key, value, ulog_type)
        for fmt in self.formats.values():
            out += fmt.format_message()
        for spec in self.params.table:
            is_int = spec.type == "INT32"
            out += ulog.parameter(spec.name, self.params[spec.name], is_int)
            out += ulog.parameter_default(spec.name, spec.default, is_int)
        return bytes(out)

    def _encode(self, log: _OpenLog, name: str, message: tuple[Any, ...]) -> bytes:
        encode = log.encoders.get(name)
        if encode is None:
            return b""
        try:
            return encode(message)
        except Exception:
            self.dropped[name] += 1
            return b""

    def _writer(self, log: _OpenLog, name: str, append: Callable[[bytearray, tuple[Any, ...]], None],
                packing: tuple[bytes, int, Callable[..., None]] | None = None) -> Callable[[tuple[Any, ...]], None]:
        buf, limit, dropped = log.buf, self.chunk_bytes, self.dropped
        interval_s = self.intervals_s.get(name, 0.0)
        if packing is not None:
            return self._packing_writer(log, name, append, packing, interval_s)

        def write(message: tuple[Any, ...]) -> None:
            try:
                append(buf, message)
            except Exception:  # a message of another type on this topic: counted, never the loop's problem
                dropped[name] += 1
                return
            if len(buf) >= limit:
                self._flush(log, log.last_flush_s)

        if not interval_s > 0.0:
            return write
        due_s = -math.inf

        def write_at_rate(message: Any) -> None:
            # On a schedule, not "interval since the last one": at 250 Hz ticks a 10 ms interval then logs 100
            # messages a second (every 2nd or 3rd tick), not 83. After a gap (a topic that paused) it starts over.
            # (write's body repeated, not called: eight topics a tick come through here.)
            nonlocal due_s
            t = message.timestamp_s
            if t < due_s - _DUE_TOLERANCE_S:
                return
            due_s += interval_s
            if due_s <= t:
                due_s = t + interval_s
            try:
                append(buf, message)
            except Exception:
                dropped[name] += 1
                return
            if len(buf) >= limit:
                self._flush(log, log.last_flush_s)

        return write_at_rate

    def _packing_writer(self, log: _OpenLog, name: str, append: Callable[[bytearray, tuple[Any, ...]], None],
                        packing: tuple[bytes, int, Callable[..., None]], interval_s: float
                        ) -> Callable[[tuple[Any, ...]], None]:
        """``_writer``'s two writers for a format without strings, with ``append``'s packing written in (the same
        bytes, ``TopicFormat.packer``): eleven messages a tick come through here, and the call a message was a tenth
        of the log's cost. What that packing refuses goes through ``append`` (coerced, or counted as dropped)."""
        buf, limit, dropped = log.buf, self.chunk_bytes, self.dropped
        blank, at, pack_into = packing
        stamp_into, extend, errors = ulog.stamp_us_into, buf.extend, ulog.PACK_ERRORS

        def careful(message: tuple[Any, ...], n: int) -> None:
            del buf[n:]
            try:
                append(buf, message)
            except Exception:  # a message of another type on this topic: counted, never the loop's problem
                dropped[name] += 1

        def write(message: tuple[Any, ...]) -> None:
            n = len(buf)
            extend(blank)
            try:
                args: tuple[Any, ...] = (buf, n + at) + message  # (one tuple: see TopicFormat.appender)
                pack_into(*args)
                stamp_into(buf, n + at, int(message[0] * 1e6 + 0.5))
            except errors:
                careful(message, n)
            if len(buf) >= limit:
                self._flush(log, log.last_flush_s)

        if not interval_s > 0.0:
            return write
        due_s = -math.inf

        def write_at_rate(message: Any) -> None:
            # (the schedule as _writer's write_at_rate; write's body repeated, not called)
            nonlocal due_s
            t = message.timestamp_s
            if t < due_s - _DUE_TOLERANCE_S:
                return
            due_s += interval_s
            if due_s <= t:
                due_s = t + interval_s
            n = len(buf)
            extend(blank)
            try:
                args: tuple[Any, ...] = (buf, n + at) + message
                pack_into(*args)
                stamp_into(buf, n + at, int(message[0] * 1e6 + 0.5))
            except errors:
                careful(message, n)
            if len(buf) >= limit:
                self._flush(log, log.last_flush_s)

        return write_at_rate

    def _append(self, log: _OpenLog, data: bytes) -> None:
        log.buf.extend(data)
        if len(log.buf) >= self.chunk_bytes:
            self._flush(log, log.last_flush_s)

    def _flush(self, log: _OpenLog, now_s: float) -> None:
        if log.closed:
            return
        try:
            log.flush()
            log.last_flush_s = now_s
        except OSError as e:
            if log is self._open:
                self._open = None
            log.abandon()
            self._fail(f"{log.path}: {e}")

    def _fail(self, why: str) -> None:
        self.error = why
        if self.say is not None:
            self.say(f"Logging failed: {why}"[:200], 3)  # MAV_SEVERITY_ERROR

    def _check_mission(self, log: _OpenLog, now_s: float) -> None:
        if T_MISSION not in self.formats:
            return
        items = self.bus.latest(T_MISSION_PLAN)
        if items is None:
            return
        if items is log.mission_ref:
            return
        log.mission_ref = items
        for item in items:
            command = getattr(item.command, "value", item.command)
            waypoint = MissionWaypoint(now_s, item.seq, item.x_m, item.y_m, item.z_m, str(command))
            self._append(log, self._encode(log, T_MISSION, waypoint))

    def _on_param(self, name: str, value: float) -> None:
        log = self._open
        if log is not None:
            self._append(log, ulog.parameter(name, value, self.params.spec(name).type == "INT32"))

    def _on_announcement(self, a: Announcement) -> None:
        # ULog's levels are syslog's, as MAVLink's severities are: '0' emergency .. '7' debug.
        self.log_text(a.timestamp_s, a.text, ulog.EMERGENCY + min(max(a.severity, 0), 7))

    # --- what the MAVLink server adds ---
    def log_text(self, now_s: float, text: str, level: int = ulog.INFO_LEVEL) -> None:
        """A line for the operator (a commander announcement), as a ULog LOGGING message."""
        log = self._open
        if log is not None:
            self._append(log, ulog.logging(level, round(max(now_s, 0.0) * 1e6), text))

    def record_sent(self, packets: Iterable[bytes], now_s: float) -> None:
        """MAVLink packets the vehicle sent, into the .tlog."""
        log = self._open
        if log is not None:
            log.tlog_buf.extend(self._tlog.sent(packets, log.unix_us(now_s)))
            if len(log.tlog_buf) >= self.chunk_bytes:
                self._flush(log, log.last_flush_s)

    def record_received(self, data: bytes, now_s: float, link: Hashable = 0) -> None:
        """Bytes the vehicle received on ``link``; every complete packet goes into the .tlog."""
        log = self._open
        if log is not None:
            log.tlog_buf.extend(self._tlog.received(data, log.unix_us(now_s), link))
