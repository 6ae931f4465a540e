"""Failure injection: the vocabulary, and the interface a simulated world offers to break itself.

As PX4's (MAVLink's MAV_CMD_INJECT_FAILURE, PX4's ``failure`` shell command): a failure is a *unit* (a sensor
or a system: MAVLink's FAILURE_UNIT numbers), a *kind* (FAILURE_TYPE: off, stuck, garbage, ...) and an
*instance* (1.. the unit's instances, 0 all of them). Kind OK restores the unit.

Failures act in the simulated world (the sensor models, the motor commands before the physics), never in the
flight stack: the vehicle meets a failed sensor exactly as it would meet a broken chip. Only a world that can
break itself implements ``FailureInjector``; the SIL does (``autopilot.runtime.sil.Sil.failures``), a vehicle on
its own hardware does not, and the MAVLink edge then answers UNSUPPORTED. Whoever injects publishes what it did
on ``T_FAILURE`` (``FailureInjected``), so the flight log records it beside what the vehicle made of it.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

from autopilot.core.commands import Result

# MAVLink's FAILURE_UNIT numbers.
UNIT_GYRO, UNIT_ACCEL, UNIT_MAG, UNIT_BARO, UNIT_GPS = 0, 1, 2, 3, 4
UNIT_OPTICAL_FLOW, UNIT_VIO, UNIT_DISTANCE_SENSOR, UNIT_AIRSPEED = 5, 6, 7, 8
UNIT_BATTERY, UNIT_MOTOR, UNIT_SERVO, UNIT_AVOIDANCE, UNIT_RC_SIGNAL, UNIT_MAVLINK_SIGNAL = 100, 101, 102, 103, 104, 105

# MAVLink's FAILURE_TYPE numbers.
OK, OFF, STUCK, GARBAGE, WRONG, SLOW, DELAYED, INTERMITTENT = 0, 1, 2, 3, 4, 5, 6, 7

# The names PX4's ``failure`` command uses for them (``failure gyro off -i 1``).
UNIT_NAMES = {
    UNIT_GYRO: "gyro", UNIT_ACCEL: "accel", UNIT_MAG: "mag", UNIT_BARO: "baro", UNIT_GPS: "gps",
    UNIT_OPTICAL_FLOW: "optical_flow", UNIT_VIO: "vio", UNIT_DISTANCE_SENSOR: "distance_sensor",
    UNIT_AIRSPEED: "airspeed", UNIT_BATTERY: "battery", UNIT_MOTOR: "motor", UNIT_SERVO: "servo",
    UNIT_AVOIDANCE: "avoidance", UNIT_RC_SIGNAL: "rc_signal", UNIT_MAVLINK_SIGNAL: "mavlink_signal",
}  # fmt: skip
KIND_NAMES = {OK: "ok", OFF: "off", STUCK: "stuck", GARBAGE: "garbage", WRONG: "wrong", SLOW: "slow",
              DELAYED: "delayed", INTERMITTENT: "intermittent"}

T_FAILURE = "failure_injected"  # FailureInjected: one per accepted injection (kind OK included)


class FailureInjected(NamedTuple):
    """A failure injected into the simulated world (or, kind OK, taken away), as asked: MAVLink's numbers."""

    timestamp_s: float
    unit: int  # FAILURE_UNIT (UNIT_*)
    kind: int  # FAILURE_TYPE (OK, OFF, STUCK, ...)
    instance: int  # 1.. the unit's instance, 0 all


def describe(unit: int, kind: int, instance: int = 0) -> str:
    """The operator's line, in PX4's words: "Failure injection: gyro off", "Failure injection: motor 3 ok"."""
    unit_name = UNIT_NAMES.get(unit, f"unit {unit}")
    kind_name = KIND_NAMES.get(kind, f"type {kind}")
    which = f" {instance}" if instance else ""
    return f"Failure injection: {unit_name}{which} {kind_name}"


class FailureInjector(Protocol):
    """A world that can break itself (the SIL's sensors, battery and motors)."""

    def supports(self, unit: int, kind: int) -> bool:
        """This world models ``kind`` failures of ``unit`` (a unit it does not have is not supported)."""
        ...

    def signal_lost(self, unit: int) -> bool:
        """UNIT_RC_SIGNAL or UNIT_MAVLINK_SIGNAL failed OFF: the link delivers nothing (the MAVLink server drops
        what arrives: the stick messages, or every message but the injection that restores the link)."""
        ...

    def inject(self, unit: int, kind: int, instance: int) -> Result:
        """Break ``instance`` of ``unit`` as ``kind`` says (0: every instance; kind OK restores it), from now on.
        Refused (changing nothing) when injection is disabled (SYS_FAILURE_EN 0), the pair is not supported or
        there is no such instance; once accepted it is on the bus (``T_FAILURE``) and announced."""
        ...
