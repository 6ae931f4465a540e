"""The one place that knows both motor orders: the paper's and PX4's quad-X.

The flight stack numbers motors as the paper does, clockwise from front-left (``MotorOutputs``: FL, FR,
RR, RL). PX4's quad-X geometry numbers them for the wire and for output channels
(HIL_ACTUATOR_CONTROLS, SERVO_OUTPUT_RAW, a flight controller's MAIN 1-4 pins, here PCA9685 channels)::

          front
      2 (CW)   0 (CCW)          index: PX4 motor index (motor number - 1)
           \\ /                  CW / CCW: propeller spin seen from above
           / \\
      1 (CCW)  3 (CW)

    index  position     spin   MotorOutputs field
    0      front-right  CCW    m_fr
    1      rear-left    CCW    m_rl
    2      front-left   CW     m_fl
    3      rear-right   CW     m_rr

The spins are the mixer's (``autopilot.control.mixer``: FL and RR clockwise), which are PX4's.
"""

from __future__ import annotations

from collections.abc import Sequence

from autopilot.core.messages import MotorOutputs

# PX4 quad-X index -> (position, spin seen from above, MotorOutputs field).
PX4_QUAD_X = (
    ("front-right", "CCW", "m_fr"),
    ("rear-left", "CCW", "m_rl"),
    ("front-left", "CW", "m_fl"),
    ("rear-right", "CW", "m_rr"),
)


def px4_motor(paper_index: int) -> int:
    """PX4's motor number (1..4, as MAV_CMD_INJECT_FAILURE and the failsafe messages count) of our motor
    ``paper_index`` (0..3: FL, FR, RR, RL, MotorOutputs' order)."""
    field = MotorOutputs._fields[1 + paper_index]
    return next(i for i, (_, _, f) in enumerate(PX4_QUAD_X) if f == field) + 1


def to_px4_quad_x(m: MotorOutputs) -> tuple[float, float, float, float]:
    """Our MotorOutputs as PX4's quad-X outputs 0..3: (front-right, rear-left, front-left, rear-right)."""
    return m.m_fr, m.m_rl, m.m_fl, m.m_rr


def from_px4_quad_x(outputs: Sequence[float], timestamp_s: float) -> MotorOutputs:
    """PX4 quad-X outputs 0..3 (any sequence of at least four) as our MotorOutputs at ``timestamp_s``."""
    if len(outputs) < 4:
        raise ValueError(f"expected four PX4 quad-X outputs, got {len(outputs)}")
    fr, rl, fl, rr = outputs[0], outputs[1], outputs[2], outputs[3]
    return MotorOutputs(timestamp_s, float(fl), float(fr), float(rr), float(rl))
