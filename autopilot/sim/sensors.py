"""Seeded sensor models: the simulator's ground truth in, the flight stack's sensor messages out.

Four models, each usable alone and each with its own random stream derived from one seed:

- ``ImuModel``, an MPU-6050: white noise at the datasheet densities, a turn-on bias and a slow bias
  random walk, scale-factor error, saturation, the digital low-pass (DLPF), 16-bit quantisation.
- ``MagModel``: a fixed earth field in NED rotated into the body, plus noise and a hard-iron offset.
- ``BaroModel``: ISA pressure at the true altitude, white noise and a random-walk drift.
- ``PositionModel``: motion capture (centimetre white noise) or GPS (metre-level Gauss-Markov error,
  a delay, velocity), chosen by preset.

``SensorSuite`` holds one of each and is called once per control tick.

Scheduling: a model emits when the truth's time reaches its next due instant and then schedules the
next one a period later, keeping phase. The average rate is exact; when the rate does not divide the
tick rate the spacing alternates between neighbouring whole numbers of ticks (100 Hz at a 250 Hz tick:
2, 3, 2, 3 ... ticks apart), as for a real sensor polled by a fixed-rate loop. A model cannot emit
faster than it is called; a slot a slow caller missed is dropped and the phase restarts from then.
Every sample is stamped with the truth's time (for a delayed sensor, the time it describes).

Randomness: standard normals are drawn from numpy's PCG64 in blocks and handed out one row (all the
draws one sample needs) at a time as plain floats: about 0.05 us a draw against 0.4 us for
``random.gauss``. A seed and a config give bit-identical output on one numpy version.

Every magnitude, rate and delay is a field of the model's config NamedTuple; ``config.ideal()`` gives
the same sensor with its errors switched off.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Final, NamedTuple, Protocol

import numpy as np
from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.frames import GRAVITY_M_S2, ISA_LAPSE_K_M, ISA_T0_K, isa_altitude_m, isa_pressure_pa, ned_to_body
from autopilot.core.messages import NAN, BaroSample, ImuSample, MagSample, PositionFix, VehicleTruth, make
from autopilot.core.topics import Readings

# MPU-6050 sensitivity per full-scale setting (datasheet, section 6.1 and 6.2).
GYRO_LSB_PER_DPS = {250: 131.0, 500: 65.5, 1000: 32.8, 2000: 16.4}
ACCEL_LSB_PER_G = {2: 16384.0, 4: 8192.0, 8: 4096.0, 16: 2048.0}

ORIGIN_ALT_M = 400.0  # default height of the local origin above mean sea level (Zurich is ~410 m)

# Timestamps built by summing floats land a hair either side of the due instant.
_TIME_TOL_S: Final = 1e-7
_BLOCK_ROWS = 64  # small blocks keep the occasional refill short (15-30 us)

# Stream numbers: each sensor draws from its own sequence, so changing one cannot shift another.
_STREAM_IMU = 1
_STREAM_MAG = 2
_STREAM_BARO = 3
_STREAM_POSITION = 4
# The datasheet grade's extra turn-on errors (cross-axis terms, temperature coefficients, soft iron): their own
# streams, so that adding them changed none of the draws the older grades make.
_STREAM_IMU_EXTRA = 5
_STREAM_MAG_EXTRA = 6
_STREAM_BARO_EXTRA = 8


@mypyc_attr(serializable=True)
class _Normals:
    """Standard normal draws in rows of a fixed width, pre-drawn in blocks from one seeded stream."""

    __slots__ = ("_rng", "_width", "_rows", "_i")

    def __init__(self, seed: int, stream: int, width: int, episode: int | None = None) -> None:
        # ``episode``: another stream of the same sensor (SensorSuite.reseed_noise); None, the seed's own.
        self._rng = np.random.default_rng([seed, stream] if episode is None else [seed, stream, 1 + episode])
        self._width = width
        self._rows: list[list[float]] = []
        self._i = _BLOCK_ROWS

    def draw(self, n: int) -> list[float]:
        """n draws outside the row sequence: the turn-on state at reset."""
        draws: list[float] = self._rng.standard_normal(n).tolist()  # (tolist is Any to mypy)
        return draws

    def row(self) -> list[float]:
        i = self._i
        if i == _BLOCK_ROWS:
            self._rows = self._rng.standard_normal((_BLOCK_ROWS, self._width)).tolist()
            i = 0
        self._i = i + 1
        return self._rows[i]


def _clamped(sigma: float, n: float) -> float:
    """A turn-on error: normal with this sigma, kept within two sigma like a datasheet's limits."""
    return max(-2.0 * sigma, min(2.0 * sigma, sigma * n))


def _check_rate(rate_hz: float) -> float:
    if not rate_hz > 0.0 or math.isinf(rate_hz):
        raise ValueError(f"rate_hz must be positive and finite, got {rate_hz!r}")
    return 1.0 / rate_hz


# --- IMU ----------------------------------------------------------------------------------------------


class ImuConfig(NamedTuple):
    """MPU-6050 defaults. Sigmas of turn-on errors are per axis; each draw is kept within two sigma."""

    rate_hz: float = 250.0
    gyro_fs_dps: int = 500  # full scale: 250, 500, 1000 or 2000
    accel_fs_g: int = 4  # full scale: 2, 4, 8 or 16
    dlpf_hz: float = 42.0  # DLPF -3 dB cutoff (DLPF_CFG=3 is 42 Hz gyro / 44 Hz accel); 0 = off
    gyro_noise_dps_rt_hz: float = 0.005  # rate noise spectral density
    accel_noise_ug_rt_hz: float = 400.0  # accel noise spectral density
    gyro_bias_dps: float = 0.5  # turn-on bias sigma: up to 1 deg/s
    accel_bias_mg: float = 20.0  # turn-on bias sigma: up to 40 mg
    gyro_bias_walk_dps_rt_s: float = 0.001  # bias random walk: ~0.01 deg/s in 100 s
    accel_bias_walk_mg_rt_s: float = 0.05  # ~0.5 mg in 100 s
    gyro_scale_error: float = 0.015  # scale-factor sigma: within +-3 %
    accel_scale_error: float = 0.015
    temperature_c: float = 25.0
    temperature_noise_c: float = 0.05
    quantize: bool = True  # round to the 16-bit output registers
    # --- the datasheet grade's extra errors (zero here, so that the older grades fly bit for bit as before) ---
    accel_bias_z_mg: float = 20.0  # turn-on bias sigma of the z axis (the datasheet's zero-g offset is wider on z)
    gyro_cross_axis: float = 0.0  # cross-axis sensitivity sigma per off-diagonal term (datasheet: +-2 %)
    accel_cross_axis: float = 0.0
    gyro_tempco_dps_c: float = 0.0  # sigma of the bias' temperature coefficient, per axis
    accel_tempco_mg_c: float = 0.0  # x and y
    accel_tempco_z_mg_c: float = 0.0
    warmup_c: float = 0.0  # the board warms by this much after power-on (the chip's own and the regulator's heat)...
    warmup_tau_s: float = 300.0  # ...with this time constant: temperature_c + warmup_c * (1 - exp(-t / tau))

    def ideal(self) -> ImuConfig:
        """No noise, bias, scale error, DLPF or quantisation; the full-scale clip stays (it is the range)."""
        return self._replace(
            dlpf_hz=0.0,
            gyro_noise_dps_rt_hz=0.0,
            accel_noise_ug_rt_hz=0.0,
            gyro_bias_dps=0.0,
            accel_bias_mg=0.0,
            gyro_bias_walk_dps_rt_s=0.0,
            accel_bias_walk_mg_rt_s=0.0,
            gyro_scale_error=0.0,
            accel_scale_error=0.0,
            temperature_noise_c=0.0,
            quantize=False,
            accel_bias_z_mg=0.0,
            gyro_cross_axis=0.0,
            accel_cross_axis=0.0,
            gyro_tempco_dps_c=0.0,
            accel_tempco_mg_c=0.0,
            accel_tempco_z_mg_c=0.0,
            warmup_c=0.0,
        )


MPU6050 = ImuConfig()
# What is left after a good ground calibration (PX4/QGC six-side accelerometer calibration): 1.5 mg
# (one sigma) of bias and a few tenths of a percent of scale. The gyro bias stays: the autopilot measures it at
# every start-up (estimation/gyro_cal.py), as the MPU-6050's turn-on bias demands.
# Kept as the SIL default ("legacy" grade) until the datasheet sensor, calibrated by the product's own calibrations,
# passes the paper's experiments; it is an assumption, not what the product's calibrations were shown to leave.
MPU6050_CALIBRATED = MPU6050._replace(accel_bias_mg=1.5, accel_bias_z_mg=1.5, accel_scale_error=0.003)
# The MPU-6050 as its datasheet (PS-MPU-6000A-00 rev 3.4, tables 6.1 and 6.2) specifies it, each limit taken as two
# sigma: gyro zero-rate output +-20 deg/s at 25 C and a further +-20 deg/s over -40..85 C (0.16 deg/s/C); accel
# zero-g offset +-50 mg on x and y, +-80 mg on z, and +-35 / +-60 mg over 0..70 C (0.5 / 0.86 mg/C); sensitivity
# +-3 %; cross-axis sensitivity +-2 %; noise densities as above. The board warms 12 C in the first minutes.
MPU6050_DATASHEET = MPU6050._replace(
    gyro_bias_dps=10.0, accel_bias_mg=25.0, accel_bias_z_mg=40.0, gyro_cross_axis=0.01, accel_cross_axis=0.01,
    gyro_tempco_dps_c=0.08, accel_tempco_mg_c=0.25, accel_tempco_z_mg_c=0.43, warmup_c=12.0, warmup_tau_s=300.0,
)


def noise_bandwidth_hz(config: ImuConfig) -> float:
    """Equivalent noise bandwidth of the modelled DLPF: pi/2 * cutoff for a first-order low-pass.

    With the DLPF off, the band up to Nyquist (an ideal anti-alias filter). The expected white-noise
    sigma of a sample is density * sqrt(this).
    """
    if config.dlpf_hz > 0.0:
        return 0.5 * math.pi * config.dlpf_hz
    return 0.5 * config.rate_hz


@mypyc_attr(serializable=True)
class _Periodic:
    """A sensor's schedule: due once per period, keeping phase so the mean rate is exact; a slot missed
    by a slow caller is dropped and the schedule restarts from then."""

    _next_s = -math.inf
    _period_s = 1.0

    def _due(self, t: float) -> bool:
        return t >= self._next_s - _TIME_TOL_S

    def _advance(self, t: float) -> None:
        nxt = self._next_s + self._period_s
        self._next_s = nxt if nxt > t else t + self._period_s


class ImuModel(_Periodic):
    """MPU-6050 gyro and accelerometer, body FRD, rad/s and m/s^2.

    Per axis, in output counts: u = (truth * (1 + scale error) + bias + white noise), clipped to the
    int16 range (the ADC saturates before the digital filter); y = DLPF(u); out = round(y).

    The DLPF is modelled as the step-invariant discretisation of a first-order low-pass at the sample
    rate: y += (1 - a) * (u - y), a = exp(-2 pi f_c / f_s). The chip's filter is higher order and
    runs at 1 kHz before the sample-rate divider; first order keeps its -3 dB point and roughly its
    lag (1 / (2 pi f_c), 3.8 ms at 42 Hz; the datasheet gives 4.8 ms), and the white noise injected
    before it is scaled so the filtered noise has sigma = density * sqrt(pi/2 * f_c): the variance
    and sample-to-sample correlation of continuous noise through that filter, sampled at f_s.
    Truth is sampled only when the model is called, so content above the sample rate is not aliased.

    The bias random walk steps every ``_WALK_EVERY`` samples with the variance of that many steps:
    the same drift at a tenth of the draws.
    """

    _WALK_EVERY = 10

    def __init__(self, config: ImuConfig = MPU6050, seed: int = 0) -> None:
        self._seed = seed
        self.configure(config)

    def configure(self, config: ImuConfig) -> None:
        """Apply a config; the model restarts from its seed (a new full scale invalidates the state)."""
        if config.gyro_fs_dps not in GYRO_LSB_PER_DPS:
            raise ValueError(f"gyro_fs_dps must be one of {sorted(GYRO_LSB_PER_DPS)}, got {config.gyro_fs_dps!r}")
        if config.accel_fs_g not in ACCEL_LSB_PER_G:
            raise ValueError(f"accel_fs_g must be one of {sorted(ACCEL_LSB_PER_G)}, got {config.accel_fs_g!r}")
        if not config.dlpf_hz >= 0.0:
            raise ValueError(f"dlpf_hz must be >= 0, got {config.dlpf_hz!r}")
        self.config = config
        self._period_s = _check_rate(config.rate_hz)
        a = math.exp(-2.0 * math.pi * config.dlpf_hz * self._period_s) if config.dlpf_hz > 0.0 else 0.0
        self._gain = 1.0 - a
        # White noise before the filter, so that after it the sigma is density * sqrt(bandwidth).
        pre = math.sqrt(noise_bandwidth_hz(config) * (1.0 + a) / (1.0 - a))
        # The sample path works in output counts: one scaling in, one out.
        self._kg = kg = GYRO_LSB_PER_DPS[config.gyro_fs_dps] * 180.0 / math.pi  # counts per rad/s
        self._ka = ka = ACCEL_LSB_PER_G[config.accel_fs_g] / GRAVITY_M_S2  # counts per m/s^2
        rt_walk = math.sqrt(self._WALK_EVERY * self._period_s)
        self._gyro_white = math.radians(config.gyro_noise_dps_rt_hz) * pre * kg
        self._accel_white = config.accel_noise_ug_rt_hz * 1e-6 * GRAVITY_M_S2 * pre * ka
        self._gyro_walk = math.radians(config.gyro_bias_walk_dps_rt_s) * rt_walk * kg
        self._accel_walk = config.accel_bias_walk_mg_rt_s * 1e-3 * GRAVITY_M_S2 * rt_walk * ka
        self.reset()

    def reset(self) -> None:
        """Power-cycle: redraw the turn-on errors from the seed and restart the stream and schedule."""
        c = self.config
        kg, ka = self._kg, self._ka
        self._normals = _Normals(self._seed, _STREAM_IMU, 7)
        n = self._normals.draw(12)
        gb = math.radians(c.gyro_bias_dps) * kg
        ab = c.accel_bias_mg * 1e-3 * GRAVITY_M_S2 * ka
        self._gbx, self._gby, self._gbz = (_clamped(gb, v) for v in n[0:3])
        self._abx, self._aby, self._abz = (_clamped(ab, v) for v in n[3:6])
        self._gsx, self._gsy, self._gsz = ((1.0 + _clamped(c.gyro_scale_error, v)) * kg for v in n[6:9])
        self._asx, self._asy, self._asz = ((1.0 + _clamped(c.accel_scale_error, v)) * ka for v in n[9:12])
        if c.accel_bias_z_mg != c.accel_bias_mg:
            self._abz = _clamped(c.accel_bias_z_mg * 1e-3 * GRAVITY_M_S2 * ka, n[5])
        e = _Normals(self._seed, _STREAM_IMU_EXTRA, 1).draw(18)
        # Cross-axis terms, as fractions of the other axes' input: (xy, xz, yx, yz, zx, zy).
        self._gyro_cross = tuple(_clamped(c.gyro_cross_axis, v) for v in e[0:6])
        self._accel_cross = tuple(_clamped(c.accel_cross_axis, v) for v in e[6:12])
        self._cross = any(self._gyro_cross) or any(self._accel_cross)
        # Bias change per degree C away from temperature_c, in output counts.
        self._gyro_tempco = tuple(_clamped(math.radians(c.gyro_tempco_dps_c) * kg, v) for v in e[12:15])
        amg = 1e-3 * GRAVITY_M_S2 * ka
        self._accel_tempco = (_clamped(c.accel_tempco_mg_c * amg, e[15]), _clamped(c.accel_tempco_mg_c * amg, e[16]),
                              _clamped(c.accel_tempco_z_mg_c * amg, e[17]))
        self._thermal = c.warmup_c != 0.0 and (any(self._gyro_tempco) or any(self._accel_tempco))
        self._next_s = -math.inf
        self._primed = False
        self._walk_countdown = self._WALK_EVERY
        self._fgx = self._fgy = self._fgz = self._fax = self._fay = self._faz = 0.0

    @property
    def gyro_bias_rad_s(self) -> tuple[float, float, float]:
        """The current (walking) gyro bias, for tests and plots; the flight stack must not see it."""
        return (self._gbx / self._kg, self._gby / self._kg, self._gbz / self._kg)

    @property
    def accel_bias_m_s2(self) -> tuple[float, float, float]:
        """The turn-on (and walking) accel bias at temperature_c; ``accel_bias_at`` adds the warming board's part."""
        return (self._abx / self._ka, self._aby / self._ka, self._abz / self._ka)

    def board_temperature_c(self, t: float) -> float:
        """The board's temperature ``t`` seconds after power-on (without the register's noise)."""
        c = self.config
        if c.warmup_c == 0.0:
            return c.temperature_c
        return c.temperature_c + c.warmup_c * (1.0 - math.exp(-max(t, 0.0) / c.warmup_tau_s))

    def accel_bias_at(self, t: float, temperature_c: float | None = None) -> tuple[float, float, float]:
        """The accel bias (m/s^2) at time ``t`` (or at a board temperature): turn-on + walk + the temperature's
        part; for tests."""
        temp = self.board_temperature_c(t) if temperature_c is None else temperature_c
        dT = temp - self.config.temperature_c
        ka = self._ka
        kx, ky, kz = self._accel_tempco
        return ((self._abx + kx * dT) / ka, (self._aby + ky * dT) / ka, (self._abz + kz * dT) / ka)

    def gyro_bias_at(self, t: float) -> tuple[float, float, float]:
        dT = self.board_temperature_c(t) - self.config.temperature_c
        kg = self._kg
        kx, ky, kz = self._gyro_tempco
        return ((self._gbx + kx * dT) / kg, (self._gby + ky * dT) / kg, (self._gbz + kz * dT) / kg)

    def accel_reading_at_rest(self, fx: float, fy: float, fz: float, t: float,
                              temperature_c: float | None = None) -> tuple[float, float, float]:
        """What the accelerometer reads on average (no noise, no quantisation) for a specific force (m/s^2) held
        still at time ``t`` (or at a board temperature): the truth the calibration tests compare against."""
        ka = self._ka
        cxy, cxz, cyx, cyz, czx, czy = self._accel_cross
        bx, by, bz = self.accel_bias_at(t, temperature_c)
        return ((fx + cxy * fy + cxz * fz) * self._asx / ka + bx, (fy + cyx * fx + cyz * fz) * self._asy / ka + by,
                (fz + czx * fx + czy * fy) * self._asz / ka + bz)

    @property
    def scale_factors(self) -> tuple[float, float, float, float, float, float]:
        """(gyro x, y, z, accel x, y, z): 1 + scale error."""
        kg, ka = self._kg, self._ka
        return (self._gsx / kg, self._gsy / kg, self._gsz / kg, self._asx / ka, self._asy / ka, self._asz / ka)

    def sample(self, truth: VehicleTruth) -> ImuSample | None:
        t = truth.timestamp_s
        if not t >= self._next_s - _TIME_TOL_S:  # self._due(t), inlined: four sensors a tick
            return None
        nxt = self._next_s + self._period_s  # self._advance(t), inlined: every tick
        self._next_s = nxt if nxt > t else t + self._period_s
        n = self._normals.row()
        gw = self._gyro_white
        aw = self._accel_white

        p, q, r = truth.p_rad_s, truth.q_rad_s, truth.r_rad_s
        fx, fy, fz = truth.ax_m_s2, truth.ay_m_s2, truth.az_m_s2
        if self._cross:
            cxy, cxz, cyx, cyz, czx, czy = self._gyro_cross
            p, q, r = p + cxy * q + cxz * r, q + cyx * p + cyz * r, r + czx * p + czy * q
            cxy, cxz, cyx, cyz, czx, czy = self._accel_cross
            fx, fy, fz = fx + cxy * fy + cxz * fz, fy + cyx * fx + cyz * fz, fz + czx * fx + czy * fy
        gbx, gby, gbz, abx, aby, abz = self._gbx, self._gby, self._gbz, self._abx, self._aby, self._abz
        c = self.config
        # The board's temperature once per sample (the biases' and the register's): its exp() was a twentieth
        # of the sensor models' time when taken twice.
        board_c = c.temperature_c if c.warmup_c == 0.0 else self.board_temperature_c(t)
        if self._thermal:
            dT = board_c - c.temperature_c
            kx, ky, kz = self._gyro_tempco
            gbx, gby, gbz = gbx + kx * dT, gby + ky * dT, gbz + kz * dT
            kx, ky, kz = self._accel_tempco
            abx, aby, abz = abx + kx * dT, aby + ky * dT, abz + kz * dT
        gx = p * self._gsx + gbx + gw * n[0]
        gy = q * self._gsy + gby + gw * n[1]
        gz = r * self._gsz + gbz + gw * n[2]
        ax = fx * self._asx + abx + aw * n[3]
        ay = fy * self._asy + aby + aw * n[4]
        az = fz * self._asz + abz + aw * n[5]
        gx = -32768.0 if gx < -32768.0 else (32767.0 if gx > 32767.0 else gx)
        gy = -32768.0 if gy < -32768.0 else (32767.0 if gy > 32767.0 else gy)
        gz = -32768.0 if gz < -32768.0 else (32767.0 if gz > 32767.0 else gz)
        ax = -32768.0 if ax < -32768.0 else (32767.0 if ax > 32767.0 else ax)
        ay = -32768.0 if ay < -32768.0 else (32767.0 if ay > 32767.0 else ay)
        az = -32768.0 if az < -32768.0 else (32767.0 if az > 32767.0 else az)

        if self._primed:
            b = self._gain
            gx = self._fgx = self._fgx + b * (gx - self._fgx)
            gy = self._fgy = self._fgy + b * (gy - self._fgy)
            gz = self._fgz = self._fgz + b * (gz - self._fgz)
            ax = self._fax = self._fax + b * (ax - self._fax)
            ay = self._fay = self._fay + b * (ay - self._fay)
            az = self._faz = self._faz + b * (az - self._faz)
        else:
            # Start the filter settled on the first input, as the chip is long powered when we read it.
            self._fgx, self._fgy, self._fgz, self._fax, self._fay, self._faz = gx, gy, gz, ax, ay, az
            self._primed = True

        temp = board_c + c.temperature_noise_c * n[6]
        if c.quantize:
            # float(): the register's integer counts, kept float-typed (the same value) for the compiled build.
            gx, gy, gz = float(round(gx)), float(round(gy)), float(round(gz))
            ax, ay, az = float(round(ax)), float(round(ay)), float(round(az))
            temp = round(temp * 340.0) / 340.0  # the temperature register: 340 LSB per deg C

        self._walk_countdown -= 1
        if not self._walk_countdown:
            self._walk_countdown = self._WALK_EVERY
            self._walk_bias()
        kg = self._kg
        ka = self._ka
        return make(ImuSample, (t, gx / kg, gy / kg, gz / kg, ax / ka, ay / ka, az / ka, temp))

    def _walk_bias(self) -> None:
        n = self._normals.row()
        gwk = self._gyro_walk
        awk = self._accel_walk
        self._gbx += gwk * n[0]
        self._gby += gwk * n[1]
        self._gbz += gwk * n[2]
        self._abx += awk * n[3]
        self._aby += awk * n[4]
        self._abz += awk * n[5]


# --- magnetometer -------------------------------------------------------------------------------------


class MagConfig(NamedTuple):
    """Earth field in NED (default: Zurich, WMM: 0.48 gauss, inclination 63.5 deg, declination 3 deg)."""

    rate_hz: float = 100.0
    field_n_ga: float = 0.21
    field_e_ga: float = 0.01
    field_d_ga: float = 0.43
    noise_ga: float = 0.003  # white noise sigma per axis (HMC5883L-class)
    hard_iron_ga: float = 0.02  # sigma of the constant body-frame offset, drawn per seed
    soft_iron: float = 0.0  # sigma of each term of the symmetric soft-iron matrix's departure from identity

    def ideal(self) -> MagConfig:
        return self._replace(noise_ga=0.0, hard_iron_ga=0.0, soft_iron=0.0)


def earth_field_ned_ga(strength_ga: float, declination_deg: float,
                       inclination_deg: float) -> tuple[float, float, float]:
    """The earth's field in NED from its strength, declination (east of true north, positive) and inclination
    (below the horizon, positive), as a world magnetic model gives them."""
    d, i = math.radians(declination_deg), math.radians(inclination_deg)
    h = strength_ga * math.cos(i)
    return (h * math.cos(d), h * math.sin(d), strength_ga * math.sin(i))


# The field at PX4's SITL origin (Zurich, 47.398 N 8.546 E, 488 m), the World Magnetic Model 2025 at the end of
# 2026: 0.484 gauss, declination +3.67 deg, inclination 63.54 deg. The SIL flies at that origin; another origin
# needs its own figures.
ORIGIN_DECLINATION_DEG = 3.67
ORIGIN_INCLINATION_DEG = 63.54
ORIGIN_FIELD_GA = 0.484


MAG_ZURICH = MagConfig()
# The SIL world: magnetic north is grid north (no declination to configure), hard iron calibrated out
# down to a residual.
MAG_SIL = MAG_ZURICH._replace(field_e_ga=0.0, hard_iron_ga=0.002)
_FN, _FE, _FD = earth_field_ned_ga(ORIGIN_FIELD_GA, ORIGIN_DECLINATION_DEG, ORIGIN_INCLINATION_DEG)
# An HMC5883L-class chip on a quadrotor, uncalibrated: the real field at the origin, the airframe's hard iron
# (ESC and battery wiring, screws: 0.1 gauss sigma per axis, as big as a fifth of the field) and soft iron (3 %).
MAG_DATASHEET = MAG_ZURICH._replace(field_n_ga=_FN, field_e_ga=_FE, field_d_ga=_FD, hard_iron_ga=0.1,
                                    soft_iron=0.03)


class MagModel(_Periodic):
    """Magnetometer, body FRD, gauss: S * R(q)^T * field_ned + hard iron + white noise, S the symmetric soft-iron
    matrix (identity unless ``soft_iron``)."""

    def __init__(self, config: MagConfig = MAG_ZURICH, seed: int = 0) -> None:
        self._seed = seed
        self.configure(config)

    def configure(self, config: MagConfig) -> None:
        self.config = config
        self._period_s = _check_rate(config.rate_hz)
        self.reset()

    def reset(self) -> None:
        self._normals = _Normals(self._seed, _STREAM_MAG, 3)
        h = self.config.hard_iron_ga
        self.hard_iron_ga = tuple(h * v for v in self._normals.draw(3))
        si = self.config.soft_iron
        e = _Normals(self._seed, _STREAM_MAG_EXTRA, 1).draw(6)
        # Symmetric: (xx, yy, zz, xy, xz, yz).
        self.soft_iron = (1.0 + _clamped(si, e[0]), 1.0 + _clamped(si, e[1]), 1.0 + _clamped(si, e[2]),
                          _clamped(si, e[3]), _clamped(si, e[4]), _clamped(si, e[5]))
        self._soft = si != 0.0
        self._next_s = -math.inf

    def reading(self, qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
        """The noiseless reading in an attitude (body to NED): for tests and the calibration's checks."""
        c = self.config
        bx, by, bz = ned_to_body((qw, qx, qy, qz), c.field_n_ga, c.field_e_ga, c.field_d_ga)
        if self._soft:
            sxx, syy, szz, sxy, sxz, syz = self.soft_iron
            bx, by, bz = sxx * bx + sxy * by + sxz * bz, sxy * bx + syy * by + syz * bz, sxz * bx + syz * by + szz * bz
        hx, hy, hz = self.hard_iron_ga
        return bx + hx, by + hy, bz + hz

    def sample(self, truth: VehicleTruth) -> MagSample | None:
        t = truth.timestamp_s
        if not t >= self._next_s - _TIME_TOL_S:  # self._due(t), inlined: four sensors a tick
            return None
        self._advance(t)
        c = self.config
        fn, fe, fd = c.field_n_ga, c.field_e_ga, c.field_d_ga
        bx, by, bz = ned_to_body((truth.qw, truth.qx, truth.qy, truth.qz), fn, fe, fd)
        if self._soft:
            sxx, syy, szz, sxy, sxz, syz = self.soft_iron
            bx, by, bz = sxx * bx + sxy * by + sxz * bz, sxy * bx + syy * by + syz * bz, sxz * bx + syz * by + szz * bz
        n = self._normals.row()
        s = c.noise_ga
        hx, hy, hz = self.hard_iron_ga
        return make(MagSample, (t, bx + hx + s * n[0], by + hy + s * n[1], bz + hz + s * n[2]))


# --- barometer ----------------------------------------------------------------------------------------


class BaroConfig(NamedTuple):
    rate_hz: float = 50.0
    noise_m: float = 0.2  # white noise, as altitude
    drift_m_rt_s: float = 0.01  # random-walk drift: ~0.1 m in 100 s, ~0.6 m in an hour
    # The rotors' wash lowers the static pressure at the port: the baro reads this much high at hover thrust,
    # in proportion to the thrust (the specific force along -z while airborne, as a fraction of g).
    prop_wash_m: float = 0.0
    # Close to the ground the wash's cushion raises the pressure: this much low at hover thrust when the
    # vehicle sits just off the ground, fading as exp(-height / ground_effect_height_m).
    ground_effect_m: float = 0.0
    ground_effect_height_m: float = 0.5
    offset_pa: float = 0.0  # sigma of the absolute pressure error, drawn per seed (the baro calibration's target)

    def ideal(self) -> BaroConfig:
        return self._replace(noise_m=0.0, drift_m_rt_s=0.0, prop_wash_m=0.0, ground_effect_m=0.0, offset_pa=0.0)


BARO = BaroConfig()
# A BMP280-class sensor under the rotors: absolute accuracy +-1 hPa (8 m), 0.3 m of prop-wash at hover, 0.4 m of
# ground effect at lift-off, and a drift of 0.3 m in 15 minutes (the board warming).
BARO_DATASHEET = BaroConfig(noise_m=0.2, drift_m_rt_s=0.01, prop_wash_m=0.3, ground_effect_m=0.4, offset_pa=50.0)


class BaroModel(_Periodic):
    """Barometer: ISA pressure at (origin altitude - z) + drift + noise, and the altitude it implies.

    The temperature is the ISA temperature at the true altitude.
    """

    def __init__(self, config: BaroConfig = BARO, seed: int = 0, origin_alt_m: float = ORIGIN_ALT_M) -> None:
        self._seed = seed
        self.origin_alt_m = origin_alt_m
        self.configure(config)

    def configure(self, config: BaroConfig) -> None:
        self.config = config
        self._period_s = _check_rate(config.rate_hz)
        self._walk = config.drift_m_rt_s * math.sqrt(self._period_s)
        self.reset()

    def reset(self) -> None:
        self._normals = _Normals(self._seed, _STREAM_BARO, 2)
        self.drift_m = 0.0
        self.offset_pa = _clamped(self.config.offset_pa, _Normals(self._seed, _STREAM_BARO_EXTRA, 1).draw(1)[0])
        self._next_s = -math.inf

    def sample(self, truth: VehicleTruth) -> BaroSample | None:
        t = truth.timestamp_s
        if not t >= self._next_s - _TIME_TOL_S:  # self._due(t), inlined: four sensors a tick
            return None
        self._advance(t)
        n = self._normals.row()
        alt = self.origin_alt_m - truth.z_m
        c = self.config
        wrong = alt + self.drift_m + c.noise_m * n[0]
        if (c.prop_wash_m or c.ground_effect_m) and not truth.on_ground:
            thrust_g = max(0.0, -truth.az_m_s2 / GRAVITY_M_S2)  # ~1 in a hover
            height = max(0.0, -truth.z_m)
            wrong += thrust_g * (c.prop_wash_m - c.ground_effect_m * math.exp(-height / c.ground_effect_height_m))
        p = isa_pressure_pa(wrong) + self.offset_pa
        self.drift_m += self._walk * n[1]
        temp_c = ISA_T0_K - ISA_LAPSE_K_M * alt - 273.15
        return make(BaroSample, (t, p, isa_altitude_m(p), temp_c))


# --- position: motion capture or GPS ------------------------------------------------------------------


class PositionConfig(NamedTuple):
    """A position sensor in local NED. Horizontal sigmas are per axis (north and east each).

    The error is white noise plus a first-order Gauss-Markov process (sigma, time constant), started
    from its stationary distribution. The fix published at time t describes the truth at t - delay_s.
    """

    rate_hz: float = 100.0
    delay_s: float = 0.0
    white_h_m: float = 0.02
    white_v_m: float = 0.02
    gm_h_m: float = 0.0
    gm_v_m: float = 0.0
    gm_tau_s: float = 30.0
    has_velocity: bool = False
    vel_noise_h_m_s: float = 0.0
    vel_noise_v_m_s: float = 0.0
    num_sats: int = 0  # nominal satellites in view; 0 = not a GNSS receiver
    sats_sigma: float = 0.0  # slow wander of the satellite count
    sats_tau_s: float = 60.0

    def ideal(self) -> PositionConfig:
        """No error; the rate and the delay stay (a delay is not noise)."""
        return self._replace(
            white_h_m=0.0, white_v_m=0.0, gm_h_m=0.0, gm_v_m=0.0, vel_noise_h_m_s=0.0, vel_noise_v_m_s=0.0,
            sats_sigma=0.0,
        )  # fmt: skip


MOCAP = PositionConfig()
GPS = PositionConfig(
    rate_hz=10.0,
    delay_s=0.15,
    white_h_m=0.1,
    white_v_m=0.2,
    gm_h_m=0.6,
    gm_v_m=1.5,
    gm_tau_s=30.0,
    has_velocity=True,
    vel_noise_h_m_s=0.1,
    vel_noise_v_m_s=0.15,
    num_sats=14,
    sats_sigma=1.5,
    sats_tau_s=60.0,
)
POSITION_PROFILES = {"mocap": MOCAP, "gps": GPS}

_MIN_ACC_M: Final = 0.001  # reported accuracy floor: a zero sigma would make an estimator divide by zero
_MIN_SATS: Final = 4  # fewer and a receiver has no 3D fix


class PositionModel(_Periodic):
    """Motion capture or GPS fixes (``PositionFix``) from the truth, possibly delayed.

    The delay is served from a buffer of the truths this model was called with: a fix describes the
    latest truth at or before t - delay_s, so the delay resolves to the calling period. No fix is
    published until a truth that old exists. ``h_acc_m``/``v_acc_m`` are the per-axis one-sigma of the
    configured error, scaled by sqrt(nominal / current satellite count) as a receiver's estimate is.
    """

    def __init__(self, config: PositionConfig = MOCAP, seed: int = 0) -> None:
        self._seed = seed
        self.configure(config)

    def configure(self, config: PositionConfig) -> None:
        if not config.delay_s >= 0.0:
            raise ValueError(f"delay_s must be >= 0, got {config.delay_s!r}")
        if not config.gm_tau_s > 0.0:
            raise ValueError(f"gm_tau_s must be > 0, got {config.gm_tau_s!r}")
        if not config.sats_tau_s > 0.0:
            raise ValueError(f"sats_tau_s must be > 0, got {config.sats_tau_s!r}")
        self.config = config
        self._period_s = dt = _check_rate(config.rate_hz)
        # Exact discretisation of the Gauss-Markov process at the nominal fix period.
        self._phi = math.exp(-dt / config.gm_tau_s)
        drive = math.sqrt(1.0 - self._phi * self._phi)
        self._drive_h = config.gm_h_m * drive
        self._drive_v = config.gm_v_m * drive
        self._phi_sats = math.exp(-dt / config.sats_tau_s)
        self._drive_sats = config.sats_sigma * math.sqrt(1.0 - self._phi_sats * self._phi_sats)
        self._sigma_h = math.hypot(config.gm_h_m, config.white_h_m)
        self._sigma_v = math.hypot(config.gm_v_m, config.white_v_m)
        self.reset()

    def reset(self) -> None:
        c = self.config
        self._normals = _Normals(self._seed, _STREAM_POSITION, 10)
        n = self._normals.draw(4)
        self.error_m = [c.gm_h_m * n[0], c.gm_h_m * n[1], c.gm_v_m * n[2]]  # Gauss-Markov part, NED
        self._sats_offset = c.sats_sigma * n[3]
        self._buffer: deque[VehicleTruth] = deque()
        self._next_s = -math.inf

    def sample(self, truth: VehicleTruth) -> PositionFix | None:
        t = truth.timestamp_s
        delay = self.config.delay_s
        if delay > 0.0:
            buf = self._buffer
            buf.append(truth)
        if not t >= self._next_s - _TIME_TOL_S:  # self._due(t), inlined: four sensors a tick
            return None
        if delay > 0.0:
            target = t - delay + _TIME_TOL_S
            if buf[0].timestamp_s > target:
                return None
            while len(buf) > 1 and buf[1].timestamp_s <= target:
                buf.popleft()
            truth = buf[0]
        self._advance(t)

        c = self.config
        n = self._normals.row()
        e = self.error_m
        phi = self._phi
        e[0] = phi * e[0] + self._drive_h * n[3]
        e[1] = phi * e[1] + self._drive_h * n[4]
        e[2] = phi * e[2] + self._drive_v * n[5]
        x = truth.x_m + e[0] + c.white_h_m * n[0]
        y = truth.y_m + e[1] + c.white_h_m * n[1]
        z = truth.z_m + e[2] + c.white_v_m * n[2]
        if c.has_velocity:
            vx = truth.vx_m_s + c.vel_noise_h_m_s * n[6]
            vy = truth.vy_m_s + c.vel_noise_h_m_s * n[7]
            vz = truth.vz_m_s + c.vel_noise_v_m_s * n[8]
        else:
            vx = vy = vz = NAN
        h_acc = self._sigma_h
        v_acc = self._sigma_v
        sats = 0
        if c.num_sats > 0:
            self._sats_offset = self._phi_sats * self._sats_offset + self._drive_sats * n[9]
            sats = max(_MIN_SATS, round(c.num_sats + self._sats_offset))
            fewer = math.sqrt(c.num_sats / sats)
            h_acc *= fewer
            v_acc *= fewer
        return make(PositionFix, (
            truth.timestamp_s, x, y, z, vx, vy, vz, max(h_acc, _MIN_ACC_M), max(v_acc, _MIN_ACC_M), sats
        ))


# --- grades -------------------------------------------------------------------------------------------


class SensorGrade(NamedTuple):
    imu: ImuConfig
    mag: MagConfig
    baro: BaroConfig
    ideal: bool = False  # every error off, the position sensor's too
    calibrate: bool = False  # the runtime runs the product's own calibrations before handing the vehicle over


# ``legacy`` is the SIL's sensor before issue 11 (1.5 mg of accel bias "left after a six-side calibration", mag
# "calibrated", no declination): an assumption the product's calibrations never produced. It stays the default
# until ``calibrated`` passes the paper's experiments. ``datasheet``: the chips as specified, nothing calibrated but
# the gyro at start-up (as the flight stack always does). ``calibrated``: the same chips after the product's own
# calibrations (accelerometer six sides, level horizon), run in the simulator before the flight.
SENSOR_GRADES: dict[str, SensorGrade] = {
    "ideal": SensorGrade(MPU6050_CALIBRATED, MAG_SIL, BARO, ideal=True),
    "legacy": SensorGrade(MPU6050_CALIBRATED, MAG_SIL, BARO),
    "datasheet": SensorGrade(MPU6050_DATASHEET, MAG_DATASHEET, BARO_DATASHEET),
    "calibrated": SensorGrade(MPU6050_DATASHEET, MAG_DATASHEET, BARO_DATASHEET, calibrate=True),
}
DEFAULT_GRADE = "legacy"


def sensor_grade(name: str) -> SensorGrade:
    try:
        return SENSOR_GRADES[name]
    except KeyError:
        raise ValueError(f"sensor grade must be one of {sorted(SENSOR_GRADES)}, got {name!r}") from None


# --- the suite ----------------------------------------------------------------------------------------


# One tick's new samples, None where a sensor had nothing due: the flight stack's own ``Readings``, so the SIL's
# sensor source hands the suite's tuple over as it is (one message built a tick, not two).
SensorReadings = Readings


class Faults(Protocol):
    """What a suite's ``faults`` does (``autopilot.sim.failures.SensorFaults``): a tick's samples as failed."""

    def apply(self, r: SensorReadings, t: float) -> SensorReadings: ...


@mypyc_attr(serializable=True)
class SensorSuite:
    """IMU, magnetometer, barometer and a position sensor, all from one seed; call once per tick.

    ``imu_hz`` overrides the IMU config's rate. ``position_profile`` names a preset of
    ``POSITION_PROFILES``; ``position`` (a full config) wins over it. ``ideal=True`` switches every
    error off (see each config's ``ideal()``), keeping rates, the full-scale clip and the GPS delay.
    """

    def __init__(
        self,
        seed: int,
        imu_hz: float | None = None,
        position_profile: str = "mocap",
        origin_alt_m: float = ORIGIN_ALT_M,
        *,
        imu: ImuConfig | None = None,
        mag: MagConfig | None = None,
        baro: BaroConfig | None = None,
        position: PositionConfig | None = None,
        ideal: bool = False,
    ) -> None:
        if not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        if position is None:
            if position_profile not in POSITION_PROFILES:
                names = sorted(POSITION_PROFILES)
                raise ValueError(f"position_profile must be one of {names}, got {position_profile!r}")
            position = POSITION_PROFILES[position_profile]
        imu = imu or MPU6050
        if imu_hz is not None:
            imu = imu._replace(rate_hz=float(imu_hz))
        mag = mag or MAG_ZURICH
        baro = baro or BARO
        if ideal:
            imu, mag, baro, position = imu.ideal(), mag.ideal(), baro.ideal(), position.ideal()
        self.seed = seed
        self.imu = ImuModel(imu, seed)
        self.mag = MagModel(mag, seed)
        self.baro = BaroModel(baro, seed, origin_alt_m)
        self.position = PositionModel(position, seed)
        # Failures injected into the samples (``autopilot.sim.failures.SensorFaults``: ``apply(readings, t)``);
        # None: the sensors work.
        self.faults: Faults | None = None

    def reset(self) -> None:
        """Restart every sensor from the seed: the same truth then gives the same output again."""
        self.imu.reset()
        self.mag.reset()
        self.baro.reset()
        self.position.reset()

    def reseed_noise(self, episode: int) -> None:
        """Restart every sensor's sample-to-sample noise on its own stream number ``episode`` of this seed, keeping
        the turn-on errors (biases, scale factors, offsets) and every other state: the same airframe flown again
        with fresh noise (the gym environment's episodes; the flight stack's calibrations stay right)."""
        if not isinstance(episode, int) or episode < 0:
            raise ValueError(f"episode must be a non-negative int, got {episode!r}")
        for model, stream in ((self.imu, _STREAM_IMU), (self.mag, _STREAM_MAG), (self.baro, _STREAM_BARO),
                              (self.position, _STREAM_POSITION)):
            model._normals = _Normals(self.seed, stream, model._normals._width, episode)

    def sample(self, truth: VehicleTruth) -> SensorReadings:
        # make() here and in the models' sample(): every tick (a NamedTuple's own __new__ is a Python frame). The
        # magnetometer's and the baro's schedules are asked here, as their sample() asks first: most ticks neither
        # is due, and that is then no call. (The IMU is due every tick; the position model buffers every tick.)
        t = truth.timestamp_s
        mag, baro = self.mag, self.baro
        readings = make(SensorReadings, (
            self.imu.sample(truth),
            mag.sample(truth) if t >= mag._next_s - _TIME_TOL_S else None,
            baro.sample(truth) if t >= baro._next_s - _TIME_TOL_S else None,
            self.position.sample(truth),
        ))
        faults = self.faults
        return readings if faults is None else faults.apply(readings, truth.timestamp_s)


@mypyc_attr(serializable=True)
class DerivedSensors:
    """GPS, barometer and magnetometer from the ground truth, each with its own seeded noise stream."""

    def __init__(self, seed: int, origin_alt_m: float) -> None:
        self.gps = PositionModel(GPS, seed)
        self.baro = BaroModel(BARO, seed, origin_alt_m)
        self.mag = MagModel(MAG_SIL, seed)
