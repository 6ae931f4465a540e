"""Scenario files: a flight written as lines of commands, run headless against the SIL.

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

Conditions for ``wait``: ``mode NAME``, ``landed``, ``airborne``, ``disarmed``, ``armed``, ``mission_done``,
``prearm`` (the pre-arm checks pass). A refused command or a wait that times out stops the run with
an error naming the file and line.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from autopilot.messages import NAN, ManualControl
from autopilot.modes import FlightMode
from autopilot.navigation.mission import Command, Mission, MissionItem
from autopilot.params import ParamError


class ScenarioError(Exception):
    """A scenario that cannot be parsed or did not fly as written; the message names file and line."""


class Step(NamedTuple):
    line: int
    verb: str
    args: tuple[str, ...]


DEFAULT_WAIT_S = 30.0
VERBS = {"arm", "disarm", "takeoff", "land", "rtl", "goto", "mission", "mode", "althold", "sticks", "sleep",
         "wait", "param"}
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


def _floats(step: Step, name: str, words, count: int | None = None) -> list[float]:
    try:
        values = [float(w) for w in words]
    except ValueError:
        raise ScenarioError(f"{name}:{step.line}: {step.verb}: expected numbers, got {' '.join(words)!r}") from None
    if count is not None and len(values) != count:
        raise ScenarioError(f"{name}:{step.line}: {step.verb}: expected {count} numbers, got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise ScenarioError(f"{name}:{step.line}: {step.verb}: numbers must be finite")
    return values


def waypoints_mission(points: list[tuple[float, float, float]]) -> Mission:
    return Mission(MissionItem(i, Command.WAYPOINT, x, y, z) for i, (x, y, z) in enumerate(points))


def run(sil, steps: list[Step], name: str = "<scenario>", log: Callable[[str], None] = lambda s: None) -> None:
    """Fly the steps on a ``Sil``; raises ScenarioError at the first step that fails."""
    v = sil.vehicle
    c = v.commander

    def fail(step: Step, why: str):
        raise ScenarioError(f"{name}:{step.line}: {' '.join((step.verb, *step.args))}: {why}")

    def check(step: Step, result) -> None:
        if not result.ok:
            fail(step, result.reason)

    repeater = _StickRepeater(v)
    for step in steps:
        a = step.args
        log(f"[{sil.now_s:8.2f}s] {step.verb} {' '.join(a)}")
        if step.verb == "arm":
            check(step, c.arm(force=a[:1] == ("force",)))
        elif step.verb == "disarm":
            check(step, c.disarm(force=a[:1] == ("force",)))
        elif step.verb == "takeoff":
            alt = _floats(step, name, a, 1)[0] if a else NAN
            check(step, c.takeoff(alt))
        elif step.verb == "land":
            check(step, c.set_mode(FlightMode.LAND))
        elif step.verb == "rtl":
            check(step, c.set_mode(FlightMode.RTL))
        elif step.verb == "goto":
            x, y, z, *yaw = _floats(step, name, a)
            check(step, c.goto(x, y, z, math.radians(yaw[0]) if yaw else NAN))
        elif step.verb == "mission":
            points = [tuple(_floats(step, name, w.split(","), 3)) for w in a]
            if not points:
                fail(step, "give at least one x,y,z waypoint")
            c.modes[FlightMode.MISSION].set_mission(waypoints_mission(points))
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
            v.set_manual(ManualControl(sil.now_s, r, p, y, t))
            if repeater not in sil.services:
                sil.services.append(repeater)
        elif step.verb == "sleep":
            sil.run_for(_floats(step, name, a, 1)[0])
        elif step.verb == "param":
            if len(a) != 2:
                fail(step, "param NAME VALUE")
            try:
                sil.params.set(a[0], a[1])
            except ParamError as e:
                fail(step, str(e))
        elif step.verb == "wait":
            cond, rest = a[0], a[1:]
            if cond == "mode":
                if not rest:
                    fail(step, "wait mode NAME [timeout]")
                target, rest = rest[0].upper(), rest[1:]
                predicate = lambda t=target: c.mode.name.value == t  # noqa: E731
            else:
                predicate = _CONDITIONS[cond](v)
            timeout = _floats(step, name, rest, 1)[0] if rest else DEFAULT_WAIT_S
            if not sil.run_until(predicate, timeout):
                fail(step, f"not true after {timeout:g} s (mode {c.mode.name.value}, armed {c.armed}, "
                     f"landed {c.landed})")


_CONDITIONS = {
    "landed": lambda v: lambda: v.commander.landed,
    "airborne": lambda v: lambda: not v.commander.landed,
    "disarmed": lambda v: lambda: not v.commander.armed,
    "armed": lambda v: lambda: v.commander.armed,
    "mission_done": lambda v: lambda: v.commander.modes[FlightMode.MISSION].runner.finished,
    "prearm": lambda v: lambda: v.commander.prearm_check().ok,
}


class _StickRepeater:
    """A transmitter repeats its sticks every frame; so does a scenario, until the next ``sticks`` line."""

    def __init__(self, vehicle) -> None:
        self.vehicle = vehicle

    def __call__(self, now_s: float) -> None:
        m = self.vehicle.manual
        if m is not None:
            self.vehicle.set_manual(m._replace(timestamp_s=now_s))
