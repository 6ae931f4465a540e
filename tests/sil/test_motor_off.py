"""A motor OFF in a 2.5 m hover, in lockstep SIL (issue 10): judged within tens of milliseconds from the angular
acceleration the commands do not explain (control/motor_failure.MotorOffDetector), flown down on the rotors left
with yaw let go (control/reduced_attitude.py), said (STATUSTEXT CRITICAL), landed and disarmed by the land
detector. Before, the vehicle fell at up to 6 m/s^2 with the rate loop fighting the lost motor, touched down at
4.8-6.2 m/s and the attitude-failure detector cut the motors 1.06-1.58 s after the failure (after the impact).

What no controller can do here, and so is not asked: touch down under 3 m/s from 2.5 m. The two rotors left once
the failed motor's opposite is off give 12 N against the 14.7 N this quad weighs (1.8 m/s^2 down: 3.0 m/s after
2.5 m even if the failure were caught at once, tests/unit/test_reduced_attitude.py), and the rotation the opposite
motor made before the detection cannot be braked (one-sided authority until the yaw spin builds up). Measured here
(seeds 0-2): detected and said after 28 ms, touchdown 3.4-3.9 m/s, 1.2-1.6 m from where the failure began, tilt
14-21 deg, disarmed 5.3 s after the failure; the fault campaign's hover rows (3 s settled, seeds 0-2): 3.0-4.3 m/s,
0.5-2.0 m. On the code before this change all four tests fail (no motor-off failsafe; the attitude-failure detector
cut the motors at 1.28 s, after the impact)."""

from __future__ import annotations

import math

import pytest

from autopilot.core import failures as F
from autopilot.core.messages import SEVERITY_CRITICAL, FlightMode
from autopilot.core.topics import T_ANNOUNCEMENT
from autopilot.runtime.sil import Sil
from tools.experiments import paper


def _hovering(seed: int) -> Sil:
    sil = Sil(seed=seed)
    assert sil.params["FD_ACT_EN"] == 1  # the default: a motor off is looked for (weak or stuck only at 2)
    paper._hover(sil, 2.5, 2.0)
    sil.params.set("SYS_FAILURE_EN", 1)
    return sil


class _Watch:
    """Truth every tick from the failure on: farthest, tiltiest in the air, the touchdown's speed; what was said."""

    def __init__(self, sil: Sil) -> None:
        self.sil = sil
        t = sil.truth
        self.t0, self.x0, self.y0 = sil.now_s, t.x_m, t.y_m
        self.farthest_m = self.max_tilt_deg = 0.0
        self.touchdown_m_s = math.nan
        self.said: list[tuple[float, str, int]] = []
        self._prev = t
        sil.bus.subscribe(T_ANNOUNCEMENT, lambda a: self.said.append((sil.now_s - self.t0, a.text, a.severity)))
        sil.services.append(self)

    def __call__(self, now_s: float) -> None:
        t, p = self.sil.truth, self._prev
        self.farthest_m = max(self.farthest_m, math.hypot(t.x_m - self.x0, t.y_m - self.y0))
        if not t.on_ground and math.isnan(self.touchdown_m_s):
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(t.roll_rad) * math.cos(t.pitch_rad)))))
            self.max_tilt_deg = max(self.max_tilt_deg, tilt)
        if t.on_ground and not p.on_ground and math.isnan(self.touchdown_m_s):
            self.touchdown_m_s = math.sqrt(p.vx_m_s ** 2 + p.vy_m_s ** 2 + p.vz_m_s ** 2)
        self._prev = t


@pytest.mark.parametrize("seed, motor", [(0, 1), (1, 1), (2, 3)])
def test_a_motor_off_in_a_hover_comes_down_under_control_is_told_and_disarms(seed, motor):
    sil = _hovering(seed)
    c = sil.vehicle.commander
    watch = _Watch(sil)
    assert sil.failures.inject(F.UNIT_MOTOR, F.OFF, motor).ok
    assert sil.run_until(lambda: not c.armed, 15.0)  # disarmed by the land detector, on the ground
    sil.run_for(0.1)
    assert sil.truth.on_ground
    said = [(t, text) for t, text, _ in watch.said]
    failsafe = [(t, text, sev) for t, text, sev in watch.said if text.startswith(f"Failsafe: motor {motor} off")]
    print(f"seed {seed} motor {motor}: touchdown {watch.touchdown_m_s:.2f} m/s, {watch.farthest_m:.2f} m off, "
          f"tilt {watch.max_tilt_deg:.0f} deg, said {said}")
    assert len(failsafe) == 1, said  # the right motor, once
    t_said, text, severity = failsafe[0]
    assert t_said < 0.05 and text.endswith("descending") and severity == SEVERITY_CRITICAL
    assert not any(text.startswith("Failsafe: attitude failure") for _, text in said)  # never cut in the air
    assert ("Disarmed: landed" in (text for _, text in said))
    # Before: 4.8-6.2 m/s; what this airframe allows at best: 3.0 (the module's doc). Measured 3.4-3.9.
    assert watch.touchdown_m_s < 4.6
    assert watch.farthest_m < 5.0  # 1.2-1.6 m
    assert watch.max_tilt_deg < 35.0  # 14-21 deg: came down right way up


def test_after_a_motor_off_only_land_may_be_asked():
    # Two rotors cannot hold a hover: a ground station (or a scenario) asking MISSION or HOLD after the failsafe is
    # refused with the reason, and the descent goes on (before: MISSION taken, on the ground at full thrust, armed).
    sil = _hovering(0)
    c = sil.vehicle.commander
    assert sil.failures.inject(F.UNIT_MOTOR, F.OFF, 2).ok
    assert sil.run_until(lambda: c.mode.name is FlightMode.LAND, 0.1)
    for mode in (FlightMode.HOLD, FlightMode.MISSION, FlightMode.POSITION):
        result = c.set_mode(mode)
        assert not result.ok and "motor 2 off" in result.reason
    assert c.mode.name is FlightMode.LAND
    assert sil.run_until(lambda: not c.armed, 15.0)


def _missing_worst(sil: Sil) -> list[float]:
    """The largest missing thrust fraction the motor-off detector sees on any motor where it judges (in the air,
    0.3 m up or more; a leg on the ground makes torques of its own), filled as it flies."""
    worst = [0.0]
    v = sil.vehicle

    def watch(now_s: float) -> None:
        if v.commander.armed and not v.commander.landed and -sil.truth.z_m > v.motor_off.min_height_m:
            worst[0] = max(worst[0], *v.motor_off.missing)

    sil.services.append(watch)
    return worst


def test_healthy_flights_never_judge_a_motor_off_and_the_detector_changes_nothing_until_it_does():
    # The paper's square, then MAVSDK's velocity example (180 deg heading steps at 2 m/s, the motors saturating),
    # with FD_ACT_EN on: no motor judged off, the largest "missing" under the 0.4 it takes (measured 0.23 and 0.17),
    # and the square flown bit for bit as with the detection off (the detectors only watch until they fire).
    from autopilot.runtime import scenario
    from tests.sil import test_saturation as sat
    from tools.fault_campaign import SQUARE

    ends = []
    for on in (0, 1):
        sil = Sil(seed=0)
        sil.params.set("FD_ACT_EN", on)
        worst = _missing_worst(sil)
        scenario.run(sil, scenario.load(SQUARE), str(SQUARE))
        t = sil.truth
        ends.append((t.x_m, t.y_m, t.z_m, t.qw, t.qx, t.qy, t.qz, sil.now_s))
        assert sil.vehicle.three_rotors.failed == -1 and sil.vehicle.motor_failure.failed == -1
        if on:
            assert 0.05 < worst[0] < 0.3
    assert ends[0] == ends[1]

    started = sat.started
    watched: list[list[float]] = []

    def started_with_detection(seed, params=None):
        sil = started(seed, params)
        sil.params.set("FD_ACT_EN", 1)
        watched.append(_missing_worst(sil))
        return sil

    sat.started = started_with_detection
    try:
        sil, *_ = sat.fly_mavsdk_velocity_example(0)
    finally:
        sat.started = started
    assert sil.vehicle.three_rotors.failed == -1 and sil.vehicle.motor_failure.failed == -1
    assert 0.05 < watched[0][0] < 0.3


def test_a_cg_4cm_off_flies_the_square_with_the_detection_on_and_no_motor_judged_off():
    # An airframe's steady torque is an unexplained acceleration too. Judged as it is, not against its own slow
    # mean, a CG 4 cm to the right read 0.54 of a motor missing on this healthy vehicle, was judged "motor off" on
    # the first leg and rolled over (135 deg, the motors cut; seed 0, measured). Against the mean it reads 0.18.
    from autopilot.runtime import scenario
    from autopilot.sim.airframe import Airframe
    from tools.fault_campaign import SQUARE

    sil = Sil(seed=0, airframe=Airframe(cg_y_m=0.04))
    assert sil.params["FD_ACT_EN"] == 1
    worst = _missing_worst(sil)
    scenario.run(sil, scenario.load(SQUARE), str(SQUARE))  # raises if a step is not reached: the square is flown
    assert sil.vehicle.three_rotors.failed == -1 and not sil.vehicle.commander.armed
    assert 0.05 < worst[0] < 0.3
