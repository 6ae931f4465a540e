"""The simulated world, broken on request: failures in the sensor models, the battery's reading and the motors.

MAV_CMD_INJECT_FAILURE's units and kinds (``autopilot.core.failures``) act here, between the simulator and the
flight stack, never inside it: the sensor models' samples are dropped, frozen, replaced or offset before the
vehicle's sensor source hands them over (``SensorSuite.faults``), and the motor commands are changed between the
vehicle's motor outputs and JSBSim. The flight stack meets a failure exactly as it would meet a broken chip, a
dead ESC or a bad power module.

What each kind does (PX4's simulator does OFF and STUCK for the IMU, mag and baro, OFF/STUCK/WRONG for GPS, OFF
for vision; the rest are ours, with their magnitudes in ``FaultConfig``):

    OFF           no samples (a motor: no thrust; the battery: reads empty, as PX4's battery simulator)
    STUCK         the last value delivered, repeated with fresh timestamps (a motor: its command frozen)
    GARBAGE       uniform random values over the sensor's range (IMU, mag, baro; a position fix's checksum
                  would drop garbage, so GPS and vision have none)
    WRONG         an offset (GPS: PX4's +1 deg latitude and longitude, +100 m altitude, (+5, -8, +2) m/s);
                  a motor: a fraction of the thrust asked (a chipped propeller)
    SLOW          one sample in ``slow_divider`` (a motor: a fraction of the rotor speed asked)
    DELAYED       samples held back by the sensor's delay, stamped with the time they describe
    INTERMITTENT  each sample lost with ``drop_probability``

The MPU-6050 gives gyro and accelerometer in one read (one ``ImuSample``): a failure of either in *time* (off,
slow, delayed, intermittent) is the chip's and acts on the whole sample; one in *value* (stuck, garbage, wrong)
acts on its own three axes. The position sensor is GPS (FAILURE_UNIT_SENSOR_GPS) when the world flies GPS and
motion capture, PX4's external vision (FAILURE_UNIT_SENSOR_VIO), when it flies mocap; the other is not there.
Motors are numbered as PX4's (instance 1..4 = PX4 quad-X outputs 0..3: front-right, rear-left, front-left,
rear-right; ``autopilot.core.motor_order``). Every sensor has one instance: 0 or 1.

A change of kind restarts the unit's failure from now (what a DELAYED unit still held is lost). Random draws
come from their own seeded streams, so a run with failures is as repeatable as one without.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, Generic, NamedTuple, TypeVar

import numpy as np
from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.commands import OK as RESULT_OK
from autopilot.core.commands import Result
from autopilot.core.failures import (
    DELAYED,
    GARBAGE,
    INTERMITTENT,
    KIND_NAMES,
    OFF,
    OK,
    SLOW,
    STUCK,
    UNIT_ACCEL,
    UNIT_BARO,
    UNIT_BATTERY,
    UNIT_GPS,
    UNIT_GYRO,
    UNIT_MAG,
    UNIT_MAVLINK_SIGNAL,
    UNIT_MOTOR,
    UNIT_NAMES,
    UNIT_RC_SIGNAL,
    UNIT_VIO,
    WRONG,
)
from autopilot.core.frames import GRAVITY_M_S2, GeoOrigin, isa_altitude_m, isa_pressure_pa
from autopilot.core.messages import BaroSample, BatteryState, ImuSample, MagSample, MotorOutputs, PositionFix
from autopilot.core.motor_order import PX4_QUAD_X, from_px4_quad_x, to_px4_quad_x
from autopilot.sim.battery import cell_ocv_v
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN
from autopilot.sim.sensors import SensorReadings, SensorSuite

_TIME_TOL_S = 1e-7
# Stream numbers of the failures' random draws, apart from the sensor models' (1..4).
_STREAM_GYRO, _STREAM_ACCEL, _STREAM_MAG, _STREAM_BARO, _STREAM_POSITION = 11, 12, 13, 14, 15

_SENSOR_KINDS = frozenset((OK, OFF, STUCK, GARBAGE, WRONG, SLOW, DELAYED, INTERMITTENT))
_POSITION_KINDS = _SENSOR_KINDS - {GARBAGE}
_BATTERY_KINDS = frozenset((OK, OFF, STUCK, WRONG))
_MOTOR_KINDS = frozenset((OK, OFF, STUCK, WRONG, SLOW))
# The links: as PX4's simulator, a signal is there or it is not (the link stops delivering).
_SIGNAL_KINDS = frozenset((OK, OFF))
SIGNAL_UNITS = (UNIT_RC_SIGNAL, UNIT_MAVLINK_SIGNAL)
MOTOR_COUNT = len(PX4_QUAD_X)


class FaultConfig(NamedTuple):
    """The magnitudes of the failures."""

    slow_divider: int = 10  # SLOW: one sample in this many gets through
    drop_probability: float = 0.5  # INTERMITTENT: each sample is lost with this probability
    imu_delay_s: float = 0.02  # DELAYED: extra latency, per sensor
    mag_delay_s: float = 0.1
    baro_delay_s: float = 0.2
    position_delay_s: float = 0.3
    gyro_offset_rad_s: float = 0.1  # WRONG: added to each axis (5.7 deg/s)
    accel_offset_m_s2: float = 1.0  # WRONG: added to each axis
    mag_offset_ga: float = 0.2  # WRONG: added to each axis (a magnetised part near the compass)
    baro_offset_m: float = 10.0  # WRONG: the baro reads this much higher
    gps_offset_deg: float = 1.0  # WRONG, PX4's: latitude and longitude this much north and east...
    gps_offset_alt_m: float = 100.0  # ...this much higher...
    gps_offset_vel_m_s: tuple[float, float, float] = (5.0, -8.0, 2.0)  # ...and this velocity error, NED
    vio_offset_m: float = 1.0  # WRONG: the mocap frame moved this much north and east
    motor_wrong_thrust: float = 0.75  # WRONG: the fraction of the asked thrust the motor gives
    motor_slow_speed: float = 0.8  # SLOW: the fraction of the asked rotor speed it reaches
    battery_wrong_v_per_cell: float = -0.5  # WRONG: added to the voltage read, per cell


FAULTS = FaultConfig()


# The sample a channel passes: each channel one type, its fields replaced by name.
S = TypeVar("S", ImuSample, MagSample, BaroSample, PositionFix)


def _replaced(s: S, values: dict[str, Any]) -> S:
    """``s._replace(**values)`` for a sample of any channel's type (mypy, as mypyc runs it, types ``_replace`` on the
    constrained S as the union of the four, so the compiled build could not take this module)."""
    out: S = type(s)._make(values.get(name, v) for name, v in zip(s._fields, s, strict=True))
    return out


@mypyc_attr(serializable=True)
class _Channel(Generic[S]):
    """One sensor's stream of samples (NamedTuples, timestamp first) and the failure acting on it.

    ``values`` does the failures in value on an arriving sample's ``fields``, ``timing`` those in time; both
    pass a sample through unchanged while the kind is OK."""

    def __init__(self, fields: tuple[str, ...], garbage: tuple[float, float], offsets: tuple[float, ...],
                 delay_s: float, config: FaultConfig, seed: int, stream: int) -> None:
        self.fields, self.garbage, self.offsets, self.delay_s = fields, garbage, offsets, delay_s
        self.divider, self.drop = max(1, int(config.slow_divider)), float(config.drop_probability)
        self._rng = np.random.default_rng([seed, stream])
        self.kind = OK
        self.held: S | None = None  # STUCK: the sample whose values repeat
        self._queue: deque[S] = deque()  # DELAYED: the samples not yet due
        self._count = 0  # SLOW: samples seen since the failure began

    def set(self, kind: int, last: S | None) -> None:
        """Fail as ``kind`` from now on; ``last`` is the sample the flight stack got last (None: none yet)."""
        self.kind = kind
        self.held = last
        self._queue.clear()
        self._count = 0

    def values(self, s: S) -> S:
        kind = self.kind
        if kind == STUCK:
            if self.held is None:
                self.held = s
            held = self.held
            return _replaced(s, {f: getattr(held, f) for f in self.fields})
        if kind == GARBAGE:
            lo, hi = self.garbage
            return _replaced(s, dict(zip(self.fields, self._rng.uniform(lo, hi, len(self.fields)).tolist(),
                                         strict=True)))
        if kind == WRONG:
            return _replaced(s, {f: getattr(s, f) + o for f, o in zip(self.fields, self.offsets, strict=True)})
        return s

    def timing(self, s: S | None, t: float) -> S | None:
        kind = self.kind
        if kind == OFF:
            return None
        if kind == SLOW:
            if s is None:
                return None
            self._count += 1
            return s if self._count % self.divider == 1 or self.divider == 1 else None
        if kind == INTERMITTENT:
            if s is None:
                return None
            return None if self._rng.random() < self.drop else s
        if kind == DELAYED:
            q = self._queue
            if s is not None:
                q.append(s)
            if q and q[0].timestamp_s <= t - self.delay_s + _TIME_TOL_S:
                return q.popleft()
            return None
        return s


class _BaroChannel(_Channel[BaroSample]):
    """The baro's pressure and the altitude it implies stay consistent: GARBAGE draws a pressure within a
    BMP280's range (300-1100 hPa) and a temperature within its -40..85 C; WRONG shifts the altitude."""

    def values(self, s: BaroSample) -> BaroSample:
        kind = self.kind
        if kind == GARBAGE:
            p = float(self._rng.uniform(30_000.0, 110_000.0))
            return s._replace(pressure_pa=p, alt_m=isa_altitude_m(p), temperature_c=float(self._rng.uniform(-40, 85)))
        if kind == WRONG:
            p = isa_pressure_pa(s.alt_m + self.offsets[0])
            return s._replace(pressure_pa=p, alt_m=isa_altitude_m(p))
        return super().values(s)


@mypyc_attr(serializable=True)
class SensorFaults:
    """The sensor suite's failures: applied to every tick's samples (``SensorSuite.faults``)."""

    def __init__(self, suite: SensorSuite, seed: int = 0, origin: tuple[float, float, float] | None = None,
                 config: FaultConfig = FAULTS) -> None:
        c = config
        imu = suite.imu.config
        gyro_fs, accel_fs = math.radians(imu.gyro_fs_dps), imu.accel_fs_g * GRAVITY_M_S2  # the full scales
        g, a, m = c.gyro_offset_rad_s, c.accel_offset_m_s2, c.mag_offset_ga
        self.gps = suite.position.config.num_sats > 0
        self.position_unit = UNIT_GPS if self.gps else UNIT_VIO
        if self.gps:
            geo = GeoOrigin(*(origin or PX4_SITL_ORIGIN))
            d = math.radians(c.gps_offset_deg)
            vn, ve, vd = c.gps_offset_vel_m_s
            position_offsets = (d * geo.m_per_rad_lat, d * geo.m_per_rad_lon, -c.gps_offset_alt_m, vn, ve, vd)
        else:
            position_offsets = (c.vio_offset_m, c.vio_offset_m, 0.0, 0.0, 0.0, 0.0)
        xyz = ("x_m", "y_m", "z_m")
        # Each channel its own sample type: Any here, the channels' own methods are typed.
        self.channels: dict[int, _Channel[Any]] = {
            UNIT_GYRO: _Channel(("gyro_x", "gyro_y", "gyro_z"), (-gyro_fs, gyro_fs), (g, g, g), c.imu_delay_s, c,
                                seed, _STREAM_GYRO),
            UNIT_ACCEL: _Channel(("accel_x", "accel_y", "accel_z"), (-accel_fs, accel_fs), (a, a, a), c.imu_delay_s,
                                 c, seed, _STREAM_ACCEL),
            UNIT_MAG: _Channel(("x_ga", "y_ga", "z_ga"), (-1.3, 1.3), (m, m, m), c.mag_delay_s, c, seed, _STREAM_MAG),
            UNIT_BARO: _BaroChannel(("pressure_pa", "alt_m", "temperature_c"), (0.0, 0.0), (c.baro_offset_m,),
                                    c.baro_delay_s, c, seed, _STREAM_BARO),
            self.position_unit: _Channel(
                (*xyz, "vx_m_s", "vy_m_s", "vz_m_s", "h_acc_m", "v_acc_m", "num_sats"), (0.0, 0.0),
                (*position_offsets, 0.0, 0.0, 0), c.position_delay_s, c, seed, _STREAM_POSITION),
        }
        self.active = False  # any channel failing: while not, samples pass untouched
        # What the flight stack got last:
        self._last_imu: ImuSample | None = None
        self._last_mag: MagSample | None = None
        self._last_baro: BaroSample | None = None
        self._last_position: PositionFix | None = None

    def kinds(self, unit: int) -> frozenset[int]:
        if unit not in self.channels:
            return frozenset()
        return _POSITION_KINDS if unit == self.position_unit else _SENSOR_KINDS

    def set(self, unit: int, kind: int) -> None:
        previous = {UNIT_GYRO: self._last_imu, UNIT_ACCEL: self._last_imu, UNIT_MAG: self._last_mag,
                    UNIT_BARO: self._last_baro, self.position_unit: self._last_position}[unit]
        self.channels[unit].set(kind, previous)
        self.active = any(ch.kind != OK for ch in self.channels.values())

    def apply(self, r: SensorReadings, t: float) -> SensorReadings:
        """This tick's samples (truth time ``t``) as the failed sensors give them."""
        if self.active:
            ch = self.channels
            gyro, accel = ch[UNIT_GYRO], ch[UNIT_ACCEL]
            imu = r.imu
            if imu is not None:
                imu = accel.values(gyro.values(imu))
            imu = accel.timing(gyro.timing(imu, t), t)
            mag_ch, baro_ch, position_ch = ch[UNIT_MAG], ch[UNIT_BARO], ch[self.position_unit]
            r = SensorReadings(
                imu,
                mag_ch.timing(mag_ch.values(r.mag) if r.mag is not None else None, t),
                baro_ch.timing(baro_ch.values(r.baro) if r.baro is not None else None, t),
                position_ch.timing(position_ch.values(r.position) if r.position is not None else None, t),
            )
        imu, mag, baro, position = r
        if imu is not None:
            self._last_imu = imu
        if mag is not None:
            self._last_mag = mag
        if baro is not None:
            self._last_baro = baro
        if position is not None:
            self._last_position = position
        return r


@mypyc_attr(serializable=True)
class MotorFaults:
    """The motor commands between the vehicle's outputs and the physics, per PX4 motor (instance 1..4)."""

    def __init__(self, config: FaultConfig = FAULTS) -> None:
        self.kinds = [OK] * MOTOR_COUNT  # per PX4 quad-X index
        self._stuck = [0.0] * MOTOR_COUNT
        self._wrong = math.sqrt(config.motor_wrong_thrust)  # thrust goes as the speed squared
        self._slow = config.motor_slow_speed
        self.active = False
        self.last = MotorOutputs(0.0, 0.0, 0.0, 0.0, 0.0)  # the commands the physics got last

    def set(self, index: int, kind: int) -> None:
        """PX4 quad-X index 0..3; STUCK freezes the command the physics got last."""
        self.kinds[index] = kind
        self._stuck[index] = to_px4_quad_x(self.last)[index]
        self.active = any(k != OK for k in self.kinds)

    def apply(self, m: MotorOutputs) -> MotorOutputs:
        if self.active:
            out = list(to_px4_quad_x(m))
            for i, kind in enumerate(self.kinds):
                if kind == OFF:
                    out[i] = 0.0
                elif kind == STUCK:
                    out[i] = self._stuck[i]
                elif kind == WRONG:
                    out[i] *= self._wrong
                elif kind == SLOW:
                    out[i] *= self._slow
            m = from_px4_quad_x(out, m.timestamp_s)
        self.last = m
        return m


@mypyc_attr(serializable=True)
class BatteryFaults:
    """The battery's reading (the power module), not the pack: the motors fly on as before."""

    def __init__(self, config: FaultConfig = FAULTS) -> None:
        self.kind = OK
        self._wrong_v_per_cell = config.battery_wrong_v_per_cell
        self._held: BatteryState | None = None
        self.last: BatteryState | None = None

    def set(self, kind: int) -> None:
        self.kind = kind
        self._held = self.last

    def apply(self, s: BatteryState) -> BatteryState:
        kind = self.kind
        if kind == OFF:  # PX4's battery simulator: "battery empty"
            s = s._replace(voltage_v=s.cells * cell_ocv_v(0.0), remaining=0.0, consumed_mah=s.capacity_mah)
        elif kind == STUCK:
            if self._held is None:
                self._held = s
            s = self._held._replace(timestamp_s=s.timestamp_s)
        elif kind == WRONG:
            s = s._replace(voltage_v=max(0.0, s.voltage_v + s.cells * self._wrong_v_per_cell))
        self.last = s
        return s


@mypyc_attr(serializable=True)
class SimFailures:
    """Every failure the simulated world models: its sensors (``sensors``, hooked into the suite), its motors
    (``motors.apply`` before the physics) and its battery's reading (``battery.apply``).

    ``supports`` and ``inject`` are ``autopilot.core.failures.FailureInjector``'s, less what the runtime adds
    (SYS_FAILURE_EN, the bus): ``inject`` checks the unit, kind and instance and changes nothing if refused."""

    def __init__(self, suite: SensorSuite, seed: int = 0, origin: tuple[float, float, float] | None = None,
                 config: FaultConfig = FAULTS) -> None:
        self.sensors = SensorFaults(suite, seed, origin, config)
        suite.faults = self.sensors
        self.motors = MotorFaults(config)
        self.battery = BatteryFaults(config)
        # The links that stopped delivering (UNIT_RC_SIGNAL: the stick input, MANUAL_CONTROL and
        # RC_CHANNELS_OVERRIDE; UNIT_MAVLINK_SIGNAL: everything the ground stations send). The MAVLink server asks
        # ``signal_lost`` for each message it receives: the radio link is the world's, not the flight stack's.
        self.signals_lost: set[int] = set()

    def signal_lost(self, unit: int) -> bool:
        return unit in self.signals_lost

    @property
    def position_unit(self) -> int:
        return self.sensors.position_unit

    def kinds(self, unit: int) -> frozenset[int]:
        """The kinds of failure modelled for ``unit`` (empty: the unit is not modelled or not there)."""
        if unit == UNIT_MOTOR:
            return _MOTOR_KINDS
        if unit == UNIT_BATTERY:
            return _BATTERY_KINDS
        if unit in SIGNAL_UNITS:
            return _SIGNAL_KINDS
        return self.sensors.kinds(unit)

    def supports(self, unit: int, kind: int) -> bool:
        return kind in self.kinds(unit)

    def inject(self, unit: int, kind: int, instance: int) -> Result:
        name = UNIT_NAMES.get(unit, f"unit {unit}")
        if not self.supports(unit, kind):
            return Result(False, f"Failure injection: {name} {KIND_NAMES.get(kind, kind)} is not simulated")
        if unit == UNIT_MOTOR:
            if not 0 <= instance <= MOTOR_COUNT:
                return Result(False, f"Failure injection: no motor {instance} (a quad has motors 1..{MOTOR_COUNT})")
            for i in range(MOTOR_COUNT) if instance == 0 else (instance - 1,):
                self.motors.set(i, kind)
            return RESULT_OK
        if instance not in (0, 1):
            return Result(False, f"Failure injection: no {name} {instance} (the vehicle has one)")
        if unit in SIGNAL_UNITS:
            if kind == OFF:
                self.signals_lost.add(unit)
            else:
                self.signals_lost.discard(unit)
        elif unit == UNIT_BATTERY:
            self.battery.set(kind)
        else:
            self.sensors.set(unit, kind)
        return RESULT_OK
