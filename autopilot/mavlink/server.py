"""The vehicle's MAVLink server: the endpoint with its services for one vehicle, and the links.

The server sees the vehicle through the two seams only: what the vehicle publishes on the bus (read through
``VehicleState``, or subscribed to) and ``VehicleCommands`` for everything it asks. What it says to the operator
it publishes as an ``Announcement`` on the bus, like the commander's lines, and STATUSTEXT sends them all; the
console and the flight log subscribe to the same topic.

``poll(now_s)`` is one round, called every tick of the loop (before the vehicle's step) and while a paced
loop waits: read every link without blocking, dispatch, tick the services, send what they produced. Services
are added one per protocol; a new one is one more ``endpoint.add``.

MAVLink 2 signing (``signing.py``) is the endpoint's, for the links of ``urls``: the one marked ``?signing=setup``
(else the first) takes SETUP_SIGNING, those marked ``?signing=off`` stay unsigned; the key lives in ``state_dir``.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Hashable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import development as mavlink

import autopilot
from autopilot.core.bus import Bus
from autopilot.core.commands import VehicleCommands
from autopilot.core.failures import UNIT_MAVLINK_SIGNAL, UNIT_RC_SIGNAL, FailureInjector
from autopilot.core.frames import GeoOrigin
from autopilot.core.handling import AirframeHandler
from autopilot.core.messages import SEVERITY_INFO, Announcement
from autopilot.core.topics import T_ANNOUNCEMENT
from autopilot.flightlog.logger import FlightLogger
from autopilot.mavlink.endpoint import Endpoint, Route
from autopilot.mavlink.health import SensorWatch
from autopilot.mavlink.services.actuators import Actuators
from autopilot.mavlink.services.calibration import GyroCalibrationService
from autopilot.mavlink.services.commands import CommandService
from autopilot.mavlink.services.component_metadata import MSG_ID_COMPONENT_METADATA, ComponentMetadata
from autopilot.mavlink.services.follow_target import FollowTargetService
from autopilot.mavlink.services.ftp import FtpService
from autopilot.mavlink.services.ground_truth import GroundTruth
from autopilot.mavlink.services.handling import HandlingService
from autopilot.mavlink.services.heartbeat import Heartbeat
from autopilot.mavlink.services.logs import LogService
from autopilot.mavlink.services.mission import MissionService
from autopilot.mavlink.services.params import ParamService
from autopilot.mavlink.services.sensor_telemetry import ExternalBatteries, SampleTap, SensorTelemetry
from autopilot.mavlink.services.setpoint_telemetry import SetpointTelemetry
from autopilot.mavlink.services.setpoints import SetpointService
from autopilot.mavlink.services.standard_modes import CURRENT_MODE_HZ, StandardModes
from autopilot.mavlink.services.statustext import StatusText
from autopilot.mavlink.services.telemetry import Telemetry
from autopilot.mavlink.services.timesync import Timesync
from autopilot.mavlink.services.version import AutopilotVersion, protocol_version
from autopilot.mavlink.signing import Signing
from autopilot.mavlink.state import VehicleState
from autopilot.mavlink.transport import DEFAULT_URLS, Transport, TransportLike, signing_links, split_url

if TYPE_CHECKING:
    from autopilot.core.params import Params

PROTOCOL_VERSION_ID = 300  # not in pymavlink's dialects; services/version.py defines it


_STICK_MESSAGES = frozenset(("MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE"))


def _delivered(failures: FailureInjector, msg: mavlink.MAVLink_message) -> bool:
    """Whether the link delivers ``msg`` while failures are injected, as PX4's SITL: with the MAVLink signal off
    nothing arrives but MAV_CMD_INJECT_FAILURE for the MAVLink signal itself (the one way a ground station can end
    the test); with the RC signal off no stick input arrives. The vehicle goes on sending: the ground station
    sees what the vehicle makes of the silence (its failsafe's STATUSTEXT)."""
    name = msg.get_type()
    if failures.signal_lost(UNIT_MAVLINK_SIGNAL):
        return name in ("COMMAND_LONG", "COMMAND_INT") and msg.command == mavlink.MAV_CMD_INJECT_FAILURE \
            and int(msg.param1) == UNIT_MAVLINK_SIGNAL
    return not (name in _STICK_MESSAGES and failures.signal_lost(UNIT_RC_SIGNAL))


class MavlinkServer:
    def __init__(
        self,
        bus: Bus,
        commands: VehicleCommands,
        params: Params,
        origin: tuple[float, float, float],
        urls: Iterable[str] = DEFAULT_URLS,
        transport: TransportLike | None = None,
        unix_time_s: Callable[[], float] | None = time.time,
        raise_errors: bool = False,
        state_dir: str | Path | None = None,
        flight_log: FlightLogger | None = None,
        failures: FailureInjector | None = None,
        handling: AirframeHandler | None = None,
    ) -> None:
        """``bus`` and ``commands`` are the vehicle's seams; ``params`` its parameter table. ``origin`` (lat deg,
        lon deg, alt m) is where local NED (0, 0, 0) is on the globe. ``transport`` (anything with ``receive()``,
        ``send(packets)``, ``close()``) replaces the links opened from ``urls``. ``state_dir`` keeps the accepted
        mission across restarts (None: in memory only). ``flight_log`` (built and closed by the runtime) is what
        the log protocol lists and downloads, and gets every packet both ways in its .tlog; None: no logs.
        ``state_dir`` also keeps the MAVLink signing key (``signing.py``); a URL's ``?signing=`` marks its link.
        ``failures`` is the simulated world MAV_CMD_INJECT_FAILURE breaks (SIL's ``Sil.failures``); None: the command
        is UNSUPPORTED, as on a vehicle without a simulator. ``handling`` is the simulated world's hands that turn the
        airframe for the ground calibrations (SIL's ``Sil.handling``, MAV_CMD_USER_1); None: UNSUPPORTED."""
        self.bus = bus
        self.vehicle_commands = commands
        self.state = state = VehicleState(bus)
        self.origin = GeoOrigin(*origin)
        self.flight_log = flight_log
        self._now_s = 0.0
        urls = tuple(urls)
        setup_link, unsigned_links = signing_links(urls)  # ValueError for two setup links
        links: dict[Hashable, str] = {i: split_url(url)[0] for i, url in enumerate(urls)} or {0: "link 0"}
        self.signing = Signing(links, setup_link, unsigned_links, state_dir, unix_time_s, self.say,
                               lambda: state.armed)
        self._log_link = next(iter(links))  # with signing on each link gets its own copy: the .tlog keeps one
        # Every link forwards to every other, as PX4 SITL's instances (each started with -f, MAV_x_FORWARD 1). A given
        # transport has links of its own (the URLs are not opened): those are learnt as they are heard from.
        # The system id is read once, as PX4 reads MAV_SYS_ID at boot: a ground station must not see a vehicle
        # change its identity under it (a PARAM_SET of it is stored and applies at the next start).
        system_id = int(params["MAV_SYS_ID"])
        self.endpoint = ep = Endpoint(system_id=system_id, raise_errors=raise_errors, signing=self.signing,
                                      links=links if urls and transport is None else ())
        if failures is not None and hasattr(failures, "signal_lost"):
            ep.accept = functools.partial(_delivered, failures)  # injected link failures (RC, MAVLink signal)
        say = self.say
        self.sensors = SensorWatch(bus)
        self.statustext = ep.add(StatusText(bus, ep.send))
        self.heartbeat = ep.add(Heartbeat(state, commands, ep.send))
        self.params = ep.add(ParamService(params, ep.send, say))
        self.telemetry = ep.add(Telemetry(state, params, self.origin, ep.send, self.sensors, unix_time_s))
        self.commands = ep.add(CommandService(state, commands, params, self.origin, ep.send, say, self.telemetry,
                                              failures))
        self.mission = ep.add(MissionService(state, commands, self.origin, ep.send, say, state_dir))
        self.commands.handlers.update(self.mission.command_handlers())
        self.actuators = ep.add(Actuators(state, params))
        self.commands.handlers.update(self.actuators.command_handlers())
        self.mission.on_set_actuator = self.actuators.set  # a mission's DO_SET_ACTUATOR, when it is reached
        # On request (MAVSDK's set_rate_actuator_output_status), as PX4 streams it on a ground-station link.
        self.telemetry.add_stream(mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, self.actuators.output_status)
        self.calibration = ep.add(GyroCalibrationService(state, commands, params, say, self.origin))
        self.commands.handlers.update(self.calibration.command_handlers())
        self.handling = HandlingService(handling)
        self.commands.handlers.update(self.handling.command_handlers())
        self.setpoints = ep.add(SetpointService(state, commands, self.origin, say))
        self.follow_target = ep.add(FollowTargetService(commands, self.origin, say))
        self.modes = ep.add(StandardModes(state, ep.send))
        self.version = AutopilotVersion(ep.handled, ep.system_id)
        # Other services' messages, streamed and requested (REQUEST_MESSAGE) like the telemetry's own.
        self.telemetry.add_stream(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, self.version.message)
        self.telemetry.add_stream(PROTOCOL_VERSION_ID, protocol_version)
        self.telemetry.add_stream(mavlink.MAVLINK_MSG_ID_CURRENT_MODE, self.modes.current_mode, CURRENT_MODE_HZ)
        self.telemetry.add_stream(mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR, self.modes.monitor)
        self.commands.requests[mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES] = self.modes.request
        truth = self.ground_truth = GroundTruth(bus, self.origin)  # SIL and HIL only: T_TRUTH on the bus
        self.telemetry.add_stream(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, truth.message,
                                  available=truth.available)
        self.external_batteries = ep.add(ExternalBatteries(ep.system_id, ep.component_id))
        self.sensor_telemetry = SensorTelemetry(state, self.origin, SampleTap(bus, self.sensors),
                                                self.external_batteries)
        self.sensor_telemetry.register(self.telemetry.add_stream)
        for msg_id, build, rate_hz in SetpointTelemetry(state, self.origin).streams():
            self.telemetry.add_stream(msg_id, build, rate_hz)
        self.telemetry.battery_fields = self.sensor_telemetry.sys_status_battery
        self.telemetry.battery_healthy = self.sensor_telemetry.battery_healthy
        self.timesync = ep.add(Timesync(ep.send))
        self.logs = ep.add(LogService(flight_log.store if flight_log is not None else None, ep.send,
                                      lambda: flight_log.path if flight_log is not None else None))
        # MAVLink FTP: param.pck, the logs (read-only), the component metadata, a scratch directory in the state.
        self.metadata = ComponentMetadata(params.table, firmware=autopilot.__version__)
        self.telemetry.add_stream(MSG_ID_COMPONENT_METADATA, self.metadata.message)
        scratch = Path(state_dir) / "ftp" if state_dir is not None else None
        if scratch is not None:
            scratch.mkdir(parents=True, exist_ok=True)
        self.ftp = ep.add(FtpService(params, ep.send, say,
                                     log_root=flight_log.store.root if flight_log is not None else None,
                                     scratch=scratch, files=self.metadata.files))
        self.transport = transport if transport is not None else Transport(urls)

    def burst_limit_s(self) -> float:
        """The longest burst a paced loop may send this server's messages in, in the server's (simulated) seconds:
        half the shortest stream period, so each stream's messages leave at most half a period late and never two
        in one burst (inf: nothing streams)."""
        return 0.5 * self.telemetry.shortest_period_s()

    def say(self, text: str, severity: int = SEVERITY_INFO) -> None:
        """A service's words to the operator: an announcement on the bus, so STATUSTEXT, the console and the
        flight log all get it, once."""
        self.bus.publish(T_ANNOUNCEMENT, Announcement(self._now_s, text, severity))

    def poll(self, now_s: float) -> None:
        self._now_s = now_s
        self.sensors.tick(now_s)  # samples published from now on arrived at now_s
        ep = self.endpoint
        log = self.flight_log
        for link, data in self.transport.receive():
            # Into the .tlog before it is acted on: the log open when a packet arrived is the one it belongs
            # to (an arming starts a log and a disarming ends one while the command is handled).
            if log is not None:
                log.record_received(data, now_s, link)
            ep.receive(data, now_s, link)
        ep.tick(now_s)
        routed = ep.drain_routed()
        run: list[bytes] = []
        for i, (route, packet) in enumerate(routed):  # runs of packets for the same links, in order
            run.append(packet)
            if i + 1 == len(routed) or routed[i + 1][0] != route:
                self._send(run, route, now_s)
                run = []

    def _send(self, packets: list[bytes], route: Route, now_s: float) -> None:
        if route is None:
            self.transport.send(packets)  # signing off: any transport with send(packets) will do
        else:
            self.transport.send(packets, links=route)
        if self.flight_log is not None and (route is None or self._log_link in route):
            self.flight_log.record_sent(packets, now_s)

    def close(self) -> None:
        """Close the links and stop listening to the bus (the flight log is the runtime's to close)."""
        for part in (self.sensors, self.sensor_telemetry, self.statustext, self.mission, self.calibration):
            part.close()
        self.signing.close()  # the latest signing timestamp, so the next start carries on after it
        self.transport.close()
