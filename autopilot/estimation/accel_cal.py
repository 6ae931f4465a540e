"""Ground calibrations of the accelerometer, as PX4's commander runs them: six sides, and the level horizon.

``SixSideCalibration``: the vehicle is put on each of its six sides in any order and held still. On each, a rest
detector (an exponential mean with a max-hold dispersion, PX4's detect_orientation: 0.5 s time constant,
0.25 m/s^2 threshold with hysteresis, 1.3 s of rest) waits for stillness, the side is recognised from the mean
(within 5 m/s^2 of +-g on one axis and 0 on the others), then measured: the mean over ``measure_s`` of samples that
do not jump (a sample 0.5 m/s^2 from the previous restarts the mean, PX4's read_accelerometer_avg) with a variance
below 0.005 (m/s^2)^2 per axis, else measured again (five attempts). A side already done, or no side at all,
counts as a failure; five in a row end it ("timeout: no motion"), as PX4's orientation_failures.

From the six means, per axis, the offset is the mean of its two opposite sides and the scale 2 g over their span
(``fit_six_sides``), stored as PX4 stores them (CAL_ACC0_*OFF, *SCALE: corrected = (raw - offset) * scale). The
cross-axis terms are not in it (PX4's parameters do not keep them, and opposite sides cannot tell them from the
placement error): what they leave at rest is a small tilt, which the level-horizon calibration first reads as the
board's; the magnetometer calibration's turns then measure them against the gyro (CAL_ACC0_M*, see mag_cal) and
give the accelerometer its part of that tilt back.

``LevelCalibration``: held level and still for ``duration_s``, the mean tilt of the (six-side corrected) specific
force is the board's roll and pitch offset from the airframe (SENS_BOARD_X_OFF, SENS_BOARD_Y_OFF); refused
above 10 degrees (the vehicle is not level) or when it moves.

Pure: samples come in with their timestamps; each update returns the events it produced, (kind, side, sides,
progress, detail) as ``autopilot.core.messages.CalibrationEvent`` carries them.
"""

from __future__ import annotations

import math

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.frames import GRAVITY_M_S2

G = GRAVITY_M_S2
# PX4's side names and order (detect_orientation_str), and the specific force each side reads.
SIDES = ("back", "front", "left", "right", "up", "down")
EXPECTED = {"back": (G, 0.0, 0.0), "front": (-G, 0.0, 0.0), "left": (0.0, G, 0.0), "right": (0.0, -G, 0.0),
            "up": (0.0, 0.0, G), "down": (0.0, 0.0, -G)}

EMA_S = 0.5  # rest detector's mean time constant
STILL_THR2 = 0.25**2  # (m/s^2)^2: dispersion below this is rest...
# ...and above four times it motion (the hysteresis between)
STILL_TIME_S = 1.3  # rest this long before the side is judged
SIDE_ERR_M_S2 = 5.0  # how far from +-g / 0 a side may read
JUMP_M_S2 = 0.5  # a sample this far from the previous restarts the side's mean
MAX_VARIANCE = 0.005  # (m/s^2)^2 per axis over a side's measurement
MEASURE_ATTEMPTS = 5
MAX_FAILURES = 5  # sides not recognised or already done, in a row
DETECT_TIMEOUT_S = 90.0  # no rest this long: the calibration gives up (PX4's 90 s)
MAX_LEVEL_TILT_DEG = 10.0

# A fit: (offsets, scales) for the accelerometer, (offsets, correction matrix terms) for the magnetometer.
Fit = tuple[tuple[float, ...], tuple[float, ...]]
Event = tuple[str, str, tuple[str, ...], int, str]  # (kind, side, sides, progress, detail)


def _event(kind: str, side: str = "", sides: tuple[str, ...] = (), progress: int = -1, detail: str = "") -> Event:
    return (kind, side, sides, progress, detail)


# Each axis' two sides: (+g side, -g side).
PAIRS = (("back", "front"), ("left", "right"), ("up", "down"))


def fit_six_sides(means: dict[str, tuple[float, float, float]]) -> Fit | None:
    """The calibration from the six side means: ((x, y, z offsets m/s^2), (x, y, z scales)), or None when the sides
    do not determine it (an axis whose two sides do not straddle zero). Per axis, as PX4's
    calculate_calibration_values: the offset is the mean of its two sides' readings, the scale 2 g over their
    span. From opposite sides a placement a few degrees off costs only its cosine (a fraction of a mg), where a
    fit of the full 12-term model to the nominal directions takes the placement errors into the offsets (several
    mg at 2 degrees: tried)."""
    offsets, scales = [], []
    for i, (plus, minus) in enumerate(PAIRS):
        hi, lo = means[plus][i], means[minus][i]
        if not hi > 0.0 > lo:
            return None
        offsets.append(0.5 * (hi + lo))
        scales.append(2.0 * G / (hi - lo))
    return tuple(offsets), tuple(scales)


@mypyc_attr(serializable=True)
class SixSideCalibration:
    still_thr2 = STILL_THR2
    still_time_s = STILL_TIME_S

    def __init__(self, measure_s: float = 3.0) -> None:
        self.measure_s = measure_s
        self.means: dict[str, tuple[float, float, float]] = {}
        self.result: Fit | None = None  # (offsets, scales) once done
        self.finished = False
        self._failures = 0
        self._detect_reset(None)

    def pending(self) -> tuple[str, ...]:
        return tuple(s for s in SIDES if s not in self.means)

    def start(self) -> list[Event]:
        return [_event("started"), _event("pending", sides=self.pending())]

    # --- rest detection ---
    def _detect_reset(self, t: float | None) -> None:
        self._phase = "detect"
        self._ema: list[float] | None = None
        self._disp = [0.0, 0.0, 0.0]
        self._still_since: float | None = None
        self._t_prev = t
        self._detect_start = t

    def _measure_reset(self) -> None:
        self._n = 0
        self._mean = [0.0, 0.0, 0.0]
        self._m2 = [0.0, 0.0, 0.0]
        self._prev: tuple[float, float, float] | None = None

    def update(self, t: float, ax: float, ay: float, az: float) -> list[Event]:
        if self.finished:
            return []
        if self._phase == "detect":
            return self._detect(t, (ax, ay, az))
        return self._measure(t, (ax, ay, az))

    def _detect(self, t: float, a: tuple[float, float, float]) -> list[Event]:
        if self._detect_start is None:
            self._detect_start = t
        if self._ema is None:
            self._ema = list(a)
            self._t_prev = t
            return []
        assert self._t_prev is not None  # set with the first average, above
        dt = t - self._t_prev
        self._t_prev = t
        w = min(1.0, max(0.0, dt / EMA_S))
        for i in range(3):
            d = a[i] - self._ema[i]
            self._ema[i] += d * w
            d2 = min(d * d, 8.0 * self.still_thr2)
            self._disp[i] = max(self._disp[i] * (1.0 - w), d2)
        events: list[Event] = []
        if max(self._disp) < self.still_thr2:
            if self._still_since is None:
                self._still_since = t
                events.append(_event("still"))
            elif t - self._still_since > self.still_time_s:
                return events + self._judge(t)
        elif max(self._disp) > 4.0 * self.still_thr2 and self._still_since is not None:
            self._still_since = None
            events.append(_event("motion"))
        if t - self._detect_start > DETECT_TIMEOUT_S:
            self.finished = True
            events.append(_event("failed", detail="timeout: no motion"))
        return events

    def _judge(self, t: float) -> list[Event]:
        ema = self._ema
        assert ema is not None  # judged only after detection has averaged
        side = next((s for s in SIDES if all(abs(ema[i] - EXPECTED[s][i]) < SIDE_ERR_M_S2 for i in range(3))), None)
        if side is None or side in self.means:
            self._failures += 1
            events = [_event("motion") if side is None else _event("already", side=side)]
            if self._failures >= MAX_FAILURES:
                self.finished = True
                events.append(_event("failed", detail="timeout: no motion"))
            else:
                self._detect_reset(t)
                events.append(_event("pending", sides=self.pending()))
            return events
        self._failures = 0
        self._side = side
        self._attempts = 0
        self._phase = "measure"
        self._measure_start = t
        self._measure_reset()
        return [_event("detected", side=side), _event("measuring", side=side)]

    def _measure(self, t: float, a: tuple[float, float, float]) -> list[Event]:
        prev = self._prev
        if prev is not None and math.dist(a, prev) > JUMP_M_S2:
            self._measure_reset()
        self._prev = a
        n = self._n = self._n + 1
        for i in range(3):
            d = a[i] - self._mean[i]
            self._mean[i] += d / n
            self._m2[i] += d * (a[i] - self._mean[i])
        if t - self._measure_start < self.measure_s:
            return []
        var = [m / (n - 1) for m in self._m2] if n > 1 else [math.inf] * 3
        side = self._side
        if n < 10 or max(var) > MAX_VARIANCE:
            self._attempts += 1
            if self._attempts >= MEASURE_ATTEMPTS:
                self.finished = True
                return [_event("failed", detail=f"{side} side: vehicle moving")]
            self._measure_start = t
            self._measure_reset()
            return [_event("measuring", side=side)]
        mean = (self._mean[0], self._mean[1], self._mean[2])
        self.means[side] = mean
        # PX4's order: the side's mean, the progress (17 a side; PX4's 102 at the end is held to 100 here, a
        # percentage), then "side done".
        events = [_event("measured", side=side, detail=f"[{mean[0]:.3f} {mean[1]:.3f} {mean[2]:.3f}]"),
                  _event("progress", progress=min(100, 17 * len(self.means))), _event("side_done", side=side)]
        if len(self.means) == len(SIDES):
            self.finished = True
            self.result = fit_six_sides(self.means)
            if self.result is None:
                return events + [_event("failed", detail="the sides do not fit a calibration")]
            return events + [_event("done")]
        self._detect_reset(t)
        return events + [_event("pending", sides=self.pending())]


@mypyc_attr(serializable=True)
class LevelCalibration:
    """Mean roll and pitch (rad) of the specific force over a still window: the board's offsets."""

    def __init__(self, duration_s: float = 3.0) -> None:
        self.duration_s = duration_s
        self.result: tuple[float, float] | None = None
        self.finished = False
        self._restarts = 0
        self._reset(None)

    def _reset(self, t: float | None) -> None:
        self._t0 = t
        self._n = 0
        self._sum = [0.0, 0.0, 0.0]
        self._sq = [0.0, 0.0, 0.0]
        self._prev: tuple[float, float, float] | None = None
        self._said = 0

    def start(self) -> list[Event]:
        return [_event("started"), _event("progress", progress=0)]

    def update(self, t: float, ax: float, ay: float, az: float) -> list[Event]:
        if self.finished:
            return []
        a = (ax, ay, az)
        if self._t0 is None:
            self._reset(t)
        if self._prev is not None and math.dist(a, self._prev) > JUMP_M_S2:
            return self._motion(t, a)
        self._prev = a
        self._n += 1
        for i in range(3):
            self._sum[i] += a[i]
            self._sq[i] += a[i] * a[i]
        assert self._t0 is not None  # _reset(t) above
        elapsed = t - self._t0
        events: list[Event] = []
        step = min(90, 10 * int(10.0 * elapsed / self.duration_s))
        if step > self._said:
            self._said = step
            events.append(_event("progress", progress=step))
        if elapsed < self.duration_s:
            return events
        n = self._n
        fx, fy, fz = (s / n for s in self._sum)
        # A slow turn never jumps between samples: its spread over the window gives it away.
        if max(sq / n - m * m for sq, m in zip(self._sq, (fx, fy, fz), strict=True)) > 4.0 * MAX_VARIANCE:
            return events + self._motion(t, a)
        roll = math.atan2(-fy, -fz)
        pitch = math.atan2(fx, math.hypot(fy, fz))
        self.finished = True
        if max(abs(roll), abs(pitch)) > math.radians(MAX_LEVEL_TILT_DEG):
            return events + [_event("failed", detail="vehicle not level")]
        self.result = (roll, pitch)
        return events + [_event("progress", progress=100), _event("done")]

    def _motion(self, t: float, a: tuple[float, float, float]) -> list[Event]:
        self._restarts += 1
        if self._restarts >= MEASURE_ATTEMPTS:
            self.finished = True
            return [_event("failed", detail="vehicle moving")]
        self._reset(t)
        self._prev = a
        return [_event("motion")]
