"""Shared pieces of the MAVLink tests: a ground station that speaks bytes, and the server on lockstep SIL
with an in-memory transport (no sockets), so every test drives the real core with real packets."""

from __future__ import annotations

import time
from types import SimpleNamespace

from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.topics import T_ANNOUNCEMENT, T_BATTERY
from autopilot.mavlink.server import MavlinkServer
from autopilot.runtime.sil import Sil

GCS_SYSTEM, GCS_COMPONENT = 255, 190
UNIX_TIME_S = 1_700_000_000.25


class _Sink:
    def __init__(self) -> None:
        self.data: list[bytes] = []

    def write(self, data) -> None:
        self.data.append(bytes(data))


class BytesGcs:
    """Encodes what a ground station would send and decodes what the vehicle sent, with pymavlink."""

    def __init__(self, system: int = GCS_SYSTEM, component: int = GCS_COMPONENT) -> None:
        self._sink = _Sink()
        self.mav = mavlink.MAVLink(self._sink, srcSystem=system, srcComponent=component)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True

    def encode(self, msg) -> bytes:
        self.mav.send(msg)
        return self._sink.data.pop()

    def decode(self, packets) -> list:
        out = []
        for p in packets:
            out.extend(m for m in self._parser.parse_buffer(p) or [] if m.get_type() != "BAD_DATA")
        return out


class MemoryTransport:
    def __init__(self) -> None:
        self.inbox: list[tuple[int, bytes]] = []
        self.sent: list[bytes] = []

    def receive(self) -> list[tuple[int, bytes]]:
        chunks, self.inbox = self.inbox, []
        return chunks

    def send(self, packets) -> None:
        self.sent.extend(packets)

    def close(self) -> None:
        pass


class Rig(SimpleNamespace):
    """Sil + server + a bytes GCS. ``run(s)`` steps and returns the messages the vehicle sent meanwhile."""

    def run(self, seconds: float) -> list:
        self.sil.run_for(seconds)
        return self.take()

    def step(self, n: int = 1) -> list:
        for _ in range(n):
            self.sil.step()
        return self.take()

    def take(self) -> list:
        packets, self.transport.sent = self.transport.sent, []
        return self.gcs.decode(packets)

    def send(self, msg, link: int = 0) -> list:
        """Deliver one GCS message, step one tick (the server reads it in that tick), return the answer."""
        self.transport.inbox.append((link, self.gcs.encode(msg)))
        return self.step()

    def ready(self) -> None:
        c = self.sil.vehicle.commander
        assert self.sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
        self.take()


class NoBattery:
    """The vehicle's bus as on a vehicle without a battery monitor: nothing on T_BATTERY."""

    def __init__(self, bus) -> None:
        self._bus = bus

    def latest(self, topic: str, default=None):
        return default if topic == T_BATTERY else self._bus.latest(topic, default)

    def subscribe(self, topic: str, callback):
        return (lambda: None) if topic == T_BATTERY else self._bus.subscribe(topic, callback)

    def __getattr__(self, name: str):
        return getattr(self._bus, name)


def make_rig(battery: bool = False, **sil_kwargs) -> Rig:
    """``battery``: the server sees the simulated pack (as the CLI's SIL); without, it is a vehicle with none."""
    sil = Sil(seed=0, **sil_kwargs)
    transport = MemoryTransport()
    echoed: list[tuple[float, str]] = []  # every announcement, as the console hears them
    sil.bus.subscribe(T_ANNOUNCEMENT, lambda a: echoed.append((a.timestamp_s, a.text)))
    server = MavlinkServer(sil.bus if battery else NoBattery(sil.bus), sil.commands, sil.params, sil.origin,
                           transport=transport, unix_time_s=lambda: UNIX_TIME_S, raise_errors=True,
                           handling=sil.handling)
    sil.services.append(server.poll)
    return Rig(sil=sil, server=server, transport=transport, gcs=BytesGcs(), echoed=echoed)


def of_type(msgs, name: str) -> list:
    return [m for m in msgs if m.get_type() == name]


WALL_TIMEOUT_S = 10.0


class UdpStation:
    """A pymavlink ground station on an ephemeral UDP port, and the SIL it watches."""

    def __init__(self) -> None:
        self.gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
        port = self.gcs.port.getsockname()[1]
        self.sil = Sil(seed=0)
        self.server = MavlinkServer(self.sil.bus, self.sil.commands, self.sil.params, self.sil.origin,
                                    urls=[f"udpout:127.0.0.1:{port}"], raise_errors=True)
        self.sil.services.append(self.server.poll)
        self.seen: list = []

    def close(self) -> None:
        self.server.close()
        self.gcs.close()

    def drain(self) -> list:
        got = []
        for _ in range(10_000):
            m = self.gcs.recv_match(blocking=False)
            if m is None:
                break
            if m.get_type() != "BAD_DATA":
                got.append(m)
        self.seen.extend(got)
        return got

    def heard(self, sim_s: float = 2.0) -> None:
        """Step until the ground station has heard the vehicle: a udpin station knows no address to send to
        before its first packet, as QGroundControl answers only a vehicle it has heard."""
        self.pump(lambda msgs: bool(self.seen), sim_s)

    def pump(self, until, sim_s: float = 10.0):
        """Step the vehicle and read the ground station until ``until(new_messages)`` is truthy."""
        deadline = time.monotonic() + WALL_TIMEOUT_S
        for _ in range(round(sim_s * self.sil.loop_hz)):
            self.sil.step()
            result = until(self.drain())
            if result:
                return result
            assert time.monotonic() < deadline, "wall-clock timeout"
        raise AssertionError(f"condition not met within {sim_s} s simulated")
