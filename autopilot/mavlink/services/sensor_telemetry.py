"""The raw-sensor and battery streams: GPS_RAW_INT, HIGHRES_IMU, BATTERY_STATUS (and SYS_STATUS's
battery fields), built from the latest samples and registered on ``Telemetry`` with ``add_stream``.

``SampleTap`` subscribes to the samples the vehicle publishes as they arrive and keeps the latest of each
kind; the battery is the latest ``BatteryState`` on the bus (T_BATTERY: the simulated LiPo in SIL and HIL;
nothing on hardware, and then there is no BATTERY_STATUS and SYS_STATUS reports no battery). As PX4:

- GPS_RAW_INT describes a GNSS receiver. PX4 sends it only when its GPS driver publishes, so a PX4 SITL
  flying on vision (motion capture) sends none; with the mocap profile we send none either, rather than a
  NO_GPS message that would make a ground station warn about a receiver the vehicle does not have.
  eph/epv are PX4's older convention, the accuracy in cm (we have no DOP); h_acc/v_acc carry it in mm.
- SCALED_IMU (PX4's: mG, mrad/s, mGauss, the gyro bias-corrected) and RAW_IMU (the samples as they came, no bias
  removed, the same units, as ArduPilot sends it: PX4 has none) on request only, like HIGHRES_IMU on a GCS link.
- HIGHRES_IMU is PX4's bias-corrected IMU (sensor_combined minus the estimator's biases): the gyro less the
  start-up calibration's bias; the accelerometer as measured (our accel bias lives in the position filter,
  in NED). ``fields_updated`` flags what arrived since the last HIGHRES_IMU. Not streamed on a GCS link by
  default (PX4's "Normal" mode does not), only on request or SET_MESSAGE_INTERVAL.
- BATTERY_STATUS at 0.5 Hz, streamed from the first battery state on (a vehicle that has none has no such
  stream, as PX4 without a battery monitor); no per-cell measurement, so the pack voltage is in cell 0 (the
  spec's rule). Other components' batteries of our system (a companion's or a smart battery's BATTERY_STATUS,
  ``ExternalBatteries``) are reported too, in the same stream, as PX4 publishes them as battery_status instances
  and its BATTERY_STATUS stream sends every instance: each keeps its id and what it said (temperature,
  voltages...), now from the autopilot; a payload battery (MAV_BATTERY_FUNCTION_PAYLOAD) is not the vehicle's and
  is left out, as PX4 leaves it out. At most ``MAX_EXTERNAL`` of them (PX4 has four battery slots, one ours); one
  not heard for ``EXTERNAL_TIMEOUT_S`` is dropped (PX4 sends each report once; we stream the latest, so a battery
  whose sender went quiet must not be reported forever).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core import units
from autopilot.core.frames import GRAVITY_M_S2, GeoOrigin
from autopilot.core.messages import BaroSample, BatteryState, ImuSample, MagSample, PositionFix
from autopilot.core.topics import T_BARO, T_BATTERY, T_IMU, T_MAG, T_POSITION_FIX
from autopilot.mavlink.health import SensorWatch
from autopilot.mavlink.state import VehicleState

if TYPE_CHECKING:
    from autopilot.core.bus import Bus

M = mavlink
GPS_RAW_INT_HZ = 1.0
BATTERY_STATUS_HZ = 0.5
HIGHRES_IMU_HZ = 0.0  # PX4 onboard/config links: 50 Hz; GCS link: on request
SCALED_IMU_HZ = RAW_IMU_HZ = 0.0  # on request (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE), as PX4's GCS link

GPS_TIMEOUT_S = 1.0  # a receiver silent this long has no fix
MIN_3D_SATS = 4
UINT16_MAX = 65535
INT16_MAX = 32767
MAX_EXTERNAL = 3
EXTERNAL_TIMEOUT_S = 30.0
# PX4's BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR defaults: remaining fractions for the charge state.
LOW, CRITICAL, EMERGENCY = 0.15, 0.07, 0.05

# HIGHRES_IMU.fields_updated bits (HIGHRES_IMU_UPDATED_FLAGS)
ACCEL_BITS = 0b111
GYRO_BITS = 0b111 << 3
MAG_BITS = 0b111 << 6
ABS_PRESSURE_BIT = 1 << 9
PRESSURE_ALT_BIT = 1 << 11
TEMPERATURE_BIT = 1 << 12


# A stream's builder (``Telemetry.add_stream``): now_s -> the message, a tuple of them, or None (nothing to send).
Builder = Callable[[float], "mavlink.MAVLink_message | tuple[mavlink.MAVLink_message, ...] | None"]

class ExternalBatteries:
    """The latest BATTERY_STATUS of each battery another component of our system reports (a service: the endpoint
    gives it every BATTERY_STATUS); ``messages(now_s)`` re-sends them as ours."""

    handles = ("BATTERY_STATUS",)

    def __init__(self, system_id: int, component_id: int) -> None:
        self.system_id, self.component_id = system_id, component_id
        # battery id -> (heard at, message)
        self._latest: dict[int, tuple[float, mavlink.MAVLink_battery_status_message]] = {}

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        if msg.get_srcSystem() != self.system_id or msg.get_srcComponent() == self.component_id:
            return  # another vehicle's, or our own come back
        if msg.battery_function == M.MAV_BATTERY_FUNCTION_PAYLOAD:
            return
        if msg.id not in self._latest and len(self._latest) >= MAX_EXTERNAL:
            return  # every slot taken: the ones first heard keep theirs
        self._latest[msg.id] = (now_s, msg)

    def tick(self, now_s: float) -> None:
        for battery_id, (heard_s, _) in list(self._latest.items()):
            if now_s - heard_s > EXTERNAL_TIMEOUT_S:
                del self._latest[battery_id]

    def messages(self) -> list[mavlink.MAVLink_battery_status_message]:
        """Each battery's last report, as a message of ours (sent with our system and component id)."""
        out = []
        for _, m in sorted(self._latest.values(), key=lambda e: e[1].id):
            ext = [getattr(m, f, d) for f, d in (("time_remaining", 0), ("charge_state", 0),
                                                 ("voltages_ext", [0, 0, 0, 0]), ("mode", 0), ("fault_bitmask", 0))]
            out.append(M.MAVLink_battery_status_message(
                m.id, m.battery_function, m.type, m.temperature, list(m.voltages), m.current_battery,
                m.current_consumed, m.energy_consumed, m.battery_remaining, *ext))
        return out


class SampleTap:
    """The latest sample of each kind the vehicle published; arrival times on the watch's clock."""

    def __init__(self, bus: Bus, watch: SensorWatch) -> None:
        self.watch = watch
        self.imu: ImuSample | None = None
        self.mag: MagSample | None = None
        self.baro: BaroSample | None = None
        self.position: PositionFix | None = None
        self.gnss: PositionFix | None = None  # the latest fix that came with satellites
        self.gnss_arrival_s = -math.inf
        self.updated = 0  # HIGHRES_IMU bits of what arrived since ``take_updated``
        self._unsubscribe = [bus.subscribe(T_IMU, self._imu), bus.subscribe(T_MAG, self._mag),
                             bus.subscribe(T_BARO, self._baro), bus.subscribe(T_POSITION_FIX, self._position)]

    def close(self) -> None:
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []

    def _imu(self, imu: ImuSample) -> None:
        self.imu = imu
        self.updated |= ACCEL_BITS | GYRO_BITS | (0 if math.isnan(imu.temperature_c) else TEMPERATURE_BIT)

    def _mag(self, mag: MagSample) -> None:
        self.mag = mag
        self.updated |= MAG_BITS

    def _baro(self, baro: BaroSample) -> None:
        self.baro = baro
        self.updated |= ABS_PRESSURE_BIT | PRESSURE_ALT_BIT

    def _position(self, fix: PositionFix) -> None:
        self.position = fix
        if fix.num_sats > 0:
            self.gnss, self.gnss_arrival_s = fix, self.watch.now_s

    def take_updated(self) -> int:
        bits, self.updated = self.updated, 0
        return bits


def _int16(value: float) -> int:
    return min(max(round(value), -INT16_MAX - 1), INT16_MAX)


def _clamp_u16(value: float) -> int:
    return min(max(round(value), 0), UINT16_MAX - 1)


class SensorTelemetry:
    def __init__(self, state: VehicleState, origin: GeoOrigin, tap: SampleTap,
                 external: ExternalBatteries | None = None) -> None:
        self.state = state
        self.origin = origin
        self.tap = tap
        self.external = external
        self._unsubscribe_battery: Callable[[], None] | None = None

    def battery(self) -> BatteryState | None:
        """The latest battery state on the bus; None where nobody publishes one (no battery)."""
        return self.state.bus.latest(T_BATTERY)

    def register(self, add_stream: Callable[[int, Builder, float], None]) -> None:
        """Add the streams with ``add_stream(message id, builder, default rate Hz)`` (``Telemetry.add_stream``):
        BATTERY_STATUS once a battery state is on the bus (now, or when the first is published)."""
        add_stream(M.MAVLINK_MSG_ID_GPS_RAW_INT, self.gps_raw_int, GPS_RAW_INT_HZ)
        add_stream(M.MAVLINK_MSG_ID_HIGHRES_IMU, self.highres_imu, HIGHRES_IMU_HZ)
        add_stream(M.MAVLINK_MSG_ID_SCALED_IMU, self.scaled_imu, SCALED_IMU_HZ)
        add_stream(M.MAVLINK_MSG_ID_RAW_IMU, self.raw_imu, RAW_IMU_HZ)

        def add_battery(_state: BatteryState | None = None) -> None:
            if self._unsubscribe_battery is not None:
                self._unsubscribe_battery()
                self._unsubscribe_battery = None
            add_stream(M.MAVLINK_MSG_ID_BATTERY_STATUS, self.battery_statuses, BATTERY_STATUS_HZ)

        if self.battery() is not None:
            add_battery()
        else:
            self._unsubscribe_battery = self.state.bus.subscribe(T_BATTERY, add_battery)

    def close(self) -> None:
        if self._unsubscribe_battery is not None:
            self._unsubscribe_battery()
            self._unsubscribe_battery = None
        self.tap.close()

    def gps_raw_int(self, now_s: float) -> mavlink.MAVLink_gps_raw_int_message | None:
        fix = self.tap.gnss
        if fix is None:
            return None  # no GNSS receiver (motion capture): as PX4, no GPS_RAW_INT at all
        fresh = now_s - self.tap.gnss_arrival_s <= GPS_TIMEOUT_S
        sats = fix.num_sats if fresh else 0
        fix_type = M.GPS_FIX_TYPE_3D_FIX if sats >= MIN_3D_SATS else M.GPS_FIX_TYPE_NO_FIX
        lat, lon, alt = self.origin.to_global_int(fix.x_m, fix.y_m, fix.z_m)
        if math.isfinite(fix.vx_m_s) and math.isfinite(fix.vy_m_s):
            vel = _clamp_u16(100.0 * math.hypot(fix.vx_m_s, fix.vy_m_s))
            cog = units.heading_cdeg(math.atan2(fix.vy_m_s, fix.vx_m_s))
        else:
            vel = cog = UINT16_MAX
        h_acc_mm, v_acc_mm = round(fix.h_acc_m * 1000.0), round(fix.v_acc_m * 1000.0)
        return M.MAVLink_gps_raw_int_message(
            round(fix.timestamp_s * 1e6), fix_type, lat, lon, alt,
            _clamp_u16(fix.h_acc_m * 100.0), _clamp_u16(fix.v_acc_m * 100.0), vel, cog, sats,
            alt,  # ellipsoid altitude: no geoid model, the same as the one reported as MSL (units.py)
            h_acc_mm, v_acc_mm, 0, 0, 0)

    def highres_imu(self, now_s: float) -> mavlink.MAVLink_highres_imu_message | None:
        tap = self.tap
        imu = tap.imu
        if imu is None:
            return None
        est = self.state.estimator
        bx, by, bz = est.gyro_bias_x_rad_s, est.gyro_bias_y_rad_s, est.gyro_bias_z_rad_s
        mag, baro = tap.mag, tap.baro
        mx, my, mz = (mag.x_ga, mag.y_ga, mag.z_ga) if mag is not None else (math.nan,) * 3
        pressure_hpa, pressure_alt = (baro.pressure_pa / 100.0, baro.alt_m) if baro is not None else (math.nan,) * 2
        return M.MAVLink_highres_imu_message(
            round(imu.timestamp_s * 1e6), imu.accel_x, imu.accel_y, imu.accel_z,
            imu.gyro_x - bx, imu.gyro_y - by, imu.gyro_z - bz, mx, my, mz,
            pressure_hpa, math.nan, pressure_alt, imu.temperature_c, tap.take_updated(), 0)

    def _imu_fields(self, bias_corrected: bool) -> tuple[int, ...] | None:
        """(accel mG x3, gyro mrad/s x3, mag mGauss x3, temperature cdegC) for SCALED_IMU and RAW_IMU; int16."""
        imu = self.tap.imu
        if imu is None:
            return None
        if bias_corrected:
            est = self.state.estimator
            bx, by, bz = est.gyro_bias_x_rad_s, est.gyro_bias_y_rad_s, est.gyro_bias_z_rad_s
        else:
            bx = by = bz = 0.0
        mag = self.tap.mag
        mx, my, mz = (mag.x_ga, mag.y_ga, mag.z_ga) if mag is not None else (0.0, 0.0, 0.0)
        mg = 1000.0 / GRAVITY_M_S2
        t = imu.temperature_c
        # The spec's temperature: 0 means "none", so a sensor at 0.00 C says 1 (0.01 C), as PX4 does.
        temperature = 0 if math.isnan(t) else (_int16(100.0 * t) or 1)
        return (_int16(imu.accel_x * mg), _int16(imu.accel_y * mg), _int16(imu.accel_z * mg),
                _int16(1000.0 * (imu.gyro_x - bx)), _int16(1000.0 * (imu.gyro_y - by)),
                _int16(1000.0 * (imu.gyro_z - bz)),
                _int16(1000.0 * mx), _int16(1000.0 * my), _int16(1000.0 * mz), temperature)

    def scaled_imu(self, now_s: float) -> mavlink.MAVLink_scaled_imu_message | None:
        """PX4's SCALED_IMU: the IMU in mG and mrad/s (the gyro less the calibration's bias, as HIGHRES_IMU), the
        magnetometer in mGauss, in body FRD."""
        fields = self._imu_fields(bias_corrected=True)
        if fields is None:
            return None
        assert self.tap.imu is not None  # _imu_fields gave fields: there is a sample
        return M.MAVLink_scaled_imu_message(round(self.tap.imu.timestamp_s * 1000.0) & 0xFFFFFFFF, *fields)

    def raw_imu(self, now_s: float) -> mavlink.MAVLink_raw_imu_message | None:
        """RAW_IMU: the samples as the sensors gave them (no bias removed), in SCALED_IMU's units (mG, mrad/s,
        mGauss) as ArduPilot sends it: PX4 has no RAW_IMU stream; tools that plot it (MAVProxy's graphs) get one."""
        fields = self._imu_fields(bias_corrected=False)
        if fields is None:
            return None
        assert self.tap.imu is not None  # _imu_fields gave fields: there is a sample
        return M.MAVLink_raw_imu_message(round(self.tap.imu.timestamp_s * 1e6), *fields[:9], 0, fields[9])

    def battery_statuses(self, now_s: float) -> tuple[mavlink.MAVLink_battery_status_message, ...] | None:
        """The stream's messages: our battery's, then the other components' batteries (``ExternalBatteries``)."""
        own = self.battery_status(now_s)
        if own is None:
            return None
        return (own, *(self.external.messages() if self.external is not None else ()))

    def battery_status(self, now_s: float) -> mavlink.MAVLink_battery_status_message | None:
        b = self.battery()
        if b is None:
            return None  # no battery: no BATTERY_STATUS, as PX4 without a battery monitor
        mv = min(round(b.voltage_v * 1000.0), UINT16_MAX - 1)
        voltages = [mv] + [UINT16_MAX] * 9
        if b.remaining <= EMERGENCY:
            charge = M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        elif b.remaining <= CRITICAL:
            charge = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif b.remaining <= LOW:
            charge = M.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            charge = M.MAV_BATTERY_CHARGE_STATE_OK
        left_mah = b.remaining * b.capacity_mah
        time_left_s = round(left_mah * 3.6 / b.current_a) if b.current_a > 0 else 0
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, INT16_MAX, voltages,
            round(b.current_a * 100.0), round(b.consumed_mah), -1, self.remaining_pct(b), time_left_s, charge,
            [0, 0, 0, 0], M.MAV_BATTERY_MODE_UNKNOWN, 0)

    @staticmethod
    def remaining_pct(b: BatteryState) -> int:
        return round(100.0 * b.remaining)

    def battery_healthy(self) -> bool | None:
        """SYS_STATUS's battery bit: unhealthy from the critical level on, where PX4's failsafe acts."""
        b = self.battery()
        return None if b is None else b.remaining > CRITICAL

    def sys_status_battery(self) -> tuple[int, int, int]:
        """SYS_STATUS's (voltage mV, current cA, remaining %); the spec's "unknown" without a battery."""
        b = self.battery()
        if b is None:
            return UINT16_MAX, -1, -1
        return min(round(b.voltage_v * 1000.0), UINT16_MAX - 1), round(b.current_a * 100.0), self.remaining_pct(b)
