"""Sensor consistency checks: a sensor whose readings cannot be a real sensor's is declared failed.

What the estimators' own gates cannot see. An innovation gate (``position.PositionEstimator``) catches a
measurement that disagrees with the rest; it cannot catch a sensor that repeats one value (MAV_CMD_INJECT_
FAILURE's STUCK: a frozen GPS is "right" while the vehicle hovers, and the filter then believes it over the
accelerometer as the vehicle drifts off, 257 m in 20 s), nor an accelerometer, which drives the prediction
itself and has no measurement to disagree with (GARBAGE climbed the vehicle to 146 m). So, as PX4's sensor
and EKF2 checks do, each stream is tested on its own:

* stuck: a real sensor's noise never repeats its reading to the last bit (the MPU-6050's noise is 2-20 LSB,
  a mocap's or GPS's centimetres); ``STUCK_MIN_SAMPLES`` samples in a row with the same values, over at least
  ``STUCK_S``, are a frozen sensor. Soon, because every frozen fix fused drags the estimate: a mocap frozen
  while the vehicle crossed the square at 2 m/s for 0.5 s left the filter's velocity and bias so wrong that
  the landing without a position drifted 25 m (measured); 5 samples are 0.05 s of mocap, 0.4 s of GPS. Only
  checked in the air: still on the ground an ideal (noise-free) simulated sensor may repeat itself honestly.
* accelerometer range: the specific force of a flying quad stays below 3.5 g (hover 1 g, full thrust about
  2.5 g; the MPU-6050's range is 4 g); ``ACCEL_BAD_MIN`` of the last ``WINDOW`` samples above it (or NaN) is a
  failed chip. One hard touchdown's spike is a few samples, not ten. There is no lower limit: a quad on idle
  thrust falls freely and reads 0 g honestly (an offboard setpoint below the ground does that).
* magnetometer range: the field's strength is the earth's, within a factor of 2 of the strength measured on
  the ground before arming; ``MAG_BAD_MIN`` of the last ``WINDOW`` samples outside it is a failed (or newly
  magnetised) compass.

* IMU rate (``ImuRateMonitor``): new samples counted over the last 0.2 s against IMU_RATE_HZ; below a fifth of
  it (MAV_CMD_INJECT_FAILURE's SLOW, one sample in ten: 25 Hz) a cascade flown as at the nominal rate wobbles the
  vehicle off; the vehicle then flies on each new sample and lands (``Commander.imu_rate_fault``).

A declared failure latches until ``reset`` (the vehicle resets at disarming: the next flight's checks
start over). ``failed`` maps a sensor ("gyro", "accel", "mag", "baro", "fix") to why; ``take_new`` returns
the failures not yet announced.
"""

from __future__ import annotations

from collections import deque
from math import sqrt

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.frames import GRAVITY_M_S2

STUCK_S = 0.04
STUCK_MIN_SAMPLES = 5
WINDOW = 25
ACCEL_MAX_M_S2 = 3.5 * GRAVITY_M_S2
ACCEL_BAD_MIN = 10
MAG_RATIO = 2.0
MAG_BAD_MIN = 10


@mypyc_attr(serializable=True)
class _Stuck:
    """How long one stream's readings have been identical."""

    __slots__ = ("last", "since", "count")

    def __init__(self) -> None:
        self.last: tuple[float, ...] | float | None = None
        self.since = 0.0
        self.count = 0

    def update(self, t: float, values: tuple[float, ...] | float) -> bool:
        if values != self.last:
            self.last, self.since, self.count = values, t, 1
            return False
        self.count += 1
        return self.count >= STUCK_MIN_SAMPLES and t - self.since >= STUCK_S


@mypyc_attr(serializable=True)
class _Window:
    """How many of the last WINDOW samples were bad."""

    __slots__ = ("flags", "bad")

    def __init__(self) -> None:
        self.flags: deque[bool] = deque(maxlen=WINDOW)
        self.bad = 0

    def update(self, bad: bool) -> int:
        f = self.flags
        if len(f) == WINDOW:
            self.bad -= f[0]
        f.append(bad)
        self.bad += bad
        return self.bad


@mypyc_attr(serializable=True)
class SensorChecks:
    """The checks of every stream the vehicle reads; feed each sample, read ``failed``."""

    SENSORS = ("gyro", "accel", "mag", "baro", "fix")

    def __init__(self) -> None:
        self.mag_reference = 0.0  # the field's strength before arming (any unit; 0: not known yet)
        self._mag_sum = 0.0
        self._mag_n = 0
        self.reset()

    def reset(self) -> None:
        """Forget what failed (a new flight); the magnetometer's reference strength is kept."""
        self.failed: dict[str, str] = {}
        self._announced: set[str] = set()
        self._stuck = {name: _Stuck() for name in self.SENSORS}
        self._accel = _Window()
        self._mag = _Window()

    def take_new(self) -> list[tuple[str, str]]:
        """(sensor, why) of the failures declared since the last call."""
        new = [(s, why) for s, why in self.failed.items() if s not in self._announced]
        self._announced.update(s for s, _ in new)
        return new

    def _fail(self, sensor: str, why: str) -> None:
        self.failed.setdefault(sensor, why)

    def imu(self, t: float, gyro: tuple[float, float, float], accel: tuple[float, float, float],
            in_air: bool) -> None:
        if in_air:
            if "gyro" not in self.failed and self._stuck["gyro"].update(t, gyro):
                self._fail("gyro", "stuck")
            if "accel" not in self.failed and self._stuck["accel"].update(t, accel):
                self._fail("accel", "stuck")
        if "accel" in self.failed:
            return
        ax, ay, az = accel
        n = sqrt(ax * ax + ay * ay + az * az)
        # NaN fails the comparison: out of range, as it should be.
        if self._accel.update(not n <= ACCEL_MAX_M_S2) >= ACCEL_BAD_MIN:
            self._fail("accel", f"out of range ({n / GRAVITY_M_S2:.1f} g)")

    def mag(self, t: float, field: tuple[float, float, float], armed: bool, in_air: bool) -> None:
        x, y, z = field
        n = sqrt(x * x + y * y + z * z)
        if not armed:
            if n > 0.0 and n < float("inf"):
                # The reference is the mean strength on the ground, where nothing moves the field.
                self._mag_sum += n
                self._mag_n += 1
                self.mag_reference = self._mag_sum / self._mag_n
            return
        if "mag" in self.failed:
            return
        if in_air and self._stuck["mag"].update(t, field):
            self._fail("mag", "stuck")
            return
        ref = self.mag_reference
        if ref > 0.0:
            bad = not ref / MAG_RATIO <= n <= ref * MAG_RATIO
            if self._mag.update(bad) >= MAG_BAD_MIN:
                self._fail("mag", f"field {n / ref:.1f} times the earth's")

    def baro(self, t: float, alt_m: float, in_air: bool) -> None:
        if in_air and "baro" not in self.failed and self._stuck["baro"].update(t, alt_m):
            self._fail("baro", "stuck")

    def fix(self, t: float, values: tuple[float, ...], in_air: bool) -> None:
        if in_air and "fix" not in self.failed and self._stuck["fix"].update(t, values):
            self._fail("fix", "stuck")


# The IMU's rate. A new sample is one the sensor source hands over (``Readings.imu`` not None: the simulated chip's
# sample, HIL_SENSOR, the MPU-6050 driver's read); between them the rate loop flies on the last one.
IMU_RATE_WINDOW_S = 0.2
# Judged low below this fraction of the nominal rate (IMU_RATE_HZ): 50 Hz of 250. Not half: the fault campaign's
# INTERMITTENT IMU (each sample lost with probability 0.5, 125 Hz on average) flies its square within the bound, and
# half its 0.2 s windows hold fewer than 25 of the 50 samples (a binomial's median); under 10 of them has probability
# 3e-6 a window. And the vehicle flies at a steady 50 Hz (one sample in five) as it does at 250 (measured, gyro SLOW
# with slow_divider 2..5: the square flown, hover and mission legs, 3.0 and 4.8 m as at 250 Hz); at 42 Hz the tilt
# monitor lands it on a false gyro bias, at 31 Hz it crashes 9-14 m away, at 25 Hz (one in ten) 4-25 m.
IMU_RATE_MIN_FRACTION = 0.2
_TIME_TOL_S = 1e-9


@mypyc_attr(serializable=True)
class ImuRateMonitor:
    """How many new IMU samples arrived in the last ``IMU_RATE_WINDOW_S``, against the nominal rate.

    ``sample(now_s)`` at each new sample's arrival (the vehicle's clock) counts it and judges the window ending
    then: ``rate_hz`` the rate it held, ``low`` whether that is below ``IMU_RATE_MIN_FRACTION`` of the nominal one.
    Judged only at a sample: an IMU that stops altogether is the IMU lost (the commander's IMU_LOST_S), not a slow
    one; and only once a whole window has been watched. Nothing else reads or changes anything: a healthy flight is
    untouched."""

    def __init__(self, nominal_hz: float) -> None:
        self.configure(nominal_hz)
        self.reset()

    def configure(self, nominal_hz: float) -> None:
        self.nominal_hz = float(nominal_hz)
        self.min_hz = IMU_RATE_MIN_FRACTION * self.nominal_hz

    def reset(self) -> None:
        self._times: deque[float] = deque()
        self._start_s = float("nan")
        self.rate_hz = float("nan")  # NaN: not judged yet
        self.low = False

    def sample(self, now_s: float) -> bool:
        """A new sample arrived at ``now_s``; returns ``low``."""
        times = self._times
        times.append(now_s)
        if not self._start_s <= now_s:  # the first sample (NaN start), or a clock that went back: start over
            times.clear()
            times.append(now_s)
            self._start_s = now_s
        since = now_s - IMU_RATE_WINDOW_S + _TIME_TOL_S
        while times[0] < since:
            times.popleft()
        if now_s - self._start_s < IMU_RATE_WINDOW_S - _TIME_TOL_S:
            return False  # not a whole window yet
        self.rate_hz = len(times) / IMU_RATE_WINDOW_S
        self.low = self.rate_hz < self.min_hz
        return self.low
