"""The HIL link's bytes: one TCP or UDP socket between a simulator and an autopilot, MAVLink 2 framing.

Who listens is PX4's convention (``simulator_mavlink``): over TCP the simulator listens (port 4560) and the
autopilot connects, retrying until the simulator is up; over UDP the autopilot binds a port and the
simulator sends to it first, the autopilot answering whoever wrote. TCP_NODELAY on both ends: a step is a
few small messages each way and Nagle's delay would be most of the round trip.

``receive(timeout_s)`` waits at most that long for data and returns the messages decoded from it (pymavlink
parses, robustly: garbage is skipped). No thread: the owner's loop calls it.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink

DEFAULT_PORT = 4560  # PX4's simulator port
READ_SIZE = 65536
SIM_SYSTEM, SIM_COMPONENT = 1, 200  # as PX4's Gazebo plugin sends
AUTOPILOT_SYSTEM, AUTOPILOT_COMPONENT = 1, 1


class HilClosed(ConnectionError):
    """The peer closed the TCP connection."""


def parse_address(text: str, default_host: str = "0.0.0.0") -> tuple[str, int]:
    """'HOST:PORT' or 'PORT' -> (host, port); ValueError saying what is expected."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host = default_host
    if not (host and port.isdigit() and 0 <= int(port) <= 65535):
        raise ValueError(f"expected HOST:PORT or PORT, got {text!r}")
    return host, int(port)


def parse_sim_url(url: str) -> tuple[str, str, int]:
    """'tcp:HOST:PORT' (connect to a simulator listening there) or 'udp:HOST:PORT' (bind there; the
    simulator sends to it) -> (scheme, host, port); ValueError naming the forms."""
    scheme, sep, rest = url.partition(":")
    if sep and scheme in ("tcp", "udp"):
        try:
            host, port = parse_address(rest)
        except ValueError:
            pass
        else:
            if rest.count(":") == 1:
                return scheme, host, port
    raise ValueError(f"simulator URL {url!r}: expected tcp:HOST:PORT (the simulator listens there) "
                     f"or udp:HOST:PORT (this end binds it; the simulator sends to it)")


class HilSocket:
    """One HIL connection. Build it with the classmethods; ``send`` bytes, ``receive`` messages."""

    def __init__(self, sock: socket.socket, stream: bool, peer: tuple[str, int] | None, system: int,
                 component: int, fixed_peer: bool = False) -> None:
        self.sock = sock
        self.stream = stream
        self.peer = peer  # UDP: where to send (None until someone wrote to a bound socket)
        self.fixed_peer = fixed_peer  # UDP: a connected socket that talks to ``peer`` only
        self.closed = False
        self._out = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self._in = mavlink.MAVLink(None)
        self._in.robust_parsing = True

    # --- construction ---
    @classmethod
    def tcp_listen(cls, host: str, port: int) -> socket.socket:
        """The simulator's listening socket (accept with ``tcp_accept``)."""
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((host, port))
            listener.listen(1)
        except OSError:
            listener.close()
            raise
        return listener

    @classmethod
    def tcp_accept(cls, listener: socket.socket, timeout_s: float | None = None,
                   system: int = SIM_SYSTEM) -> HilSocket | None:
        """The next autopilot to connect, or None after ``timeout_s`` (None: wait for ever). ``system``: the
        simulator's MAVLink system id (PX4's multi-vehicle Gazebo gives instance N's model N+1)."""
        ready, _, _ = select.select([listener], [], [], timeout_s)
        if not ready:
            return None
        sock, peer = listener.accept()
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return cls(sock, True, peer, system, SIM_COMPONENT)

    @classmethod
    def tcp_connect(cls, host: str, port: int, timeout_s: float | None = None, retry_s: float = 0.05,
                    wall_clock: Callable[[], float] = time.monotonic,
                    sleep: Callable[[float], None] = time.sleep, system: int = AUTOPILOT_SYSTEM) -> HilSocket:
        """The autopilot's end: connect, retrying while the simulator is not up yet (as PX4 does);
        TimeoutError after ``timeout_s`` (None: for ever). ``system``: the autopilot's MAV_SYS_ID."""
        deadline = None if timeout_s is None else wall_clock() + timeout_s
        while True:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                sock.connect((host, port))
            except (ConnectionRefusedError, ConnectionAbortedError, TimeoutError):
                sock.close()
                if deadline is not None and wall_clock() >= deadline:
                    raise TimeoutError(f"no simulator accepted a connection on tcp:{host}:{port} "
                                       f"within {timeout_s:g} s") from None
                sleep(retry_s)
                continue
            except OSError:
                sock.close()
                raise
            return cls(sock, True, (host, port), system, AUTOPILOT_COMPONENT)

    @classmethod
    def udp_bind(cls, host: str, port: int, system: int = AUTOPILOT_SYSTEM) -> HilSocket:
        """The autopilot's end over UDP: listen; replies go to whoever sent last."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except OSError:
            sock.close()
            raise
        return cls(sock, False, None, system, AUTOPILOT_COMPONENT)

    @classmethod
    def udp_to(cls, host: str, port: int, system: int = SIM_SYSTEM) -> HilSocket:
        """The simulator's end over UDP: send to the autopilot's port (from an ephemeral one)."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.connect((host, port))  # fixes the peer: stray datagrams from elsewhere are not read
        except OSError:
            sock.close()
            raise
        return cls(sock, False, (host, port), system, SIM_COMPONENT, fixed_peer=True)

    @property
    def local_address(self) -> tuple[str, int]:
        address: tuple[str, int] = self.sock.getsockname()[:2]  # (Any to mypy: the shape is the family's)
        return address

    # --- traffic ---
    def send(self, *msgs: mavlink.MAVLink_message) -> None:
        """Send messages as one write (one datagram over UDP). Nothing is sent before a UDP peer wrote."""
        data = b"".join(m.pack(self._out) for m in msgs)
        if self.closed:
            raise HilClosed("the HIL connection is closed")
        try:
            if self.stream:
                self.sock.sendall(data)
            elif self.fixed_peer:
                self.sock.send(data)
            elif self.peer is not None:
                self.sock.sendto(data, self.peer)
            else:
                return
        except (BrokenPipeError, ConnectionResetError) as e:
            self.closed = True
            raise HilClosed(f"the peer closed the HIL connection ({e.strerror})") from None
        except ConnectionRefusedError:
            pass  # UDP: nobody listening there (yet); the lockstep wait re-sends

    def receive(self, timeout_s: float = 0.0) -> list[mavlink.MAVLink_message]:
        """Messages that arrive within ``timeout_s`` (all that are waiting once something is); [] if none.
        HilClosed when a TCP peer has closed."""
        if self.closed:
            raise HilClosed("the HIL connection is closed")
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        if not ready:
            return []
        out: list[mavlink.MAVLink_message] = []
        while True:
            try:
                if self.stream:
                    data = self.sock.recv(READ_SIZE)
                    if not data:
                        self.closed = True
                        if out:
                            return out
                        raise HilClosed("the peer closed the HIL connection")
                else:
                    data, sender = self.sock.recvfrom(READ_SIZE)
                    if not self.fixed_peer:
                        self.peer = sender
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                break  # UDP: an earlier datagram found no listener
            except ConnectionResetError:
                self.closed = True
                raise HilClosed("the peer reset the HIL connection") from None
            for m in self._in.parse_buffer(data) or ():
                if m.get_type() != "BAD_DATA":
                    out.append(m)
            ready, _, _ = select.select([self.sock], [], [], 0.0)
            if not ready:
                break
        return out

    def close(self) -> None:
        self.closed = True
        self.sock.close()

