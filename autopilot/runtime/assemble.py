"""Assembling a vehicle's surroundings, the same for every backend: its MAVLink server, its flight log and its
console reporter. Each one subscribes to the bus and asks through the command interface; none reaches into the
vehicle.

    loop = Sil(params)                     # or HilRunner(...), HardwareRun(...): the backend builds the Vehicle
    parts = assemble(loop, urls=DEFAULT_URLS, origin=loop.origin, state_dir=Path("state"), say=print)
    try:
        loop.run_paced()
    finally:
        parts.close()
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import autopilot
from autopilot.core.messages import SEVERITY_INFO, SEVERITY_WARNING, Announcement
from autopilot.core.topics import T_ANNOUNCEMENT
from autopilot.flightlog.logger import FlightLogger
from autopilot.mavlink.services.version import pack_version
from autopilot.runtime.plugins import describe as describe_plugins

if TYPE_CHECKING:
    from autopilot.mavlink.server import MavlinkServer
    from autopilot.runtime.loop import Loop


class Assembly:
    """What ``assemble`` built; ``close()`` ends the links and closes the flight log, whatever was built."""

    def __init__(self, server: MavlinkServer | None, flight_log: FlightLogger | None,
                 reporter: Reporter | None) -> None:
        self.server, self.flight_log, self.reporter = server, flight_log, reporter

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
        if self.flight_log is not None:
            self.flight_log.close()


def assemble(loop: Loop, *, urls: Iterable[str] = (), origin: tuple[float, float, float] | None = None,
             state_dir: Path | None = None, say: Callable[[str], None] | None = None,
             report_every_s: float | None = 5.0, unix_time_s: Callable[[], float] = time.time) -> Assembly:
    """Give ``loop`` (a backend: Sil, HilRunner, HardwareRun) its surroundings.

    ``urls``: the MAVLink links (none: no server); ``origin`` (lat deg, lon deg, alt m) of local NED for them;
    ``state_dir``: the flight logs go to ``<state_dir>/log`` and the accepted mission to the server's file there
    (None: no log); ``say(line)``: the console, which gets every announcement as it is made and, every
    ``report_every_s`` of loop time (None: never), the backend's status line."""
    flight_log = None
    if state_dir is not None:
        flight_log = flight_logger(loop, Path(state_dir) / "log", unix_time_s)
    server = None
    urls = tuple(urls)
    if urls:
        from autopilot.mavlink.server import MavlinkServer

        assert origin is not None  # a backend with links knows its origin (HIL waits for the simulator's)
        server = MavlinkServer(loop.bus, loop.commands, loop.params, origin, urls, unix_time_s=unix_time_s,
                               state_dir=state_dir, flight_log=flight_log,
                               failures=getattr(loop, "failures", None),  # SIL's simulated world; HIL: none yet
                               handling=getattr(loop, "handling", None))
        loop.services.append(server.poll)
        loop.idle.append(server.poll)
        fds = getattr(server.transport, "fds", None)  # a transport without descriptors is polled while waiting
        if fds is not None:
            loop.wake_fds.append(fds)
        burst_limits = getattr(loop, "burst_limits", None)  # a loop that batches paced ticks (SIL)
        if burst_limits is not None:
            burst_limits.append(server.burst_limit_s)
    reporter = None
    if say is not None:
        reporter = Reporter(loop, say, report_every_s)
        loop.services.append(reporter)
    # What flies where it is not the default set: the console and STATUSTEXT say so (the flight log's INFO names
    # all six, see flight_logger).
    for line in describe_plugins(getattr(loop, "plugins", None)):
        announce(loop, line)
    for warning in loop.params.warnings:  # a bad state file: the vehicle boots, and everyone hears why
        announce(loop, f"Parameters: {warning}", SEVERITY_WARNING)
    return Assembly(server, flight_log, reporter)


def flight_logger(loop: Loop, root: Path, unix_time_s: Callable[[], float] | None = time.time,
                  **kwargs: Any) -> FlightLogger:
    """The flight log of a loop's vehicle: everything on its bus, and what it runs on (``ver_hw``: the sensor
    source's class, e.g. SimSensors in SIL) in the log's INFO."""
    bus = loop.bus
    info = {"ver_hw": type(loop.vehicle.source).__name__,
            "ver_sw_release": (pack_version(autopilot.__version__), "uint32_t")}
    plugins = getattr(loop, "plugins", None)
    if plugins:  # every slot's name as flown, so a log says which algorithms made it (the log starts at arming)
        info["sys_plugins"] = ",".join(f"{slot}={name}" for slot, name in plugins.items())
    kwargs.setdefault("say", lambda text, severity: announce(loop, text, severity))
    return FlightLogger(bus, loop.params, root, unix_time_s, info=info, **kwargs)


class Reporter:
    """The console: every announcement as it is published, and every ``every_s`` of loop time the backend's
    ``status_line(now_s)``."""

    def __init__(self, loop: Loop, say: Callable[[str], None], every_s: float | None = 5.0) -> None:
        self.loop, self.say, self.every_s = loop, say, every_s
        self.next_s = 0.0
        loop.bus.subscribe(T_ANNOUNCEMENT, self._announce)

    def _announce(self, a: Announcement) -> None:
        self.say(f"[{a.timestamp_s:7.1f}s] {a.text}")

    def __call__(self, now_s: float) -> None:
        if self.every_s is None or now_s < self.next_s:
            return
        line = self.loop.status_line(now_s)
        if line is not None:
            self.next_s = now_s + self.every_s
            self.say(line)


def announce(loop: Loop, text: str, severity: int = SEVERITY_INFO) -> None:
    """A line from the runtime itself (HIL link reports, loop overruns) to the operator, like any other."""
    loop.bus.publish(T_ANNOUNCEMENT, Announcement(loop.now_s, text, severity))
