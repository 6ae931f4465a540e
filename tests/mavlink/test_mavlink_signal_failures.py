"""FAILURE_UNIT_SYSTEM_RC_SIGNAL and FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL end to end: a pymavlink ground station over UDP
loopback injects them (MAV_CMD_INJECT_FAILURE), the link stops delivering (in the simulated world: the MAVLink
server drops what arrives, as PX4's SITL), and the vehicle meets the silence with PX4's failsafes: COM_DL_LOSS_T and
NAV_DLL_ACT for the ground-station link, the stick-mode fallback and NAV_RCL_ACT / COM_RCL_EXCEPT for the sticks.
Lockstep SIL stepped in the test thread; every wait is bounded in simulated and in wall time."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core import failures as F
from autopilot.core.messages import FlightMode
from autopilot.core.topics import T_STATUS
from tests.mavlink.test_mavlink_failure_injection import Station, enable, inject, take_off

M = mavlink


@pytest.fixture
def station():
    s = Station()
    c = s.sil.vehicle.commander
    assert s.sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    s.drain()
    yield s
    s.close()


class Gcs:
    """While pumping: a HEARTBEAT each second, MANUAL_CONTROL (sticks centred) each 0.1 s when ``sticks``; collects
    STATUSTEXTs with the simulated time they were heard."""

    def __init__(self, station, sticks: bool = False) -> None:
        self.s, self.sticks = station, sticks
        self.texts: list[tuple[float, str]] = []
        self._hb = self._mc = -math.inf

    def __call__(self, msgs, until=lambda: False):
        now = self.s.sil.now_s
        self.texts += [(now, m.text) for m in msgs if m.get_type() == "STATUSTEXT"]
        if now - self._hb >= 1.0:
            self._hb = now
            self.s.gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if self.sticks and now - self._mc >= 0.1:
            self._mc = now
            self.s.gcs.mav.manual_control_send(1, 0, 0, 500, 0, 0)
        return until()

    def pump(self, until, sim_s: float):
        return self.s.pump(lambda msgs: self(msgs, until), sim_s)

    def wait(self, until, sim_s: float) -> bool:
        """As ``pump``, for longer: in pieces of 3 s simulated, each with the pump's own wall-clock bound."""
        end = self.s.sil.now_s + sim_s
        while self.s.sil.now_s < end:
            piece = min(self.s.sil.now_s + 3.0, end)
            if self.pump(lambda piece=piece: until() or self.s.sil.now_s >= piece, 3.5) and until():
                return True
        return until()

    def said(self, start: str, after_s: float = -math.inf):
        return next((t for t, text in self.texts if text.startswith(start) and t >= after_s), None)


def status(station):
    return station.sil.bus.latest(T_STATUS)


def test_mavlink_signal_off_stops_the_link_and_nav_dll_act_lands_then_ok_restores_it(station):
    sil = station.sil
    sil.params.set("NAV_DLL_ACT", 3)  # Land
    sil.params.set("COM_DL_LOSS_T", 5.0)
    enable(station)
    take_off(station, 2.5)
    gcs = Gcs(station)
    t_hb = sil.now_s
    gcs.pump(lambda: sil.now_s - t_hb > 0.2, 1.0)  # a heartbeat: the vehicle has a ground station to lose
    result, texts = inject(station, F.UNIT_MAVLINK_SIGNAL, F.OFF)
    assert result == M.MAV_RESULT_ACCEPTED and "Failure injection: mavlink_signal off" in texts
    t0, truth = sil.now_s, sil.truth
    x0, y0 = truth.x_m, truth.y_m
    # Nothing the ground station says arrives now: a parameter read goes unanswered.
    station.gcs.mav.param_request_read_send(1, 1, b"NAV_DLL_ACT", -1)
    got = []
    station.pump(lambda msgs: got.extend(m for m in msgs if m.get_type() == "PARAM_VALUE") or sil.now_s - t0 > 1.5,
                 2.0)
    assert not got
    assert gcs.pump(lambda: gcs.said("Failsafe: data link lost, LAND") is not None, 8.0)
    failsafe_s = gcs.said("Failsafe: data link lost, LAND") - t0
    assert 4.5 <= failsafe_s <= 5.6  # COM_DL_LOSS_T after the last heartbeat that got through
    assert gcs.wait(lambda: not status(station).armed, 16.0)  # landed and disarmed from 2.5 m
    down_s = sil.now_s - t0
    drift_m = math.hypot(sil.truth.x_m - x0, sil.truth.y_m - y0)
    print(f"mavlink signal off: failsafe after {failsafe_s:.2f} s, disarmed after {down_s:.1f} s, {drift_m:.2f} m off")
    assert drift_m < 1.0
    # The injection that restores the link is the one message let through; the link is back.
    result, _ = inject(station, F.UNIT_MAVLINK_SIGNAL, F.OK)
    assert result == M.MAV_RESULT_ACCEPTED
    t1 = sil.now_s
    assert gcs.pump(lambda: gcs.said("Data link regained", t1) is not None, 3.0)


def test_rc_signal_off_in_position_mode_meets_nav_rcl_act_return(station):
    sil = station.sil
    enable(station)
    take_off(station, 2.5)
    gcs = Gcs(station, sticks=True)
    assert sil.commands.set_mode(FlightMode.POSITION).ok
    gcs.wait(lambda: False, 1.0)
    assert status(station).mode == "POSITION"
    result, texts = inject(station, F.UNIT_RC_SIGNAL, F.OFF)
    assert result == M.MAV_RESULT_ACCEPTED and "Failure injection: rc_signal off" in texts
    t0 = sil.now_s
    word = "Failsafe: manual control lost, RTL"  # NAV_RCL_ACT's default, PX4's: Return
    assert gcs.wait(lambda: gcs.said(word) is not None, 3.0)  # the sticks are still sent: the link drops them
    assert gcs.said(word) - t0 <= 1.3  # the 1 s stick timeout
    assert status(station).mode == "RTL"
    assert sil.vehicle.commander.manual_fresh(sil.vehicle.commander._inputs) is False


@pytest.mark.parametrize("exceptions, action, expected", [(0, 3, "LAND"), (2, 3, "HOLD")])
def test_rc_signal_off_in_hold_meets_nav_rcl_act_unless_com_rcl_except(station, exceptions, action, expected):
    sil = station.sil
    sil.params.set("COM_RCL_EXCEPT", exceptions)
    sil.params.set("NAV_RCL_ACT", action)
    enable(station)
    take_off(station, 2.5)
    gcs = Gcs(station, sticks=True)
    gcs.wait(lambda: False, 1.0)  # sticks there in this flight (HOLD does not use them)
    assert status(station).mode == "HOLD"
    assert inject(station, F.UNIT_RC_SIGNAL, F.OFF)[0] == M.MAV_RESULT_ACCEPTED
    t0 = sil.now_s
    word = "Failsafe: manual control lost, LAND" if expected == "LAND" else "Manual control lost, HOLD continues"
    assert gcs.pump(lambda: gcs.said(word) is not None, 3.0)
    assert gcs.said(word) - t0 <= 1.3
    gcs.wait(lambda: False, 1.0)
    assert status(station).mode == expected
