"""The autopilot's loop in HIL: one Vehicle tick per HIL_SENSOR, on the simulator's clock.

The simulator drives: the loop waits for a step's HIL_SENSOR, flies one tick at that step's time, answers with
HIL_ACTUATOR_CONTROLS at once, and waits again. While it waits it keeps polling the ``idle`` callbacks (the
MAVLink ground-station links), as the paced SIL does, and every tick it runs the ``services``, so a ground
station sees exactly what it sees in SIL; their timestamps are the simulator's time. A simulated LiPo drains
with the motor commands, as in SIL.

The wall clock (injected) is read only for the link's statistics, the loop's timing (LoopTiming, as SIL
publishes it) and to notice a silent simulator: after ``timeout_s`` without a step the operator is told
(an announcement on the bus: STATUSTEXT, the console and the flight log), and again when it comes back.
Round trips and missed steps are reported the same way every ``REPORT_EVERY_S`` of flight.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

from autopilot.core.messages import SEVERITY_INFO, SEVERITY_WARNING, VehicleTruth
from autopilot.core.params import Params
from autopilot.core.topics import T_BATTERY, T_TRUTH
from autopilot.hil import protocol as hp
from autopilot.hil.link import NEW_STEP, REPEAT, HilError, HilLink, percentile
from autopilot.runtime.assemble import announce
from autopilot.runtime.loop import Loop
from autopilot.runtime.plugins import chosen as chosen_plugins
from autopilot.runtime.plugins import resolve as resolve_plugins
from autopilot.sim.battery import LipoBattery
from autopilot.sim.sensors import DerivedSensors
from autopilot.vehicle import Vehicle

if TYPE_CHECKING:
    from pymavlink.dialects.v20 import development as mavlink

    from autopilot.core.messages import MotorOutputs
    from autopilot.hil.transport import HilSocket


class HilRunner(Loop):
    """The HIL backend: the simulator drives, one tick per HIL_SENSOR, on the simulator's clock."""

    IDLE_POLL_S = 0.001  # the ground-station links are polled this often while the loop waits
    HEARTBEAT_EVERY_S = 1.0  # wall seconds between HEARTBEATs on the simulator link
    REPORT_EVERY_S = 20.0  # simulated seconds between link reports
    ADVICE_AFTER_S = 2.0  # simulated seconds of flying before telling what the simulator does not send

    def __init__(self, connection: HilSocket, params: Params | None = None, seed: int = 0,
                 origin: tuple[float, float, float] | None = None, timeout_s: float = 1.0,
                 wall_clock: Callable[[], float] = time.perf_counter, plugins: Mapping[str, str] | None = None) -> None:
        """``connection``: a ``HilSocket`` (anything with ``send(*msgs)`` and ``receive(timeout_s)``); ``plugins``:
        slot -> plug-in name, as ``Sil``'s."""
        params = params or Params()
        factories = resolve_plugins(plugins)
        self.connection = connection
        self.link = HilLink(params, seed, origin, derive=DerivedSensors)
        super().__init__(Vehicle(params, self.link, self.link, plugins=factories), params, timer=wall_clock)
        self.plugins = chosen_plugins(plugins)
        self.battery = LipoBattery()
        self.timeout_s = timeout_s
        self._wall = wall_clock
        self._inbox: deque[tuple[mavlink.MAVLink_message, float]] = deque()
        self._last_step_wall_s = math.nan
        self._silent = False
        self._next_report_s = math.nan
        self._advice_s = math.nan
        self._advised = False
        self._heartbeat_due_s = -math.inf  # wall time of the next HEARTBEAT to the simulator: at once

    # --- what the CLI and the MAVLink server read ---
    @property
    def origin(self) -> tuple[float, float, float] | None:
        return self.link.origin

    @property
    def now_s(self) -> float:
        t = self.link.time_s
        return t if math.isfinite(t) else 0.0

    @property
    def truth(self) -> VehicleTruth | None:
        """The simulator's ground truth (HIL_STATE_QUATERNION), None if it sends none."""
        return self.link.truth

    def say(self, text: str, severity: int = SEVERITY_INFO) -> None:
        """To the operator, as an announcement on the bus: STATUSTEXT, the console and the flight log get it."""
        announce(self, text, severity)

    # --- the loop ---
    def wait_for_origin(self, timeout_s: float | None = None) -> tuple[float, float, float]:
        """Read the simulator until its first position fixes the local frame. HilError when HIL_SENSORs keep
        coming for ``timeout_s`` (default: the silence timeout) with no HIL_STATE_QUATERNION or HIL_GPS."""
        limit = self.timeout_s if timeout_s is None else timeout_s
        first_sensor_s = math.nan
        self._heartbeat()
        while self.link.origin is None:
            self._heartbeat()
            if not self._inbox:
                self._receive(self.IDLE_POLL_S * 10)
                continue
            msg, arrival = self._inbox[0]
            if msg.get_type() == "HIL_SENSOR":
                if math.isnan(first_sensor_s):
                    first_sensor_s = arrival
                elif arrival - first_sensor_s > limit:
                    raise HilError("the simulator sends HIL_SENSOR but no HIL_STATE_QUATERNION or HIL_GPS, so the "
                                   "local origin is unknown: give it (--origin LAT,LON,ALT)")
                self._inbox.popleft()  # a step before the frame is known is not flown
                continue
            self._inbox.popleft()
            self.link.handle(msg, arrival)
        return self.link.origin

    def step(self, wait_s: float | None = None) -> bool:
        """Wait (at most ``wait_s`` wall seconds, default the silence timeout) for the next step and fly it;
        False if none came. HilClosed when the simulator closed the connection."""
        wall = self._wall
        deadline = wall() + (self.timeout_s if wait_s is None else wait_s)
        link = self.link
        while not link.pending:
            self._heartbeat()
            if self._inbox:
                msg, arrival = self._inbox.popleft()
                kind = link.handle(msg, arrival)
                if kind == REPEAT:  # a re-sent step (UDP): answer it again, do not fly it again
                    self.connection.send(link.reply(self.vehicle.commander.armed))
                elif kind == NEW_STEP and link.geo is None:
                    link.pending = False  # no local frame yet (no position message so far): not flown
                continue
            now = wall()
            if now >= deadline:
                self._check_silence(now)
                return False
            if not self._receive(min(self.IDLE_POLL_S, deadline - now)):
                for poll in self.idle:
                    poll(self.now_s)
                self._check_silence(wall())
        self._fly()
        return True

    def _heartbeat(self) -> None:
        """A HEARTBEAT to the simulator once a second of wall time (the first as soon as the loop runs)."""
        now = self._wall()
        if now >= self._heartbeat_due_s:
            self._heartbeat_due_s = now + self.HEARTBEAT_EVERY_S
            self.connection.send(hp.encode_heartbeat(self.vehicle.commander.armed))

    def run(self, stop: Callable[[], bool] = lambda: False, duration_s: float | None = None) -> None:
        """Fly whatever steps come, until ``stop()`` or ``duration_s`` of simulated time."""
        start = self.now_s
        while not stop() and (duration_s is None or self.now_s - start < duration_s):
            self.step()

    def _receive(self, timeout_s: float) -> bool:
        msgs = self.connection.receive(timeout_s)
        if not msgs:
            return False
        arrival = self._wall()
        self._inbox.extend((m, arrival) for m in msgs)
        return True

    def _fly(self) -> None:
        link = self.link
        now = link.time_s
        if self._silent:
            self._silent = False
            gap = self._wall() - self._last_step_wall_s
            self.say(f"HIL: simulator back after {gap:.1f} s silent")
        self.tick(now, start_s=link.arrival_s)  # the tick's cost: HIL_SENSOR in -> reply out
        self._report(now)

    def after_tick(self, now_s: float, motors: MotorOutputs) -> None:
        link = self.link
        self.battery.update(now_s, motors, link.period_us * 1e-6 if link.period_us else self.dt_s)
        self.bus.publish(T_BATTERY, self.battery.state())
        self.connection.send(link.reply(self.vehicle.commander.armed))
        sent = self._wall()
        link.replied(sent)
        self._last_step_wall_s = sent
        if link.truth is not None:
            self.bus.publish(T_TRUTH, link.truth)

    def _check_silence(self, now_wall_s: float) -> None:
        if self._silent or math.isnan(self._last_step_wall_s):
            return
        silent_s = now_wall_s - self._last_step_wall_s
        if silent_s >= self.timeout_s:
            self._silent = True
            self.say(f"HIL: simulator silent for {silent_s:.1f} s (last step at {self.now_s:.3f} s); waiting",
                     SEVERITY_WARNING)
            for poll in self.idle:  # out now, not at the next step that may never come
                poll(self.now_s)

    def _report(self, now_s: float) -> None:
        if math.isnan(self._next_report_s):
            self._next_report_s = now_s + self.REPORT_EVERY_S
            self._advice_s = now_s + self.ADVICE_AFTER_S
        if not self._advised and now_s >= self._advice_s:
            self._advised = True
            for text in self.link.advice():
                self.say(text)
        if now_s >= self._next_report_s:
            self._next_report_s = now_s + self.REPORT_EVERY_S
            self.say(self.report())

    def report(self) -> str:
        """The link so far: round trip through the simulator, missed steps, and this end's tick."""
        stats = self.link.stats
        tick = percentile(stats.compute_s, 0.5) * 1e3
        return f"HIL: {stats.summary('round trip via the simulator')}; tick median {tick:.2f} ms"
