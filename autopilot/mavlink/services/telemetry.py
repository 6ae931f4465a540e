"""Telemetry streams: messages sent unprompted, each at its own rate on the tick clock.

Default rates are PX4's for a ground-station link ("Normal" mode, ``configure_streams_to_default``),
plus ATTITUDE_QUATERNION and SYSTEM_TIME (PX4 streams those on its onboard link, and MAVSDK reads the
quaternion). ``set_interval_us`` and ``send_now`` are what MAV_CMD_SET_MESSAGE_INTERVAL and
MAV_CMD_REQUEST_MESSAGE need; ``add_stream`` lets another service's message (AUTOPILOT_VERSION,
CURRENT_MODE) be streamed and requested the same way. Every link gets the same streams.

What goes out is the vehicle's own estimate (attitude filter, position estimator), never the
simulator's truth (HIL_STATE_QUATERNION, on request and only with a simulator, is ``ground_truth``'s): the
latest of each on the bus (``state``), as are the setpoints, motors and status. A stream whose data does
not exist yet (no attitude before the filter is up, no global position without a valid estimate) skips its
turn. Units and frames convert in ``frames``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import development as mavlink

from autopilot.core import units
from autopilot.core.frames import GeoOrigin, ned_to_body
from autopilot.core.messages import FlightMode, LocalPosition
from autopilot.core.motor_order import to_px4_quad_x
from autopilot.core.topics import T_MOTORS, T_TORQUE_SP
from autopilot.mavlink.health import SensorWatch, sensor_bits
from autopilot.mavlink.services.periodic import TOLERANCE_S, Periodic
from autopilot.mavlink.state import VehicleState

if TYPE_CHECKING:
    from autopilot.core.params import Params

M = mavlink
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 15.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 0.0,  # on request (PX4 streams it on onboard links: MAVROS, companions)
}

PWM_MIN, PWM_MAX, PWM_DISARMED = 1000, 2000, 900  # PX4's PWM_MAIN_MIN / MAX / DISARM defaults, us
UINT16_MAX = 65535


def _ms(t_s: float) -> int:
    return int(t_s * 1000.0) & 0xFFFFFFFF


def _us(t_s: float) -> int:
    return int(t_s * 1e6)


class Telemetry:
    handles: tuple[str, ...] = ()

    def __init__(self, state: VehicleState, params: Params, origin: GeoOrigin,
                 send: Callable[[mavlink.MAVLink_message], None], watch: SensorWatch,
                 unix_time_s: Callable[[], float] | None = None, rates_hz: dict[int, float] | None = None) -> None:
        """``params`` say which sensors are used (SYS_STATUS). ``unix_time_s`` gives SYSTEM_TIME's wall-clock
        time (the server passes ``time.time``); None reports it unknown (0). ``rates_hz`` overrides defaults
        per message id (0 disables)."""
        self.state = state
        self.params = params
        self.origin = origin
        self._send = send
        self.watch = watch
        self.unix_time_s = unix_time_s
        self._build: dict[int, Callable[[float], mavlink.MAVLink_message | None]] = {
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_ODOMETRY: self.odometry,
        }
        rates = {**DEFAULT_RATES_HZ, **(rates_hz or {})}
        self.default_period_s = {i: (1.0 / rates[i] if rates[i] > 0 else 0.0) for i in self._build}
        self.streams = {i: Periodic(self.default_period_s[i]) for i in self._build}
        # The earliest time any stream is due: most ticks none is, and then the streams are not asked one by one.
        # Back to -inf (ask them all) whenever a stream is added or its rate changes.
        self._next_due_s = -math.inf
        self._shortest_s: float | None = None  # shortest_period_s, None when a rate changed since
        # SYS_STATUS's (voltage mV, current cA, remaining %); the server points it at a battery if there is one.
        self.battery_fields: Callable[[], tuple[int, int, int]] = lambda: (UINT16_MAX, -1, -1)
        # SYS_STATUS's battery bit: None without a battery, else whether it is healthy.
        self.battery_healthy: Callable[[], bool | None] = lambda: None
        self._home_sent: tuple[float, float, float] | None = None
        self._now_s = 0.0
        # Streams that exist only while their data can (ground truth: with a simulator): msg id -> offered now?
        self._available: dict[int, Callable[[], bool]] = {}

    def add_stream(self, msg_id: int, build: Callable[[float], mavlink.MAVLink_message | None],
                   rate_hz: float = 0.0, available: Callable[[], bool] | None = None) -> None:
        """Another service's message, streamed and requested like ours: ``build(now_s)`` makes it (None:
        nothing to say yet); ``rate_hz`` 0 sends it only on request until SET_MESSAGE_INTERVAL asks.
        ``available()`` False makes it a message we do not have (not merely nothing to say yet)."""
        self._build[msg_id] = build
        self.default_period_s[msg_id] = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.streams[msg_id] = Periodic(self.default_period_s[msg_id])
        self._next_due_s = -math.inf
        self._shortest_s = None
        if available is not None:
            self._available[msg_id] = available

    def offers(self, msg_id: int) -> bool:
        """Whether this is a message of ours now (REQUEST_MESSAGE's DENIED, SET_MESSAGE_INTERVAL's FAILED if not)."""
        if msg_id not in self.streams:
            return False
        available = self._available.get(msg_id)
        return available is None or available()

    # --- rates (for MAV_CMD_SET_MESSAGE_INTERVAL / REQUEST_MESSAGE) ---
    def set_interval_us(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL's semantics: -1 stops the stream, 0 restores its default, > 0 is the
        interval. False for a message we do not stream (the command's UNSUPPORTED)."""
        stream = self.streams.get(msg_id)
        if stream is None or not self.offers(msg_id) or not math.isfinite(interval_us):
            return False
        self._next_due_s = -math.inf
        self._shortest_s = None
        if interval_us < 0:
            stream.set_period(0.0)
        elif interval_us == 0:
            stream.set_period(self.default_period_s[msg_id])
        else:
            stream.set_period(interval_us * 1e-6)
        return True

    def shortest_period_s(self) -> float:
        """The shortest period of any stream running now (inf: none runs): a paced loop that sends its ticks' messages
        in bursts keeps them shorter than this, so no stream ever has two messages in one burst."""
        if self._shortest_s is None:
            self._shortest_s = min((p.period_s for p in self.streams.values() if 0.0 < p.period_s < math.inf),
                                   default=math.inf)
        return self._shortest_s

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's answer: the interval in us, -1 if stopped, 0 if we do not stream it."""
        stream = self.streams.get(msg_id)
        if stream is None or not self.offers(msg_id):
            return 0
        return round(stream.period_s * 1e6) if stream.period_s > 0 else -1

    def send_now(self, msg_id: int) -> bool:
        """One message now, outside its schedule; False if we cannot build it (not ours, no data)."""
        build = self._build.get(msg_id)
        msg = build(self._now_s) if build is not None else None
        if msg is None:
            return False
        self._send_all(msg)
        return True

    def _send_all(self, msg: mavlink.MAVLink_message) -> None:
        """One message, or a builder's tuple of them (one per instance: BATTERY_STATUS per battery)."""
        for m in msg if isinstance(msg, tuple) else (msg,):
            self._send(m)

    # --- the tick ---
    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        pass

    def tick(self, now_s: float) -> None:
        self._now_s = now_s
        if now_s >= self._next_due_s - TOLERANCE_S:
            next_due = math.inf
            for msg_id, stream in self.streams.items():
                if stream.due(now_s):
                    msg = self._build[msg_id](now_s)
                    if msg is not None:
                        self._send_all(msg)
                next_due = min(next_due, stream.next_s)
            self._next_due_s = next_due
        home = self.state.home
        if home is not None and home != self._home_sent:  # a new home is news: tell at once
            self.send_now(M.MAVLINK_MSG_ID_HOME_POSITION)

    # --- the messages ---
    def _position(self) -> LocalPosition | None:
        lp = self.state.local_position
        return lp if lp is not None and lp.xy_valid and lp.z_valid else None

    def _home(self) -> tuple[float, float, float] | None:
        """The commander's home once armed; before that, where it would be set if armed now."""
        state = self.state
        home = state.home
        if home is not None:
            return home
        lp = self._position()
        return (lp.x_m, lp.y_m, lp.z_m) if lp is not None and not state.armed else None

    def attitude(self, now_s: float) -> mavlink.MAVLink_attitude_message | None:
        a = self.state.attitude
        if a is None:
            return None
        return M.MAVLink_attitude_message(_ms(a.timestamp_s), a.roll_rad, a.pitch_rad, a.yaw_rad,
                                          a.rollspeed_rad_s, a.pitchspeed_rad_s, a.yawspeed_rad_s)

    def attitude_quaternion(self, now_s: float) -> mavlink.MAVLink_attitude_quaternion_message | None:
        a = self.state.attitude
        if a is None:
            return None
        return M.MAVLink_attitude_quaternion_message(_ms(a.timestamp_s), a.qw, a.qx, a.qy, a.qz, a.rollspeed_rad_s,
                                                     a.pitchspeed_rad_s, a.yawspeed_rad_s, [0.0, 0.0, 0.0, 0.0])

    def local_position_ned(self, now_s: float) -> mavlink.MAVLink_local_position_ned_message | None:
        lp = self.state.local_position
        if lp is None or not (lp.xy_valid or lp.z_valid):
            return None
        return M.MAVLink_local_position_ned_message(_ms(lp.timestamp_s), lp.x_m, lp.y_m, lp.z_m,
                                                    lp.vx_m_s, lp.vy_m_s, lp.vz_m_s)

    def odometry(self, now_s: float) -> mavlink.MAVLink_odometry_message | None:
        """As PX4 sends it: pose in local NED, velocity in body FRD (the child frame), covariances unknown."""
        lp, a = self._position(), self.state.attitude
        if lp is None or a is None:
            return None
        q = (a.qw, a.qx, a.qy, a.qz)
        vx, vy, vz = ned_to_body(q, lp.vx_m_s, lp.vy_m_s, lp.vz_m_s)
        unknown = [math.nan] + [0.0] * 20
        return M.MAVLink_odometry_message(_us(lp.timestamp_s), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD,
                                          lp.x_m, lp.y_m, lp.z_m, list(q), vx, vy, vz, a.rollspeed_rad_s,
                                          a.pitchspeed_rad_s, a.yawspeed_rad_s, unknown, unknown, 0,
                                          M.MAV_ESTIMATOR_TYPE_AUTOPILOT)

    def global_position_int(self, now_s: float) -> mavlink.MAVLink_global_position_int_message | None:
        lp = self._position()
        if lp is None:
            return None
        lat, lon, alt = self.origin.to_global_int(lp.x_m, lp.y_m, lp.z_m)
        home = self._home()
        home_z = home[2] if home is not None else 0.0
        a = self.state.attitude
        hdg = units.heading_cdeg(a.yaw_rad) if a is not None else units.UINT16_MAX
        return M.MAVLink_global_position_int_message(
            _ms(lp.timestamp_s), lat, lon, alt, units.mm(home_z - lp.z_m),
            units.cm_s(lp.vx_m_s), units.cm_s(lp.vy_m_s), units.cm_s(lp.vz_m_s), hdg)

    def sys_status(self, now_s: float) -> mavlink.MAVLink_sys_status_message:
        bits = sensor_bits(self.state, self.params, self.watch, now_s)
        present, enabled, health = bits.present, bits.enabled, bits.health
        battery_ok = self.battery_healthy()
        if battery_ok is not None:
            present |= M.MAV_SYS_STATUS_SENSOR_BATTERY
            enabled |= M.MAV_SYS_STATUS_SENSOR_BATTERY
            health |= M.MAV_SYS_STATUS_SENSOR_BATTERY if battery_ok else 0
        voltage_mv, current_ca, remaining_pct = self.battery_fields()  # without a battery: "unknown" markers
        return M.MAVLink_sys_status_message(present, enabled, health, 0, voltage_mv, current_ca,
                                            remaining_pct, 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def extended_sys_state(self, now_s: float) -> mavlink.MAVLink_extended_sys_state_message:
        state = self.state
        mode = state.mode
        if state.landed:
            landed = M.MAV_LANDED_STATE_ON_GROUND
        elif mode is FlightMode.TAKEOFF:
            landed = M.MAV_LANDED_STATE_TAKEOFF
        elif mode is FlightMode.LAND:
            landed = M.MAV_LANDED_STATE_LANDING
        else:
            landed = M.MAV_LANDED_STATE_IN_AIR
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def home_position(self, now_s: float) -> mavlink.MAVLink_home_position_message | None:
        home = self._home()
        if home is None:
            return None
        self._home_sent = self.state.home
        x, y, z = home
        lat, lon, alt = self.origin.to_global_int(x, y, z)
        # q: the heading at home (PX4 sends its home yaw there, level), the approach vector zero as PX4's. Before
        # arming, the home it would be: here, heading as now.
        state = self.state
        attitude = state.attitude
        yaw = state.home_yaw_rad if state.home is not None else (attitude.yaw_rad if attitude else math.nan)
        q = [1.0, 0.0, 0.0, 0.0] if math.isnan(yaw) else [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]
        return M.MAVLink_home_position_message(lat, lon, alt, x, y, z, q, 0.0, 0.0, 0.0, _us(now_s))

    def vfr_hud(self, now_s: float) -> mavlink.MAVLink_vfr_hud_message | None:
        state = self.state
        lp, a = state.local_position, state.attitude
        if lp is None or a is None:
            return None
        ground_speed = math.hypot(lp.vx_m_s, lp.vy_m_s)
        torque = state.bus.latest(T_TORQUE_SP)
        thrust = torque.thrust if state.armed and torque is not None else 0.0
        # No air data: airspeed is reported as ground speed, as for a multicopter without a sensor.
        return M.MAVLink_vfr_hud_message(ground_speed, ground_speed, round(units.heading_deg(a.yaw_rad)) % 360,
                                         round(100.0 * min(max(thrust, 0.0), 1.0)),
                                         self.origin.alt_m - lp.z_m, -lp.vz_m_s)

    def servo_output_raw(self, now_s: float) -> mavlink.MAVLink_servo_output_raw_message:
        motors = self.state.bus.latest(T_MOTORS)
        if self.state.armed and motors is not None:
            pwm = [round(PWM_MIN + (PWM_MAX - PWM_MIN) * min(max(u, 0.0), 1.0))
                   for u in to_px4_quad_x(motors)]
        else:
            pwm = [PWM_DISARMED] * 4
        return M.MAVLink_servo_output_raw_message(_us(now_s) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def system_time(self, now_s: float) -> mavlink.MAVLink_system_time_message:
        unix_us = _us(self.unix_time_s()) if self.unix_time_s is not None else 0
        return M.MAVLink_system_time_message(unix_us, _ms(now_s))
