"""The barometer calibration, as PX4's (baro_calibration.cpp): three seconds on the ground averaging the static
pressure and the GNSS altitude; the pressure offset that makes the ISA altitude of the corrected pressure equal the
GNSS altitude is CAL_BARO0_OFF (Pa; corrected = raw - offset). Without a GNSS fix it fails ("GPS required for baro
cal"), as PX4's. The fix's altitude above sea level is the local z under the origin's altitude, which the caller
knows (the MAVLink edge, the runtime).

Pure: samples and fixes come in with their timestamps.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.frames import isa_pressure_pa

if TYPE_CHECKING:
    from autopilot.core.messages import PositionFix
    from autopilot.estimation.accel_cal import Event

DURATION_S = 3.0
MAX_V_ACC_M = 100.0  # PX4's epv < 100


@mypyc_attr(serializable=True)
class BaroCalibration:
    def __init__(self, origin_alt_m: float, duration_s: float = DURATION_S) -> None:
        self.origin_alt_m = origin_alt_m
        self.duration_s = duration_s
        self.result: float | None = None  # the pressure offset, Pa
        self.finished = False
        self._t0: float | None = None
        self._p = self._np = 0.0
        self._alt = self._nalt = 0.0

    def start(self) -> list[Event]:
        return [("started", "", (), -1, "")]

    def update(self, t: float, baro: float | None = None, fix: PositionFix | None = None) -> list[Event]:
        """``baro``: a BaroSample's raw pressure (Pa) or None; ``fix``: a PositionFix or None."""
        if self.finished:
            return []
        if self._t0 is None:
            self._t0 = t
        if baro is not None and math.isfinite(baro):
            self._p += baro
            self._np += 1
        if (fix is not None and fix.num_sats > 0 and fix.v_acc_m < MAX_V_ACC_M and math.isfinite(fix.z_m)
                and math.isfinite(self.origin_alt_m)):
            self._alt += self.origin_alt_m - fix.z_m
            self._nalt += 1
        if t - self._t0 < self.duration_s:
            return []
        self.finished = True
        if self._nalt == 0:
            return [("failed", "", (), -1, "GPS required for baro cal")]
        if self._np == 0:
            return [("failed", "", (), -1, "reading sensor")]
        pressure = self._p / self._np
        self.result = pressure - isa_pressure_pa(self._alt / self._nalt)
        return [("progress", "", (), 100, ""), ("done", "", (), -1, "")]
