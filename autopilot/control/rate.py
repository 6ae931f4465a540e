"""Body-rate loop: one PID per axis from rate error to normalised torque (the paper's rate mode).

Torques are in the mixer's units (TorqueSetpoint: one unit moves each motor's thrust fraction by one),
so a gain reads "torque units per rad/s of rate error", as PX4's MC_ROLLRATE_P. The D term
differentiates the gyro (no kick on setpoint steps) through the IMU_DGYRO_CUTOFF low-pass.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.control.mixer import NO_SATURATION, MixerSaturation
from autopilot.control.pid import PID, PidGains
from autopilot.core.messages import RateSetpoint, TorqueSetpoint, make

if TYPE_CHECKING:
    from autopilot.core.params import Params


def gains_from_params(p: Params) -> tuple[PidGains, PidGains, PidGains, float]:
    """MC_*RATE_P/I/D, the integral limits and the D low-pass: the constructor's arguments."""
    return (
        PidGains(p["MC_ROLLRATE_P"], p["MC_ROLLRATE_I"], p["MC_ROLLRATE_D"], p["MC_RR_INT_LIM"]),
        PidGains(p["MC_PITCHRATE_P"], p["MC_PITCHRATE_I"], p["MC_PITCHRATE_D"], p["MC_PR_INT_LIM"]),
        PidGains(p["MC_YAWRATE_P"], p["MC_YAWRATE_I"], p["MC_YAWRATE_D"], p["MC_YR_INT_LIM"]),
        p["IMU_DGYRO_CUTOFF"],
    )


@mypyc_attr(serializable=True)
class RateController:
    def __init__(
        self,
        roll: PidGains,
        pitch: PidGains,
        yaw: PidGains,
        d_cutoff_hz: float | None = None,
        torque_limit: float = 1.0,
    ) -> None:
        lim = torque_limit
        self.roll = PID(*roll, -lim, lim, d_cutoff_hz)
        self.pitch = PID(*pitch, -lim, lim, d_cutoff_hz)
        self.yaw = PID(*yaw, -lim, lim, d_cutoff_hz)
        self._saturation = NO_SATURATION

    @classmethod
    def from_params(cls, params: Params) -> RateController:
        """The plug-in factory (slot rate_controller): gains from the parameter table."""
        return cls(*gains_from_params(params))

    def params_updated(self, params: Params) -> None:
        self.set_gains(*gains_from_params(params))

    def set_gains(
        self,
        roll: PidGains,
        pitch: PidGains,
        yaw: PidGains,
        d_cutoff_hz: float | None = None,
        torque_limit: float = 1.0,
    ) -> None:
        lim = torque_limit
        self.roll.set_gains(*roll, -lim, lim, d_cutoff_hz)
        self.pitch.set_gains(*pitch, -lim, lim, d_cutoff_hz)
        self.yaw.set_gains(*yaw, -lim, lim, d_cutoff_hz)

    def reset(self) -> None:
        """On disarm, mode change and while landed: integrals built on the ground are not flight trim."""
        self.roll.reset()
        self.pitch.reset()
        self.yaw.reset()
        self._saturation = NO_SATURATION

    def update(
        self,
        sp: RateSetpoint,
        p: float,
        q: float,
        r: float,
        dt: float,
        saturation: MixerSaturation | None = None,
    ) -> TorqueSetpoint:
        """Rates p, q, r in rad/s (body FRD); ``saturation`` is the mixer's report from the last step.

        The output carries the setpoint's timestamp and thrust unchanged.
        """
        s = NO_SATURATION if saturation is None else saturation
        if s is not self._saturation:  # the mixer hands back the same object while nothing saturates
            self._saturation = s
            self.roll.set_saturation(s.roll_pos, s.roll_neg)
            self.pitch.set_saturation(s.pitch_pos, s.pitch_neg)
            self.yaw.set_saturation(s.yaw_pos, s.yaw_neg)
        return make(TorqueSetpoint, (
            sp.timestamp_s,
            self.roll.update(sp.roll_rad_s, p, dt),
            self.pitch.update(sp.pitch_rad_s, q, dt),
            self.yaw.update(sp.yaw_rad_s, r, dt),
            sp.thrust,
        ))
