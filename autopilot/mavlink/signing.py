"""MAVLink 2 message signing, as PX4 does it (``mavlink_sign_control.cpp``): one secret key for the vehicle, set by
SETUP_SIGNING, kept in the state directory; with a key every packet we send is signed and every unsigned or wrongly
signed packet we get is refused before any service sees it, but for PX4's allow-list (RADIO_STATUS from radios,
ADSB_VEHICLE and COLLISION from traffic receivers, which cannot sign).

pymavlink does the signing and the checking: each link's parser and encoder share one ``MAVLinkSigning`` (the
C library's per-channel ``mavlink_signing_t``), so each link has its own link id and its own outgoing timestamp,
which a signed packet received on it moves forward. All links share the key and one table of the incoming streams'
last timestamps (MAVLink's ``signing_streams``, common to every channel, so a packet recorded on one link cannot be
replayed on another).

Our rules, where PX4's differ or say nothing:
- SETUP_SIGNING is taken on one link only, the secure one (``?signing=setup``, ``--signing-setup-link``; default
  the first link); on any other it is ignored, and a STATUSTEXT says so. Once signing is on it must itself be
  signed with the current key (it is not on the allow-list), so only a key holder can change or remove the key.
  It is refused while armed (PX4 v1.18). An all-zero key with timestamp 0 turns signing off and deletes the file.
- A link marked ``?signing=off`` is outside signing: it neither signs nor checks (a telemetry radio, a companion
  without the key); it gets the unsigned copy of every packet.
- Timestamps never go backwards: the latest is written to the key file whenever it has moved 5 s (of signing
  time) past the stored one, and at close; at start signing begins at max(stored + 5 s, now). While the vehicle
  runs, its timestamp follows the wall clock (when there is one), so a ground station that connects an hour later
  does not take our packets for a replay (MAVLink refuses a new stream more than a minute behind its own time).
- A corrupt key file at boot: signing off, a critical STATUSTEXT saying so, the file left for the operator; the
  vehicle boots.

The key file (``<state_dir>/mavlink_signing_key.json``, mode 0600, written atomically)::

    {"format": "pyquad-mavlink-signing-key/1", "secret_key": "<64 hex digits>", "timestamp": 278125520000000}

``timestamp`` is in the signature's units: 10 us since 2015-01-01 00:00 UTC.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Callable, Hashable, Iterable, Mapping
from pathlib import Path

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.messages import SEVERITY_CRITICAL, SEVERITY_INFO, SEVERITY_NOTICE, SEVERITY_WARNING
from autopilot.core.params import atomic_write_text

FILE_NAME = "mavlink_signing_key.json"
FORMAT = "pyquad-mavlink-signing-key/1"
KEY_BYTES = 32
EPOCH_2015_UNIX_S = 1_420_070_400  # the signature timestamp's zero
UNITS_PER_S = 100_000  # it counts 10 us
MAX_TIMESTAMP = (1 << 48) - 1  # six bytes on the wire
SAVE_STEP = 5 * UNITS_PER_S  # write the timestamp when it has moved this far; the margin at start
NOTICE_EVERY_S = 30.0  # at most one "refused N messages" STATUSTEXT per link this often (loop time)
# PX4's allow-list: accepted unsigned whatever the key (mavlink_sign_control.cpp, unsigned_messages).
ALLOWED_UNSIGNED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
                              mavlink.MAVLINK_MSG_ID_COLLISION})
_ZERO_KEY = bytes(KEY_BYTES)


class KeyFileError(ValueError):
    """The key file is there but is not a key file we wrote."""


def read_key_file(path: Path) -> tuple[bytes, int] | None:
    """(secret key, timestamp) from ``path``; None if there is no file; KeyFileError if it is not valid."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as e:
        raise KeyFileError(f"cannot read it: {e}") from None
    try:
        doc = json.loads(text)
    except ValueError:
        raise KeyFileError("not JSON") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise KeyFileError(f"no \"format\": \"{FORMAT}\"")
    hex_key, timestamp = doc.get("secret_key"), doc.get("timestamp")
    try:
        key = bytes.fromhex(hex_key) if isinstance(hex_key, str) else b""
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"\"secret_key\" is not {KEY_BYTES} bytes in hex")
    if type(timestamp) is not int or not 0 <= timestamp <= MAX_TIMESTAMP:
        raise KeyFileError("\"timestamp\" is not a whole number of 10 us since 2015")
    return key, timestamp


def write_key_file(path: Path, key: bytes, timestamp: int) -> None:
    """Atomically, mode 0600 (the temporary file ``atomic_write_text`` renames is created so)."""
    doc = {"format": FORMAT, "secret_key": key.hex(), "timestamp": int(timestamp)}
    atomic_write_text(path, json.dumps(doc) + "\n")


def delete_key_file(path: Path) -> None:
    path.unlink(missing_ok=True)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)  # the deletion survives a power cut, as a write does
    finally:
        os.close(dir_fd)


def signing_time(unix_s: float) -> int | None:
    """Seconds since 1970 in the signature's units; None for a clock set before 2015 (no clock at all)."""
    if not unix_s > EPOCH_2015_UNIX_S:
        return None
    return min(int((unix_s - EPOCH_2015_UNIX_S) * UNITS_PER_S), MAX_TIMESTAMP)


class Signing:
    """The vehicle's signing state for its links. The endpoint gives each link's parser and encoder the
    ``link_state(link)`` object, hands SETUP_SIGNING to ``setup`` with the link it came on, and ticks it."""

    def __init__(self, links: Mapping[Hashable, str], setup_link: Hashable | None = None,
                 unsigned_links: Iterable[Hashable] = (), state_dir: str | Path | None = None,
                 unix_time_s: Callable[[], float] | None = None,
                 say: Callable[[str, int], None] | None = None, armed: Callable[[], bool] | None = None) -> None:
        """``links``: every link the endpoint sends on, in order, with a name for the operator (its URL).
        ``setup_link``: the one that takes SETUP_SIGNING (None: the first); ``unsigned_links``: those outside
        signing. ``state_dir``: where the key is kept (None: in memory until the process ends). ``unix_time_s``:
        the wall clock (None: none; timestamps then only count up from the stored one)."""
        self.names = dict(links)
        if not self.names:
            raise ValueError("MAVLink signing needs at least one link")
        self.setup_link = next(iter(self.names)) if setup_link is None else setup_link
        self.unsigned_links = frozenset(unsigned_links)
        if self.setup_link not in self.names or not self.unsigned_links <= set(self.names):
            raise ValueError("MAVLink signing: the setup link and the unsigned links must be links")
        if self.setup_link in self.unsigned_links:
            raise ValueError(f"MAVLink signing: the setup link {self.names[self.setup_link]} cannot be outside "
                             f"signing (?signing=off)")
        self.signed_links = tuple(link for link in self.names if link not in self.unsigned_links)
        self.path = Path(state_dir) / FILE_NAME if state_dir is not None else None
        self._unix_time_s = unix_time_s
        self._say = say or (lambda text, severity: None)
        self._armed = armed or (lambda: False)
        self.key: bytes | None = None  # None: signing is off
        # (link id, system, component) -> last timestamp, for every link at once
        self._streams: dict[tuple[Hashable, int, int], int] = {}
        self._states: dict[Hashable, mavlink.MAVLinkSigning] = {}
        for link in self.names:
            self.link_state(link)
        self._saved = 0  # the timestamp in the file
        self._store_failed = False
        self._pending: list[tuple[str, int]] = []  # said at the first tick, when everyone is listening
        self.refused: Counter[Hashable] = Counter()  # by link: unsigned or wrongly signed, not on the allow-list
        self._noted: Counter[Hashable] = Counter()
        self._next_notice_s: dict[Hashable, float] = {}
        self._load()

    @property
    def active(self) -> bool:
        return self.key is not None

    @property
    def timestamp(self) -> int:
        """The latest signing timestamp of any signed link."""
        return max(self._states[link].timestamp for link in self._signed_states())

    def link_state(self, link: Hashable) -> mavlink.MAVLinkSigning:
        """The pymavlink signing state ``link``'s parser and encoder share (a link not named at construction is
        treated as a signed one)."""
        state = self._states.get(link)
        if state is None:
            state = self._states[link] = mavlink.MAVLinkSigning()
            state.link_id = len(self._states) - 1 & 0xFF
            state.stream_timestamps = self._streams
            if self.key is not None and link not in self.unsigned_links:
                self._sign(link, state, self._start_time(self.timestamp))
        return state

    # --- SETUP_SIGNING ---
    def setup(self, msg: mavlink.MAVLink_message, link: Hashable, now_s: float) -> None:
        """A SETUP_SIGNING for us arrived on ``link`` (signed with the current key if signing is on: the parser
        refused it otherwise)."""
        name = self.names.get(link, f"link {link!r}")
        if link != self.setup_link:
            self._say(f"SETUP_SIGNING ignored on {name}: only {self.names[self.setup_link]} takes a signing key",
                      SEVERITY_WARNING)
            return
        if self._armed():
            self._say("SETUP_SIGNING refused: disarm first", SEVERITY_WARNING)
            return
        key, initial = bytes(msg.secret_key), int(msg.initial_timestamp)
        if key == _ZERO_KEY and initial == 0:
            self._turn_off()
            return
        start = self._start_time(max(min(initial, MAX_TIMESTAMP), self.timestamp))  # never backwards
        if self.path is not None:
            try:
                write_key_file(self.path, key, start)
            except OSError as e:
                self._say(f"SETUP_SIGNING failed: cannot store the key ({e}); signing unchanged", SEVERITY_CRITICAL)
                return
            self._saved = start
        self.key = key
        for link_ in self._signed_states():
            self._sign(link_, self._states[link_], start)
        where = "" if self.path is not None else " (kept in memory only: no state directory)"
        self._say(f"MAVLink signing on{where}: unsigned messages are refused{self._except_unsigned()}",
                  SEVERITY_NOTICE)

    def _turn_off(self) -> None:
        failed = None
        if self.path is not None:
            try:
                delete_key_file(self.path)  # a corrupt one too: the zero key is also how to clear it
            except OSError as e:
                failed = e
        if failed is not None:
            self._say(f"MAVLink signing off, but {self.path} could not be deleted ({failed}): it is back at the "
                      f"next start", SEVERITY_CRITICAL)
        else:
            self._say("MAVLink signing off: key deleted" if self.active else "MAVLink signing was off already",
                      SEVERITY_NOTICE)  # said while the key is still on: signed, so the station can trust it
        self.key = None
        for state in self._states.values():
            state.secret_key, state.sign_outgoing, state.allow_unsigned_callback = None, False, None

    # --- the loop ---
    def tick(self, now_s: float) -> None:
        for text, severity in self._pending:
            self._say(text, severity)
        self._pending.clear()
        if self.key is None:
            return
        now = self._now()
        if now is not None:
            for link in self._signed_states():
                state = self._states[link]
                state.timestamp = max(state.timestamp, now)
        timestamp = self.timestamp
        if self.path is not None and timestamp >= self._saved + SAVE_STEP:
            self._store(timestamp)
        for link, n in self.refused.items():
            if n > self._noted[link] and now_s >= self._next_notice_s.get(link, -1.0):
                self._say(f"MAVLink signing: refused {n - self._noted[link]} unsigned or wrongly signed messages on "
                          f"{self.names.get(link, link)}", SEVERITY_WARNING)
                self._noted[link] = n
                self._next_notice_s[link] = now_s + NOTICE_EVERY_S

    def close(self) -> None:
        """Write the latest timestamp (the loop has stopped)."""
        if self.key is not None and self.path is not None and self.timestamp > self._saved:
            self._store(self.timestamp)

    # --- inside ---
    def _signed_states(self) -> list[Hashable]:
        return [link for link in self._states if link not in self.unsigned_links]

    def _sign(self, link: Hashable, state: mavlink.MAVLinkSigning, timestamp: int) -> None:
        state.secret_key = self.key
        state.sign_outgoing = True
        state.timestamp = max(state.timestamp, timestamp)
        state.allow_unsigned_callback = self._allow(link)

    def _allow(self, link: Hashable) -> Callable[[mavlink.MAVLink, int], bool]:
        """pymavlink asks this of every unsigned or wrongly signed packet: accepted only if on the allow-list."""

        def allow(mav: mavlink.MAVLink, msg_id: int) -> bool:
            if msg_id in ALLOWED_UNSIGNED:
                return True
            self.refused[link] += 1
            return False

        return allow

    def _now(self) -> int | None:
        return signing_time(self._unix_time_s()) if self._unix_time_s is not None else None

    def _start_time(self, at_least: int) -> int:
        now = self._now()
        return max(at_least, now if now is not None else 0)

    def _store(self, timestamp: int) -> None:
        assert self.path is not None and self.key is not None
        try:
            write_key_file(self.path, self.key, timestamp)
        except OSError as e:
            if not self._store_failed:  # said once, not every few seconds
                self._say(f"MAVLink signing: cannot write {self.path} ({e})", SEVERITY_CRITICAL)
            self._store_failed = True
            self._saved = timestamp - SAVE_STEP // 2  # try again a little later
            return
        self._store_failed = False
        self._saved = timestamp

    def _except_unsigned(self) -> str:
        if not self.unsigned_links:
            return ""
        return " (not on " + ", ".join(self.names[link] for link in self.names if link in self.unsigned_links) + ")"

    def _load(self) -> None:
        if self.path is None:
            return
        try:
            stored = read_key_file(self.path)
        except KeyFileError as e:
            self._pending.append((f"MAVLink signing OFF: {self.path} is corrupt ({e}); send SETUP_SIGNING again "
                                  f"or fix the file", SEVERITY_CRITICAL))
            return
        if stored is None:
            return
        key, timestamp = stored
        if key == _ZERO_KEY and timestamp == 0:
            return  # PX4's "disabled" record
        self.key = key
        start = self._start_time(min(timestamp + SAVE_STEP, MAX_TIMESTAMP))
        for link in self._signed_states():
            self._sign(link, self._states[link], start)
        self._saved = timestamp
        self._pending.append((f"MAVLink signing on (key from {self.path.name}): unsigned messages are refused"
                              f"{self._except_unsigned()}", SEVERITY_INFO))
