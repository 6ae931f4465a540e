"""A simulated LiPo pack for SIL: the current the motors draw, the voltage it sags to, the charge left.

The rotors' power goes as rotor speed cubed (thrust ~ w^2, torque ~ w^2, power = torque * w), and a
motor command is a fraction of maximum rotor speed, so each motor draws ``full_current_a / 4 * u^3``
(equivalently thrust^1.5). The pack is an open-circuit voltage that falls with the charge used (a
typical LiPo discharge curve per cell) behind an internal resistance: under load it sags by I * R.
Deterministic: no noise, so a lockstep run stays bit-identical.

On hardware a driver (a power module's ADC) will be the battery source instead; it only has to give
``state()``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.messages import BatteryState, make

if TYPE_CHECKING:
    from autopilot.core.messages import MotorOutputs

# Open-circuit voltage of one LiPo cell against state of charge: the plateau near 3.7-3.9 V and the
# knees at both ends are what make "remaining %" from voltage alone unreliable, hence coulomb counting.
_OCV_CURVE: tuple[tuple[float, float], ...] = (
    (0.00, 3.30), (0.05, 3.50), (0.10, 3.62), (0.20, 3.70), (0.40, 3.78),
    (0.60, 3.86), (0.80, 3.98), (0.95, 4.12), (1.00, 4.20),
)  # fmt: skip


# The curve's segments as (s0, v0, s1, v1), paired once: the pack is read every tick.
_OCV_SEGMENTS: tuple[tuple[float, float, float, float], ...] = tuple(
    (s0, v0, s1, v1) for (s0, v0), (s1, v1) in zip(_OCV_CURVE, _OCV_CURVE[1:], strict=False))


def cell_ocv_v(soc: float) -> float:
    """Open-circuit cell voltage (V) at a state of charge 0..1 (clamped)."""
    soc = min(max(soc, 0.0), 1.0)
    for s0, v0, s1, v1 in _OCV_SEGMENTS:
        if soc <= s1:
            return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
    return _OCV_CURVE[-1][1]


@mypyc_attr(serializable=True)
class LipoBattery:
    def __init__(self, cells: int = 4, capacity_mah: float = 5000.0, internal_resistance_ohm: float = 0.02,
                 full_current_a: float = 28.0, idle_current_a: float = 0.5, charge: float = 1.0) -> None:
        """``full_current_a``: the pack's current with all four motors at full command; ``idle_current_a``:
        the electronics' draw (flight controller, receiver, ESCs idling); ``charge``: initial state 0..1."""
        self.configure(cells, capacity_mah, internal_resistance_ohm, full_current_a, idle_current_a)
        self.initial_charge = min(max(charge, 0.0), 1.0)
        self.reset()

    def configure(self, cells: int, capacity_mah: float, internal_resistance_ohm: float,
                  full_current_a: float, idle_current_a: float) -> None:
        if cells < 1 or capacity_mah <= 0 or internal_resistance_ohm < 0 or full_current_a < 0 or idle_current_a < 0:
            raise ValueError("battery needs cells >= 1, capacity > 0 and non-negative resistance and currents")
        self.cells = int(cells)
        self.capacity_mah = float(capacity_mah)
        self.r_ohm = float(internal_resistance_ohm)
        self.full_current_a = float(full_current_a)
        self.idle_current_a = float(idle_current_a)

    def reset(self) -> None:
        self.consumed_mah = (1.0 - self.initial_charge) * self.capacity_mah
        self.current_a = self.idle_current_a
        self.timestamp_s = 0.0

    @property
    def remaining(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def voltage_v(self) -> float:
        return max(0.0, self.cells * cell_ocv_v(self.remaining) - self.current_a * self.r_ohm)

    def update(self, now_s: float, motors: MotorOutputs, dt_s: float) -> None:
        """Draw for ``dt_s`` seconds at the current the motor commands (MotorOutputs, 0..1) ask."""
        per_motor = self.full_current_a / 4.0
        load = 0.0
        for u in (motors.m_fl, motors.m_fr, motors.m_rr, motors.m_rl):
            u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)  # min(max(u, 0), 1) without the two calls
            load += per_motor * u * u * u
        self.current_a = self.idle_current_a + load
        self.consumed_mah += self.current_a * dt_s / 3.6  # A * s -> mAh
        self.timestamp_s = now_s

    def state(self) -> BatteryState:
        # voltage_v and remaining inlined (the charge left once, not twice): the SIL publishes this every tick.
        remaining = max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)
        voltage = max(0.0, self.cells * cell_ocv_v(remaining) - self.current_a * self.r_ohm)
        return make(BatteryState, (self.timestamp_s, voltage, self.current_a, self.consumed_mah, remaining,
                                   self.cells, self.capacity_mah))
