"""Outputs as PX4 describes them: PWM_MAIN_FUNCn, MAV_CMD_DO_SET_ACTUATOR and ACTUATOR_OUTPUT_STATUS.

Each PWM output MAIN n has a function (``PWM_MAIN_FUNCn``, PX4's numbering): 101..104 are the motors (PX4's quad-X
order), 301..306 "Peripheral via Actuator Set 1..6", 0 off. DO_SET_ACTUATOR sets the actuator-set values, -1..1,
as PX4 reads it: param1..4 are actuators 1..4, param5/param6 actuators 5 and 6 (COMMAND_LONG: floats; COMMAND_INT
and a mission's MISSION_ITEM_INT: x/y scaled by 1e7, INT32_MAX "not set"), NaN leaves that actuator as it is,
param7 the set index (only 0: six actuators here). An actuator never set outputs the disarmed pulse.

ACTUATOR_OUTPUT_STATUS reports every output as the pulse it carries (us): a motor ``PWM_MAIN_MIN`` + its command
x (``PWM_MAIN_MAX`` - ``PWM_MAIN_MIN``) while armed, ``PWM_MAIN_DISARM`` otherwise; an actuator-set value v
``PWM_MAIN_MIN`` + (v + 1) / 2 x (max - min); an output off 0. ``active`` is the number of outputs, as PX4 fills it.
There is no servo in SIL: the values are what a ground station sees of the outputs; the PCA9685 driver on the Pi
drives the four motors only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.motor_order import to_px4_quad_x
from autopilot.core.params import N_OUTPUTS
from autopilot.core.topics import T_MOTORS
from autopilot.mavlink.services.commands import ACCEPTED, DENIED, UNSUPPORTED, Answer, Command
from autopilot.mavlink.state import VehicleState

if TYPE_CHECKING:
    from autopilot.core.params import Params

M = mavlink
N_ACTUATORS = 6  # one actuator set: DO_SET_ACTUATOR's six values
ACTUATOR_SET1_FUNCTION = 301  # "Peripheral via Actuator Set 1"; set n is 300 + n
MOTOR1_FUNCTION = 101


def actuator_pwm_us(value: float, pwm_min_us: float, pwm_max_us: float) -> float:
    """An actuator-set value -1..1 as its pulse: -1 the minimum, 1 the maximum."""
    return pwm_min_us + (value + 1.0) / 2.0 * (pwm_max_us - pwm_min_us)


class Actuators:
    """The actuator-set values, changed by DO_SET_ACTUATOR (command or mission item), and the output status."""

    handles: tuple[str, ...] = ()

    def __init__(self, state: VehicleState, params: Params) -> None:
        self.state = state
        self.params = params
        self.values: list[float] = [math.nan] * N_ACTUATORS  # NaN: never set

    def set(self, values: Iterable[float]) -> str:
        """Six values, -1..1 or NaN (unchanged); all checked before any is taken. "" when taken, else why not."""
        values = tuple(float(v) for v in values)
        for i, v in enumerate(values, start=1):
            if not (math.isnan(v) or -1.0 <= v <= 1.0):
                return f"DO_SET_ACTUATOR: actuator {i} must be -1..1 or NaN (unchanged), got {v:g}"
        for i, v in enumerate(values):
            if not math.isnan(v):
                self.values[i] = v
        return ""

    def outputs_us(self) -> list[float]:
        """Every output MAIN 1..N_OUTPUTS as the pulse it carries now (us; 0: off)."""
        p = self.params
        pwm_min, pwm_max, disarmed = p["PWM_MAIN_MIN"], p["PWM_MAIN_MAX"], p["PWM_MAIN_DISARM"]
        motors = self.state.bus.latest(T_MOTORS)
        px4 = to_px4_quad_x(motors) if motors is not None and self.state.armed else None
        out = []
        for n in range(1, N_OUTPUTS + 1):
            function = int(p[f"PWM_MAIN_FUNC{n}"])
            motor = function - MOTOR1_FUNCTION
            actuator = function - ACTUATOR_SET1_FUNCTION
            if 0 <= motor < 4:
                u = px4[motor] if px4 is not None else math.nan
                out.append(disarmed if math.isnan(u) else pwm_min + (pwm_max - pwm_min) * min(max(u, 0.0), 1.0))
            elif 0 <= actuator < N_ACTUATORS:
                v = self.values[actuator]
                out.append(disarmed if math.isnan(v) else actuator_pwm_us(v, pwm_min, pwm_max))
            else:
                out.append(0.0)  # off, or a function this vehicle has nothing for
        return out

    def output_status(self, now_s: float) -> mavlink.MAVLink_actuator_output_status_message:
        outputs = self.outputs_us()
        return M.MAVLink_actuator_output_status_message(int(now_s * 1e6), len(outputs),
                                                        [float(v) for v in outputs] + [0.0] * (32 - len(outputs)))

    def command_handlers(self) -> dict[int, Callable[[Command], Answer]]:
        return {M.MAV_CMD_DO_SET_ACTUATOR: self.set_actuator}

    def set_actuator(self, cmd: Command) -> Answer:
        index = cmd.params[6]
        if not (math.isnan(index) or index == 0.0):
            return Answer(UNSUPPORTED, f"DO_SET_ACTUATOR: actuator set index {index:g}: only 0 (six actuators)")
        why = self.set(cmd.params[:6])
        return Answer(DENIED, why) if why else Answer(ACCEPTED)

    needs_tick = False  # acts on messages only: the endpoint skips its tick (see Endpoint.add)

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        pass  # handles nothing (its commands come through CommandService): the endpoint's Service has it

    def tick(self, now_s: float) -> None:
        pass
