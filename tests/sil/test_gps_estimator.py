"""The position filter on GPS in lockstep flight (issue 12/10, PX4's rtl_with_geofence): legs of 50 m at PX4's
cruise (MPC_XY_CRUISE 5 m/s) and at its speed limit (MPC_XY_VEL_MAX 12 m/s) keep every fix fused, and a GPS that
jumps is refused, dead-reckoned through, then reset onto after EST_FIX_RESET_S, as PX4's EKF2 resets onto the GNSS.

Sensors: the Sil's default grade (legacy). On the datasheet grade (``autopilot sil``'s default) the heading drifts
by ~0.25 deg/s (60 deg after 200 s), the accelerometer is then rotated into the wrong direction while the vehicle
accelerates, and the filter refuses GPS: that is the attitude estimator's to fix, not this filter's (see the
issue's note)."""

from __future__ import annotations

import math

import pytest

from autopilot.core import failures as F
from autopilot.core.messages import FlightMode
from autopilot.core.params import Params
from autopilot.core.topics import T_LOCAL_POSITION, T_MISSION_PROGRESS, T_POSITION_FIX, T_STATUS
from autopilot.navigation.mission import Command, Mission, MissionItem
from autopilot.runtime.sil import Sil, SilFailures
from autopilot.sim.failures import FAULTS, SimFailures
from tools.experiments import paper

ALT_M = 10.0
LEGS = ((50.0, 0.0), (50.0, 50.0), (0.0, 50.0), (0.0, 0.0))


class Watch:
    """At each fix: the horizontal estimate error against the truth, and how long fixes have been refused."""

    def __init__(self, sil: Sil) -> None:
        self.sil, self.est = sil, sil.vehicle.position_estimator
        self.max_err_m = 0.0
        self.max_refused_s = 0.0
        self._since = None
        self._rejected = self.est.rejected
        sil.bus.subscribe(T_POSITION_FIX, self)

    def __call__(self, fix) -> None:
        sil, lp = self.sil, self.sil.bus.latest(T_LOCAL_POSITION)
        if lp is None:
            return
        self.max_err_m = max(self.max_err_m, math.hypot(lp.x_m - sil.truth.x_m, lp.y_m - sil.truth.y_m))
        # The subscriber runs before the filter fuses this fix: a count that moved since the last one was a refusal.
        refused = self.est.rejected != self._rejected
        self._rejected = self.est.rejected
        if refused:
            self._since = sil.now_s if self._since is None else self._since
            self.max_refused_s = max(self.max_refused_s, sil.now_s - self._since)
        else:
            self._since = None


@pytest.mark.parametrize("how, speed_m_s", [("mission", 5.0), ("goto", 12.0)])
def test_legs_at_cruise_and_at_the_speed_limit_keep_every_fix_fused(how, speed_m_s):
    """A mission flies its 50 m legs at MPC_XY_CRUISE (5 m/s); a goto (a reposition) flies them at MPC_XY_VEL_MAX
    (12 m/s): a mission at a 12 m/s cruise peaks at 9 m/s on a 50 m leg, MPC_ACC_HOR braking for the next."""
    sil = Sil(Params(), seed=0, position_profile="gps")
    paper._hover(sil, ALT_M, 2.0)
    watch = Watch(sil)
    est = sil.vehicle.position_estimator
    top = [0.0]
    sil.services.append(lambda now: top.__setitem__(0, max(top[0], math.hypot(sil.truth.vx_m_s, sil.truth.vy_m_s))))
    if how == "mission":
        items = [MissionItem(i, Command.WAYPOINT, n, e, -ALT_M) for i, (n, e) in enumerate(LEGS)]
        assert sil.commands.set_mission(Mission(items)).ok
        assert sil.commands.set_mode(FlightMode.MISSION).ok
        done = sil.run_until(lambda: (m := sil.bus.latest(T_MISSION_PROGRESS)) is not None and m.finished, 120.0)
        assert done, "the mission did not finish"
    else:
        for n, e in LEGS:
            assert sil.commands.goto(n, e, -ALT_M).ok
            assert sil.run_until(lambda n=n, e=e: math.hypot(sil.truth.x_m - n, sil.truth.y_m - e) < 1.0, 30.0)
            sil.run_for(2.0)
    assert top[0] > 0.9 * speed_m_s  # the legs were flown at that speed
    # GM error 0.6 m per axis (tau 30 s) with 0.1 m white: the estimate follows the GPS within ~3 sigma of it.
    assert watch.max_err_m < 2.0, watch.max_err_m
    assert watch.max_refused_s < 0.5, watch.max_refused_s  # never a refusal that lasts (xy stays valid without one)
    assert est.resets == 0 and est.failures == {}


def _jumping_gps(sil: Sil, deg: float) -> None:
    """GPS WRONG as a jump of ``deg`` in latitude and longitude, nothing else (PX4's is 1 deg, 100 m and
    (5, -8, 2) m/s)."""
    config = FAULTS._replace(gps_offset_deg=deg, gps_offset_alt_m=0.0, gps_offset_vel_m_s=(0.0, 0.0, 0.0))
    sil.faults = SimFailures(sil.suite, 0, sil.origin, config)
    sil.failures = SilFailures(sil, sil.faults)


def test_a_gps_jump_is_refused_then_reset_onto_and_back_without_a_failsafe():
    sil = Sil(Params(), seed=0, position_profile="gps")
    paper._hover(sil, ALT_M, 5.0)
    est = sil.vehicle.position_estimator
    lp = lambda: sil.bus.latest(T_LOCAL_POSITION)  # noqa: E731
    deg = 0.00005
    north, east = deg * 111_200.0, deg * 111_320.0 * math.cos(math.radians(sil.origin[0]))  # 5.6 m, 3.8 m
    _jumping_gps(sil, deg)
    sil.params.set("SYS_FAILURE_EN", 1)
    reset_s = sil.params["EST_FIX_RESET_S"]
    rejected = est.rejected
    assert sil.failures.inject(F.UNIT_GPS, F.WRONG, 0).ok
    t0 = sil.now_s
    # Refused while the estimate dead-reckons: still valid, still where the vehicle is.
    sil.run_for(0.8 * reset_s)
    assert est.rejected > rejected and est.resets == 0
    assert lp().xy_valid and math.hypot(lp().x_m - sil.truth.x_m, lp().y_m - sil.truth.y_m) < 1.5
    # Then reset onto the GPS (the only absolute reference it has, as EKF2): the estimate now carries the jump.
    assert sil.run_until(lambda: est.resets == 1, 0.2 * reset_s + 0.3)
    assert sil.now_s - t0 < reset_s + 0.3
    assert lp().x_m - sil.truth.x_m == pytest.approx(north, abs=1.5)
    assert lp().y_m - sil.truth.y_m == pytest.approx(east, abs=1.5)
    sil.run_for(3.0)
    # The GPS back where it was: refused, then reset back; no failsafe on the way, the vehicle holds.
    assert sil.failures.inject(F.UNIT_GPS, F.OK, 0).ok
    assert sil.run_until(lambda: est.resets == 2, reset_s + 0.3)
    sil.run_for(3.0)
    assert math.hypot(lp().x_m - sil.truth.x_m, lp().y_m - sil.truth.y_m) < 1.5
    assert est.failures == {} and lp().xy_valid
    assert sil.bus.latest(T_STATUS).mode == FlightMode.HOLD.value


def _yaw_error_deg(sil: Sil) -> float:
    return math.degrees(math.remainder(sil.vehicle.attitude.yaw_rad - sil.truth.yaw_rad, 2.0 * math.pi))


@pytest.mark.parametrize("reset_deg", [Params()["EST_GNSS_YAW_RST"], 0.0])
def test_a_heading_40_deg_off_is_found_by_the_gps_velocity_and_reset(reset_deg):
    """The heading turned 40 deg off in a hover (what the datasheet gyro's warm-up drift did over 3 minutes of
    mission); no compass, so nothing else corrects it. Flying the legs, the GPS velocity shows it at the first
    accelerations and EST_GNSS_YAW_RST turns it back; with the reset off it stays off (50 deg at the end)."""
    from autopilot.core.topics import T_ANNOUNCEMENT

    p = Params()
    p.set("ATT_USE_MAG", 0)
    p.set("EST_GNSS_YAW_RST", reset_deg)
    sil = Sil(p, seed=0, position_profile="gps")
    said = []
    sil.bus.subscribe(T_ANNOUNCEMENT, lambda a: said.append(a.text))
    paper._hover(sil, ALT_M, 2.0)
    f = sil.vehicle.attitude_filter
    f.set_yaw(f.yaw + math.radians(40.0))
    sil.run_for(0.5)
    assert _yaw_error_deg(sil) == pytest.approx(40.0, abs=2.0)
    watch = Watch(sil)
    for n, e in LEGS[:2]:
        assert sil.commands.goto(n, e, -ALT_M).ok
        assert sil.run_until(lambda n=n, e=e: math.hypot(sil.truth.x_m - n, sil.truth.y_m - e) < 1.0, 40.0)
        sil.run_for(2.0)
    resets = [t for t in said if t.startswith("Inflight: heading")]
    if reset_deg:
        assert resets and "deg off the GPS velocity's, reset" in resets[0]
        assert abs(_yaw_error_deg(sil)) < 6.0
        assert watch.max_refused_s < 0.5 and sil.vehicle.position_estimator.failures == {}
    else:
        assert resets == [] and abs(_yaw_error_deg(sil)) > 30.0  # 50 deg: nothing brings it back
