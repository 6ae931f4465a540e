"""What a SIL tick costs, part by part, and how fast the lockstep SIL flies compared with JSBSim alone.

Two measurements, both on the real ``Sil`` (seed 0, mocap profile, default parameters):

``hover_costs``: the vehicle hovers at 1.5 m in HOLD; the parts of ``Sil.step`` are wrapped on the
instance with ``perf_counter_ns`` pairs: JSBSim's step, the sensor models (``SimSensors.read``, i.e.
``SensorSuite.sample``) and ``Vehicle.step``. The sensors are sampled just *before* the vehicle's timer
starts and handed to it, so the ``Vehicle.step`` figure is the flight stack alone (estimators,
commander, cascade, mixer, bus) and not the simulator's sensor models. A timer pair costs something;
its own figure is reported, nothing is subtracted.

``square_flight``: the shipped ``tools/scenarios/square.txt`` with its square repeated ``laps`` times
(at the default cruise speed), flown as ``autopilot sil --speed max --quiet --scenario FILE`` flies it: the
vehicle built by the command's own ``autopilot.cli.sil.build`` from its parsed arguments (its defaults: GPS
profile, datasheet sensors, seed 0; the flight log on in a fresh state directory; no links, as a scenario
opens none) and what it built frozen out of the garbage collector's passes as the command does
(``cli.sil.freeze_built``), then ``scenario.run`` uninstrumented; then ``JSBSimQuad.step`` alone, hover commands
held, for the same number of ticks. Both as real-time factors (simulated s / process CPU s: what a quiet machine's wall
clock shows, and other work on a shared one does not count), each flight timed from the scenario's first step
to its last (building the vehicle, JSBSim's model load included, is not).

    python -m tools.bench          (the table; this module only measures)
"""

from __future__ import annotations

import contextlib
import gc
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple

from autopilot.cli import sil as cli_sil
from autopilot.cli.main import build_parser
from autopilot.core.messages import MotorOutputs
from autopilot.runtime import scenario
from autopilot.runtime.sil import Sil
from autopilot.sim.jsbsim_vehicle import JSBSimQuad

SQUARE = Path(__file__).resolve().parents[1] / "scenarios" / "square.txt"

_ns = time.perf_counter_ns
# The speeds are of CPU time (the process's, single-threaded), so other work on a shared machine does not count.
_cpu = time.process_time


class HoverRun(NamedTuple):
    """One instrumented stretch of hover; every list is per tick, nanoseconds."""

    tick_ns: list[int]  # the whole Sil.step, wrappers included
    jsbsim_ns: list[int]
    sensors_ns: list[int]
    vehicle_ns: list[int]
    position_due: list[bool]  # the position controller ran in this tick's Vehicle.step
    fused: list[bool]  # a position fix or a baro sample arrived this tick (the estimator fuses it)


class _Probe:
    """Times the parts of one Sil's step and records them. The Sil (interpreted) is handed stand-ins for its vehicle
    and its JSBSim vehicle that time the real ones' ``step`` and pass everything else through; the vehicle's sensor
    source is replaced by one that gives it the readings sampled just before its timer started. Nothing is set on
    the vehicle's or the simulator's own methods, so this measures the compiled build as well (a compiled
    instance's methods cannot be replaced)."""

    def __init__(self, sil: Sil) -> None:
        self.run: HoverRun | None = None
        vehicle, sim = sil.vehicle, sil.sim
        read, vehicle_step, sim_step = vehicle.source.read, vehicle.step, sim.step
        pending = [None]
        probe = self

        class _Handed:
            """The vehicle's sensor source: gives the readings sampled just before its timer started."""

            def read(self, now_s: float):
                return pending[0]

        vehicle.source = _Handed()

        class _TimedVehicle:
            def __getattr__(self, name: str):
                return getattr(vehicle, name)

            def step(self, now_s: float):
                r = probe.run
                t0 = _ns()
                pending[0] = readings = read(now_s)
                t1 = _ns()
                due = vehicle.tick % vehicle.pos_divider == 0
                motors = vehicle_step(now_s)
                t2 = _ns()
                if r is not None:
                    r.sensors_ns.append(t1 - t0)
                    r.vehicle_ns.append(t2 - t1)
                    r.position_due.append(due)
                    r.fused.append(readings.position is not None or readings.baro is not None)
                return motors

        class _TimedSim:
            def __getattr__(self, name: str):
                return getattr(sim, name)

            def step(self, motors, dt_s):
                t0 = _ns()
                truth = sim_step(motors, dt_s)
                t1 = _ns()
                if probe.run is not None:
                    probe.run.jsbsim_ns.append(t1 - t0)
                return truth

        sil.vehicle = _TimedVehicle()
        sil.sim = _TimedSim()


def _hovering_sil(altitude_m: float = 1.5, settle_s: float = 2.0) -> Sil:
    sil = Sil()
    c = sil.vehicle.commander
    if not sil.run_until(lambda: c.prearm_check().ok, 10.0):
        raise RuntimeError(f"benchmark vehicle never passed its pre-arm checks: {c.prearm_check().reason}")
    for request in (c.arm, lambda: c.takeoff(altitude_m)):
        result = request()
        if not result.ok:
            raise RuntimeError(f"benchmark take-off refused: {result.reason}")
    if not sil.run_until(lambda: c.mode.name.value == "HOLD", 20.0):
        raise RuntimeError("benchmark take-off did not finish")
    sil.run_for(settle_s)
    return sil


def hover_costs(repeats: int = 7, ticks: int = 2500) -> list[HoverRun]:
    """``repeats`` consecutive stretches of ``ticks`` hover ticks each, from one hovering Sil."""
    sil = _hovering_sil()
    probe = _Probe(sil)
    step = sil.step
    runs = []
    for _ in range(repeats):
        probe.run = run = HoverRun([], [], [], [], [], [])
        for _ in range(ticks):
            t0 = _ns()
            step()
            run.tick_ns.append(_ns() - t0)
        probe.run = None
        runs.append(run)
    if sil.vehicle.commander.mode.name.value != "HOLD" or sil.truth.z_m > -1.0:
        raise RuntimeError("the benchmark vehicle stopped hovering; its figures would not be a hover's")
    return runs


def timer_pair_ns(n: int = 20000) -> float:
    """Median cost of one ``perf_counter_ns`` pair, as the wrappers use it."""
    samples = []
    for _ in range(n):
        t0 = _ns()
        samples.append(_ns() - t0)
    return statistics.median(samples)


def square_steps(laps: int) -> list[scenario.Step]:
    """square.txt with its mission's square flown ``laps`` times (and its wait scaled to match)."""
    steps = scenario.load(SQUARE)
    out = []
    for s in steps:
        if s.verb == "mission":
            points = list(s.args)
            closed = points[0] == points[-1]
            lap = points[1:] if closed else points
            s = s._replace(args=tuple(points + lap * (laps - 1)))
        elif s.verb == "wait" and s.args[:1] == ("mission_done",):
            s = s._replace(args=("mission_done", f"{60 * laps:g}"))
        out.append(s)
    return out


class SpeedRun(NamedTuple):
    sim_s: float
    sil_cpu_s: float
    jsbsim_cpu_s: float
    ticks: int

    @property
    def sil_rtf(self) -> float:
        return self.sim_s / self.sil_cpu_s

    @property
    def jsbsim_rtf(self) -> float:
        return self.sim_s / self.jsbsim_cpu_s


@contextlib.contextmanager
def cli_square_vehicle() -> Iterator[tuple[Sil, Callable[[str], None]]]:
    """The vehicle ``autopilot sil --speed max --quiet --scenario square.txt`` builds (in a fresh state directory),
    and the scenario's console; what it built frozen out of the garbage collector's passes as the command does
    before it flies, closed and unfrozen after (the vehicle is garbage then: the next flight builds its own)."""
    with tempfile.TemporaryDirectory() as state:
        args = build_parser().parse_args(["sil", "--speed", "max", "--quiet", "--scenario", str(SQUARE),
                                          "--state-dir", state])
        sil, parts, _one_lap, say = cli_sil.build(args)
        cli_sil.freeze_built()
        try:
            yield sil, say
        finally:
            parts.close()
            gc.unfreeze()
    if sil.vehicle.commander.armed:
        raise RuntimeError("the square flight did not end disarmed")


def square_flight(repeats: int = 5, laps: int = 5) -> list[SpeedRun]:
    """Fly the square ``repeats`` times as the CLI does, each followed by JSBSim alone for the same ticks
    (interleaved, so a slow spell of the machine hits both)."""
    steps = square_steps(laps)
    runs = []
    for _ in range(repeats):
        with cli_square_vehicle() as (sil, say):
            t_sim0, tick0 = sil.now_s, sil.ticks
            t0 = _cpu()
            scenario.run(sil, steps, str(SQUARE), log=say)
            sil_cpu = _cpu() - t0
        ticks, sim_s = sil.ticks - tick0, sil.now_s - t_sim0

        runs.append(SpeedRun(sim_s, sil_cpu, jsbsim_alone(ticks, sil.dt_s, sil.sim.physics_hz), ticks))
    return runs


def jsbsim_alone(ticks: int, dt_s: float = 1.0 / 250.0, physics_hz: int = 1000) -> float:
    """``JSBSimQuad.step`` alone for ``ticks`` ticks, hover commands held from a 2.5 m start; its CPU seconds (the
    model's construction not counted)."""
    h = JSBSimQuad.HOVER_COMMAND
    quad = JSBSimQuad(physics_hz=physics_hz, start_height_m=2.5, start_motor_command=h)
    motors, step = MotorOutputs(0.0, h, h, h, h), quad.step
    t0 = _cpu()
    for _ in range(ticks):
        step(motors, dt_s)
    return _cpu() - t0
