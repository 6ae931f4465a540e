"""Many simulated vehicles on one simulated clock, stepped in one loop (``autopilot swarm COUNT``).

Each vehicle is a whole ``Sil`` (its own JSBSim, sensor models, bus, parameters, vehicle and, once assembled, its
own MAVLink server, flight log and state directory): vehicle N is PX4 SITL's instance N, MAVLink system N+1. The
swarm only owns the clock: one tick steps every vehicle once, in instance order, so they all stand at the same
simulated time. Nothing is shared between them: in lockstep (``run_for``, ``run_until``) vehicle N flies
bit-identically to ``Sil(params, seed=seed + N, origin=spawn_origin(origin, N, spacing_m))`` flown alone.

Paced (``run_paced``), the loop ticks every vehicle, then sleeps in one ``select`` over all their links'
descriptors until the next tick is due or a packet arrives; a packet wakes only the vehicles whose links are
readable, so 20 quiet vehicles cost 20 ticks a tick and one system call, not 20 pollings.

Spawn points follow PX4's multi-vehicle SITL (Tools/simulation/gazebo-classic/sitl_multiple_run.sh spawns instance
N at y = 3 N m in Gazebo's ENU world, a line northward): here instance N starts ``spacing_m`` * N metres north of
``origin``, at rest on the ground. Each vehicle's estimator origin is where it starts (its local NED (0, 0, 0)),
as on a real vehicle, so the local positions all read about zero at start while GLOBAL_POSITION_INT tells them
apart.
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from autopilot.core.frames import GeoOrigin
from autopilot.core.params import Params
from autopilot.runtime.loop import LockstepLoop
from autopilot.runtime.sil import Sil, profile_params
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN
from autopilot.sim.sensors import DEFAULT_GRADE

if TYPE_CHECKING:
    from collections.abc import MutableSequence

DEFAULT_SPACING_M = 3.0  # PX4's sitl_multiple_run.sh: 3 m between instances


def spawn_origin(origin: tuple[float, float, float], instance: int, spacing_m: float) -> tuple[float, float, float]:
    """Where instance N starts (lat deg, lon deg, alt m): ``spacing_m`` * N metres north of ``origin``, on its
    ground (the same altitude)."""
    if instance == 0:
        return origin  # bit-for-bit the single vehicle's origin: instance 0 flies as `autopilot sil` does
    return GeoOrigin(*origin).to_global(spacing_m * instance, 0.0, 0.0)


class Swarm(LockstepLoop):
    """``count`` SIL vehicles, instances ``first_instance`` .. ``first_instance + count - 1``, on one clock.

    ``params``: one table per vehicle (None: fresh ones, ``profile_params(position_profile)``); they must agree on
    LOOP_HZ, the clock's tick. Vehicle N gets sensor seed ``seed + N`` (independent noise, as separate airframes
    have) and starts at ``spawn_origin(origin, N, spacing_m)``."""

    IDLE_POLL_S = Sil.IDLE_POLL_S

    def __init__(
        self,
        count: int,
        params: Sequence[Params] | None = None,
        seed: int = 0,
        position_profile: str = "mocap",
        wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        sensors: str = DEFAULT_GRADE,
        spacing_m: float = DEFAULT_SPACING_M,
        origin: tuple[float, float, float] = PX4_SITL_ORIGIN,
        first_instance: int = 0,
    ) -> None:
        if count < 1:
            raise ValueError(f"a swarm needs at least one vehicle, got {count}")
        if params is not None and len(params) != count:
            raise ValueError(f"{count} vehicles need {count} parameter tables, got {len(params)}")
        if not (math.isfinite(spacing_m) and spacing_m >= 0.0):
            raise ValueError(f"spacing must be a finite distance >= 0 m, got {spacing_m!r}")
        self.instances = tuple(range(first_instance, first_instance + count))
        self.vehicles: list[Sil] = []
        for k, n in enumerate(self.instances):
            p = params[k] if params is not None else profile_params(position_profile)
            self.vehicles.append(Sil(p, seed=seed + n, position_profile=position_profile, wind_ned_m_s=wind_ned_m_s,
                                     origin=spawn_origin(origin, n, spacing_m), sensors=sensors))
        rates = {v.loop_hz for v in self.vehicles}
        if len(rates) != 1:
            raise ValueError(f"a swarm's vehicles share one clock: LOOP_HZ must be the same, got {sorted(rates)}")
        self.dt_s = self.vehicles[0].dt_s
        self.ticks = 0
        self.wall_s = 0.0  # wall time spent in run_paced, for sim time / wall time
        self.paced_sim_s = 0.0

    def __len__(self) -> int:
        return len(self.vehicles)

    def __getitem__(self, instance: int) -> Sil:
        """Vehicle of instance N (system N+1)."""
        return self.vehicles[self.instances.index(instance)]

    @property
    def now_s(self) -> float:
        return self.vehicles[0].now_s

    def step(self) -> None:
        for vehicle in self.vehicles:
            vehicle.step()
        self.ticks += 1

    def run_paced(
        self,
        seconds: float | None = None,
        speed: float = 1.0,
        stop: Callable[[], bool] = lambda: False,
        wall_clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        batch_ticks: int = 1,
        start_wall_s: float | None = None,
        keep_up: Callable[[int], None] | None = None,
    ) -> None:
        """Step every vehicle in time with the wall clock at ``speed`` times real time, as ``Sil.run_paced`` does
        for one: between ticks one ``select`` over every vehicle's links; what a packet wakes is the vehicles it
        came for (their ``idle`` callbacks: the MAVLink server answers within about a millisecond). A vehicle
        whose links have no descriptors is polled every ``IDLE_POLL_S``.

        ``batch_ticks`` B > 1 runs the ticks in bursts: once caught up with the wall clock the loop sleeps until
        B ticks are due and runs them back to back, so the loop wakes 1/B as often (each wake-up costs about as
        much as a vehicle's tick); the simulated clock then lags the wall clock by at most B ticks, and packets
        still wake the vehicles at once. A tick that comes late (the CPU is short) is never skipped: the swarm
        falls behind real time, and ``real_time_factor`` says by how much. ``start_wall_s``: the wall-clock
        instant (``wall_clock``'s) at which the current simulated time was due, so several processes' swarms
        pace to one clock (default: now). ``keep_up(ticks)``, called after every tick with the ticks run so far,
        may hold this loop back for other processes' swarms (``TickGate``), so that all keep one simulated clock
        even when the CPU is short and each would fall behind real time by its own amount."""
        if batch_ticks < 1:
            raise ValueError(f"batch_ticks must be 1 or more, got {batch_ticks}")
        start_wall = wall_clock() if start_wall_s is None else start_wall_s
        first_wall, start_sim = max(wall_clock(), start_wall), self.now_s
        lag_s = (batch_ticks - 1) * self.dt_s / speed
        last_wake = -math.inf
        try:
            while not stop() and (seconds is None or self.now_s - start_sim < seconds):
                self.step()
                if keep_up is not None:
                    keep_up(self.ticks)
                due_s = (self.now_s - start_sim) / speed  # when the next tick is due, from start_wall
                if batch_ticks > 1 and due_s <= wall_clock() - start_wall:
                    continue  # in a burst (or late): the next tick is due already
                while (ahead := due_s + lag_s - (wall_clock() - start_wall)) > 0:
                    fd_owner, polled = self._wake_map()
                    for vehicle in polled:  # no descriptors: polled, as Sil polls such links
                        for poll in vehicle.idle:
                            poll(vehicle.now_s)
                    if not fd_owner:
                        sleep(min(ahead, self.IDLE_POLL_S) if polled else ahead)
                        continue
                    timeout = min(ahead, self.IDLE_POLL_S) if polled else ahead
                    readable = select.select(list(fd_owner), (), (), timeout)[0]
                    if not readable:
                        continue
                    # A socket can stay readable with nothing to take (a TCP peer gone): no busier than polling.
                    if (gap := wall_clock() - last_wake) < self.IDLE_POLL_S:
                        sleep(self.IDLE_POLL_S - gap)
                    last_wake = wall_clock()
                    for vehicle in dict.fromkeys(fd_owner[fd] for fd in readable):
                        for poll in vehicle.idle:
                            poll(vehicle.now_s)
        finally:
            self.wall_s += wall_clock() - first_wall
            self.paced_sim_s += self.now_s - start_sim

    def real_time_factor(self) -> float:
        """Simulated seconds per wall second over the paced runs so far (NaN before any)."""
        return self.paced_sim_s / self.wall_s if self.wall_s > 0 else math.nan

    def _wake_map(self) -> tuple[dict[int, Sil], list[Sil]]:
        """({descriptor: the vehicle it belongs to}, [vehicles with idle callbacks and no descriptors])."""
        owner: dict[int, Sil] = {}
        polled: list[Sil] = []
        for vehicle in self.vehicles:
            if not vehicle.idle:
                continue
            fds = vehicle._wake_fds() if vehicle.wake_fds else None
            if fds is None:
                polled.append(vehicle)
                continue
            for fd in fds:
                owner[fd] = vehicle
        return owner, polled

    def status_line(self, now_s: float) -> str:
        """One line for the whole swarm: how many are armed and flying, and how close to real time it keeps."""
        from autopilot.core.topics import T_STATUS

        statuses = [v.bus.latest(T_STATUS) for v in self.vehicles]
        armed = sum(1 for s in statuses if s is not None and s.armed)
        flying = sum(1 for s in statuses if s is not None and not s.landed)
        rtf = self.real_time_factor()
        pace = "" if math.isnan(rtf) else f", {rtf:.2f} x real time"
        first, last = self.instances[0], self.instances[-1]
        which = f"vehicle {first}" if first == last else f"vehicles {first}-{last}"
        return f"[{now_s:7.1f}s] {which}: {armed} armed, {flying} flying{pace}"


class TickGate:
    """Several processes' swarms on one simulated clock: each publishes its tick count in shared memory
    (``counts``, one slot per process, e.g. a ``multiprocessing.Array('q', P)``) and waits while any other is more
    than ``slack_ticks`` behind it. Pacing alone keeps them together only while every process keeps real time; the
    gate also holds when the CPU is short. A process silent for ``give_up_s`` (ended, or killed) is not waited for."""

    def __init__(self, counts: MutableSequence[int], index: int, slack_ticks: int,
                 sleep: Callable[[float], None] = time.sleep,
                 wall_clock: Callable[[], float] = time.monotonic, give_up_s: float = 5.0) -> None:
        self.counts, self.index, self.slack = counts, index, slack_ticks
        self._sleep, self._wall, self.give_up_s = sleep, wall_clock, give_up_s
        self.held_s = 0.0  # wall time spent waiting for the others

    def __call__(self, ticks: int) -> None:
        counts = self.counts
        counts[self.index] = ticks
        if min(counts) >= ticks - self.slack:
            return
        start = self._wall()
        while min(counts) < ticks - self.slack and self._wall() - start < self.give_up_s:
            self._sleep(0.0005)
        self.held_s += self._wall() - start

    def done(self) -> None:
        """This process has stopped: no one waits for it any more."""
        self.counts[self.index] = 2**62
