"""``python -m tools.fault_campaign --seeds 0:3 [--out FILE] [--jobs N]``: every failure the SIL models, injected at
every phase of the paper's square, in lockstep SIL; one row per flight, and whether the safety bound held.

The flight is ``tools/scenarios/square.txt`` run by the scenario runner, with a 3 s hover in HOLD after the take-off
(as the paper's experiments settle before the square). The offboard phase replaces the mission by a companion
computer streaming the square's first leg (a position moving north at 1 m/s, with its velocity feed-forward).
A failure (``Sil.failures.inject``, what MAV_CMD_INJECT_FAILURE does) begins at:

    takeoff   the take-off climb, at half its 2.5 m
    hover     1.5 s into the hover in HOLD
    mission   3 s into the mission (the second leg, at cruise speed)
    offboard  1.5 s into the offboard leg (at 1 m/s)
    landing   1 s into LAND (about 1.8 m up, descending)

and lasts to the end. The flight then goes on (scenario steps that a failsafe makes impossible are dropped) until
the vehicle is disarmed, or 40 s after the failure, or it is beyond any bound (a fly-away is cut short).

The bound, from the physics of this vehicle (``BOUND``):

* horizontal: 15 m from where the failure began. A failure is caught within the position timeout (0.5 s) or the
  rejection timeout (EST_REJ_TOUT, 1 s); at the 2 m/s cruise that is 2 m, then about 1 m to stop (2 m/s braked
  at ~2 m/s^2). A landing without position then descends blind, level by the attitude filter alone: a 1 degree
  attitude error is 0.17 m/s^2 sideways, 0.5 a t^2 = 2-4 m over the 5-7 s of a blind descent from 2.5-7.5 m.
  That is 5-7 m; 15 m leaves room for wind and an estimate that was already off when it was declared failed.
  A motor stuck or slow is judged failed by the motor failure detector within 1-4 s of the trim it leaves (the rate
  loop's integrals, FD_MOT_TRIM), while the other three still hold the attitude (1-2 m of drift); yaw is then given
  up and it lands at MPC_LAND_SPEED holding its position, tilt within FD_MOT_TILT: the same 15 m holds. A motor off
  is judged within 28-32 ms (control/motor_failure.MotorOffDetector) and flown down level on the two rotors left with
  yaw let go (control/reduced_attitude.py): 0.1-3.7 m from where it failed. Its touchdown cannot be held to the
  bound below by any controller on this quad: two rotors give 12 N against 14.7 N of weight (1.8 m/s^2 down: 3.0 m/s
  after a 2.5 m fall even if caught at once), the third can be used only once the yaw spin couples the axes (it
  builds at ~2 rad/s^2, too slowly for 2.5 m), and what the failed motor's opposite turned the vehicle by before
  the detection no rotor can take back: 3.0-4.3 m/s measured (tests/sil/test_fault_campaign.py, UNBOUNDED).
* vertical: never above the failure altitude + 5 m (a wrong altitude reading caught within 1.5 s at the 3 m/s climb
  limit is 4.5 m).
* touchdown: no ground contact faster than 3 m/s (a drop from 0.46 m, what a small quad's legs take; a normal
  landing touches at MPC_LAND_SPEED, 0.7 m/s, a blind one at 1-2 m/s).
* telling: whenever the vehicle did not fly on as planned, an announcement (STATUSTEXT to the ground station) other
  than the injection's own echo said so.

Outcomes: ``landed`` (down and disarmed by a failsafe or a detector), ``flew on`` (the square finished as planned),
``holding`` (armed in the air at the end, in HOLD or LAND), ``crashed`` (a touchdown faster than the bound, or the
motors cut in the air), ``fly-away`` (still armed beyond the bound).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

from autopilot.core import failures as F
from autopilot.core.messages import FlightMode, TrajectorySetpoint
from autopilot.core.topics import T_ANNOUNCEMENT, T_STATUS
from autopilot.runtime import scenario
from autopilot.runtime.sil import Sil

SQUARE = Path(__file__).resolve().parent / "scenarios" / "square.txt"
PHASES = ("takeoff", "hover", "mission", "offboard", "landing")
SENSOR_KINDS = (F.OFF, F.STUCK, F.GARBAGE, F.WRONG, F.SLOW, F.DELAYED, F.INTERMITTENT)
# (profile, unit, instance, kinds): the position sensor is motion capture (PX4's vision) or GPS.
CASES = (
    ("mocap", F.UNIT_GYRO, 0, SENSOR_KINDS),
    ("mocap", F.UNIT_ACCEL, 0, SENSOR_KINDS),
    ("mocap", F.UNIT_MAG, 0, SENSOR_KINDS),
    ("mocap", F.UNIT_BARO, 0, SENSOR_KINDS),
    ("mocap", F.UNIT_VIO, 0, tuple(k for k in SENSOR_KINDS if k != F.GARBAGE)),
    ("gps", F.UNIT_GPS, 0, tuple(k for k in SENSOR_KINDS if k != F.GARBAGE)),
    ("mocap", F.UNIT_MOTOR, 1, (F.OFF, F.STUCK, F.WRONG, F.SLOW)),
    ("mocap", F.UNIT_BATTERY, 0, (F.OFF, F.STUCK, F.WRONG)),
)
ALT_M = 2.5
HOVER_S = 3.0
OBSERVE_S = 40.0


@dataclass(frozen=True)
class Bound:
    horizontal_m: float = 15.0
    above_failure_m: float = 5.0
    touchdown_m_s: float = 3.0


BOUND = Bound()


@dataclass
class Row:
    profile: str
    unit: str
    kind: str
    phase: str
    seed: int
    outcome: str = ""
    max_horizontal_m: float = 0.0
    failure_alt_m: float = math.nan
    max_alt_m: float = 0.0
    touchdown_m_s: float = math.nan  # the fastest ground contact after the failure (NaN: none)
    failsafe_s: float = math.nan  # from the failure to the first failsafe or failure announcement
    disarmed_s: float = math.nan  # from the failure to the disarm (NaN: still armed at the end)
    max_tilt_deg: float = 0.0  # the largest tilt after the failure (truth)
    told: list[str] = field(default_factory=list)
    injected: bool = False
    within_bound: bool = False
    why: str = ""  # which bound was broken

    @property
    def label(self) -> str:
        return f"{self.unit} {self.kind}"


def _alerts(texts: list[str]) -> list[str]:
    """What the ground station was told about the failure: not the injection's echo, mode changes or arming."""
    skip = ("Failure injection", "Mode ", "Armed", "Home set")
    return [t for t in texts if not t.startswith(skip)]


def _is_alert(text: str) -> bool:
    return text.startswith(("Failsafe", "Inflight", "Preflight", "Battery"))


class _Watch:
    """Every tick after the failure: the farthest point, the highest, ground contacts and what was said."""

    def __init__(self, sil: Sil, row: Row) -> None:
        self.sil, self.row = sil, row
        self.t0 = math.nan
        self.x0 = self.y0 = 0.0
        self.prev = None
        self.texts: list[tuple[float, str]] = []
        self.cut_in_air = False
        sil.bus.subscribe(T_ANNOUNCEMENT, self._said)

    def start(self) -> None:
        t = self.sil.truth
        self.t0, self.x0, self.y0 = self.sil.now_s, t.x_m, t.y_m
        self.row.failure_alt_m = self.row.max_alt_m = -t.z_m
        self.prev = t
        self.row.injected = True

    def _said(self, a) -> None:
        if math.isfinite(self.t0):
            self.texts.append((a.timestamp_s - self.t0, a.text))
            if a.text.startswith("Failsafe: attitude failure") and not self.sil.truth.on_ground:
                self.cut_in_air = True

    def __call__(self, now_s: float) -> None:
        if not math.isfinite(self.t0):
            return
        t, r = self.sil.truth, self.row
        r.max_horizontal_m = max(r.max_horizontal_m, math.hypot(t.x_m - self.x0, t.y_m - self.y0))
        r.max_alt_m = max(r.max_alt_m, -t.z_m)
        if not t.on_ground:
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(t.roll_rad) * math.cos(t.pitch_rad)))))
            r.max_tilt_deg = max(r.max_tilt_deg, tilt)
        if math.isnan(r.disarmed_s) and not self.sil.vehicle.commander.armed:
            r.disarmed_s = now_s - self.t0
        p = self.prev
        if t.on_ground and p is not None and not p.on_ground:
            v = math.sqrt(p.vx_m_s ** 2 + p.vy_m_s ** 2 + p.vz_m_s ** 2)
            r.touchdown_m_s = v if math.isnan(r.touchdown_m_s) else max(r.touchdown_m_s, v)
        self.prev = t

    def beyond(self) -> bool:
        r = self.row
        return r.max_horizontal_m > 3 * BOUND.horizontal_m or r.max_alt_m > r.failure_alt_m + 3 * BOUND.above_failure_m


class _Offboard:
    """The companion computer: the square's first leg, a position moving north at 1 m/s, streamed every tick."""

    SPEED_M_S = 1.0
    LEG_M = 4.0

    def __init__(self, sil: Sil) -> None:
        lp = sil.vehicle.local_position
        self.mode = sil.vehicle.commander.modes[FlightMode.OFFBOARD]
        self.t0, self.x0, self.y0, self.z0 = sil.now_s, lp.x_m, lp.y_m, -ALT_M
        self.yaw = sil.vehicle.attitude.yaw_rad
        self(sil.now_s)

    def __call__(self, now_s: float) -> None:
        d = min(self.SPEED_M_S * (now_s - self.t0), self.LEG_M)
        v = self.SPEED_M_S if d < self.LEG_M else 0.0
        self.mode.set_setpoint(TrajectorySetpoint(now_s, self.x0 + d, self.y0, self.z0, v, 0.0, 0.0, self.yaw), now_s)


def _steps():
    steps = scenario.load(SQUARE)
    i = next(i for i, s in enumerate(steps) if s.verb == "wait" and s.args[:2] == ("mode", "HOLD"))
    hover = scenario.Step(steps[i].line, "sleep", (str(HOVER_S),))
    j = next(k for k, s in enumerate(steps) if s.verb == "land")
    return steps[: i + 1] + [hover], steps[i + 1: j], steps[j:]


def fly(profile: str, unit: int, instance: int, kind: int, phase: str, seed: int) -> Row:
    """One flight of the square with one failure injected at ``phase``."""
    row = Row(profile, F.UNIT_NAMES[unit] + (f" {instance}" if instance else ""), F.KIND_NAMES[kind], phase, seed)
    sil = Sil(seed=seed, position_profile=profile)
    sil.params.set("SYS_FAILURE_EN", 1)
    # The weak/stuck motor detector (FD_ACT_EN 2; the default, 1, finds a motor off only) is off by default, as a CG
    # 2 cm off trips it at take-off; the campaign flies the nominal airframe, on which it is meant to be turned on.
    sil.params.set("FD_ACT_EN", 2)
    watch = _Watch(sil, row)
    sil.services.append(watch)
    c = sil.vehicle.commander
    phase_start = [math.nan]

    def mode_is(mode: FlightMode) -> bool:
        return c.mode.name is mode

    def trigger(now_s: float) -> None:
        if row.injected:
            return
        if phase == "takeoff":
            due = mode_is(FlightMode.TAKEOFF) and -sil.truth.z_m >= 0.5 * ALT_M
        else:
            mode, after = {"hover": (FlightMode.HOLD, 1.5), "mission": (FlightMode.MISSION, 3.0),
                           "offboard": (FlightMode.OFFBOARD, 1.5), "landing": (FlightMode.LAND, 1.0)}[phase]
            if not mode_is(mode) or not c.armed:
                phase_start[0] = math.nan
                return
            if math.isnan(phase_start[0]):
                phase_start[0] = now_s
            due = now_s - phase_start[0] >= after - 1e-9
        if due:
            result = sil.failures.inject(unit, kind, instance)
            if not result.ok:
                raise RuntimeError(result.reason)
            watch.start()

    sil.services.insert(0, trigger)
    start, middle, end = _steps()
    planned = False
    try:
        scenario.run(sil, start, str(SQUARE))
        if phase == "offboard":
            sil.services.append(_Offboard(sil))
            if not c.set_mode(FlightMode.OFFBOARD).ok:
                raise scenario.ScenarioError("offboard refused")
            sil.run_until(lambda: not mode_is(FlightMode.OFFBOARD), _Offboard.LEG_M / _Offboard.SPEED_M_S + 2.0)
            if not mode_is(FlightMode.OFFBOARD):
                raise scenario.ScenarioError("left offboard")
        else:
            scenario.run(sil, middle, str(SQUARE))
        scenario.run(sil, end, str(SQUARE))
        planned = True
    except scenario.ScenarioError:
        pass  # a failsafe (or the failure itself) made the plan impossible: watch what the vehicle does instead
    if not row.injected:
        raise RuntimeError(f"{row.label} at {phase}: the phase was never reached")
    status = lambda: sil.bus.latest(T_STATUS)  # noqa: E731
    end_s = watch.t0 + OBSERVE_S
    while sil.now_s < end_s and not (not status().armed and sil.truth.on_ground) and not watch.beyond():
        sil.run_for(0.5)
    sil.run_for(0.5)  # the last contact, the disarm's announcement
    texts = [t for _, t in watch.texts]
    row.told = _alerts(texts)[:4]
    alert_times = [s for s, t in watch.texts if _is_alert(t)]
    row.failsafe_s = min(alert_times) if alert_times else math.nan
    st = status()
    crashed = watch.cut_in_air or (math.isfinite(row.touchdown_m_s) and row.touchdown_m_s > BOUND.touchdown_m_s)
    said_failsafe = any(t.startswith("Failsafe") for t in texts)
    if crashed:
        row.outcome = "crashed"
    elif watch.beyond() and st.armed:
        row.outcome = "fly-away"
    elif st.armed and not sil.truth.on_ground:
        row.outcome = "holding"
    elif planned and not said_failsafe:
        row.outcome = "flew on"
    else:
        row.outcome = "landed"
    broken = []
    if row.max_horizontal_m > BOUND.horizontal_m:
        broken.append(f"horizontal {row.max_horizontal_m:.1f} m")
    if row.max_alt_m > row.failure_alt_m + BOUND.above_failure_m:
        broken.append(f"altitude {row.max_alt_m:.1f} m")
    if math.isfinite(row.touchdown_m_s) and row.touchdown_m_s > BOUND.touchdown_m_s:
        broken.append(f"touchdown {row.touchdown_m_s:.1f} m/s")
    if row.outcome in ("crashed", "fly-away"):
        broken.append(row.outcome)
    if row.outcome != "flew on" and not row.told:
        broken.append("ground station not told")
    row.why = ", ".join(broken)
    row.within_bound = not broken
    return row


def cases(seeds, phases=PHASES, units=None):
    for profile, unit, instance, kinds in CASES:
        if units is not None and unit not in units:
            continue
        for kind in kinds:
            for phase in phases:
                for seed in seeds:
                    yield profile, unit, instance, kind, phase, seed


def _fly(args) -> Row:
    return fly(*args)


def table(rows: list[Row]) -> str:
    head = ("| failure | phase | seed | outcome | max horiz (m) | fail alt (m) | max alt (m) | touchdown (m/s) "
            "| to failsafe (s) | max tilt (deg) | to disarmed (s) | bound | told (STATUSTEXT) |")
    lines = [head, "|" + "---|" * 13]
    for r in rows:
        fs = "" if math.isnan(r.failsafe_s) else f"{r.failsafe_s:.2f}"
        td = "" if math.isnan(r.touchdown_m_s) else f"{r.touchdown_m_s:.1f}"
        down = "" if math.isnan(r.disarmed_s) else f"{r.disarmed_s:.1f}"
        pos = "" if r.profile == "mocap" else f" ({r.profile})"
        bound = "ok" if r.within_bound else f"**NO**: {r.why}"
        told = "; ".join(r.told).replace("|", "/")
        lines.append(f"| {r.label}{pos} | {r.phase} | {r.seed} | {r.outcome} | {r.max_horizontal_m:.1f} | "
                     f"{r.failure_alt_m:.1f} | {r.max_alt_m:.1f} | {td} | {fs} | {r.max_tilt_deg:.0f} | {down} "
                     f"| {bound} | {told} |")
    return "\n".join(lines)


_LETTER = {"landed": "L", "flew on": "F", "holding": "H", "crashed": "C", "fly-away": "A"}


def summary(rows: list[Row]) -> str:
    """Per failure and phase over the seeds: the outcomes' letters, the largest horizontal distance from where the
    failure began, the most above the failure altitude, the fastest touchdown, **NO** where a seed broke the bound;
    then when the ground station was first told and what."""
    lines = ["| failure | " + " | ".join(PHASES) + " | failsafe/told after (s) | what the GCS heard first |",
             "|" + "---|" * (len(PHASES) + 3)]
    labels = list(dict.fromkeys((r.label, r.profile) for r in rows))
    for label, profile in labels:
        mine = [r for r in rows if (r.label, r.profile) == (label, profile)]
        cells = []
        for phase in PHASES:
            rs = sorted((r for r in mine if r.phase == phase), key=lambda r: r.seed)
            if not rs:
                cells.append("")
                continue
            td = [r.touchdown_m_s for r in rs if math.isfinite(r.touchdown_m_s)]
            cell = (f"{''.join(_LETTER[r.outcome] for r in rs)} {max(r.max_horizontal_m for r in rs):.1f}m "
                    f"+{max(r.max_alt_m - r.failure_alt_m for r in rs):.1f}m" + (f" {max(td):.1f}m/s" if td else ""))
            cells.append(cell + ("" if all(r.within_bound for r in rs) else " **NO**"))
        fs = [r.failsafe_s for r in mine if math.isfinite(r.failsafe_s)]
        told = next((r.told[0] for r in mine if r.told), "-").replace("|", "/")
        pos = "" if profile == "mocap" else f" ({profile})"
        when = f"{min(fs):.2f}-{max(fs):.2f}" if fs else "-"
        lines.append(f"| {label}{pos} | " + " | ".join(cells) + f" | {when} | {told[:70]} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.fault_campaign", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0:3", help="first:last+1 (0:3 = seeds 0, 1, 2)")
    parser.add_argument("--phases", default=",".join(PHASES))
    parser.add_argument("--units", default="", help="comma-separated unit names (gyro,accel,...); empty: all")
    parser.add_argument("--kinds", default="", help="comma-separated failure kinds (off,stuck,...); empty: all")
    parser.add_argument("--out", type=Path, help="also write the rows as JSON here (and the table beside, .md)")
    parser.add_argument("--jobs", type=int, default=1, help="flights in parallel (processes)")
    args = parser.parse_args(argv)
    a, _, b = args.seeds.partition(":")
    seeds = range(int(a), int(b)) if b else (int(a),)
    names = {v: k for k, v in F.UNIT_NAMES.items()}
    units = {names[u] for u in args.units.split(",")} if args.units else None
    kind_names = {v: k for k, v in F.KIND_NAMES.items()}
    kinds = {kind_names[k] for k in args.kinds.split(",")} if args.kinds else None
    todo = [c for c in cases(seeds, tuple(args.phases.split(",")), units) if kinds is None or c[3] in kinds]
    rows = []
    # Each row printed as it is flown (in order), so a long campaign shows its progress and a cut one its part.
    if args.jobs > 1:
        from multiprocessing import Pool

        with Pool(args.jobs) as pool:
            for row in pool.imap(_fly, todo, chunksize=1):
                rows.append(row)
                print(table([row]).splitlines()[-1], flush=True)
    else:
        for t in todo:
            rows.append(_fly(t))
            print(table(rows[-1:]).splitlines()[-1], flush=True)
    text = table(rows)
    held = sum(r.within_bound for r in rows)
    held_line = (f"\n{held} of {len(rows)} flights within the bound (horizontal {BOUND.horizontal_m:g} m, altitude "
               f"failure + {BOUND.above_failure_m:g} m, touchdown {BOUND.touchdown_m_s:g} m/s, told)")
    print(held_line)
    if args.out:
        args.out.write_text(json.dumps([asdict(r) for r in rows], indent=1))
        args.out.with_suffix(".md").write_text(summary(rows) + "\n\n" + text + "\n" + held_line + "\n")
    return 0 if held == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
