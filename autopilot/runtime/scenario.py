"""Scenario files: a flight written as lines of commands, run headless against a loop (SIL, HIL).

One command per line; ``#`` starts a comment. Positions are local NED metres (z down: 2.5 m up is
z = -2.5), angles in degrees, times in seconds of simulated time::

    arm                      # [force]
    takeoff 2.5              # [altitude above home]
    wait mode HOLD 20        # wait for a condition, at most 20 s (the default is 30 s)
    goto 2 2 -2.5            # [yaw_deg]: the paper's position hold at a point
    mission 2,2,-2.5 -2,2,-2.5 -2,-2,-2.5   # upload these waypoints and fly them (MISSION mode)
    mode ALTITUDE            # any FlightMode name
    althold on               # the paper's altitude hold in ACRO / STABILIZED
    sticks 0 0 0 0.5         # roll pitch yaw throttle
    sleep 5
    land | rtl | disarm [force]
    param MPC_XY_CRUISE 1.5
    calibrate accel          # or level, mag, baro: the ground calibration, to its end (at most 180 s; the default)
    hands auto               # the simulator's hands (SIL): auto (follow the calibration prompts), off,
                             # side back|front|left|right|up|down, place ROLL PITCH, release

Conditions for ``wait``: ``mode NAME``, ``landed``, ``airborne``, ``disarmed``, ``armed``, ``mission_done``,
``prearm`` (the pre-arm checks pass). A refused command or a wait that times out stops the run with
an error naming the file and line.

The runner sees the vehicle as the MAVLink server does: it asks through the loop's ``commands``
(``VehicleCommands``) and its waits read the loop's ``bus`` (``VehicleStatus``, ``MissionProgress``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, NoReturn

from autopilot.core.geomag import declination_deg
from autopilot.core.messages import NAN, FlightMode, ManualControl, MissionProgress, VehicleStatus
from autopilot.core.params import ParamError
from autopilot.core.topics import T_CALIBRATION, T_MANUAL, T_MISSION_PROGRESS, T_STATUS
from autopilot.navigation.mission import Command, Mission, MissionItem

if TYPE_CHECKING:
    from autopilot.core.bus import Bus
    from autopilot.core.commands import Result, VehicleCommands
    from autopilot.core.messages import CalibrationEvent
    from autopilot.runtime.loop import Loop


class ScenarioError(Exception):
    """A scenario that cannot be parsed or did not fly as written; the message names file and line."""


class Step(NamedTuple):
    line: int
    verb: str
    args: tuple[str, ...]


DEFAULT_WAIT_S = 30.0
VERBS = {"arm", "disarm", "takeoff", "land", "rtl", "goto", "mission", "mode", "althold", "sticks", "sleep",
         "wait", "param", "calibrate", "hands"}
CALIBRATE_S = 180.0
CONDITIONS = {"mode", "landed", "airborne", "disarmed", "armed", "mission_done", "prearm"}


def parse(text: str, name: str = "<scenario>") -> list[Step]:
    steps = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        verb, args = words[0].lower(), tuple(words[1:])
        if verb not in VERBS:
            raise ScenarioError(f"{name}:{lineno}: unknown command {verb!r} (known: {', '.join(sorted(VERBS))})")
        if verb == "wait" and (not args or args[0] not in CONDITIONS):
            raise ScenarioError(f"{name}:{lineno}: wait needs a condition: {', '.join(sorted(CONDITIONS))}")
        steps.append(Step(lineno, verb, args))
    return steps


def load(path: str | Path) -> list[Step]:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ScenarioError(f"{path}: {e.strerror}") from None
    return parse(text, str(path))


def _floats(step: Step, name: str, words: Sequence[str], count: int | None = None) -> list[float]:
    try:
        values = [float(w) for w in words]
    except ValueError:
        raise ScenarioError(f"{name}:{step.line}: {step.verb}: expected numbers, got {' '.join(words)!r}") from None
    if count is not None and len(values) != count:
        raise ScenarioError(f"{name}:{step.line}: {step.verb}: expected {count} numbers, got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise ScenarioError(f"{name}:{step.line}: {step.verb}: numbers must be finite")
    return values


def waypoints_mission(points: Sequence[Sequence[float]]) -> Mission:
    return Mission(MissionItem(i, Command.WAYPOINT, x, y, z) for i, (x, y, z) in enumerate(points))


def run(loop: Loop, steps: list[Step], name: str = "<scenario>",
        log: Callable[[str], None] = lambda s: None) -> None:
    """Fly the steps on a loop (``Sil``, ``HilRunner``: anything with ``bus``, ``commands``, ``params``,
    ``services``, ``now_s``, ``run_for`` and ``run_until``); raises ScenarioError at the first step that fails."""
    c = loop.commands
    bus = loop.bus

    def fail(step: Step, why: str) -> NoReturn:
        raise ScenarioError(f"{name}:{step.line}: {' '.join((step.verb, *step.args))}: {why}")

    def check(step: Step, result: Result) -> None:
        if not result.ok:
            fail(step, result.reason)

    repeater = _StickRepeater(bus, c)
    for step in steps:
        a = step.args
        log(f"[{loop.now_s:8.2f}s] {step.verb} {' '.join(a)}")
        if step.verb == "arm":
            check(step, c.arm(force=a[:1] == ("force",)))
        elif step.verb == "disarm":
            check(step, c.disarm(force=a[:1] == ("force",)))
        elif step.verb == "takeoff":
            alt = _floats(step, name, a, 1)[0] if a else NAN
            check(step, c.takeoff(alt))
        elif step.verb == "land":
            check(step, c.land())
        elif step.verb == "rtl":
            check(step, c.set_mode(FlightMode.RTL))
        elif step.verb == "goto":
            x, y, z, *yaw = _floats(step, name, a)
            check(step, c.goto(x, y, z, math.radians(yaw[0]) if yaw else NAN))
        elif step.verb == "mission":
            points = [tuple(_floats(step, name, w.split(","), 3)) for w in a]
            if not points:
                fail(step, "give at least one x,y,z waypoint")
            check(step, c.set_mission(waypoints_mission(points)))
            check(step, c.set_mode(FlightMode.MISSION))
        elif step.verb == "mode":
            try:
                mode = FlightMode[a[0].upper()] if a else None
            except KeyError:
                mode = None
            if mode is None:
                fail(step, f"name one of {', '.join(m.name for m in FlightMode)}")
            check(step, c.set_mode(mode))
        elif step.verb == "althold":
            check(step, c.set_altitude_hold(a[:1] != ("off",)))
        elif step.verb == "sticks":
            r, p, y, t = _floats(step, name, a, 4)
            check(step, c.set_manual(ManualControl(loop.now_s, r, p, y, t)))
            if repeater not in loop.services:
                loop.services.append(repeater)
        elif step.verb == "sleep":
            loop.run_for(_floats(step, name, a, 1)[0])
        elif step.verb == "param":
            if len(a) != 2:
                fail(step, "param NAME VALUE")
            try:
                loop.params.set(a[0], a[1])
            except ParamError as e:
                fail(step, str(e))
        elif step.verb == "calibrate":
            _calibrate(loop, step, a, fail, check)
        elif step.verb == "hands":
            hands = getattr(loop, "handling", None)
            if hands is None:
                fail(step, "no simulated world to handle the airframe (SIL only)")
            what, rest = (a[0], a[1:]) if a else ("", ())
            if what in ("auto", "off") and not rest:
                check(step, hands.set_auto(what == "auto"))
            elif what == "release" and not rest:
                check(step, hands.release())
            elif what == "side" and len(rest) == 1:
                check(step, hands.place_side(rest[0]))
            elif what == "place":
                roll, pitch = _floats(step, name, rest, 2)
                check(step, hands.place(roll, pitch))
            else:
                fail(step, "hands auto | off | release | side NAME | place ROLL PITCH")
        elif step.verb == "wait":
            cond, rest = a[0], a[1:]
            if cond == "mode":
                if not rest:
                    fail(step, "wait mode NAME [timeout]")
                target, rest = rest[0].upper(), rest[1:]
                predicate = _mode_is(bus, target)
            else:
                predicate = _CONDITIONS[cond](bus)
            timeout = _floats(step, name, rest, 1)[0] if rest else DEFAULT_WAIT_S
            if not loop.run_until(predicate, timeout):
                s = _status(bus)
                fail(step, f"not true after {timeout:g} s (mode {s.mode}, armed {s.armed}, landed {s.landed})")


def _calibrate(loop: Loop, step: Step, a: tuple[str, ...], fail: Callable[[Step, str], NoReturn],
               check: Callable[[Step, Result], None]) -> None:
    if not a or a[0] not in ("accel", "level", "mag", "baro") or len(a) > 2:
        fail(step, "calibrate accel | level | mag | baro [timeout]")
    timeout = float(a[1]) if len(a) == 2 else CALIBRATE_S
    events: list[CalibrationEvent] = []
    unsubscribe = loop.bus.subscribe(T_CALIBRATION, events.append)
    try:
        c = loop.commands
        origin = getattr(loop, "origin", None)  # the declination there, its altitude, as the MAVLink edge has them
        if a[0] == "mag":
            check(step, c.start_mag_calibration(NAN if origin is None else declination_deg(origin[0], origin[1])))
        elif a[0] == "baro":
            check(step, c.start_baro_calibration(NAN if origin is None else origin[2]))
        else:
            check(step, c.start_accel_calibration() if a[0] == "accel" else c.start_level_calibration())
        ended = lambda: bool(events) and events[-1].kind in ("done", "failed", "cancelled")  # noqa: E731
        if not loop.run_until(ended, timeout):
            c.cancel_calibration()
            fail(step, f"not done after {timeout:g} s (last: {events[-1].kind if events else 'nothing'})")
        if events[-1].kind != "done":
            fail(step, f"{events[-1].kind}: {events[-1].detail}")
    finally:
        unsubscribe()


def _status(bus: Bus) -> VehicleStatus:
    status: VehicleStatus = bus.latest(T_STATUS)  # (the bus is Any: one type a topic)
    return status


def _mission(bus: Bus) -> MissionProgress:
    progress: MissionProgress = bus.latest(T_MISSION_PROGRESS)
    return progress


def _mode_is(bus: Bus, mode: str) -> Callable[[], bool]:
    return lambda: _status(bus).mode == mode


# Each reads what the vehicle published last: its state as of the latest tick (or request).
_CONDITIONS: dict[str, Callable[[Bus], Callable[[], bool]]] = {
    "landed": lambda bus: lambda: _status(bus).landed,
    "airborne": lambda bus: lambda: not _status(bus).landed,
    "disarmed": lambda bus: lambda: not _status(bus).armed,
    "armed": lambda bus: lambda: _status(bus).armed,
    "mission_done": lambda bus: lambda: _mission(bus).finished,
    "prearm": lambda bus: lambda: _status(bus).prearm_ok,
}


class _StickRepeater:
    """A transmitter repeats its sticks every frame; so does a scenario, until the next ``sticks`` line (or
    whatever stick input came last, as the vehicle published it)."""

    def __init__(self, bus: Bus, commands: VehicleCommands) -> None:
        self.bus = bus
        self.commands = commands

    def __call__(self, now_s: float) -> None:
        m = self.bus.latest(T_MANUAL)
        if m is not None:
            self.commands.set_manual(m._replace(timestamp_s=now_s))
