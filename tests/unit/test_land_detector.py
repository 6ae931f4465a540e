"""Landed or flying, from climb rate, ground speed and thrust."""

from __future__ import annotations

import pytest

from autopilot.modes.land_detector import LandDetector

HOVER = 0.6
DT = 1.0 / 64  # exact in binary: times below add up without rounding


def _flying(det: LandDetector, t: float = 0.0) -> float:
    """Take off: hover thrust while climbing; returns the time after."""
    assert det.update(t, True, HOVER, HOVER, -1.0, 0.0) is False
    return t + DT


def _run(det, t0, seconds, thrust, vz, speed=0.0):
    """Feed constant inputs; returns (time after, the first time landed was reported or None)."""
    t, first = t0, None
    for _ in range(round(seconds / DT)):
        if det.update(t, True, thrust, HOVER, vz, speed) and first is None:
            first = t
        t += DT
    return t, first


def test_starts_landed_and_disarmed_is_always_landed():
    det = LandDetector(0.25, 1.0)
    assert det.landed
    assert det.update(0.0, False, 1.0, HOVER, -5.0, 3.0) is True


def test_armed_on_the_ground_stays_landed_until_it_climbs_with_thrust():
    det = LandDetector(0.25, 1.0)
    assert det.update(0.0, True, 0.2, HOVER, -1.0, 0.0)  # climbing without thrust: a bump, not a take-off
    assert det.update(0.1, True, HOVER, HOVER, 0.0, 0.0)  # thrust but not moving yet
    assert det.update(0.2, True, HOVER, HOVER, -0.1, 0.0)  # below the take-off climb rate
    assert det.update(0.3, True, HOVER, HOVER, -0.5, 0.0) is False


def test_take_off_needs_more_than_most_of_hover_thrust():
    det = LandDetector(0.25, 1.0)
    assert det.update(0.0, True, 0.8 * HOVER - 0.01, HOVER, -1.0, 0.0) is True
    assert det.update(0.1, True, 0.8 * HOVER + 0.01, HOVER, -1.0, 0.0) is False


def test_lands_after_trigger_time_of_quiet_low_thrust():
    det = LandDetector(0.25, 1.0)
    t = _flying(det)
    t, first = _run(det, t, 3.0, thrust=0.1, vz=0.05)
    assert first == DT + 1.0  # quiet since the first tick after take-off
    assert det.landed


def test_hovering_never_lands():
    det = LandDetector(0.25, 1.0)
    t = _flying(det)
    _, first = _run(det, t, 5.0, thrust=HOVER, vz=0.0)
    assert first is None


@pytest.mark.parametrize(
    ("thrust", "vz", "speed"),
    [(0.1, 0.3, 0.0), (0.1, -0.3, 0.0), (0.1, 0.0, 1.2), (0.35 * HOVER + 0.01, 0.0, 0.0)],
    ids=["sinking", "climbing", "sliding", "thrust"],
)
def test_each_condition_alone_keeps_it_flying(thrust, vz, speed):
    det = LandDetector(0.25, 1.0)
    t = _flying(det)
    _, first = _run(det, t, 3.0, thrust, vz, speed)
    assert first is None


def test_an_interruption_restarts_the_quiet_timer():
    det = LandDetector(0.25, 1.0)
    t = _flying(det)
    t, first = _run(det, t, 0.8, thrust=0.1, vz=0.0)
    assert first is None
    t, _ = _run(det, t, DT, thrust=0.1, vz=0.5)  # one bounce
    t_quiet = t
    t, first = _run(det, t, 2.0, thrust=0.1, vz=0.0)
    assert first == t_quiet + 1.0


def test_disarming_resets_to_landed_and_rearming_needs_a_new_take_off():
    det = LandDetector(0.25, 1.0)
    t = _flying(det)
    assert det.update(t, False, 0.0, HOVER, 0.0, 0.0) is True
    assert det.update(t + DT, True, 0.1, HOVER, 0.0, 0.0) is True


def test_set_config_changes_trigger_time_and_speed_limit():
    det = LandDetector(0.25, 1.0)
    det.set_config(0.5, 0.25)
    t = _flying(det)
    _, first = _run(det, t, 1.0, thrust=0.1, vz=0.4)  # 0.4 m/s is quiet under the new limit
    assert first == t + 0.25


def test_still_while_asked_down_and_held_up_below_hover_is_landed_as_px4s_hit_ground():
    d = LandDetector(0.25, 1.0)
    d.update(0.0, True, 0.7, 0.6, -1.0, 0.0)  # took off
    assert not d.landed
    t = 0.0
    for _ in range(60):  # 1.2 s at the ground, a descent asked for, thrust at 0.8 hover (the ground carries some)
        t += 0.02
        d.update(t, True, 0.48, 0.6, 0.0, 0.0, descent_demanded=True)
    assert d.landed


def test_still_while_asked_down_but_at_hover_thrust_is_flying():
    d = LandDetector(0.25, 1.0)
    d.update(0.0, True, 0.7, 0.6, -1.0, 0.0)
    t = 0.0
    for _ in range(200):  # a vehicle that hangs at hover thrust is carried by its rotors, whatever is asked
        t += 0.02
        d.update(t, True, 0.6, 0.6, 0.0, 0.0, descent_demanded=True)
    assert not d.landed
    for _ in range(200):  # and still, at a thrust below hover, but not asked down: flying (the old rule)
        t += 0.02
        d.update(t, True, 0.48, 0.6, 0.0, 0.0, descent_demanded=False)
    assert not d.landed
