"""The one loop every backend runs: services, the vehicle's tick, the backend's world, the loop's timing.

A tick at time ``now_s`` (the backend's clock: simulated in SIL, the simulator's step in HIL, the wall
clock on the Pi) runs, in this order: every ``services`` callback (the MAVLink links, reporters), the
vehicle's ``step(now_s)`` (sensors in, motors out), the backend's ``after_tick`` (SIL: the physics step;
HIL: the reply to the simulator), then publishes the tick's ``LoopTiming`` on the bus. The backends differ
only in where time comes from and what happens around the vehicle:

- ``autopilot.runtime.sil.Sil``: JSBSim and the sensor models, lockstep (or paced for a ground station);
- ``autopilot.runtime.hil.HilRunner``: a simulator over PX4's simulator MAVLink API, which drives the steps;
- ``autopilot.runtime.hardware.HardwareRun``: the MPU-6050 and PCA9685 on a wall-clock scheduler.

``run_for`` and ``run_until`` count loop time, not wall time, so a test or a scenario reads the same in
every backend.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from autopilot.core.clock import TickStats
from autopilot.core.messages import LoopTiming, MotorOutputs, make
from autopilot.core.topics import T_LOCAL_POSITION, T_LOOP_TIMING, T_STATUS, T_TRUTH

if TYPE_CHECKING:
    from autopilot.core.bus import Bus
    from autopilot.core.params import Params
    from autopilot.vehicle import Vehicle


class LockstepLoop:
    """``run_for`` and ``run_until`` in loop time, for anything with ``step()``, ``now_s`` and ``dt_s``."""

    if TYPE_CHECKING:  # what the subclasses give (declared for mypy only: each backend has its own now_s)
        dt_s: float

        @property
        def now_s(self) -> float: ...

        def step(self) -> object: ...

    def run_for(self, seconds: float) -> None:
        end = self.now_s + seconds - 0.5 * self.dt_s
        while self.now_s < end:
            self.step()

    def run_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Step until ``condition()`` holds (True) or ``timeout_s`` of loop time pass (False)."""
        end = self.now_s + timeout_s - 0.5 * self.dt_s
        while self.now_s < end:
            if condition():
                return True
            self.step()
        return condition()


class Loop(LockstepLoop):
    """The loop around one vehicle. Subclasses (the backends) set ``now_s`` and implement ``step()``."""

    def __init__(self, vehicle: Vehicle, params: Params, timer: Callable[[], float] = time.perf_counter) -> None:
        self.vehicle = vehicle
        self.params = params
        self.bus = vehicle.bus
        self.commands = vehicle.commands
        self.loop_hz = int(params["LOOP_HZ"])
        self.dt_s = 1.0 / self.loop_hz
        self.services: list[Callable[[float], None]] = []  # every tick, before the vehicle (MAVLink, reporters)
        self.idle: list[Callable[[float], None]] = []  # while the loop waits (MAVLink links, so requests get answers)
        # The descriptors whose input should wake a waiting loop for the idle callbacks (None from one: poll it).
        self.wake_fds: list[Callable[[], list[int] | None]] = []
        self.ticks = 0
        # The tick's cost on the host's CPU (a fact about the machine, not flight time), for the flight log.
        self.tick_stats = TickStats(self.dt_s)
        self._timer = timer
        self._tick_start_s = math.nan

    def step(self) -> object:
        raise NotImplementedError

    def after_tick(self, now_s: float, motors: MotorOutputs) -> None:
        """The backend's part of the tick, once the vehicle has its motor commands."""

    def status_line(self, now_s: float) -> str | None:
        """The console's line every few seconds (``assemble.Reporter``); None while there is nothing to say."""
        return position_status_line(self.bus, now_s)

    def overruns(self, compute_s: float) -> int:
        """Overruns so far, this tick included; a backend with its own scheduler counts its own."""
        return self.tick_stats.overruns

    def tick(self, now_s: float, start_s: float | None = None) -> MotorOutputs:
        """One tick at ``now_s``. ``start_s`` (the timer's reading) is when the tick's work began, if earlier than
        now (HIL: when the simulator's step arrived)."""
        if start_s is None:
            start_s = self._timer()
        for service in self.services:
            service(now_s)
        motors = self.vehicle.step(now_s)
        self.after_tick(now_s, motors)
        self.ticks += 1
        compute_s = self._timer() - start_s
        self.tick_stats.record(compute_s, 0.0)
        self.bus.publish(T_LOOP_TIMING, make(LoopTiming, (now_s, compute_s, start_s - self._tick_start_s,
                                                          self.overruns(compute_s))))
        self._tick_start_s = start_s
        return motors


def position_status_line(bus: Bus, now_s: float) -> str | None:
    """Mode, arming, landing and where the vehicle is (the simulator's truth if there is one, else the estimate)."""
    status, where = bus.latest(T_STATUS), bus.latest(T_TRUTH) or bus.latest(T_LOCAL_POSITION)
    if status is None or where is None:
        return None
    ready = "" if status.armed else ("ready to arm" if status.prearm_ok else status.prearm_reason)
    return (f"[{now_s:7.1f}s] {status.mode:10} {'ARMED' if status.armed else 'disarmed'} "
            f"{'landed' if status.landed else 'flying'}  N {where.x_m:6.2f} E {where.y_m:6.2f} alt {-where.z_m:5.2f} m"
            f"  {ready}")
