"""MAV_CMD_PREFLIGHT_CALIBRATION for the gyroscope, the accelerometer (six sides) and the level horizon, answered as
PX4's commander answers it, so that QGroundControl's sensor page and MAVSDK's calibration plugin
(``calibrate_gyro()``, ``calibrate_accelerometer()``, ``calibrate_level_horizon()``) can run them.

PX4's protocol: the command is ACKed at once, then the calibration reports in STATUSTEXT lines that both
clients read by their text alone (PX4's calibration_messages.h; MAVSDK and QGroundControl ignore the
severity, which is PX4's: INFO while it goes, CRITICAL when it ends badly)::

    [cal] calibration started: 2 gyro    (INFO; the 2 is the protocol version both clients check)
    [cal] progress <n>                   (INFO; n = 0, 10, ... 100 as the still window fills; never less)
    [cal] calibration done: gyro         (INFO)
    [cal] motion, retrying..             (CRITICAL; the window restarted; at most once a second)
    [cal] calibration failed: <why>      (CRITICAL; motion detected, vehicle armed, reading sensor)
    [cal] calibration cancelled          (CRITICAL; an all-zero PREFLIGHT_CALIBRATION while one runs)

The work is the vehicle's own start-up calibration (estimation/gyro_cal.py), asked for through
``VehicleCommands.start_gyro_calibration`` with CAL_GYRO_TIME and CAL_GYRO_MAXDEV as they are now: it averages
a new still window, and its progress (done, windows restarted) is the ``EstimatorStatus`` on the bus.
Meanwhile the old bias stays applied (the attitude does not jump), pre-arm fails ("gyro calibrating")
and the heartbeat says CALIBRATING, as PX4's ``calibration_enabled`` does. A failed or cancelled
calibration puts the previous result back (``cancel_gyro_calibration``), as PX4 keeps its old CAL_GYRO
offsets; if there was none (the start-up calibration had not finished) the vehicle goes on collecting as at
start-up.

One COMMAND_ACK per command. Parameters are read as PX4 reads them, truncated to integers; NaN is "not
set" (MAVSDK sends NaN for the ones it leaves out). param1 = 1 starts (ACCEPTED); all seven 0 cancels
(ACCEPTED; silently when nothing runs, as PX4); while armed: TEMPORARILY_REJECTED (PX4's) with a
STATUSTEXT; a second start while one runs: TEMPORARILY_REJECTED (PX4's commander while its calibration
worker is busy), said in the worker's words. Every other calibration is UNSUPPORTED
with a STATUSTEXT naming it, and nothing changes: RC
(param4 1, trim 2), quick accelerometer (param5 4), airspeed (param6 1 or 2), ESC (param7 1), temperature
(param1, 5 or 7 = 3).

The accelerometer (param5 1) and the level horizon (param5 2) are run by the vehicle itself
(``VehicleCommands.start_accel_calibration`` / ``start_level_calibration``, the work in
estimation/accel_cal.py); each step it takes comes on the bus (``CalibrationEvent``) and is said here in PX4's
words (``ground_text``)::

    [cal] calibration started: 2 accel
    [cal] pending: back front left right up down     [cal] hold vehicle still on a pending side
    [cal] detected rest position, hold still...       [cal] detected motion, hold still...
    [cal] <side> orientation detected                 [cal] Hold still, measuring <side> side
    [cal] <side> side result: [x y z]                 [cal] progress <17 a side>
    [cal] <side> side done, rotate to a different side
    [cal] <side> side already completed               [cal] calibration done: accel
    [cal] calibration started: 2 level  ...  [cal] progress <n>  ...  [cal] calibration done: level

The barometer (param3 1): three seconds of pressure and GNSS altitude on the ground, PX4's "[cal] calibration
started: 2 baro" ... "done: baro" (or "failed: GPS required for baro cal"), CAL_BARO0_OFF. The magnetometer
(param2 1) likewise, with PX4's "[cal] Rotate vehicle around the detected orientation" and
"[cal] Continue rotation for <side> <s> s" on each side; at its end ATT_MAG_DECL is the origin's declination
(``autopilot.core.geomag``). Refused as the gyro's (armed, busy); the all-zero cancel ends them too ("[cal]
calibration cancelled").

No clock of its own: the state machine moves only in ``tick(now_s)`` (the loop's time); the command
handler only decides the answer, so the ACK goes out before the first "[cal]" line, as PX4 sends them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.commands import VehicleCommands
from autopilot.core.frames import GeoOrigin
from autopilot.core.geomag import declination_deg
from autopilot.core.topics import T_CALIBRATION
from autopilot.mavlink.services.commands import Answer, Command
from autopilot.mavlink.services.statustext import CRITICAL, INFO
from autopilot.mavlink.state import VehicleState

if TYPE_CHECKING:
    from autopilot.core.messages import CalibrationEvent
    from autopilot.core.params import Params

M = mavlink

STARTED = "[cal] calibration started: 2 gyro"
PROGRESS = "[cal] progress <{}>"
DONE = "[cal] calibration done: gyro"
RETRYING = "[cal] motion, retrying.."
FAILED = "[cal] calibration failed: {}"
CANCELLED = "[cal] calibration cancelled"

MAX_TRIES = 20  # windows spoilt by motion before giving up: PX4's gyro calibration's 20 tries
# With no result this long after the window should have closed, the samples have stopped (PX4's
# "reading sensor" failure, after a second without data).
SENSOR_TIMEOUT_S = 2.0
# A bump spoils a window within a few samples, so retries can come every 50 ms: say so once a second at
# most (QGroundControl speaks CRITICAL texts aloud).
RETRY_TEXT_S = 1.0

_IDLE, _STARTING, _RUNNING = "idle", "starting", "running"

# What PX4 would calibrate for a request that is not the gyro's: (param index, values, name).
_OTHERS = (
    (0, (3,), "Temperature"), (4, (3,), "Temperature"), (6, (3,), "Temperature"),
    (3, (1, 2), "RC"),
    (4, (4,), "Quick accelerometer"), (5, (1, 2), "Airspeed"), (6, (1,), "ESC"),
)
# The ground calibrations the vehicle runs itself (param5): 1 accelerometer six sides, 2 level horizon; and the
# magnetometer (param2 1).
_GROUND: dict[int | None, str] = {1: "accel", 2: "level"}  # (keys: the flags, Nones refused before)


def ground_text(event: CalibrationEvent) -> list[tuple[str, int]]:
    """PX4's "[cal]" lines (and severities) for one step of a ground calibration (``CalibrationEvent``), as
    PX4's calibration_routines.cpp and accelerometer_calibration.cpp word them."""
    line = _ground_line(event)
    if line is None:  # (pending and rotate always have a line)
        return []
    if event.kind == "pending":
        return [line, ("[cal] hold vehicle still on a pending side", INFO)]
    if event.kind == "rotate":
        return [line, (f"[cal] Continue rotation for {event.side} {event.detail} s", INFO)]
    return [line]


def _ground_line(event: CalibrationEvent) -> tuple[str, int] | None:
    k, side = event.kind, event.side
    if k == "started":
        return f"[cal] calibration started: 2 {event.sensor}", INFO
    if k == "pending":
        return "[cal] pending: " + " ".join(event.sides), INFO
    if k == "measured":
        return f"[cal] {side} side result: {event.detail}", INFO
    if k == "still":
        return "[cal] detected rest position, hold still...", INFO
    if k == "motion":
        return "[cal] detected motion, hold still...", INFO
    if k == "detected":
        return f"[cal] {side} orientation detected", INFO
    if k == "rotate":
        return "[cal] Rotate vehicle around the detected orientation", INFO
    if k == "already":
        return f"[cal] {side} side already completed", INFO
    if k == "measuring":
        return f"[cal] Hold still, measuring {side} side", INFO
    if k == "side_done":
        return f"[cal] {side} side done, rotate to a different side", INFO
    if k == "progress":
        return PROGRESS.format(event.progress), INFO
    if k == "done":
        return f"[cal] calibration done: {event.sensor}", INFO
    if k == "failed":
        return FAILED.format(event.detail), CRITICAL
    if k == "cancelled":
        return CANCELLED, CRITICAL
    return None


def _flag(value: float) -> int | None:
    """PX4's (int) cast of a parameter: truncation; NaN means not set (0); infinity is no number (None)."""
    if math.isnan(value):
        return 0
    return int(value) if math.isfinite(value) else None


class GyroCalibrationService:
    handles: tuple[str, ...] = ()  # commands reach it through the command service's table

    def __init__(self, state: VehicleState, commands: VehicleCommands, params: Params,
                 say: Callable[[str, int], None], origin: GeoOrigin | None = None) -> None:
        self.state = state
        self.origin = origin  # where the magnetometer calibration looks the declination up
        self.commands = commands
        self.params = params
        self._say = say
        self._phase = _IDLE
        self._cancel = False
        self._duration_s = 0.0  # the window asked for
        self._window_s = 0.0
        self._restarts = 0
        self._tries = 0
        self._retry_said_s = -math.inf
        self._progress = 0
        # the vehicle's ground-calibration steps, said at the next tick
        self._ground_events: list[CalibrationEvent] = []
        self._unsubscribe = state.bus.subscribe(T_CALIBRATION, self._ground_events.append)

    @property
    def running(self) -> bool:
        return self._phase is not _IDLE or bool(self.state.estimator.ground_calibration)

    def close(self) -> None:
        self._unsubscribe()

    def command_handlers(self) -> dict[int, Callable[[Command], Answer]]:
        return {M.MAV_CMD_PREFLIGHT_CALIBRATION: self.preflight_calibration}

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        pass

    # --- the command: decides the answer, leaves the work to tick ---
    def preflight_calibration(self, cmd: Command) -> Answer:
        flags = [_flag(v) for v in cmd.params]
        if None in flags:
            i = flags.index(None)
            return Answer(M.MAV_RESULT_DENIED, f"PREFLIGHT_CALIBRATION: param{i + 1} must be a number")
        cancel = not any(flags)
        ground = _GROUND.get(flags[4]) if flags[0] == 0 and not any(flags[1:4]) and not any(flags[5:]) else None
        if flags[1] == 1 and not flags[0] and not any(flags[2:]):
            ground = "mag"
        if flags[2] == 1 and not any(flags[:2]) and not any(flags[3:]):
            ground = "baro"
        if ground is not None:
            return self._start_ground(ground)
        if flags[0] != 1 and not cancel:
            name = next((n for i, values, n in _OTHERS if flags[i] in values), None)
            if name is None:
                return Answer(M.MAV_RESULT_UNSUPPORTED, "PREFLIGHT_CALIBRATION: no such calibration")
            return Answer(M.MAV_RESULT_UNSUPPORTED, f"{name} calibration not supported: gyro only")
        if self.state.armed:
            return Answer(M.MAV_RESULT_TEMPORARILY_REJECTED, "Calibration denied: vehicle is armed")
        if cancel:
            # Nothing running: PX4 accepts it without a word (it ends an RC calibration, had one run).
            self._cancel = self._phase is not _IDLE
            if self.state.estimator.ground_calibration:
                self.commands.cancel_calibration()  # its "[cal] calibration cancelled" comes as its last step
            return Answer(M.MAV_RESULT_ACCEPTED)
        if self.running:
            return Answer(M.MAV_RESULT_TEMPORARILY_REJECTED,
                          f"command denied during calibration: {M.MAV_CMD_PREFLIGHT_CALIBRATION}")
        self._phase = _STARTING
        self._cancel = False
        return Answer(M.MAV_RESULT_ACCEPTED)

    def _start_ground(self, sensor: str) -> Answer:
        """Accelerometer or level horizon: the vehicle runs it (``VehicleCommands``); its steps come on the bus."""
        if self.state.armed:
            return Answer(M.MAV_RESULT_TEMPORARILY_REJECTED, "Calibration denied: vehicle is armed")
        if self.running:
            return Answer(M.MAV_RESULT_TEMPORARILY_REJECTED,
                          f"command denied during calibration: {M.MAV_CMD_PREFLIGHT_CALIBRATION}")
        if sensor == "accel":
            result = self.commands.start_accel_calibration()
        elif sensor == "level":
            result = self.commands.start_level_calibration()
        elif sensor == "baro":  # the GNSS altitude is the local z under the origin's altitude
            result = self.commands.start_baro_calibration(math.nan if self.origin is None else self.origin.alt_m)
        else:  # the declination at the origin, from the world magnetic model, as PX4 looks it up at its position
            o = self.origin
            result = self.commands.start_mag_calibration(math.nan if o is None else declination_deg(o.lat_deg,
                                                                                                    o.lon_deg))
        if not result.ok:
            return Answer(M.MAV_RESULT_TEMPORARILY_REJECTED if result.temporary else M.MAV_RESULT_DENIED,
                          result.reason)
        return Answer(M.MAV_RESULT_ACCEPTED)

    # --- the state machine ---
    def tick(self, now_s: float) -> None:
        if self._ground_events:
            events, self._ground_events[:] = list(self._ground_events), []
            for event in events:
                for text, severity in ground_text(event):
                    self._say(text, severity)
        if self._phase is _IDLE:
            return
        if self._phase is _STARTING:
            self._start(now_s)
            return
        cal = self.state.estimator
        if self._cancel:
            self._say(CANCELLED, CRITICAL)
            self._finish(restore=True)
        elif self.state.armed:
            self._fail("vehicle armed")  # forced: arming is refused while the calibration runs
        elif cal.gyro_calibrated:
            self._announce(100)
            self._say(DONE, INFO)
            self._finish(restore=False)
        elif cal.gyro_cal_restarts != self._restarts:
            self._tries += cal.gyro_cal_restarts - self._restarts
            self._restarts = cal.gyro_cal_restarts
            if self._tries >= MAX_TRIES:
                self._fail("motion detected")
            else:
                if now_s - self._retry_said_s >= RETRY_TEXT_S:
                    self._say(RETRYING, CRITICAL)
                    self._retry_said_s = now_s
                self._window_s = now_s  # the progress said holds until the new window passes it
        elif now_s - self._window_s > self._duration_s + SENSOR_TIMEOUT_S:
            self._fail("reading sensor")
        elif self._duration_s > 0.0:
            # Ninety at most: a hundred is for the window actually closing (the IMU's clock, not this one).
            self._announce(min(90, 10 * int(10.0 * (now_s - self._window_s) / self._duration_s)))

    def _start(self, now_s: float) -> None:
        p = self.params
        # As PX4, today's parameters, not start-up's; a negative time is no window (the calibration's own rule).
        self._duration_s = max(0.0, float(p["CAL_GYRO_TIME"]))
        result = self.commands.start_gyro_calibration(self._duration_s, p["CAL_GYRO_MAXDEV"])
        if not result.ok:
            self._say(FAILED.format(result.reason), CRITICAL)
            self._phase = _IDLE
            return
        self._restarts = self.state.estimator.gyro_cal_restarts
        self._tries = 0
        self._retry_said_s = -math.inf
        self._window_s = now_s
        self._phase = _RUNNING
        self._say(STARTED, INFO)
        self._progress = -1
        self._announce(0)

    def _announce(self, progress: int) -> None:
        if progress > self._progress:
            self._progress = progress
            self._say(PROGRESS.format(progress), INFO)

    def _fail(self, why: str) -> None:
        self._say(FAILED.format(why), CRITICAL)
        self._finish(restore=True)

    def _finish(self, restore: bool) -> None:
        if restore:
            self.commands.cancel_gyro_calibration()  # the previous result back, as PX4 keeps its old offsets
        self._cancel = False
        self._phase = _IDLE
