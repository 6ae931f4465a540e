"""VQF (Laidig & Seel, "VQF: Highly accurate IMU orientation estimation with bias estimation and magnetic
disturbance rejection", Information Fusion 2023) as an attitude estimator, through the ``vqf`` package's C++ core.

VQF low-passes the accelerometer in an almost-inertial frame before correcting the inclination (time constant
ATT_VQF_TAU_ACC), estimates the gyro bias itself (at rest and in motion), and corrects the heading about the
vertical only (ATT_VQF_TAU_MAG) while the field's norm and dip look undisturbed. Its authors report about half
Madgwick's inclination error on their BROAD benchmark; this wrapper is what flies it in our loop.

Frames. VQF's earth frame has z up and, with a magnetometer, y toward magnetic north (ENU); it takes the
sensor's vectors in any right-handed body frame, here FRD as measured (the accelerometer reads the reaction to
gravity, which VQF expects). So VQF's quaternion is q_vqf = Q_EN (x) q, with q ours (body -> NED, magnetic frame)
and Q_EN the NED -> ENU rotation (swap x and y, negate z): (0, 1/sqrt2, 1/sqrt2, 0). Checked in the unit test: a
level vehicle facing north gives q_vqf = Q_EN. Without a magnetometer the 6D quaternion's heading is where our
start-up put it (VQF's own is arbitrary).

Start-up, north and the outputs are ``QuaternionFilter``'s: the first ATT_INIT_TIME seconds are averaged as for
Madgwick, then VQF's state is set to that attitude (gyroscope strapdown quaternion = it, inclination and heading
corrections zero); ``realign`` and ``reset(q)`` do the same. VQF integrates with a fixed sample time (1 /
IMU_RATE_HZ): a sample whose dt differs (a lost one) gets its gyro scaled by dt / Ts, so the rotation integrated
is the one turned; only the filters' time constants see the nominal rate.

Gyro bias. VQF's own bias estimation (at rest and in motion) is off unless ATT_VQF_BIAS is 1: the gyro it is
given has the ground calibration's and the in-flight observer's bias removed already, and the two estimators
fight. Measured (roll-angle step, 10 deg held 10 s, mocap, seeds 0 and 1): steady-state error 1.82 and 3.57 deg
with VQF's bias estimation on, 0.17 and 0.74 deg with it off.

Cost: ~1.1 us per update in VQF's core plus the numpy arrays the binding takes (~1 us more); the plain-float rule
of the hot loop is broken here on purpose, for a library we do not own.
"""

from __future__ import annotations

from math import sqrt
from typing import TYPE_CHECKING, Any

from autopilot.core.slots import PluginError, Quaternion
from autopilot.estimation.quaternion_filter import DEG, QuaternionFilter

if TYPE_CHECKING:
    from types import ModuleType

    from autopilot.core.params import Params

_INF = float("inf")
_S = sqrt(0.5)
Q_EN = (0.0, _S, _S, 0.0)  # NED -> ENU


def _mul(a: Quaternion, b: Quaternion) -> Quaternion:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def to_vqf(q: Quaternion) -> Quaternion:
    """Ours (body -> NED) -> VQF's (body -> ENU)."""
    return _mul(Q_EN, q)


def from_vqf(q: Quaternion) -> Quaternion:
    """VQF's (body -> ENU) -> ours (body -> NED): Q_EN's conjugate times it."""
    w, x, y, z = Q_EN
    return _mul((w, -x, -y, -z), q)


def _module() -> tuple[ModuleType, ModuleType]:
    try:
        import numpy
        import vqf
    except ImportError as e:
        raise PluginError(f"attitude_estimator=vqf needs the vqf package ({e}): "
                          f"pip install 'pyquad-autopilot[research]' (or pip install vqf)") from None
    return numpy, vqf


class VqfFilter(QuaternionFilter):
    """VQF in the attitude-estimator slot. ``ts_s``: the nominal IMU sample time; ``tau_acc_s``, ``tau_mag_s``:
    VQF's correction time constants."""

    def __init__(self, ts_s: float = 0.004, tau_acc_s: float = 3.0, tau_mag_s: float = 9.0, use_mag: bool = False,
                 init_time: float = 0.0, declination: float = 0.0, own_bias: bool = False) -> None:
        self._np, vqf = _module()
        if not (ts_s > 0.0 and tau_acc_s > 0.0 and tau_mag_s > 0.0):
            raise ValueError(f"VQF: sample time and time constants must be > 0: {ts_s!r}, {tau_acc_s!r}, {tau_mag_s!r}")
        self.ts_s = float(ts_s)
        self._vqf = vqf.VQF(self.ts_s, tauAcc=float(tau_acc_s), tauMag=float(tau_mag_s),
                            motionBiasEstEnabled=bool(own_bias), restBiasEstEnabled=bool(own_bias))
        self._marg = False  # a magnetometer sample has been fused since the attitude was set: the 9D output
        super().__init__(use_mag, init_time, declination)

    @classmethod
    def from_params(cls, params: Params) -> VqfFilter:
        """The plug-in factory (slot attitude_estimator, name vqf)."""
        return cls(1.0 / params["IMU_RATE_HZ"], params["ATT_VQF_TAU_ACC"], params["ATT_VQF_TAU_MAG"],
                   bool(params["ATT_USE_MAG"]), params["ATT_INIT_TIME"], params["ATT_MAG_DECL"] * DEG,
                   bool(params["ATT_VQF_BIAS"]))

    def params_updated(self, params: Params) -> None:
        v = self._vqf
        v.setTauAcc(float(params["ATT_VQF_TAU_ACC"]))
        v.setTauMag(float(params["ATT_VQF_TAU_MAG"]))
        own = bool(params["ATT_VQF_BIAS"])
        v.setMotionBiasEstEnabled(own)
        v.setRestBiasEstEnabled(own)
        self.use_mag = bool(params["ATT_USE_MAG"])
        self.init_time = max(0.0, float(params["ATT_INIT_TIME"]))
        self.set_declination(params["ATT_MAG_DECL"] * DEG)

    def _on_reset(self, given: bool) -> None:
        if not hasattr(self, "_vqf"):
            return
        self._vqf.resetState()
        self._marg = False
        if given:
            self._seed(self._q)

    def _seed(self, q: Quaternion) -> None:
        """VQF's state set to attitude ``q`` (ours, magnetic frame): all of it in the strapdown quaternion."""
        state = self._vqf.state
        state["gyrQuat"] = self._np.array(to_vqf(q))
        state["accQuat"] = self._np.array((1.0, 0.0, 0.0, 0.0))
        state["delta"] = 0.0
        self._vqf.state = state

    def realign(self, q: Quaternion) -> None:
        w, x, y, z = q
        r = 1.0 / sqrt(w * w + x * x + y * y + z * z)
        self._q = (w * r, x * r, y * r, z * r)
        self._marg = False
        self._seed(self._q)

    def _read(self) -> bool:
        q = self._vqf.getQuat9D() if self._marg else self._vqf.getQuat6D()
        w, x, y, z = from_vqf((float(q[0]), float(q[1]), float(q[2]), float(q[3])))
        n = w * w + x * x + y * y + z * z
        if not 0.0 < n < _INF:
            self.refused += 1
            return False
        n = 1.0 / sqrt(n)
        self._q = (w * n, x * n, y * n, z * n)
        return True

    def _gyro(self, gx: float, gy: float, gz: float, dt: float) -> Any:  # a numpy array (numpy: imported lazily)
        k = dt / self.ts_s
        return self._np.array((gx * k, gy * k, gz * k))

    def update_imu(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, dt: float) -> bool:
        n = ax * ax + ay * ay + az * az
        if not (0.0 < n < _INF and dt > 0.0 and abs(gx) + abs(gy) + abs(gz) < _INF):
            self.refused += 1
            return False
        if not self._aligned:
            self._average(ax, ay, az, None, dt)
            if self._aligned:
                self._seed(self._q)
            return True
        v = self._vqf
        v.updateGyr(self._gyro(gx, gy, gz, dt))
        v.updateAcc(self._np.array((ax, ay, az)))
        return self._read()

    def update_marg(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float,
                    mx: float, my: float, mz: float, dt: float) -> bool:
        n = ax * ax + ay * ay + az * az
        nm = mx * mx + my * my + mz * mz
        if not (0.0 < n < _INF and 0.0 < nm < _INF and dt > 0.0 and abs(gx) + abs(gy) + abs(gz) < _INF):
            self.refused += 1
            return False
        if not self._aligned:
            self._average(ax, ay, az, (mx, my, mz), dt)
            if self._aligned:
                self._seed(self._q)
            return True
        v = self._vqf
        np = self._np
        v.updateGyr(self._gyro(gx, gy, gz, dt))
        v.updateAcc(np.array((ax, ay, az)))
        v.updateMag(np.array((mx, my, mz)))
        self._marg = True
        return self._read()

    def propagate(self, gx: float, gy: float, gz: float, dt: float) -> bool:
        """The gyro alone, through VQF's strapdown integration (its bias estimate applied)."""
        if not (self._aligned and dt > 0.0 and abs(gx) + abs(gy) + abs(gz) < _INF):
            self.refused += 1
            return False
        self._vqf.updateGyr(self._gyro(gx, gy, gz, dt))
        return self._read()
