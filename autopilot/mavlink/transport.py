"""The thin I/O layer: MAVLink links opened from pymavlink-style URLs, non-blocking, bytes in and out.

Like PX4 SITL, the vehicle sends to 127.0.0.1:14550 (QGroundControl) and 127.0.0.1:14540 (MAVSDK,
offboard APIs) by default, so they find it with no configuration. Any pymavlink URL adds a link:
``udpout:HOST:PORT`` (we send first; replies come back to our port), ``udpin:HOST:PORT`` (we listen; we
answer whoever wrote), ``tcpin:HOST:PORT`` (one client at a time), ``tcp:HOST:PORT``, or a serial device
``/dev/ttyAMA0,921600`` (pyserial needed). Every link gets all of the vehicle's traffic.

The sockets are pymavlink's (``mavutil``; its UDP and TCP sockets are non-blocking, serial has a zero
timeout), but only their raw bytes are used: decoding is the endpoint's job.
"""

from __future__ import annotations

from collections.abc import Iterable

DEFAULT_URLS = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540")
READ_SIZE = 4096  # per read, for stream links (TCP, serial); a UDP read is one datagram
MAX_READS_PER_POLL = 64  # per link: a flood cannot starve the control loop
_NET_SCHEMES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcpin:", "tcp:")


def check_url(url: str) -> str:
    """The URL if we can open links like it; ValueError saying what is expected otherwise."""
    for scheme in _NET_SCHEMES:
        if url.startswith(scheme):
            host, sep, port = url[len(scheme):].rpartition(":")
            if not (sep and host and port.isdigit() and 0 <= int(port) <= 65535):
                raise ValueError(f"MAVLink URL {url!r}: expected {scheme}HOST:PORT")
            return url
    if url.startswith("/") or url.upper().startswith("COM"):
        return url  # a serial device, optionally ",BAUD"
    raise ValueError(f"MAVLink URL {url!r}: expected udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT, "
                     f"tcp:HOST:PORT or a serial device such as /dev/ttyAMA0,921600")


class Link:
    """One pymavlink connection, used for its bytes only."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil  # only where links are opened: the core never needs it

        self.url = check_url(url)
        # Reconnecting is blocking for TCP (connect with retries and sleeps): only serial reopens by itself.
        serial = not url.startswith(_NET_SCHEMES)
        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=1, autoreconnect=serial)
        self.bytes_in = self.bytes_out = 0

    def read(self) -> bytes:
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


class Transport:
    """All links at once: ``receive()`` polls every link, ``send()`` writes every packet to every link."""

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

    def send(self, packets: Iterable[bytes]) -> None:
        packets = list(packets)
        for link in self.links:
            for packet in packets:
                try:
                    link.write(packet)
                except OSError:
                    break

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.links = []
