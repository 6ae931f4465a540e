"""Missions without MAVLink: items, a validated mission, and the runner that walks it.

Positions are local NED in metres (z down); the MAVLink edge converts global frames and MAVLink's
conventions (param 0 = default, lat/lon 0 = here) into these fields before building items, and turns
the runner's ``reached`` events into MISSION_ITEM_REACHED.

What each command uses (NaN = "not given"):

| command          | position                                  | other fields                            |
|------------------|-------------------------------------------|-----------------------------------------|
| WAYPOINT         | x, y, z required                          | hold_time_s, acceptance_radius_m, yaw   |
| TAKEOFF          | z required (the altitude); x, y NaN: here | acceptance_radius_m, yaw                |
| LAND             | x, y: fly there first; NaN: land here     | acceptance_radius_m (for the approach)  |
| RETURN_TO_LAUNCH | none                                      | none                                    |
| LOITER_TIME      | x, y, z, or all NaN: where it is then     | hold_time_s (the loiter time), radius   |
| LOITER_UNLIM     | x, y, z, or all NaN: where it is then     | acceptance_radius_m, yaw                |
| CHANGE_SPEED     | none                                      | speed_m_s required                      |
| DELAY            | none: where it is when the item begins    | hold_time_s (the delay)                 |
| PAYLOAD          | none                                      | none: a camera, gimbal or actuator item |
| JUMP             | none                                      | jump_seq, repeat_count                  |
| ARM_DISARM       | none                                      | arm (True: arm, False: disarm)          |

PAYLOAD items are kept so the mission is the one uploaded (and its numbering the ground station's), and are
passed through in order, each counted reached when the vehicle gets to it: this vehicle carries no payload.
JUMP is PX4's DO_JUMP: when the mission gets to it, it goes on at ``jump_seq`` if it has jumped fewer than
``repeat_count`` times since the mission was loaded or restarted from the beginning, else at the next item. A jump
is never the current item nor reached: the runner resolves it when it moves on (or is told to go to it), as PX4's
navigator does, so MISSION_CURRENT shows where the vehicle is going, and a jump onto a jump is followed too.
ARM_DISARM is passed through like PAYLOAD (the vehicle is already armed while it flies a mission); a disarm
asks the commander to disarm, which it does only on the ground, as PX4's commander refuses a disarm in the air
that is not forced, and a mission's disarm is never forced here: it must not cut the motors in flight.
A RETURN_TO_LAUNCH that is the last item completes the mission when the return begins (PX4 reports the mission
complete then, and MAVSDK waits for it); one with items after it is done once landed.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Iterator, Sequence
from typing import NamedTuple

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.messages import NAN, TrajectorySetpoint, make
from autopilot.navigation.trajectory import Trajectory, Waypoint


class Command(enum.Enum):
    WAYPOINT = "waypoint"
    TAKEOFF = "takeoff"
    LAND = "land"
    RETURN_TO_LAUNCH = "return_to_launch"
    LOITER_TIME = "loiter_time"
    LOITER_UNLIM = "loiter_unlim"
    CHANGE_SPEED = "change_speed"
    DELAY = "delay"
    PAYLOAD = "payload"
    JUMP = "jump"
    ARM_DISARM = "arm_disarm"


class Action(enum.Enum):
    """What the commander should do with the runner's setpoint."""

    FLY = "fly"  # follow the setpoint (position hold on the moving target)
    TAKEOFF = "takeoff"  # follow the setpoint; the vehicle is climbing out
    HOLD = "hold"  # follow the setpoint; it is a point to hold
    LAND = "land"  # run the landing: descend at x, y of the setpoint (z is NaN)
    RTL = "rtl"  # run return-to-launch; the setpoint is all NaN


class MissionItem(NamedTuple):
    """One mission item. Positions local NED (m, z down); NaN means "not given" (see the module table)."""

    seq: int
    command: Command
    x_m: float = NAN
    y_m: float = NAN
    z_m: float = NAN
    hold_time_s: float = 0.0
    acceptance_radius_m: float = NAN  # NaN: the trajectory's NAV_ACC_RAD
    yaw_rad: float = NAN  # NaN: heading free
    speed_m_s: float = NAN  # CHANGE_SPEED only
    # NaN otherwise; PAYLOAD items keep nothing here (the MAVLink edge keeps their wire form)
    jump_seq: int = -1  # JUMP only: the item it goes on at
    repeat_count: int = 0  # JUMP only: how many times it jumps
    arm: bool = False  # ARM_DISARM only: True arms, False disarms


class MissionError(ValueError):
    """A mission that cannot be flown; the message names the offending item."""


_UNPLACED_COMMANDS = (Command.DELAY, Command.PAYLOAD, Command.JUMP, Command.ARM_DISARM)


def _problems(item: MissionItem) -> list[str]:
    """Everything wrong with one item, in words."""
    out: list[str] = []
    cmd = item.command
    xyz = {"x_m": item.x_m, "y_m": item.y_m, "z_m": item.z_m}
    for name, v in xyz.items():
        if math.isinf(v):
            out.append(f"{name} is {v!r}")
    if cmd is Command.WAYPOINT:
        out += [f"{n} must be finite, got {v!r}" for n, v in xyz.items() if math.isnan(v)]
    elif cmd is Command.TAKEOFF:
        if math.isnan(item.z_m):
            out.append("z_m (the take-off altitude, NED) must be finite, got nan")
        if math.isnan(item.x_m) != math.isnan(item.y_m):
            out.append("x_m and y_m must both be given or both be NaN")
    elif cmd is Command.LAND:
        if math.isnan(item.x_m) != math.isnan(item.y_m):
            out.append("x_m and y_m must both be given or both be NaN")
    elif cmd in (Command.LOITER_TIME, Command.LOITER_UNLIM):
        given = [not math.isnan(v) for v in xyz.values()]
        if any(given) and not all(given):
            out.append("x_m, y_m, z_m must all be given or all be NaN")
    elif cmd in _UNPLACED_COMMANDS and any(not math.isnan(v) for v in xyz.values()):
        out.append("x_m, y_m, z_m must be NaN (the item has no position)")
    elif cmd is Command.CHANGE_SPEED and not (math.isfinite(item.speed_m_s) and item.speed_m_s > 0.0):
        out.append(f"speed_m_s must be positive and finite, got {item.speed_m_s!r}")
    if cmd is Command.JUMP and not (isinstance(item.repeat_count, int) and item.repeat_count >= 0):
        out.append(f"repeat_count must be an integer >= 0, got {item.repeat_count!r}")
    if not (math.isfinite(item.hold_time_s) and item.hold_time_s >= 0.0):
        out.append(f"hold_time_s must be finite and >= 0, got {item.hold_time_s!r}")
    r = item.acceptance_radius_m
    if not (math.isnan(r) or (math.isfinite(r) and r > 0.0)):
        out.append(f"acceptance_radius_m must be positive (or NaN for the default), got {r!r}")
    if math.isinf(item.yaw_rad):
        out.append(f"yaw_rad must be finite or NaN, got {item.yaw_rad!r}")
    return out


@mypyc_attr(serializable=True)
class Mission:
    """An immutable, validated sequence of items; ``seq`` runs 0..n-1 in order."""

    def __init__(self, items: Iterable[MissionItem]) -> None:
        self.items: tuple[MissionItem, ...] = tuple(items)
        for index, item in enumerate(self.items):
            if not isinstance(item, MissionItem):
                raise MissionError(f"mission item {index}: not a MissionItem ({type(item).__name__})")
            if not isinstance(item.command, Command):
                raise MissionError(f"mission item {index}: unknown command {item.command!r}")
            if item.seq != index:
                raise MissionError(
                    f"mission item {index} ({item.command.name}) has seq {item.seq}; seq must be {index}"
                )
            problems = _problems(item)
            if item.command is Command.JUMP and not (
                isinstance(item.jump_seq, int) and 0 <= item.jump_seq < len(self.items)
            ):
                problems.append(f"jump_seq {item.jump_seq!r} is not an item of this {len(self.items)}-item mission")
            if problems:
                raise MissionError(f"mission item {index} ({item.command.name}): " + "; ".join(problems))

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, seq: int) -> MissionItem:
        return self.items[seq]

    def __iter__(self) -> Iterator[MissionItem]:
        return iter(self.items)


class MissionStatus(NamedTuple):
    """The runner's answer for this tick."""

    setpoint: TrajectorySetpoint
    action: Action
    seq: int  # the item being executed; -1 with no mission
    reached: tuple[int, ...]  # seqs completed during this update, each reported once
    finished: bool
    disarm: bool = False  # an ARM_DISARM item asked to disarm during this update


# Items one trajectory can fly in a row: waypoints, timed loiters and delays, with speed changes and payload
# items in between (those two act when the vehicle gets to them, between waypoints).
_PATH_COMMANDS = (Command.WAYPOINT, Command.LOITER_TIME, Command.DELAY, Command.CHANGE_SPEED, Command.PAYLOAD,
                  Command.ARM_DISARM)
_BETWEEN = (Command.CHANGE_SPEED, Command.PAYLOAD, Command.ARM_DISARM)

_TRAJ, _LAND, _RTL, _DONE = "traj", "land", "rtl", "done"


@mypyc_attr(serializable=True)
class MissionRunner:
    """Walks a mission, driving ``trajectory``; ``update`` says what to do now.

    Consecutive WAYPOINT / LOITER_TIME / DELAY / CHANGE_SPEED / PAYLOAD items (optionally ended by a
    LOITER_UNLIM) form one trajectory, so corners keep their speed; a CHANGE_SPEED (or PAYLOAD, which does
    nothing) takes effect when the waypoint before it is reached; a DELAY holds where the vehicle then is.
    TAKEOFF climbs along the same algorithm at ``takeoff_speed_m_s`` to the item's altitude
    above the current x, y (and is done at once if already that high and airborne). LAND and
    RETURN_TO_LAUNCH are actions for the commander; the runner counts them done when ``landed``, except a
    last RETURN_TO_LAUNCH, done (and the mission finished) as the return begins.
    CHANGE_SPEED sets the trajectory's cruise speed, which outlives the mission.
    After the last item it holds the last point (or keeps reporting LAND / RTL if that was last).
    """

    def __init__(self, trajectory: Trajectory, takeoff_speed_m_s: float = 1.5) -> None:
        self.trajectory = trajectory
        self.configure(takeoff_speed_m_s)
        self._mission = Mission(())
        self.reset()

    def configure(self, takeoff_speed_m_s: float) -> None:
        if not (math.isfinite(takeoff_speed_m_s) and takeoff_speed_m_s > 0.0):
            raise ValueError(f"takeoff_speed_m_s must be positive, got {takeoff_speed_m_s!r}")
        self.takeoff_speed_m_s = float(takeoff_speed_m_s)

    def load(self, mission: Mission) -> None:
        """Replace the mission and start again from item 0 at the next update."""
        if not isinstance(mission, Mission):
            mission = Mission(mission)
        self._mission = mission
        self.reset()

    def reset(self) -> None:
        """From the beginning, every jump's count back to 0 (PX4 resets them when a mission restarts)."""
        self._jumps: dict[int, int] = {}  # JUMP item seq -> jumps made
        self._disarm = False
        self._begun = False
        self._index = self._resolve(0)
        self._finished = self._index >= len(self._mission) > 0
        self._activity = _DONE
        self._action = Action.HOLD
        self._next_index = 0
        self._seqs: list[int] = []  # trajectory waypoint index -> item seq (empty for an approach)
        self._speed_after: dict[int, list[MissionItem]] = {}
        self._hold: tuple[float, float, float, float] | None = None  # x, y, z, yaw
        self._land_xy = (NAN, NAN)
        self._land_after_traj = False
        self._last_seq = -1

    @property
    def mission(self) -> Mission:
        return self._mission

    @property
    def current_seq(self) -> int:
        if self._finished or not len(self._mission):
            return self._last_seq
        if self._begun and self._activity == _TRAJ and self._seqs:
            return self._seqs[self.trajectory.waypoint_index]
        return self._mission[self._index].seq

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def progress(self) -> tuple[int, int, bool]:
        """(``current_seq``, the mission's item count, ``finished``) in one call: the vehicle compares them every
        tick for MISSION_CURRENT (five calls through the properties and ``len``)."""
        items = self._mission.items
        finished = self._finished
        if finished or not items:
            return (self._last_seq, len(items), finished)
        if self._begun and self._activity == _TRAJ and self._seqs:
            return (self._seqs[self.trajectory.waypoint_index], len(items), finished)
        return (items[self._index].seq, len(items), finished)

    def jumps_made(self, seq: int) -> int:
        """How many times JUMP item ``seq`` has jumped since the mission was loaded or restarted."""
        return self._jumps.get(seq, 0)

    def set_current(self, seq: int) -> None:
        """Jump to item ``seq``; it starts from wherever the vehicle is at the next update. A JUMP item is
        resolved now (counting the jump), as PX4's navigator resolves one set current from outside."""
        if not 0 <= seq < len(self._mission):
            raise ValueError(f"no mission item {seq}: the mission has {len(self._mission)} items")
        index = self._resolve(seq)
        self._begun = False
        if index >= len(self._mission):  # an exhausted jump at the end: the mission is done
            # The last item it shows is the last one there is to fly, never the jump itself.
            self._last_seq = next((it.seq for it in reversed(self._mission.items) if it.command is not Command.JUMP),
                                  -1)
            self._finished = True
            return
        self._index = index
        self._finished = False

    def _resolve(self, index: int) -> int:
        """The item the mission goes on at when it gets to ``index``: jumps followed and counted."""
        items = self._mission.items
        # Each pass either consumes one of a jump's finite repeats or moves past a jump, so this ends.
        while index < len(items) and items[index].command is Command.JUMP:
            item = items[index]
            made = self._jumps.get(item.seq, 0)
            if made < item.repeat_count:
                self._jumps[item.seq] = made + 1
                index = item.jump_seq
            else:
                index += 1
        return index

    def update(self, now_s: float, position: Sequence[float], landed: bool) -> MissionStatus:
        """``position`` NED (m); ``landed`` from the land detector. What to fly now."""
        pos = (float(position[0]), float(position[1]), float(position[2]))
        reached: list[int] = []
        self._disarm = False
        if not len(self._mission):
            self._finished = True
        # Each pass either returns or completes an item and moves to a later one, so this ends.
        while not self._finished:
            if not self._begun:
                self._begin(pos, landed, reached)
            result = self._run(now_s, pos, landed, reached)
            if result is not None:
                return make(MissionStatus, (result[0], result[1], self.current_seq, tuple(reached), False,
                                            self._disarm))
            self._last_seq = self._mission[self._next_index - 1].seq
            self._index, self._begun = self._resolve(self._next_index), False
            if self._index >= len(self._mission):
                self._finished = True
        return self._finished_status(now_s, pos, reached)

    # --- internals ---------------------------------------------------------------------------------

    def _begin(self, pos: tuple[float, float, float], landed: bool, reached: list[int]) -> None:
        self._begun = True
        self._seqs, self._speed_after, self._land_after_traj = [], {}, False
        item = self._mission[self._index]
        self._next_index = self._index + 1
        cmd = item.command
        if cmd in _PATH_COMMANDS or cmd is Command.LOITER_UNLIM:
            self._begin_path(pos, reached)
        elif cmd is Command.TAKEOFF:
            x = pos[0] if math.isnan(item.x_m) else item.x_m
            y = pos[1] if math.isnan(item.y_m) else item.y_m
            if not landed and pos[2] <= item.z_m:
                reached.append(item.seq)
                self._activity = _DONE
                return
            wp = Waypoint(x, y, item.z_m, item.acceptance_radius_m, 0.0, item.yaw_rad, self.takeoff_speed_m_s)
            self.trajectory.start([wp], pos)
            self._seqs = [item.seq]
            self._activity, self._action = _TRAJ, Action.TAKEOFF
        elif cmd is Command.LAND:
            if math.isnan(item.x_m):
                self._land_xy = (pos[0], pos[1])
                self._activity = _LAND
            else:
                # Approach at the current altitude first: descending on a slant is not a landing.
                self.trajectory.start([Waypoint(item.x_m, item.y_m, pos[2], item.acceptance_radius_m)], pos)
                self._land_xy = (item.x_m, item.y_m)
                self._land_after_traj = True
                self._activity, self._action = _TRAJ, Action.FLY
        elif self._index == len(self._mission) - 1:  # RETURN_TO_LAUNCH, last: the return is the mission's end
            reached.append(item.seq)
            self._activity, self._action = _DONE, Action.RTL
        else:  # RETURN_TO_LAUNCH with items after it: done once landed
            self._activity = _RTL

    def _begin_path(self, pos: tuple[float, float, float], reached: list[int]) -> None:
        """Gather the run of path items from the current one into one trajectory."""
        items = self._mission.items
        wps: list[Waypoint] = []
        prev = pos
        j = self._index
        while j < len(items) and (items[j].command in _PATH_COMMANDS or items[j].command is Command.LOITER_UNLIM):
            it = items[j]
            j += 1
            if it.command in _BETWEEN:  # acted on when the waypoint before it is reached
                self._speed_after.setdefault(len(wps) - 1, []).append(it)
                continue
            xyz = prev if math.isnan(it.x_m) else (it.x_m, it.y_m, it.z_m)
            hold = math.inf if it.command is Command.LOITER_UNLIM else it.hold_time_s
            wps.append(Waypoint(xyz[0], xyz[1], xyz[2], it.acceptance_radius_m, hold, it.yaw_rad))
            self._seqs.append(it.seq)
            prev = xyz
            if it.command is Command.LOITER_UNLIM:
                break
        self._next_index = j
        self._apply_speed(-1, reached)
        if wps:
            self.trajectory.start(wps, pos)
            self._activity, self._action = _TRAJ, Action.FLY
        else:
            self._activity = _DONE

    def _apply_speed(self, after_wp: int, reached: list[int]) -> None:
        for item in self._speed_after.pop(after_wp, ()):
            if item.command is Command.CHANGE_SPEED:
                self.trajectory.set_cruise_speed(item.speed_m_s)
            elif item.command is Command.ARM_DISARM and not item.arm:
                self._disarm = True
            reached.append(item.seq)

    def _run(
        self, now_s: float, pos: tuple[float, float, float], landed: bool, reached: list[int]
    ) -> tuple[TrajectorySetpoint, Action] | None:
        """The setpoint and action while the current item runs; None once it is done."""
        if self._activity == _TRAJ:
            sp = self.trajectory.update(pos, now_s)
            for w in self.trajectory.reached:
                if self._seqs:
                    reached.append(self._seqs[w])
                self._apply_speed(w, reached)
            if not self.trajectory.finished:
                action = self._action
                if action is Action.FLY and self.trajectory.holding:
                    action = Action.HOLD
                return sp, action
            self._hold = (sp.x_m, sp.y_m, sp.z_m, sp.yaw_rad)
            if not self._land_after_traj:
                return None
            self._land_after_traj = False
            self._activity = _LAND
        if self._activity == _LAND:
            self._action = Action.LAND
            if landed:
                reached.append(self._mission[self._index].seq)
                return None
            return TrajectorySetpoint(now_s, self._land_xy[0], self._land_xy[1]), Action.LAND
        if self._activity == _RTL:
            self._action = Action.RTL
            if landed:
                reached.append(self._mission[self._index].seq)
                return None
            return TrajectorySetpoint(now_s), Action.RTL
        return None  # _DONE: completed when it began

    def _finished_status(self, now_s: float, pos: tuple[float, float, float], reached: list[int]) -> MissionStatus:
        # make(): every tick once the mission is done (a NamedTuple's own __new__ is a Python frame).
        if self._action is Action.LAND:
            sp = TrajectorySetpoint(now_s, self._land_xy[0], self._land_xy[1])
        elif self._action is Action.RTL:
            sp = TrajectorySetpoint(now_s)
        else:
            if self._hold is None:
                self._hold = (pos[0], pos[1], pos[2], NAN)
            x, y, z, yaw = self._hold
            sp = make(TrajectorySetpoint, (now_s, x, y, z, NAN, NAN, NAN, yaw, NAN, NAN))
            self._action = Action.HOLD
        return make(MissionStatus, (sp, self._action, self._last_seq, tuple(reached), True, self._disarm))
