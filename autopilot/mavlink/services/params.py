"""The parameter protocol over ``autopilot.core.params.Params``: list, read (by name or index), set.

On the wire every value travels in PARAM_VALUE's float field. REAL32 parameters are that float.
INT32 parameters are sent **bytewise**, the float field carrying the integer's four bytes, which is what
PX4 does (``MavlinkParametersManager::send_param`` memcpy's the int32 into the float) and what
QGroundControl decodes natively (``ParameterManager::_mavlinkParamUnionToVariant`` reads the union
member of the declared type); pymavlink's ``mavparm`` encodes a typed set the same way. Incoming
PARAM_SET values are decoded by the type their sender declares, then go through ``Params.set``,
which checks type and range, persists and tells the controllers.

Indices are positions in the parameter table, so PARAM_REQUEST_LIST's ``param_count`` and
``param_index`` always agree with PARAM_REQUEST_READ by index. A list is sent ``per_tick`` values a
tick, as PX4 bursts 20 per iteration on a fast link. Refusals, as the spec asks: an unknown name or index
answers PARAM_ERROR (DOES_NOT_EXIST, as PX4); a value refused by type or range answers PARAM_VALUE with
the unchanged value and a STATUSTEXT saying why. Changes made elsewhere (a scenario, another ground
station) are announced with a PARAM_VALUE too, and so is a PARAM_SET's change once more, ``ECHO_AFTER_S``
after its answer, as PX4 announces every changed parameter: clients that cache values apart from the request
they made (MAVSDK's failure plugin reads SYS_FAILURE_EN so) learn of it only from an unrequested PARAM_VALUE.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Callable

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.params import INT32, MAV_PARAM_TYPE, REAL32, ParamError, Params
from autopilot.mavlink.services.statustext import WARNING

PER_TICK = 20
ECHO_AFTER_S = 0.005  # a PARAM_SET's change is announced again this long after its answer (PX4: a few ms)
_INT32_WIRE = MAV_PARAM_TYPE[INT32]
_REAL32_WIRE = MAV_PARAM_TYPE[REAL32]


def float32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def int_to_wire(value: float) -> float:
    """An int32 as the float whose bytes are the int's (bytewise encoding)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def wire_to_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def shortest_decimal(x: float) -> float:
    """The shortest decimal with the same float32 as ``x``: a ground station's 0.2 arrives as
    0.200000003, and 0.2 is what was meant (and what the range check and the file should see)."""
    if not math.isfinite(x):
        return x
    target = float32(x)
    for digits in range(1, 10):
        candidate = float(f"{target:.{digits}g}")
        if float32(candidate) == target:
            return candidate
    return target


def _name(raw: str) -> str:
    return raw.split("\x00", 1)[0]


class ParamService:
    handles = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")

    def __init__(self, params: Params, send: Callable[[mavlink.MAVLink_message], None], say: Callable[[str, int], None],
                 per_tick: int = PER_TICK) -> None:
        """``say(text, severity)`` reaches the operator (STATUSTEXT)."""
        self.params = params
        self._send = send
        self._say = say
        self.per_tick = per_tick
        self._names = params.names()
        self._index = {n: i for i, n in enumerate(self._names)}
        self._pending: deque[int] = deque()  # indices still to send for a list request
        self._changed: deque[int] = deque()  # changed elsewhere, to announce
        self._setting = False
        self._echo: deque[tuple[float, int]] = deque()  # (due, index): PARAM_SET changes, announced again
        self._now_s = 0.0
        params.subscribe(self._on_change)

    # --- encoding ---
    def value_message(self, index: int) -> mavlink.MAVLink_param_value_message:
        name = self._names[index]
        spec = self.params.spec(name)
        value = self.params[name]
        wire = int_to_wire(value) if spec.type == INT32 else float(value)
        return mavlink.MAVLink_param_value_message(name.encode("ascii"), wire, MAV_PARAM_TYPE[spec.type],
                                                   len(self._names), index)

    def _error(self, msg: mavlink.MAVLink_message, name: str, index: int, error: int) -> None:
        self._send(mavlink.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                       name.encode("ascii", errors="replace")[:16], index, error))

    # --- requests ---
    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self._now_s = now_s
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            self._pending = deque(range(len(self._names)))  # a new request restarts the list
        elif kind == "PARAM_REQUEST_READ":
            self._read(msg)
        else:
            self._set(msg)

    def _read(self, msg: mavlink.MAVLink_message) -> None:
        if msg.param_index < 0:
            name = _name(msg.param_id)
            index = self._index.get(name)
            if index is None:
                self._error(msg, name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
                return
        else:
            index = msg.param_index
            if index >= len(self._names):
                self._error(msg, "", index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
                return
        self._send(self.value_message(index))

    def _set(self, msg: mavlink.MAVLink_message) -> None:
        name = _name(msg.param_id)
        index = self._index.get(name)
        if index is None:
            self._error(msg, name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            self._say(f"Param {name}: no such parameter", WARNING)
            return
        why = None
        if msg.param_type == _INT32_WIRE:
            value = float(wire_to_int(msg.param_value))
        elif msg.param_type == _REAL32_WIRE:
            value = shortest_decimal(msg.param_value)
        else:
            value = math.nan
            why = f"{name}: value type {msg.param_type} not supported (INT32 or REAL32)"
        if why is None:
            try:
                self._setting = True
                self.params.set(name, value)
            except ParamError as e:
                why = str(e)
                if msg.param_type == _INT32_WIRE and self._would_fit(name, msg.param_value):
                    why += " (INT32 is sent bytewise: the float's bits are the integer)"
            finally:
                self._setting = False
        if why is not None:
            self._say(f"Param refused: {why}", WARNING)
        # Accepted or not, the answer is the value now held (the spec's acknowledgement).
        self._send(self.value_message(index))

    def _would_fit(self, name: str, value: float) -> bool:
        try:
            self.params.validate(name, value)
            return True
        except ParamError:
            return False

    def _on_change(self, name: str, value: float) -> None:
        if name not in self._index:
            return
        if self._setting:
            self._echo.append((self._now_s + ECHO_AFTER_S, self._index[name]))
        else:
            self._changed.append(self._index[name])

    # --- the tick ---
    def tick(self, now_s: float) -> None:
        while self._echo and self._echo[0][0] <= now_s:
            self._changed.append(self._echo.popleft()[1])
        while self._changed:
            self._send(self.value_message(self._changed.popleft()))
        for _ in range(min(self.per_tick, len(self._pending))):
            self._send(self.value_message(self._pending.popleft()))
