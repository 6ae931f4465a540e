"""The commander: the one owner of "which mode drives the vehicle now", of arming and of failsafes.

Requests (arm, set_mode, takeoff, ...) come from Python, scenario files and, later, MAVLink; each
answers a ``Result`` saying yes, or no and why, so every edge can refuse with its own protocol's words.
The mode actually flown can differ from the one last requested: failsafes and finished automatic
modes move it, and ``status()`` always tells the truth.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Concatenate, Literal, NamedTuple, ParamSpec, TypeVar

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

from autopilot.core.commands import OK, Result
from autopilot.core.messages import (
    NAN,
    AttitudeEstimate,
    FlightMode,
    LocalPosition,
    ManualControl,
    RateSetpoint,
    VehicleStatus,
    make,
)
from autopilot.modes import (
    Acro,
    AltitudeHold,
    FollowTarget,
    Hold,
    Land,
    Mission,
    Mode,
    ModeInputs,
    ModeOutput,
    Offboard,
    Orbit,
    PositionControl,
    ReturnToLaunch,
    Stabilized,
    Takeoff,
)
from autopilot.modes.land_detector import LandDetector
from autopilot.navigation.geofence import NO_FENCE, Breach, Geofence, RallyPoint, contingency_breach, distance_breach

if TYPE_CHECKING:
    from autopilot.core.params import Params

MANUAL_TIMEOUT_S = 1.0  # stick input older than this is lost (PX4 COM_RC_LOSS_T's default)
IMU_TIMEOUT_S = 0.1
# Armed, no IMU sample for this long is the IMU lost (a DELAYED one is 0.02 s late; an INTERMITTENT one losing half
# its samples misses 0.3 s in a row with probability 0.5**75).
IMU_LOST_S = 0.3
GNSS_FENCE_S = 1.0  # GF_SOURCE 1: a GNSS fix older than this tells nothing of where the vehicle is


class Health(NamedTuple):
    """What the estimators and sensors say of themselves, for pre-arm checks."""

    attitude_ok: bool = False  # filter initialised and gyro calibrated
    imu_ok: bool = False  # fresh IMU samples
    reason: str = ""  # why not, when one of the above is False


# Entry rules: (mode attribute or check, refusal) evaluated in order; the first failing one refuses.
def _needs(check: Callable[[Commander, Mode, ModeInputs], bool], reason: str, temporary: bool = True
           ) -> tuple[Callable[[Commander, Mode, ModeInputs], bool], str, bool]:
    return check, reason, temporary


ENTRY_RULES = (
    _needs(lambda c, m, i: not m.requires_position or i.position.xy_valid, "no valid position estimate"),
    _needs(lambda c, m, i: not m.requires_altitude or i.position.z_valid, "no valid altitude estimate"),
    _needs(lambda c, m, i: not m.requires_manual or c.manual_fresh(i), "no stick input (MANUAL_CONTROL)"),
    # As PX4: take-off may be selected before arming (QGroundControl does); arming then starts the climb.
    _needs(lambda c, m, i: m.name is not FlightMode.TAKEOFF or c.landed, "takeoff needs the vehicle on the ground",
           temporary=False),
    _needs(lambda c, m, i: m.name is not FlightMode.MISSION
           or c.modes[FlightMode.MISSION].has_mission(),  # type: ignore[attr-defined]  # (the Mission mode's)
           "no mission uploaded", temporary=False),
    # An orbit circles in the air: there is nothing to circle with on the ground (take off first).
    _needs(lambda c, m, i: m.name is not FlightMode.ORBIT or (c.armed and not c.landed),
           "orbit needs the vehicle in the air"),
    # As PX4: setpoints must already be streaming (COM_OF_LOSS_T), so the mode never starts on nothing.
    _needs(lambda c, m, i: m.name is not FlightMode.OFFBOARD or c.offboard_fresh(i.now_s),
           "no offboard setpoints (stream them first)"),
)

# COM_OBL_RC_ACT, PX4's numbering: where an offboard loss goes. The first three fly on the sticks.
OFFBOARD_LOSS_ACTIONS = (FlightMode.POSITION, FlightMode.ALTITUDE, FlightMode.STABILIZED, FlightMode.RTL,
                         FlightMode.LAND, FlightMode.HOLD)
_STICK_FALLBACKS = (FlightMode.POSITION, FlightMode.ALTITUDE, FlightMode.STABILIZED)
# NAV_DLL_ACT, PX4's numbering (PX4's 5 Terminate and 6 Lockdown are not offered): what a GCS link loss does.
DATA_LINK_LOSS_ACTIONS = (None, FlightMode.HOLD, FlightMode.RTL, FlightMode.LAND)
# Modes a pilot flies on the sticks: a lost estimate hands them down to a stick mode that needs less, not to Land.
_STICK_MODES = (FlightMode.POSITION, FlightMode.ALTITUDE, FlightMode.STABILIZED, FlightMode.ACRO)
# Battery levels, worst first: (parameter, name in the announcement).
BATTERY_LEVELS = (("BAT_EMERGEN_THR", "emergency"), ("BAT_CRIT_THR", "critical"), ("BAT_LOW_THR", "low"))
_NO_HOME = (NAN, NAN, NAN)
# GF_ACTION, PX4's numbering: what a geofence breach does (None: no mode change; "terminate": motors cut).
Action = FlightMode | Literal["terminate"] | None  # a failsafe's: a mode, the motors cut, or announced only
GEOFENCE_ACTIONS: tuple[Action, ...] = (None, None, FlightMode.HOLD, FlightMode.RTL, "terminate", FlightMode.LAND)
# NAV_RCL_ACT, PX4's numbering (its 5 Terminate and 6 Lockdown are not offered): a stick loss outside the stick modes.
RC_LOSS_ACTIONS = (None, FlightMode.HOLD, FlightMode.RTL, FlightMode.LAND)
# COM_RCL_EXCEPT bits: modes where a stick loss is only announced (bit 1: PX4's Hold, here every automatic mode).
_RC_LOSS_EXCEPTIONS = ((0, (FlightMode.MISSION,)),
                       (1, (FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RTL,
                            FlightMode.FOLLOW_TARGET)),
                       (2, (FlightMode.OFFBOARD,)))
# COM_ACT_FAIL_ACT, PX4's numbering: what a motor failure in the air does (None: announced only).
MOTOR_FAILURE_ACTIONS: tuple[Action, ...] = (None, FlightMode.HOLD, FlightMode.LAND, FlightMode.RTL, "terminate")


P = ParamSpec("P")
R = TypeVar("R")


def _request(method: Callable[Concatenate[Commander, P], R]) -> Callable[Concatenate[Commander, P], R]:
    """A request from outside: once it (and any request it makes itself) is done, ``on_change`` is called, so
    the vehicle publishes what changed before the caller reads the bus."""

    @functools.wraps(method)
    def request(self: Commander, /, *args: P.args, **kwargs: P.kwargs) -> R:
        self._requests += 1
        try:
            return method(self, *args, **kwargs)
        finally:
            self._requests -= 1
            if not self._requests and self.on_change is not None:
                self.on_change()

    return request


def _asks_descent(out: ModeOutput | None, position: LocalPosition, z_vel_max_m_s: float) -> bool:
    """Does the demand go down, as PX4's land detector reads "in descend": a descent faster than 1.1
    LNDMC_Z_VEL_MAX, or an altitude setpoint more than DESCENT_LEAD_M below the vehicle."""
    traj = out.trajectory if out is not None else None
    if traj is None:
        return False
    return traj.vz_m_s > 1.1 * z_vel_max_m_s or traj.z_m - position.z_m > DESCENT_LEAD_M


DESCENT_LEAD_M = 0.3


@mypyc_attr(serializable=True)
class Commander:
    def __init__(self, params: Params) -> None:
        self.p = params
        self.modes: dict[FlightMode, Mode] = {
            m.name: m
            for m in (
                Acro(params), Stabilized(params), AltitudeHold(params), PositionControl(params), Hold(params),
                Offboard(params), Takeoff(params), Land(params), ReturnToLaunch(params), Mission(params),
                FollowTarget(params), Orbit(params),
            )
        }
        self.mode: Mode = self.modes[FlightMode.HOLD]
        # The mode last chosen by a request or an automatic hand-over; a failsafe leaves it behind, so it
        # differs from ``mode`` while one is in force (MAVLink CURRENT_MODE.intended_custom_mode).
        self.intended: FlightMode = FlightMode.HOLD
        # PX4's "mode after disarming": the last mode chosen that allows arming (not Land, Return, Take-off), which
        # the vehicle goes back to when it disarms, so a ground station can arm and fly again after a landing.
        self._mode_after_disarm: FlightMode = FlightMode.HOLD
        self.armed: bool = False
        self.landed: bool = True
        self.home: tuple[float, float, float] | None = None
        self._home_is_set = False  # by set_home: arming then keeps it, as PX4 keeps a manual home
        self.home_yaw_rad = NAN  # the heading when home was set, as PX4's home.yaw
        self.health_source: Callable[[], Health] = Health  # the vehicle's estimators report here
        self.land_detector = LandDetector(params["LNDMC_Z_VEL_MAX"], params["LNDMC_TRIG_TIME"],
                                          math.radians(params["LNDMC_ROT_MAX"]))
        self._tilted_since_s = NAN  # roll or pitch beyond FD_FAIL_R / FD_FAIL_P since then (NaN: not now)
        self._motor_off = 0  # the motor judged off in this flight (PX4's number; 0: none): only LAND from then on
        self._attitude_unreliable = False  # its failsafe acted this flight
        # Announcements for the operator: to ``announce(text)`` when set (the vehicle publishes them on the bus
        # at once), else kept here for whoever reads them; bounded if nobody does.
        self.messages: deque[str] = deque(maxlen=100)
        self.announce: Callable[[str], None] | None = None
        self.on_change: Callable[[], None] | None = None  # after every request (see ``_request``)
        self._requests = 0
        self._inputs: ModeInputs | None = None
        self._entered = False
        self._landed_since_s = NAN
        self._armed_since_s = NAN
        self._took_off = False
        self._gcs_lost = False  # the link is lost now (announced)
        self._gcs_loss_acted = False  # this loss already moved the mode once; a pilot may switch back
        self._descent_demanded = False  # last tick's demand went down (PX4's land detector "in descend")
        self.battery_remaining = NAN  # 0..1, from the battery monitor (NaN: no battery known)
        self._battery_level = ""  # the worst level announced so far ("" none); a failsafe acts once per level
        self.geofence: Geofence = NO_FENCE  # the uploaded fence (local NED), checked with GF_MAX_* in flight
        self._gnss: tuple[float, float, float, float] = (NAN, NAN, NAN, NAN)  # the last GNSS fix: x, y, z m, at s
        self._fence_breached = False  # outside the fence now (announced, acted on once until back inside)
        self._sticks_seen = False  # stick input was fresh at some time in this flight (PX4: "RC was available")
        self._rc_lost = False  # ...and is lost now (announced; acted on once per loss)
        self._cont_breached = False  # in the contingency margin now (GF_CONT_ACTION acted once until out of it)
        # COM_FAIL_ACT_T: a geofence Return or Land held back, (action, due at s, why); None: nothing pending.
        self._delayed_action: tuple[FlightMode, float, str] | None = None
        params.subscribe(self._on_param)
        self._on_param("", 0.0)

    def _on_param(self, name: str, value: float) -> None:
        """The parameters every tick reads, copied here (and converted) when one changes: not nine table look-ups
        and two conversions a tick."""
        p = self.p
        self._thr_hover = p["MPC_THR_HOVER"]
        self._z_vel_max = p["LNDMC_Z_VEL_MAX"]
        self._fence_limits = p["GF_MAX_HOR_DIST"] > 0.0 or p["GF_MAX_VER_DIST"] > 0.0
        self._fail_limits_rad = (math.radians(p["FD_FAIL_R"]), math.radians(p["FD_FAIL_P"]))
        self._battery_levels = tuple((p[param], level) for param, level in BATTERY_LEVELS)
        # At or above every threshold there is no level to announce: the failsafe's every tick, told at once.
        self._battery_above = max(threshold for threshold, _ in self._battery_levels)

    # --- state the edges read ---
    def manual_fresh(self, inputs: ModeInputs) -> bool:
        m = inputs.manual
        return m is not None and inputs.now_s - m.timestamp_s <= MANUAL_TIMEOUT_S

    def offboard_fresh(self, now_s: float) -> bool:
        """An offboard setpoint arrived within COM_OF_LOSS_T (False if none ever did)."""
        offboard: Offboard = self.modes[FlightMode.OFFBOARD]  # type: ignore[assignment]
        return now_s - offboard.setpoint_time_s <= self.p["COM_OF_LOSS_T"]

    def status(self, now_s: float) -> VehicleStatus:
        check = self.prearm_check() if not self.armed else OK
        mode = self.mode
        alt_hold = bool(getattr(mode, "altitude_hold", False))
        home_x, home_y, home_z = self.home if self.home is not None else _NO_HOME
        rates_only = mode.name is FlightMode.OFFBOARD and isinstance(getattr(mode, "setpoint", None), RateSetpoint)
        return VehicleStatus(now_s, mode.name.value, self.armed, self.landed, alt_hold, check.ok, check.reason,
                             self.intended.value, home_x, home_y, home_z, bool(mode.requires_position),
                             bool(mode.requires_altitude), rates_only, self.home_yaw_rad)

    def set_battery(self, remaining: float) -> None:
        """The battery's charge, 0..1 (the vehicle passes on what the battery monitor publishes)."""
        self.battery_remaining = remaining

    def set_manual(self, manual: ManualControl | None) -> None:
        """New stick input: counts at once for requests made before the next tick."""
        if self._inputs is not None:
            self._inputs = self._inputs._replace(manual=manual)

    def say(self, text: str) -> None:
        if self.announce is not None:
            self.announce(text)
        else:
            self.messages.append(text)

    # --- requests ---
    @_request
    def set_mode(self, name: FlightMode) -> Result:
        if self._inputs is None:
            return Result(False, "not ready: no estimate yet", temporary=True)
        mode = self.modes[name]
        if mode is self.mode:
            return OK
        if self._motor_off and self.armed and name is not FlightMode.LAND:
            # Two rotors carry 0.82 of the weight: nothing but the descent can be flown (a scenario or a ground
            # station asking MISSION after the failsafe had the vehicle sit on the ground at full thrust).
            return Result(False, f"motor {self._motor_off} off: only {FlightMode.LAND.value} can be flown")
        check = self._can_enter(mode, self._inputs)
        if not check.ok:
            return check
        self._switch(mode)
        return OK

    @_request
    def arm(self, force: bool = False) -> Result:
        if self.armed:
            return OK
        if not force:
            check = self.prearm_check()
            if not check.ok:
                return check
        self.armed = True
        self._took_off = False
        self._motor_off = 0  # a new flight trusts its motors again (the vehicle resets its detectors on disarming)
        self._fence_breached = self._cont_breached = False  # a new flight: the first breach acts
        self._attitude_unreliable = False
        self._delayed_action = None
        self._sticks_seen = self._rc_lost = False  # and its own stick input
        self._armed_since_s = self._inputs.now_s if self._inputs else 0.0
        if self._inputs is not None:
            pos = self._inputs.position
            if not self._home_is_set:
                self.home = (pos.x_m, pos.y_m, pos.z_m)
                self.home_yaw_rad = self._inputs.attitude.yaw_rad
            assert self.home is not None  # set just now, or by set_home
            self._inputs = self._inputs._replace(home=self.home)
            self.mode.enter(self._inputs)
        self.say("Armed")
        return OK

    @_request
    def disarm(self, force: bool = False) -> Result:
        if not self.armed:
            return OK
        if not self.landed and not force:
            return Result(False, "refusing to disarm in flight (use force)")
        self._disarm("Disarmed")
        return OK

    @_request
    def takeoff(self, altitude_m: float = NAN) -> Result:
        """Climb to altitude_m above home (NaN: MIS_TAKEOFF_ALT), then hold; before arming, the climb
        starts when the vehicle is armed."""
        if math.isfinite(altitude_m) and altitude_m <= 0:
            return Result(False, f"takeoff altitude must be positive, got {altitude_m:g} m")
        takeoff: Takeoff = self.modes[FlightMode.TAKEOFF]  # type: ignore[assignment]
        previous = takeoff.altitude_m
        takeoff.altitude_m = altitude_m
        result = self.set_mode(FlightMode.TAKEOFF)
        if not result.ok:
            takeoff.altitude_m = previous
        return result

    @_request
    def goto(self, x_m: float, y_m: float, z_m: float, yaw_rad: float = NAN) -> Result:
        """Fly to and hold a point (the paper's position hold): switches to HOLD with that target."""
        if not all(math.isfinite(v) or math.isnan(v) for v in (x_m, y_m, z_m, yaw_rad)):
            return Result(False, "goto target must be finite (NaN keeps the current value)")
        if not self.armed or self.landed:
            return Result(False, "goto needs the vehicle in the air")
        refusal = self._goto_fence_refusal(x_m, y_m, z_m)
        if refusal is not None:
            return refusal
        result = self.set_mode(FlightMode.HOLD)
        if result.ok:
            self._delayed_action = None  # the operator chose where to go: a held-back failsafe gives way
            self.modes[FlightMode.HOLD].set_target(x_m, y_m, z_m, yaw_rad)  # type: ignore[attr-defined]
        return result

    @_request
    def orbit(self, radius_m: float = NAN, velocity_m_s: float = NAN, yaw_behaviour: float = NAN,
              x_m: float = NAN, y_m: float = NAN, z_m: float = NAN) -> Result:
        """Circle a centre (PX4's DO_ORBIT): switches to ORBIT, or changes the orbit flown; NaN keeps a value (see
        ``autopilot.modes.orbit``)."""
        values = (radius_m, velocity_m_s, yaw_behaviour, x_m, y_m, z_m)
        if not all(math.isfinite(v) or math.isnan(v) for v in values):
            return Result(False, "orbit parameters must be finite (NaN keeps the current value)")
        if math.isnan(x_m) != math.isnan(y_m):
            return Result(False, "orbit centre: give x and y together")
        if radius_m == 0.0:
            return Result(False, "orbit radius must not be 0 (its sign is the direction)")
        if not self.armed or self.landed:
            return Result(False, "orbit needs the vehicle in the air", temporary=True)
        orbit = self.modes[FlightMode.ORBIT]
        fresh = self.mode is not orbit
        if math.isfinite(x_m):
            refusal = self._goto_fence_refusal(x_m, y_m, z_m)
            if refusal is not None:
                return refusal
        result = self.set_mode(FlightMode.ORBIT)
        if result.ok:
            self._delayed_action = None  # the operator chose what to fly: a held-back failsafe gives way
            orbit.configure(radius_m, velocity_m_s, yaw_behaviour, x_m, y_m, z_m, fresh=fresh)  # type: ignore[attr-defined]
        return result

    @_request
    def set_home(self, x_m: float, y_m: float, z_m: float) -> Result:
        """Home (local NED) where the operator puts it: RTL returns there, arming no longer moves it."""
        if not all(math.isfinite(v) for v in (x_m, y_m, z_m)):
            return Result(False, "home must be a finite position")
        self.home = (x_m, y_m, z_m)
        self._home_is_set = True
        # PX4 keeps the heading the vehicle had when home was set by hand too.
        self.home_yaw_rad = self._inputs.attitude.yaw_rad if self._inputs is not None else NAN
        if self._inputs is not None:
            self._inputs = self._inputs._replace(home=self.home)
        self.say(f"Home set to N {x_m:.1f} E {y_m:.1f} D {z_m:.1f} m")
        return OK

    @_request
    def set_altitude_hold(self, on: bool) -> Result:
        """The paper: altitude hold can be switched on in the rate and angle modes."""
        if self.mode.name not in (FlightMode.ACRO, FlightMode.STABILIZED, FlightMode.ALTITUDE):
            return Result(False, f"altitude hold is a switch of ACRO and STABILIZED, not {self.mode.name.value}")
        if on and self._inputs is not None and not self._inputs.position.z_valid:
            return Result(False, "no valid altitude estimate", temporary=True)
        self.mode.set_altitude_hold(on, self._inputs)  # type: ignore[attr-defined]
        return OK

    @_request
    def set_cruise_speed(self, speed_m_s: float) -> Result:
        """The horizontal speed a mission or a return under way flies from now on, at most MPC_XY_VEL_MAX
        (MAVLink DO_CHANGE_SPEED; the next mission or return starts from MPC_XY_CRUISE again)."""
        if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
            return Result(False, f"cruise speed must be a positive number of m/s, got {speed_m_s:g}")
        speed = min(speed_m_s, self.p["MPC_XY_VEL_MAX"])
        self.modes[FlightMode.MISSION].runner.trajectory.set_cruise_speed(speed)  # type: ignore[attr-defined]
        self.modes[FlightMode.RTL].trajectory.set_cruise_speed(speed)  # type: ignore[attr-defined]
        return OK

    @_request
    def set_geofence(self, fence: Geofence) -> Result:
        """The fence checked from the next tick on (an empty one: only GF_MAX_HOR_DIST / GF_MAX_VER_DIST)."""
        self.geofence = fence
        self.modes[FlightMode.RTL].geofence = fence  # type: ignore[attr-defined]  # its return goes round it
        return OK

    @_request
    def set_rally_points(self, points: tuple[RallyPoint, ...]) -> Result:
        """The safe points a return (RTL_TYPE 0) may land at instead of home; from the next return on."""
        self.modes[FlightMode.RTL].rally_points = tuple(points)  # type: ignore[attr-defined]
        return OK

    def gnss_fix(self, x_m: float, y_m: float, z_m: float, now_s: float) -> None:
        """A GNSS receiver's fix (local NED), for GF_SOURCE 1."""
        self._gnss = (x_m, y_m, z_m, now_s)

    def geofence_breach(self, inputs: ModeInputs) -> Breach | None:
        """How the position breaks the fence or GF_MAX_* from home (None: it does not, or no position to tell).
        The position is the estimate's, or with GF_SOURCE 1 the GNSS receiver's own last fix, as PX4's navigator
        checks either (without a fix in the last GNSS_FENCE_S, or with no receiver, there is nothing to check)."""
        pos = inputs.position
        if int(self.p["GF_SOURCE"]) == 1:
            x, y, z, at_s = self._gnss
            fresh = inputs.now_s - at_s <= GNSS_FENCE_S
            pos = pos._replace(x_m=x, y_m=y, z_m=z, xy_valid=fresh, z_valid=fresh)
        breach = None
        if pos.xy_valid and len(self.geofence):
            breach = self.geofence.breach(pos.x_m, pos.y_m)
        if breach is None:
            max_hor, max_ver = self.p["GF_MAX_HOR_DIST"], self.p["GF_MAX_VER_DIST"]
            if max_hor > 0.0 or max_ver > 0.0:
                # Without a horizontal position only the vertical limit can be checked (and the reverse).
                breach = distance_breach((pos.x_m, pos.y_m, pos.z_m), inputs.home,
                                         max_hor if pos.xy_valid else 0.0, max_ver if pos.z_valid else 0.0)
        return breach

    def prearm_check(self) -> Result:
        i = self._inputs
        if i is None:
            return Result(False, "Preflight Fail: no sensor data yet", temporary=True)
        health = self.health_source()
        if not health.imu_ok:
            return Result(False, f"Preflight Fail: IMU {health.reason or 'not healthy'}", temporary=True)
        if not health.attitude_ok:
            return Result(False, f"Preflight Fail: attitude {health.reason or 'not ready'}", temporary=True)
        if not self.mode.allows_arming:
            return Result(False, f"Preflight Fail: arming not allowed in {self.mode.name.value}")
        check = self._can_enter(self.mode, i)
        if not check.ok:
            return Result(False, f"Preflight Fail: {check.reason}", temporary=check.temporary)
        if self.mode.manual_throttle and i.manual is not None and i.manual.throttle > 0.1:
            return Result(False, "Preflight Fail: throttle not low")
        if int(self.p["GF_ACTION"]) != 0 and len(self.geofence) and self.geofence_breach(i) is not None:
            # As PX4's geofence pre-arm check: a breach action would fire at take-off.
            return Result(False, "Preflight Fail: vehicle outside geofence", temporary=True)
        return OK

    def gcs_link(self, now_s: float, last_seen_s: float) -> None:
        """The ground-station link failsafe, fed by the MAVLink side every tick with when a GCS was last
        heard (NaN: never; a vehicle flown without a GCS has no link to lose). A loss longer than
        COM_DL_LOSS_T is announced; while armed it switches once per loss as NAV_DLL_ACT says (as PX4,
        the mode stays when the link comes back, and a pilot may choose another meanwhile)."""
        lost = now_s - last_seen_s > self.p["COM_DL_LOSS_T"]  # False for NaN
        # Nearly every tick nothing changes: then it is no request, and the vehicle republishes nothing (that
        # was a status built every tick, a tenth of the MAVLink side's cost).
        if lost == self._gcs_lost and (not lost or not self.armed or self._gcs_loss_acted or self._inputs is None):
            return
        self._gcs_link_changed(now_s, lost)

    @_request
    def _gcs_link_changed(self, now_s: float, lost: bool) -> None:
        if not lost:
            if self._gcs_lost:
                self.say("Data link regained")
            self._gcs_lost = self._gcs_loss_acted = False
            return
        if not self._gcs_lost:
            self._gcs_lost = True
            if not self.armed or DATA_LINK_LOSS_ACTIONS[int(self.p["NAV_DLL_ACT"])] is None:
                self.say("Data link lost")
        if not self.armed or self._gcs_loss_acted or self._inputs is None:
            return
        wanted = DATA_LINK_LOSS_ACTIONS[int(self.p["NAV_DLL_ACT"])]
        if wanted is None:
            return
        self._gcs_loss_acted = True
        if self.landed:
            wanted = FlightMode.LAND  # nothing to return from; landing disarms
        elif not self._can_enter(self.modes[wanted], self._inputs).ok:
            wanted = FlightMode.LAND
        self.say(f"Failsafe: data link lost, {wanted.value}")
        if self.mode.name is not wanted:
            self._switch(self.modes[wanted], intended=False)

    # --- the tick ---
    def update(self, now_s: float, attitude: AttitudeEstimate, position: LocalPosition, manual: ManualControl | None,
               thrust: float, dt_s: float) -> ModeOutput | None:
        """Run the land detector, the failsafes and the current mode. None while disarmed.

        ``thrust`` is the collective thrust the cascade commanded last tick (the land detector's clue).
        """
        # Without a horizontal position the horizontal velocity is the accelerometer's integral alone, which its
        # bias runs away with (a 50 mg offset: 1 m/s in 2 s): a blind landing would never be judged landed. As with
        # no accelerometer at all, stillness is then the gyro's (below), the vertical speed's and the thrust's.
        speed = math.hypot(position.vx_m_s, position.vy_m_s) if position.xy_valid else 0.0
        if not math.isfinite(speed):
            speed = 0.0  # no accelerometer, no motion estimate
        # Without an altitude estimate the vertical speed is the accelerometer's integral only, which a touchdown's
        # jolt may not reach: the detector then goes by thrust and stillness alone (a blind descent ends so).
        vz = position.vz_m_s if position.z_valid else 0.0
        if not position.z_valid and abs(attitude.rollspeed_rad_s) + abs(attitude.pitchspeed_rad_s) > 0.3:
            vz = math.inf  # tumbling or manoeuvring: not resting on the ground, whatever the thrust says
        rotation = math.sqrt(attitude.rollspeed_rad_s ** 2 + attitude.pitchspeed_rad_s ** 2
                             + attitude.yawspeed_rad_s ** 2)
        self.landed = landed = self.land_detector.update(
            now_s, self.armed, thrust, self._thr_hover, vz, speed, self._descent_demanded, rotation
        )
        home = self.home if self.home is not None else (position.x_m, position.y_m, position.z_m)
        self._inputs = inputs = make(ModeInputs, (now_s, attitude, position, manual, home, landed))
        if not self._entered:
            self.mode.enter(inputs)
            self._entered = True
        if not self.armed:
            return None
        self._auto_disarm(now_s)
        self._attitude_failure(now_s, attitude)
        if not self.armed:
            return None
        if self._sticks_seen or manual is not None:  # (else no sticks, ever: it would return at once)
            self._rc_loss_failsafe(inputs)  # first: a stick mode's own fallback (in _failsafes) is not acted on twice
        self._failsafes(inputs)
        if self._delayed_action is not None:  # (its own first test, without the call every tick)
            self._delayed_failsafe(inputs)
        if not (self.geofence.shapes or self._fence_limits):  # (the shapes, not len(): a Python call every tick)
            self._fence_breached = False  # no fence any more: the next one's first breach acts
        elif not landed:
            self._geofence_failsafe(inputs)
            if not self.armed:
                return None
        if self.mode.done and self.mode.next_mode is not None:
            finished = self.mode
            self._switch(self.modes[self.mode.next_mode])  # (self.mode: the narrowed one, for mypy)
            if finished.handover is not None:
                # The next mode carries on from the point the finished one aimed at, not from where the
                # vehicle was when it was declared done (take-off: REACHED_M short; RTL: still moving).
                self.mode.set_target(*finished.handover)  # type: ignore[attr-defined]
        out = self.mode.run(inputs, dt_s)
        if self.mode.disarm_requested:
            self.mode.disarm_requested = False
            if landed:
                self._disarm("Disarmed by the mission")
                return None
            # As PX4's commander answers a disarm that is not forced in the air: the motors keep running.
            self.say("Disarming denied: not landed")
        self._descent_demanded = _asks_descent(out, position, self._z_vel_max)
        return out

    # --- internals ---
    def _can_enter(self, mode: Mode, inputs: ModeInputs) -> Result:
        for check, reason, temporary in ENTRY_RULES:
            if not check(self, mode, inputs):
                return Result(False, f"{mode.name.value}: {reason}", temporary)
        return OK

    def _switch(self, mode: Mode, intended: bool = True, quiet: bool = False) -> None:
        if self._motor_off and self.armed and mode.name is not FlightMode.LAND:
            return  # a motor off: the descent is all that can be flown, whatever a later failsafe would choose
        self.mode.exit()
        self.mode = mode
        if intended:
            self.intended = mode.name
            if mode.allows_arming and mode.name is not FlightMode.TAKEOFF:
                self._mode_after_disarm = mode.name
        assert self._inputs is not None  # every caller has them (set_mode refuses without)
        mode.enter(self._inputs)
        if not quiet:
            self.say(f"Mode {mode.name.value}")

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._landed_since_s = NAN
        self.say(why)
        back = self.modes[self._mode_after_disarm]
        if self.mode is not back and self._inputs is not None:
            self._switch(back, quiet=True)  # the disarm is the news; the mode shows in the HEARTBEAT

    def _auto_disarm(self, now_s: float) -> None:
        if not self.landed:
            self._took_off = True
            self._landed_since_s = NAN
            return
        if math.isnan(self._landed_since_s):
            self._landed_since_s = now_s
        if self._took_off:
            delay = self.p["COM_DISARM_LAND"]
            if delay > 0 and now_s - self._landed_since_s >= delay:
                self._disarm("Disarmed: landed")
                self._took_off = False
        else:
            delay = self.p["COM_DISARM_PRFLT"]
            if delay > 0 and now_s - self._armed_since_s >= delay:
                self._disarm("Disarmed: no takeoff")

    def _failsafes(self, inputs: ModeInputs) -> None:
        """PX4's failsafes, checked every tick against what the mode flown needs now (its declared needs follow
        its setpoint: an offboard velocity needs the position, an attitude with its own thrust nothing), first
        one that fires wins, each says why (STATUSTEXT, the flight log). Land, with no estimate left, descends
        blind."""
        m, pos = self.mode, inputs.position
        sticks = self.manual_fresh(inputs)
        if m.requires_altitude and not pos.z_valid:
            # COM_POSCTL_NAVL's idea one level down: a pilot on live sticks keeps flying on the throttle.
            fallback = FlightMode.STABILIZED if m.name in _STICK_MODES and sticks else FlightMode.LAND
            self._failsafe(f"Failsafe: altitude lost, {fallback.value}", fallback)
        elif m.requires_position and not pos.xy_valid:
            stick_fallback = m.name in _STICK_MODES and sticks and int(self.p["COM_POSCTL_NAVL"]) == 0
            if stick_fallback:
                self._failsafe("Failsafe: position lost, ALTITUDE", FlightMode.ALTITUDE)
            else:
                self._failsafe("Failsafe: position lost, landing", FlightMode.LAND)
        elif m.requires_manual and not sticks and not self.landed:
            fallback = FlightMode.HOLD if pos.xy_valid else FlightMode.LAND
            self._failsafe(f"Failsafe: stick input lost, {fallback.value}", fallback)
        elif m.name is FlightMode.OFFBOARD and not self.offboard_fresh(inputs.now_s):
            fallback = self._offboard_fallback(inputs)
            self._failsafe(f"Failsafe: offboard setpoints lost, {fallback.value}", fallback)
        else:
            self._battery_failsafe(inputs)

    def _attitude_failure(self, now_s: float, attitude: AttitudeEstimate) -> None:
        """PX4's failure detector: roll beyond FD_FAIL_R for FD_FAIL_R_TTRI, or pitch beyond FD_FAIL_P for
        FD_FAIL_P_TTRI, is a vehicle out of control (a motor gone, a prop off): the motors are cut, so it comes
        down where it is instead of flying off or thrashing on the ground. Not on the ground before a take-off, nor
        in ACRO, where a pilot's flip is no failure."""
        p = self.p
        roll_lim, pitch_lim = self._fail_limits_rad
        roll_out = roll_lim > 0.0 and abs(attitude.roll_rad) > roll_lim
        pitch_out = pitch_lim > 0.0 and abs(attitude.pitch_rad) > pitch_lim
        if not (roll_out or pitch_out) or (self.landed and not self._took_off) or self.mode.name is FlightMode.ACRO:
            self._tilted_since_s = NAN
            return
        if math.isnan(self._tilted_since_s):
            self._tilted_since_s = now_s
        trigger = min(p["FD_FAIL_R_TTRI"] if roll_out else math.inf, p["FD_FAIL_P_TTRI"] if pitch_out else math.inf)
        if now_s - self._tilted_since_s >= trigger:
            self._tilted_since_s = NAN
            what = "roll" if roll_out else "pitch"
            self._disarm(f"Failsafe: attitude failure ({what} {math.degrees(abs(getattr(attitude, what + '_rad'))):.0f}"
                         f" deg), motors cut")

    def imu_lost(self, silent_s: float) -> None:
        """No IMU sample for ``silent_s`` while armed (PX4's "Accel #0 fail: TIMEOUT!"): with no rate sensor a
        multirotor is open-loop unstable within tenths of a second, and the attitude the estimators hold is frozen
        where the IMU stopped, so the attitude-failure detector never sees the vehicle tip over. As that detector
        does, the motors are cut: it falls where it is, instead of flying off on a frozen attitude, and says why."""
        if self.armed:
            self._disarm(f"Failsafe: IMU lost (no gyro or accelerometer sample for {silent_s:.1f} s), motors cut")

    def imu_rate_fault(self, rate_hz: float, nominal_hz: float) -> None:
        """IMU samples arriving at ``rate_hz``, far under the nominal ``nominal_hz`` (the vehicle's ImuRateMonitor):
        flown as at the nominal rate, the estimators integrated a part of every gap, the tilt monitor took the error
        for a gyro bias and the vehicle wobbled off (crashed 4-25 m away at 25 Hz, measured). By then the vehicle runs
        its cascade on each new sample with the time measured between them, as PX4's rate loop runs on each gyro
        publication; this lands at once (LAND holds the position while it has one). Not the motors cut, as for the
        IMU lost: measured over the fault campaign's slow rows, LAND 15 of 15 flights within the bound, the cut 0
        (tools/fault_campaign_results.md). Said once; the vehicle calls it once a flight."""
        if not self.armed:
            return
        what = f"Failsafe: IMU rate {rate_hz:.0f} Hz, expected {nominal_hz:.0f} Hz"
        if self.landed or self.mode.name is FlightMode.LAND:
            self.say(f"{what}, landing")
        else:
            self._failsafe(f"{what}, {FlightMode.LAND.value}", FlightMode.LAND)

    def _rc_loss_failsafe(self, inputs: ModeInputs) -> None:
        """PX4's RC loss failsafe in the modes that fly on without sticks (Position and Altitude hold, the automatic
        ones; Acro and Stabilized hand down in ``_failsafes``): once stick input was
        there in this flight, its loss (older than the manual timeout) is announced and, unless COM_RCL_EXCEPT
        excepts the mode, NAV_RCL_ACT acts once per loss; a Return that cannot fly lands. Regained, it is
        announced and the mode stays (as PX4; a pilot may choose another)."""
        fresh = self.manual_fresh(inputs)
        if fresh:
            if self._rc_lost:
                self.say("Manual control regained")
            self._sticks_seen, self._rc_lost = True, False
            return
        if not self._sticks_seen or self._rc_lost or self.landed:
            return
        self._rc_lost = True
        m = self.mode.name
        if self.mode.requires_manual:
            return  # the modes flown on the sticks alone fall back in ``_failsafes`` (they say why)
        exceptions = int(self.p["COM_RCL_EXCEPT"])
        wanted = RC_LOSS_ACTIONS[int(self.p["NAV_RCL_ACT"])]
        if wanted is None or any(exceptions >> bit & 1 and m in modes for bit, modes in _RC_LOSS_EXCEPTIONS):
            self.say(f"Manual control lost, {m.value} continues")
            return
        if wanted is not FlightMode.LAND and not self._can_enter(self.modes[wanted], inputs).ok:
            wanted = FlightMode.LAND
        self.say(f"Failsafe: manual control lost, {wanted.value}")
        if m is not wanted:
            self._switch(self.modes[wanted], intended=False)

    def motor_failure(self, motor: int, other: int) -> None:
        """A motor judged failed in the air by the vehicle's detector, which knows the diagonal pair for sure but not
        which of the two (PX4 motor numbers 1..4): ``motor`` gives too little thrust, or ``other``, the opposite one
        of the same spin, is stuck giving too much. Announced, then COM_ACT_FAIL_ACT as PX4's actuator-failure
        failsafe (Hold, Land, Return, or Terminate). The vehicle has already given up yaw, so what follows is flown
        level while turning; a Return that cannot fly lands. Once per flight: a pilot may choose another mode
        afterwards."""
        if not self.armed or self._inputs is None:
            return
        action = MOTOR_FAILURE_ACTIONS[int(self.p["COM_ACT_FAIL_ACT"])]
        what = f"Failsafe: motor {motor} weak or {other} stuck, yaw control given up"
        if action == "terminate":
            self._disarm(f"{what}, terminating: motors cut")
            return
        if action is None:
            self.say(what)
            return
        wanted = action
        if self.landed or wanted is not FlightMode.LAND and not self._can_enter(self.modes[wanted], self._inputs).ok:
            wanted = FlightMode.LAND
        self.say(f"{what}, {wanted.value}")
        if self.mode.name is not wanted:
            self._switch(self.modes[wanted], intended=False)

    def motor_off(self, motor: int) -> None:
        """A motor judged off in the air (the vehicle's MotorOffDetector; PX4 motor number 1..4): the vehicle already
        flies on the three left with yaw let go (control/reduced_attitude.py). Two rotors carry at most 0.82 of this
        quad's weight and a third only once the spin has built up, so neither Hold nor Return can be flown: it
        descends in LAND, whatever COM_ACT_FAIL_ACT asks short of Terminate (which cuts the motors, as asked).
        Announced once (CRITICAL, as every failsafe); from then on only LAND may be asked (``set_mode`` refuses the
        rest, saying why) and the land detector disarms it on the ground."""
        if not self.armed or self._inputs is None:
            return
        what = f"Failsafe: motor {motor} off, yaw control given up"
        self._motor_off = motor
        if MOTOR_FAILURE_ACTIONS[int(self.p["COM_ACT_FAIL_ACT"])] == "terminate":
            self._disarm(f"{what}, terminating: motors cut")
            return
        self.say(f"{what}, descending")
        if self.mode.name is not FlightMode.LAND:
            self._switch(self.modes[FlightMode.LAND], intended=False)

    def attitude_unreliable(self, why: str) -> None:
        """The attitude cannot be kept right in the air (the vehicle's tilt monitor: a gyro bias it cannot learn,
        an error that stays): announced and LAND, once per flight, as PX4 lands when its estimator cannot be trusted.
        LAND holds the position while the position estimate stays valid: the vehicle comes down where it is, on an
        attitude the monitor still corrects as it can. A pilot may choose another mode afterwards."""
        if not self.armed or self.landed or self._attitude_unreliable:
            return
        self._attitude_unreliable = True
        self._failsafe(f"Failsafe: {why}, {FlightMode.LAND.value}", FlightMode.LAND)

    def _failsafe(self, why: str, fallback: FlightMode) -> None:
        self.say(why)
        self._switch(self.modes[fallback], intended=False)

    def _battery_failsafe(self, inputs: ModeInputs) -> None:
        """BAT_LOW_THR / BAT_CRIT_THR / BAT_EMERGEN_THR and COM_LOW_BAT_ACT, as PX4: each level is announced once
        as the charge falls through it; at critical (action 2: Land; 1 and 3: Return) and at emergency (Land)
        the mode changes once, and a pilot may choose another afterwards."""
        remaining = self.battery_remaining
        if remaining >= self._battery_above:
            return  # (no level: below nothing, so nothing new; a NaN charge goes the long way, as before)
        level = next((name for threshold, name in self._battery_levels if remaining < threshold), "")
        order = ("", "low", "critical", "emergency")
        if order.index(level) <= order.index(self._battery_level):
            return
        self._battery_level = level
        action = int(self.p["COM_LOW_BAT_ACT"])
        wanted = None
        if level == "critical" and action:
            wanted = FlightMode.LAND if action == 2 else FlightMode.RTL
        elif level == "emergency" and action:
            wanted = FlightMode.LAND
        if wanted is FlightMode.RTL and (self.landed or not self._can_enter(self.modes[wanted], inputs).ok):
            wanted = FlightMode.LAND
        if wanted is None or self.landed or self.mode.name in (wanted, FlightMode.LAND):
            self.say(f"Battery {level}: {100 * remaining:.0f} % left")
            return
        self._failsafe(f"Failsafe: battery {level} ({100 * remaining:.0f} % left), {wanted.value}", wanted)

    def _geofence_failsafe(self, inputs: ModeInputs) -> None:
        """GF_ACTION, as PX4's geofence failsafe: a breach is announced in PX4's words with how far past the
        boundary the vehicle is, and acts once; back inside, the next breach acts again. A pilot may choose
        another mode meanwhile. Return that cannot fly lands; terminate cuts the motors."""
        breach = self.geofence_breach(inputs)
        if breach is None:
            self._fence_breached = False
            self._contingency_failsafe(inputs)
            return
        if self._fence_breached:
            return
        self._fence_breached = self._cont_breached = True  # outside the fence is in the margin too: one action
        self._fence_act(breach, int(self.p["GF_ACTION"]), inputs)

    def _fence_act(self, breach: Breach, action: int, inputs: ModeInputs) -> None:
        """GF_ACTION's or GF_CONT_ACTION's value, acted on now (Hold, Terminate) or after COM_FAIL_ACT_T of Hold
        (Return, Land: PX4's failsafe delay, in which a pilot may switch to another mode and so cancel it)."""
        if action == 0:
            return
        wanted = GEOFENCE_ACTIONS[action]
        if wanted is None:
            self.say(breach.describe())
            return
        if wanted == "terminate":
            self._disarm(f"{breach.describe()}, terminating: motors cut")
            return
        if wanted is not FlightMode.LAND and not self._can_enter(self.modes[wanted], inputs).ok:
            wanted = FlightMode.LAND
        severity = (FlightMode.HOLD, FlightMode.RTL, FlightMode.LAND)  # PX4's failsafe actions, mildest first
        if self.mode.name in severity[1:] and severity.index(self.mode.name) >= severity.index(wanted):
            # Already returning or landing (a return restarted would climb again; a landing is not undone): as
            # PX4's failsafe, the more severe action in force stays.
            self.say(f"{breach.describe()}, {self.mode.name.value}")
            return
        delay = self.p["COM_FAIL_ACT_T"]
        hold = self.modes[FlightMode.HOLD]
        if wanted is not FlightMode.HOLD and delay > 0.0 and self._can_enter(hold, inputs).ok:
            self.say(f"{breach.describe()}, {FlightMode.HOLD.value} for {delay:g} s, then {wanted.value}")
            self._switch(hold, intended=False)
            self._delayed_action = (wanted, inputs.now_s + delay, breach.describe())
            return
        self.say(f"{breach.describe()}, {wanted.value}")
        self._switch(self.modes[wanted], intended=False)  # Hold re-entered holds here, not at a goto's target

    def _contingency_failsafe(self, inputs: ModeInputs) -> None:
        """PX4's contingency geofence: inside the emergency fence but within GF_CONT_H_MARGIN of it (or of
        GF_MAX_HOR_DIST), GF_CONT_ACTION acts once; out of the margin again, the next entry acts again. The Return it
        may start flies back out through the margin without acting again."""
        pos = inputs.position
        if not pos.xy_valid:
            return
        home = self.home if self.home is not None else (pos.x_m, pos.y_m, pos.z_m)
        breach = contingency_breach(self.geofence, (pos.x_m, pos.y_m, pos.z_m), home, self.p["GF_MAX_HOR_DIST"],
                                    self.p["GF_CONT_H_MARGIN"])
        if breach is None:
            self._cont_breached = False
            return
        if self._cont_breached:
            return
        self._cont_breached = True
        self._fence_act(breach, int(self.p["GF_CONT_ACTION"]), inputs)

    def _delayed_failsafe(self, inputs: ModeInputs) -> None:
        """COM_FAIL_ACT_T's Hold ends: the held-back action starts, unless a pilot chose another mode meanwhile."""
        if self._delayed_action is None:
            return
        wanted, due_s, why = self._delayed_action
        if self.mode.name is not FlightMode.HOLD:
            self._delayed_action = None  # the pilot took over (another mode; a goto cancels it too)
            return
        if inputs.now_s < due_s:
            return
        self._delayed_action = None
        if wanted is not FlightMode.LAND and not self._can_enter(self.modes[wanted], inputs).ok:
            wanted = FlightMode.LAND
        self.say(f"{why}, {wanted.value}")
        self._switch(self.modes[wanted], intended=False)

    def _goto_fence_refusal(self, x_m: float, y_m: float, z_m: float) -> Result | None:
        """As PX4's navigator refuses a reposition: a target outside the geofence (GF_ACTION not None), or in the
        contingency margin (GF_CONT_ACTION not None), is refused and the vehicle keeps what it was doing. A target
        inside is flown to from anywhere, which is how a vehicle outside is brought back."""
        i = self._inputs
        if i is None:
            return None
        pos = i.position
        # NaN keeps the current coordinate, as goto does.
        x = pos.x_m if math.isnan(x_m) else x_m
        y = pos.y_m if math.isnan(y_m) else y_m
        z = pos.z_m if math.isnan(z_m) else z_m
        home = self.home if self.home is not None else (pos.x_m, pos.y_m, pos.z_m)
        p = self.p
        if int(p["GF_ACTION"]) != 0:
            breach = self.geofence.breach(x, y) if len(self.geofence) else None
            breach = breach or distance_breach((x, y, z), home, p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"])
            if breach is not None:
                return Result(False, f"Reposition is outside geofence ({breach.describe()})")
        if int(p["GF_CONT_ACTION"]) != 0 and contingency_breach(self.geofence, (x, y, z), home,
                                                                  p["GF_MAX_HOR_DIST"], p["GF_CONT_H_MARGIN"]):
            return Result(False, "Reposition is inside the contingency geofence margin (GF_CONT_H_MARGIN)")
        return None

    def _offboard_fallback(self, inputs: ModeInputs) -> FlightMode:
        """COM_OBL_RC_ACT if it can fly now (the stick modes only with live sticks, as PX4's "when RC is
        available"); otherwise hold with a position, land without. On the ground: land, which disarms."""
        wanted = OFFBOARD_LOSS_ACTIONS[int(self.p["COM_OBL_RC_ACT"])]
        if self.landed:
            return FlightMode.LAND
        if wanted in _STICK_FALLBACKS and not self.manual_fresh(inputs):
            wanted = FlightMode.HOLD
        if self._can_enter(self.modes[wanted], inputs).ok:
            return wanted
        return FlightMode.HOLD if inputs.position.xy_valid else FlightMode.LAND
