"""The fault campaign (``python -m tools.fault_campaign``), a sample in CI: one flight per distinct way the flight
stack meets a failure, each at one phase of the paper's square and one seed (rotated, so that together they cover
every phase, every failure kind and three seeds), flown in lockstep SIL; the full campaign
(tools/fault_campaign_results.md) flies every unit x kind x phase x seed. Each sampled flight ends landed, holding or
flying on, within the bound (``tools.fault_campaign.BOUND``: 15 m from where the failure began, never 5 m above it,
no touchdown faster than 3 m/s) and the ground station was told (an announcement, sent as STATUSTEXT).

The sample (``SAMPLE_KINDS``, 17 flights, under a minute on a loaded 2-core machine) keeps one failure per path:
the IMU gone (gyro off), no rate sensor (gyro stuck), a gyro bias (wrong: the bias observer and the tilt monitor),
the IMU at a tenth of its rate (slow), a late IMU (delayed); the accelerometer out of range (garbage: altitude and
position lost); a stuck compass; a stuck and a wrong barometer (the two rejections); motion capture off and stuck;
GPS wrong and intermittent (the GPS profile); a motor off, stuck and slow (the motor failure detector); the battery
reading empty. Left out (``LEFT_OUT``), each the twin of one kept or flown on untouched in the full campaign: the gyro's
garbage and intermittent, the accelerometer's other kinds, the compass's and barometer's others, motion capture's
wrong/slow/delayed/intermittent, GPS's off/stuck/slow/delayed, a motor at 75 % thrust, the battery's stuck and
wrong readings.

Some failures cannot be bounded by any flight stack on this vehicle, and are asserted for what is physically
possible instead (``UNBOUNDED``): with no rate sensor (the IMU off, the gyro stuck or garbage) a multirotor is
open-loop unstable within a few tenths of a second; the attitude-failure detector (FD_FAIL_R/P) cuts the motors and it
falls where it is, at sqrt(2 g h) = 7 m/s from 2.5 m. For those the test asserts that it came down near where the
failure began and that the ground station was told. A motor off leaves two rotors that cannot carry the weight: with
one rotor gone, roll and pitch balance only with the opposite one off too (Mueller and D'Andrea) until the yaw spin
couples the axes, and two rotors give at most 12 N against the 14.7 N this 1.5 kg quad weighs (hover needs 61 % of
all four): from 2.5 m it touches down at 3.0 m/s or more whatever the controller does. It is judged off within
28-32 ms now (control/motor_failure.MotorOffDetector) and flown down level on the two rotors left, yaw let go
(control/reduced_attitude.py): 3.0-4.3 m/s, 0.1-3.7 m off, right way up, disarmed on the ground (4.8-6.2 m/s before,
the attitude-failure detector cutting it after the impact); the test asserts that (``MOTOR_OFF``).

The IMU at a tenth of its rate (25 Hz, SLOW) is bounded now (it wobbled off 4-25 m before the attitude-failure
detector cut it): the vehicle counts new IMU samples (estimation/sensor_checks.ImuRateMonitor), judges the rate fault
within 0.2 s, runs its cascade on each new sample with the time measured between them and lands
(``Commander.imu_rate_fault``; tests/sil/test_imu_rate.py). The accelerometer's SLOW is the same failure of the
chip (one read gives both), flown in the full campaign.

A motor stuck or slow is bounded now (it was a fly-away of 68-179 m): the motor failure detector
(control/motor_failure.py) judges it within 1-4 s from the rate loop's trim, yaw is given up and it lands under
control (COM_ACT_FAIL_ACT).
"""

from __future__ import annotations

import itertools
import math

import pytest

from autopilot.core import failures as F
from tools import fault_campaign as fc

# (unit, kind) that no flight stack can bound on this vehicle (see the module's doc), with the reason.
UNBOUNDED = {
    (F.UNIT_GYRO, F.OFF): "no IMU", (F.UNIT_ACCEL, F.OFF): "no IMU",
    (F.UNIT_GYRO, F.STUCK): "no rate sensor", (F.UNIT_GYRO, F.GARBAGE): "no rate sensor",
    (F.UNIT_MOTOR, F.OFF): "two rotors cannot carry the weight: no touchdown under 3 m/s from 2.5 m",
}
# A motor off, flown down on the two rotors left (the fault campaign's 15 rows, seeds 0-2: 3.0-4.3 m/s, 0.1-3.7 m).
MOTOR_OFF = {"touchdown_m_s": 4.6, "horizontal_m": 5.0, "told_s": 0.05}


# (unit, kind, phase) not bounded today, though a flight stack could bound them: the reason, to be fixed, not hidden.
# Empty since the tilt monitor (estimation/gyro_bias.TiltMonitor): gyro WRONG on the mission and offboard legs, where
# the raw-accelerometer observer never judged while the vehicle accelerated (crashed 25-164 m off), is found from
# the motion capture fixes' motion in 1.8-2.1 s, learned and flown on (3.1-4.9 m, seeds 0-2).
NOT_YET_BOUNDED: dict[tuple[int, int, str], str] = {}


# One failure per way the flight stack meets it (see the module's doc).
SAMPLE_KINDS = (
    (F.UNIT_GYRO, (F.OFF, F.STUCK, F.WRONG, F.SLOW, F.DELAYED)),
    (F.UNIT_ACCEL, (F.GARBAGE,)),
    (F.UNIT_MAG, (F.STUCK,)),
    (F.UNIT_BARO, (F.STUCK, F.WRONG)),
    (F.UNIT_VIO, (F.OFF, F.STUCK)),
    (F.UNIT_GPS, (F.WRONG, F.INTERMITTENT)),
    (F.UNIT_MOTOR, (F.OFF, F.STUCK, F.SLOW)),
    (F.UNIT_BATTERY, (F.OFF,)),
)
_KEPT = {(u, k) for u, ks in SAMPLE_KINDS for k in ks}
# Flown where the full campaign found them worst before the motor failure detector (fly-aways of 68-179 m).
PINNED_PHASE = {(F.UNIT_MOTOR, F.STUCK): "hover", (F.UNIT_MOTOR, F.SLOW): "hover"}
LEFT_OUT = {(u, k) for _, u, _, ks in fc.CASES for k in ks} - _KEPT


def _sample():
    """The (profile, unit, instance, kind) kept, each at one phase and seed, rotated through all of them."""
    kinds = [(p, u, i, k) for p, u, i, ks in fc.CASES for k in ks if (u, k) in _KEPT]
    phases = itertools.cycle(fc.PHASES)
    seeds = itertools.cycle((0, 1, 2))
    return [(*case, PINNED_PHASE.get((case[1], case[3])) or next(phases), next(seeds)) for case in kinds]


SAMPLE = _sample()


def _id(case) -> str:
    profile, unit, instance, kind, phase, seed = case
    return f"{F.UNIT_NAMES[unit]}-{F.KIND_NAMES[kind]}-{phase}-{seed}"


@pytest.mark.parametrize("case", SAMPLE, ids=[_id(c) for c in SAMPLE])
def test_every_failure_type_ends_within_the_bound_and_is_told(case):
    profile, unit, instance, kind, phase, seed = case
    row = fc.fly(profile, unit, instance, kind, phase, seed)
    print(fc.table([row]).splitlines()[-1])
    assert row.injected
    if (unit, kind, phase) in NOT_YET_BOUNDED:
        assert row.told, row  # at least the operator hears of it
        return
    if (unit, kind) == (F.UNIT_MOTOR, F.OFF):
        # Found at once, flown down under control, told, disarmed on the ground: never cut in the air.
        assert row.told and row.told[0].startswith(f"Failsafe: motor {instance} off"), row
        assert row.failsafe_s < MOTOR_OFF["told_s"], row
        assert not any(t.startswith("Failsafe: attitude failure") for t in row.told), row
        assert row.touchdown_m_s < MOTOR_OFF["touchdown_m_s"], row
        assert row.max_horizontal_m < MOTOR_OFF["horizontal_m"], row
        assert math.isfinite(row.disarmed_s), row
    if (unit, kind) in UNBOUNDED:
        # It comes down where it was, and the operator knows why.
        assert row.max_horizontal_m < fc.BOUND.horizontal_m, row
        assert row.told, row
        return
    assert row.within_bound, row.why
    assert row.outcome in ("landed", "holding", "flew on"), row
    if row.outcome != "flew on":
        assert row.told, row


def test_the_sample_covers_every_failure_kind_of_every_unit_phase_and_seed():
    assert len(SAMPLE) == 17
    assert {(c[1], c[3]) for c in SAMPLE} == _KEPT  # every kind kept is one the campaign flies
    assert {c[3] for c in SAMPLE} == set(F.KIND_NAMES) - {F.OK}
    assert {c[1] for c in SAMPLE} == {u for _, u, _, _ in fc.CASES}
    assert {c[4] for c in SAMPLE} == set(fc.PHASES)
    assert {c[5] for c in SAMPLE} == {0, 1, 2}


def test_motor_stuck_on_the_mission_leg_lands_under_the_touchdown_bound():
    """Motor 1 (front-right) stuck at cruise, seed 2: it sinks 2 m/s before the detector judges it (1.1 s) and
    touched down at 3.2 m/s while the mixer shared one collective between the diagonal pairs, the failed pair's
    torque pulling the healthy pair's thrust down with it. With yaw given up each pair has its own collective
    (control/mixer.py ``_pair_collectives``) and the altitude loop's demand is delivered: 2.2 m/s."""
    row = fc.fly("mocap", F.UNIT_MOTOR, 1, F.STUCK, "mission", 2)
    print(fc.table([row]).splitlines()[-1])
    assert row.injected and row.outcome == "landed", row
    assert row.touchdown_m_s < fc.BOUND.touchdown_m_s, row
    assert row.max_horizontal_m < fc.BOUND.horizontal_m, row
    assert row.max_alt_m < row.failure_alt_m + fc.BOUND.above_failure_m, row
    assert row.failsafe_s < 2.0, row  # the detector's judgement, unchanged by the mixer
    assert any(t.startswith("Failsafe: motor 1 weak or 2 stuck, yaw control given up") for t in row.told), row
    assert row.within_bound, row.why
