"""The MAVLink core: bytes in, messages to services, messages out as bytes. No sockets, no clock.

pymavlink is only the codec (the MAVLink 2 ``development`` dialect: ``common`` plus the standard-mode
messages). The endpoint keeps one parser per link, because a stream link (TCP, serial) may split a
packet across reads and two links' bytes must never mix in one parser. Each decoded message goes to
the services registered for its type, unless it is addressed to another system or component
(target 0 is broadcast). Whatever services send is encoded with our system and component id and the
running sequence number, and waits in an outbox until ``drain()``.

A service is any object with ``handles`` (message type names, e.g. ``("PARAM_SET",)``),
``handle(msg, now_s)`` and ``tick(now_s)``; it gets a send function at construction and so never sees
the endpoint. Services are ticked in the order they were added, every loop tick; one whose ``needs_tick`` is False
(it acts on messages only, its tick does nothing) is not.

With ``signing`` (``autopilot/mavlink/signing.py``) each link's parser checks signatures once there is a key:
what it refuses never reaches a service (counted in ``refused``), and SETUP_SIGNING goes to the signing state
with the link it came on, never to a service. Each signed link then has its own encoder (its own link id and
timestamp), so every message sent is encoded once per signed link, and once unsigned for the links outside
signing; ``drain_routed()`` says which packet is for which links.

**Forwarding** (PX4's MAVLink router between its instances; mavlink.io/en/guide/routing.html): a message that came
in on one link and is not addressed to us alone goes out unchanged (its bytes as received: system and component
id, sequence, signature) on the other links, never back on the one it came on. As the routing spec says: a
broadcast (no target, or target_system 0) to every other link; one for another system to the links that system
has been heard on; one for another component of our system (or all of them, target_component 0) to the links
a component of ours other than this autopilot has been heard on; one for us (this system and component) is not
forwarded. What signing refused never arrives, so is never forwarded; a signed packet keeps its signature (we
cannot and must not re-sign another's), and our own packets coming back are never sent on. The links to forward
to are the ``links`` given (the server's, from its URLs) and any heard from.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable, Hashable, Iterable
from typing import TYPE_CHECKING, Protocol, TypeVar

from pymavlink.dialects.v20 import development as mavlink

if TYPE_CHECKING:
    from autopilot.mavlink.signing import Signing

SYSTEM_ID = 1
COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
OUTBOX_LIMIT = 10_000  # packets; a caller that never drains loses the oldest, not the process's memory


class Service(Protocol):
    @property
    def handles(self) -> tuple[str, ...]: ...  # read-only: a class's own tuple of names satisfies it

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None: ...

    def tick(self, now_s: float) -> None: ...


S = TypeVar("S", bound=Service)
Route = tuple[Hashable, ...] | None  # the links a packet is for; None: every link


class _Outbox:
    """The file pymavlink's encoders write to: one (route, bytes) per packet, the route set before each send."""

    def __init__(self) -> None:
        self.packets: deque[tuple[Route, bytes]] = deque(maxlen=OUTBOX_LIMIT)
        self.route: Route = None

    def write(self, data: bytes | bytearray) -> None:
        self.packets.append((self.route, bytes(data)))


class Endpoint:
    def __init__(self, system_id: int = SYSTEM_ID, component_id: int = COMPONENT_ID,
                 raise_errors: bool = False, signing: Signing | None = None, links: Iterable[Hashable] = (),
                 forward: bool = True) -> None:
        """``raise_errors``: let a service's exception propagate (tests); otherwise it is counted and
        kept in ``errors`` and the loop flies on: one bad message must not stop the vehicle. ``signing``: the
        vehicle's MAVLink 2 signing (None: none, every link unsigned). ``links``: every link there is, for
        forwarding (links heard from are added); ``forward`` False: route nothing between links."""
        self.system_id = system_id
        self.component_id = component_id
        self.raise_errors = raise_errors
        self._outbox = _Outbox()
        self._encoder = mavlink.MAVLink(self._outbox, srcSystem=system_id, srcComponent=component_id)
        self._parsers: dict[Hashable, mavlink.MAVLink] = {}
        self.signing = signing
        self._signed_encoders: dict[Hashable, mavlink.MAVLink] = {}
        self._unsigned_route: Route = tuple(signing.unsigned_links) if signing is not None else None
        self._services: list[Service] = []
        self._tickers: list[Service] = []  # the services with something to do every tick
        self._routes: dict[str, list[Service]] = {}
        self.received: Counter[str] = Counter()  # by message type, including ignored ones
        self.ignored = 0  # addressed to another system or component
        self.bad = 0  # failed CRC, unknown message id, garbage
        self.refused = 0  # unsigned or wrongly signed while signing is on (and not on PX4's allow-list)
        self.errors: deque[str] = deque(maxlen=20)
        self.forward = forward
        self.links: list[Hashable] = list(dict.fromkeys(links))
        self._heard: dict[tuple[int, int], set[Hashable]] = {}  # (system, component) -> links it was heard on
        self.forwarded = 0  # packets sent on to other links (one per packet, however many links)
        # A link that does not deliver (injected failures in SIL): messages it refuses are dropped before anything
        # sees them, as if they never arrived; None: every message is delivered.
        self.accept: Callable[[mavlink.MAVLink_message], bool] | None = None
        self.dropped = 0

    def add(self, service: S) -> S:
        """Register a service for the message types it handles; returns it."""
        self._services.append(service)
        if getattr(service, "needs_tick", True):
            self._tickers.append(service)
        for name in service.handles:
            self._routes.setdefault(name, []).append(service)
        return service

    def handled(self) -> frozenset[str]:
        """The message types some service handles (what AUTOPILOT_VERSION may claim)."""
        return frozenset(self._routes)

    # --- in ---
    def receive(self, data: bytes, now_s: float, link: Hashable = 0) -> list[mavlink.MAVLink_message]:
        """Decode ``data`` from ``link`` and dispatch every complete message; returns the messages
        that were for us."""
        parser = self._parsers.get(link)
        if parser is None:
            if link not in self.links:
                self.links.append(link)
            parser = self._parsers[link] = mavlink.MAVLink(None, srcSystem=self.system_id,
                                                           srcComponent=self.component_id)
            parser.robust_parsing = True
            if self.signing is not None:
                parser.signing = self.signing.link_state(link)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # robust parsing reports bad data as messages; anything else is garbage too
            self.bad += 1
            return []
        accepted = []
        for msg in msgs:
            name = msg.get_type()
            if name == "BAD_DATA":
                if getattr(msg, "reason", "") == "Invalid signature":  # pymavlink's word for a refusal
                    self.refused += 1
                else:
                    self.bad += 1
                continue
            if self.accept is not None and not self.accept(msg):
                self.dropped += 1
                continue
            self.received[name] += 1
            if self.forward:
                self._route(msg, link)
            if not self._for_us(msg):
                self.ignored += 1
                continue
            accepted.append(msg)
            if name == "SETUP_SIGNING" and self.signing is not None:
                self._call(self.signing.setup, msg, link, now_s)  # it names the link; never forwarded
                continue
            for service in self._routes.get(name, ()):
                self._call(service.handle, msg, now_s)
        return accepted

    @staticmethod
    def _target(msg: mavlink.MAVLink_message) -> tuple[int, int] | None:
        """(target system, target component) of a message that names one (component 0 if it names only a
        system); None for one without a target (a broadcast)."""
        fields = msg.fieldnames
        if "target_system" in fields:
            return msg.target_system, msg.target_component if "target_component" in fields else 0
        if "target" in fields:  # MANUAL_CONTROL names its target system so
            return msg.target, 0
        return None

    def _route(self, msg: mavlink.MAVLink_message, link: Hashable) -> None:
        """Remember where the sender is, and send the packet on to the other links it is for."""
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        me = (self.system_id, self.component_id)
        if source == me:
            return  # our own packet come back (a looped link): neither a sender to remember nor one to pass on
        self._heard.setdefault(source, set()).add(link)
        target = self._target(msg)
        if target is None or target[0] == 0:
            route = [x for x in self.links if x != link]
        elif target[0] != self.system_id:
            route = self._heard_on(lambda s, c: s == target[0], link)
        elif target[1] == self.component_id or (
                target[1] == mavlink.MAV_COMP_ID_MISSIONPLANNER and msg.get_type().startswith("MISSION_")):
            return  # ours alone (see _for_us)
        else:  # another component of our system, or all of them
            route = self._heard_on(lambda s, c: s == self.system_id and c != self.component_id
                                   and (target[1] == 0 or c == target[1]), link)
        if route:
            self._outbox.packets.append((tuple(route), bytes(msg.get_msgbuf())))
            self.forwarded += 1

    def _heard_on(self, match: Callable[[int, int], bool], came_on: Hashable) -> list[Hashable]:
        links: set[Hashable] = set()
        for (system, component), heard in self._heard.items():
            if match(system, component):
                links |= heard
        return [x for x in self.links if x in links and x != came_on]

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        target = self._target(msg)
        if target is None:
            return True
        system, component = target
        if system not in (0, self.system_id):
            return False
        # Older QGroundControl addresses mission traffic to MAV_COMP_ID_MISSIONPLANNER; PX4 answers it.
        return component in (0, self.component_id) or (
            component == mavlink.MAV_COMP_ID_MISSIONPLANNER and msg.get_type().startswith("MISSION_"))

    # --- out ---
    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Encode a message built from the dialect's classes (``mavlink.MAVLink_heartbeat_message(...)``):
        once for every link while signing is off; with signing on, once signed for each signed link and once
        unsigned for the links outside signing."""
        outbox, signing = self._outbox, self.signing
        if signing is None or signing.key is None:
            outbox.route = None
            self._encoder.send(msg)
            return
        if self._unsigned_route:
            outbox.route = self._unsigned_route
            self._encoder.send(msg)
        for link in signing.signed_links:
            outbox.route = (link,)
            self._signed_encoder(link).send(msg)

    def _signed_encoder(self, link: Hashable) -> mavlink.MAVLink:
        encoder = self._signed_encoders.get(link)
        if encoder is None:
            encoder = mavlink.MAVLink(self._outbox, srcSystem=self.system_id, srcComponent=self.component_id)
            assert self.signing is not None  # signed encoders exist only with signing on
            encoder.signing = self.signing.link_state(link)  # the parser's too: one link id, one timestamp
            encoder.seq = self._encoder.seq  # the sequence carries on where it was
            self._signed_encoders[link] = encoder
        return encoder

    def tick(self, now_s: float) -> None:
        if self.signing is not None:
            self._call(self.signing.tick, now_s)  # timestamps to the clock before anything is sent
        # Inline rather than through _call: this runs every tick for every service (a dozen calls a tick).
        for service in self._tickers:
            try:
                service.tick(now_s)
            except Exception as e:
                if self.raise_errors:
                    raise
                self.errors.append(f"{type(e).__name__}: {e}")

    def drain(self) -> list[bytes]:
        """Every packet sent since the last drain, oldest first, one bytes object each (with signing on, one
        message gives a packet per signed link: ``drain_routed`` says where each goes)."""
        return [packet for _, packet in self.drain_routed()]

    def drain_routed(self) -> list[tuple[Route, bytes]]:
        """Every packet sent since the last drain, oldest first, with the links it is for (None: every link)."""
        packets = list(self._outbox.packets)
        self._outbox.packets.clear()
        return packets

    def _call(self, fn: Callable[..., object], *args: object) -> None:
        try:
            fn(*args)
        except Exception as e:
            if self.raise_errors:
                raise
            self.errors.append(f"{type(e).__name__}: {e}")
