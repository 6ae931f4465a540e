"""The thin I/O layer: MAVLink links opened from pymavlink-style URLs, non-blocking, bytes in and out.

Like PX4 SITL, the vehicle sends to 127.0.0.1:14550 (QGroundControl) and 127.0.0.1:14540 (MAVSDK,
offboard APIs) by default, so they find it with no configuration, and listens on 127.0.0.1:14280 for a payload
or companion computer, as PX4 SITL's payload link. Messages are forwarded between the links (``endpoint.py``).
Any pymavlink URL adds a link:
``udpout:HOST:PORT`` (we send first; replies come back to our port), ``udpin:HOST:PORT`` (we listen; we
answer whoever wrote), ``tcpin:HOST:PORT`` (one client at a time), ``tcp:HOST:PORT``, or a serial device
``/dev/ttyAMA0,921600`` (pyserial needed). Every link gets all of the vehicle's traffic.

A URL may end in a link option for MAVLink 2 signing (``autopilot/mavlink/signing.py``): ``?signing=setup`` marks
the one link on which SETUP_SIGNING is accepted (default: the first link), ``?signing=off`` keeps a link outside
signing (a telemetry radio, a companion that has no key): ``/dev/ttyAMA0,57600?signing=off``.

The sockets are pymavlink's (``mavutil``; its UDP and TCP sockets are non-blocking, serial has a zero
timeout), but only their raw bytes are used: decoding is the endpoint's job.
"""

from __future__ import annotations

import select
from collections.abc import Callable, Collection, Hashable, Iterable
from typing import Protocol

# PX4 SITL's instance 0 (px4-rc.mavlink) also listens on 14280 for a payload or companion computer (its "onboard"
# link, answering to 14030) and on 13030 for a gimbal: a companion's MAVSDK writes to 14280 (PX4's
# test_mavlink_battery_status.py). We listen there too, on loopback only, answering whoever wrote; no gimbal link
# (no gimbal here). pymavlink binds with SO_REUSEADDR, so a second vehicle on the machine does not fail to start,
# but shares the port: give it its own instance (--instance N: 14280+N) or links (--mavlink).
GCS_PORT, API_PORT, PAYLOAD_PORT = 14550, 14540, 14280
MAX_INSTANCE = 249  # system id N+1 must stay a MAVLink system id (1..250; PX4's MAV_SYS_ID range)


def api_port(instance: int, base: int = API_PORT) -> int:
    """The API/offboard link's remote port of SITL instance N (PX4's px4-rc.mavlink): 14540+N up to instance 9;
    from 10 on PX4 sends them all to 14549, since 14550 would be the ground station's port (an API client there
    tells the vehicles apart by system id)."""
    return base + min(instance, 9)


def instance_urls(instance: int = 0, gcs_port: int = GCS_PORT, api_base: int = API_PORT,
                  payload_base: int = PAYLOAD_PORT) -> tuple[str, str, str]:
    """PX4 SITL instance N's links: the ground station's 14550 (every instance sends there; QGroundControl tells
    them apart by system id), the API port (``api_port``) and the payload link listening on 14280+N. The ports
    can be moved (a swarm on free ports, in the tests), the scheme stays."""
    if not 0 <= instance <= MAX_INSTANCE:
        raise ValueError(f"instance {instance}: expected 0..{MAX_INSTANCE} (system id N+1 up to 250)")
    return (f"udpout:127.0.0.1:{gcs_port}", f"udpout:127.0.0.1:{api_port(instance, api_base)}",
            f"udpin:127.0.0.1:{payload_base + instance}")


DEFAULT_URLS = instance_urls(0)
READ_SIZE = 4096  # per read, for stream links (TCP, serial); a UDP read is one datagram
MAX_READS_PER_POLL = 64  # per link: a flood cannot starve the control loop
_NET_SCHEMES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcpin:", "tcp:")
SIGNING_SETUP, SIGNING_OFF = "setup", "off"  # the values of a link's ?signing= option


def split_url(url: str) -> tuple[str, dict[str, str]]:
    """``("udpin:0.0.0.0:14550", {"signing": "off"})`` for ``udpin:0.0.0.0:14550?signing=off``: the link as
    pymavlink opens it, and its options; ValueError for an option we do not know."""
    base, sep, query = url.partition("?")
    options: dict[str, str] = {}
    for part in query.split("&") if sep else ():
        name, eq, value = part.partition("=")
        if not (eq and name == "signing" and value in (SIGNING_SETUP, SIGNING_OFF)) or name in options:
            raise ValueError(f"MAVLink URL {url!r}: the only link option is ?signing=setup or ?signing=off")
        options[name] = value
    return base, options


def check_url(url: str) -> str:
    """The URL if we can open links like it; ValueError saying what is expected otherwise."""
    base, _ = split_url(url)
    for scheme in _NET_SCHEMES:
        if base.startswith(scheme):
            host, sep, port = base[len(scheme):].rpartition(":")
            if not (sep and host and port.isdigit() and 0 <= int(port) <= 65535):
                raise ValueError(f"MAVLink URL {url!r}: expected {scheme}HOST:PORT")
            return url
    if base.startswith("/") or base.upper().startswith("COM"):
        return url  # a serial device, optionally ",BAUD"
    raise ValueError(f"MAVLink URL {url!r}: expected udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT, "
                     f"tcp:HOST:PORT or a serial device such as /dev/ttyAMA0,921600")


def signing_links(urls: Iterable[str]) -> tuple[int | None, frozenset[int]]:
    """Which links (indices into ``urls``) the URLs mark: the one that takes SETUP_SIGNING (None: unmarked, so the
    first) and those outside signing. ValueError if two links claim the setup."""
    setup: list[int] = []
    unsigned = set()
    for i, url in enumerate(urls):
        value = split_url(url)[1].get("signing")
        if value == SIGNING_SETUP:
            setup.append(i)
        elif value == SIGNING_OFF:
            unsigned.add(i)
    if len(setup) > 1:
        raise ValueError("MAVLink links: only one may be ?signing=setup, the link that takes SETUP_SIGNING")
    return (setup[0] if setup else None), frozenset(unsigned)


def mark_signing_setup(urls: Iterable[str], setup_url: str) -> tuple[str, ...]:
    """``urls`` with the one naming the same link as ``setup_url`` marked ``?signing=setup``; ValueError saying why
    if no link is that one, or it is outside signing, or another link is marked already."""
    urls = tuple(urls)
    want = split_url(setup_url)[0]
    bases = [split_url(u) for u in urls]
    matches = [i for i, (base, _) in enumerate(bases) if base == want]
    if not matches:
        listed = ", ".join(urls) if urls else "none"
        raise ValueError(f"--signing-setup-link {setup_url}: not one of the MAVLink links ({listed})")
    i = matches[0]
    if bases[i][1].get("signing") == SIGNING_OFF:
        raise ValueError(f"--signing-setup-link {setup_url}: that link is ?signing=off; the link that takes the "
                         f"key must be signed")
    others = [urls[j] for j, (_, o) in enumerate(bases) if j != i and o.get("signing") == SIGNING_SETUP]
    if others:
        raise ValueError(f"--signing-setup-link {setup_url}: {others[0]} is marked ?signing=setup already")
    marked = f"{bases[i][0]}?signing={SIGNING_SETUP}"
    return urls[:i] + (marked,) + urls[i + 1:]


class Link:
    """One pymavlink connection, used for its bytes only."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil  # only where links are opened: the core never needs it

        self.url = check_url(url)
        base = split_url(url)[0]  # the link options are ours, not pymavlink's
        # Reconnecting is blocking for TCP (connect with retries and sleeps): only serial reopens by itself.
        serial = not base.startswith(_NET_SCHEMES)
        self.conn = mavutil.mavlink_connection(base, source_system=1, source_component=1, autoreconnect=serial)
        self.bytes_in = self.bytes_out = 0
        # A UDP socket keeps its descriptor: asking it whether anything is waiting costs a quarter of a read that
        # finds nothing (pymavlink's recv raises and catches EAGAIN), and the links are read every tick.
        self._waiting: Callable[[int], list[tuple[int, int]]] | None = None
        fd = getattr(self.conn, "fd", None)
        if base.startswith(("udpin:", "udpout:", "udp:", "udpbcast:")) and isinstance(fd, int):
            poller = select.poll()
            poller.register(fd, select.POLLIN)  # errors (an ICMP refusal) are reported too: read, which clears them
            self._waiting = poller.poll

    def read(self) -> bytes:
        waiting = self._waiting
        if waiting is not None and not waiting(0):
            return b""
        data = self.conn.recv(READ_SIZE)
        if not data:
            return b""  # pymavlink answers "" (a str) when nothing is waiting
        data = bytes(data)
        self.bytes_in += len(data)
        return data

    def write(self, packet: bytes) -> None:
        self.conn.write(packet)
        self.bytes_out += len(packet)

    def close(self) -> None:
        self.conn.close()


class TransportLike(Protocol):
    """What the server needs of its links (``Transport``, or a test's own): read all, write all or some, close."""

    def receive(self) -> list[tuple[int, bytes]]: ...

    def send(self, packets: Iterable[bytes], links: Collection[Hashable] | None = None) -> None: ...

    def close(self) -> None: ...


class Transport:
    """All links at once: ``receive()`` polls every link, ``send()`` writes every packet to every link (or to the
    ones named: with signing on, each signed link gets its own signed copy of each packet)."""

    def __init__(self, urls: Iterable[str] = DEFAULT_URLS) -> None:
        self.links: list[Link] = []
        try:
            for url in urls:
                self.links.append(Link(url))
        except BaseException:
            self.close()
            raise

    def receive(self) -> list[tuple[int, bytes]]:
        """What arrived since the last call, as (link index, bytes); never blocks."""
        chunks = []
        for i, link in enumerate(self.links):
            for _ in range(MAX_READS_PER_POLL):
                try:
                    data = link.read()
                except OSError:
                    break  # a link that errors now may recover (TCP reconnect, USB replug)
                if not data:
                    break
                chunks.append((i, data))
        return chunks

    def fds(self) -> list[int] | None:
        """The links' file descriptors, for a loop that sleeps until input arrives; None if a link has none (it
        must be polled). Asked again before every wait: a TCP link's descriptor changes when a client connects."""
        fds = []
        for link in self.links:
            fd = getattr(link.conn, "fd", None)
            if fd is None:
                return None
            fds.append(fd)
        return fds

    def send(self, packets: Iterable[bytes], links: Collection[Hashable] | None = None) -> None:
        """Write ``packets`` to every link, or only to those whose index is in ``links``."""
        packets = list(packets)
        for i, link in enumerate(self.links):
            if links is not None and i not in links:
                continue
            for packet in packets:
                try:
                    link.write(packet)
                except OSError:
                    break

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.links = []
