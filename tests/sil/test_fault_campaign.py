"""The fault campaign (``python -m tools.fault_campaign``), a sample in CI: every failure type the SIL models, each
at one phase of the paper's square and one seed (rotated, so that together they cover every phase and three
seeds), flown in lockstep SIL; the vehicle ends landed or holding or flies on, within the bound
(``tools.fault_campaign.BOUND``: 15 m from where the failure began, never 5 m above it, no touchdown faster than
3 m/s) and the ground station was told (an announcement, which the MAVLink server sends as STATUSTEXT).

Some failures cannot be bounded by any flight stack on this vehicle, and are asserted for what is physically
possible instead (``UNBOUNDED``): with no rate sensor (the IMU off or at a tenth of its rate, the gyro stuck or
garbage) a multirotor is open-loop unstable within a few tenths of a second; the attitude-failure detector
(FD_FAIL_R/P) cuts the motors and it falls where it is, at sqrt(2 g h) = 7 m/s from 2.5 m. A motor off or
stuck leaves three rotors that cannot hold the attitude: the same. For those the test asserts that it came down
near where the failure began and that the ground station was told.
"""

from __future__ import annotations

import itertools

import pytest

from autopilot.core import failures as F
from tools import fault_campaign as fc

# (unit, kind) that no flight stack can bound on this vehicle (see the module's doc), with the reason.
UNBOUNDED = {
    (F.UNIT_GYRO, F.OFF): "no IMU", (F.UNIT_ACCEL, F.OFF): "no IMU",
    (F.UNIT_GYRO, F.SLOW): "IMU at 25 Hz", (F.UNIT_ACCEL, F.SLOW): "IMU at 25 Hz",
    (F.UNIT_GYRO, F.STUCK): "no rate sensor", (F.UNIT_GYRO, F.GARBAGE): "no rate sensor",
    (F.UNIT_MOTOR, F.OFF): "three rotors", (F.UNIT_MOTOR, F.STUCK): "three rotors",
}


def _sample():
    """Every (profile, unit, instance, kind), each at one phase and seed, rotated through all of them."""
    kinds = [(p, u, i, k) for p, u, i, ks in fc.CASES for k in ks]
    phases = itertools.cycle(fc.PHASES)
    seeds = itertools.cycle((0, 1, 2))
    return [(*case, next(phases), next(seeds)) for case in kinds]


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
    if (unit, kind) in UNBOUNDED:
        # It comes down where it was, and the operator knows why.
        assert row.max_horizontal_m < fc.BOUND.horizontal_m, row
        assert row.told, row
        return
    assert row.within_bound, row.why
    assert row.outcome in ("landed", "holding", "flew on"), row
    if row.outcome != "flew on":
        assert row.told, row


def test_the_sample_covers_every_failure_type_phase_and_seed():
    assert len({(c[1], c[3]) for c in SAMPLE}) == sum(len(ks) for *_, ks in fc.CASES)
    assert {c[4] for c in SAMPLE} == set(fc.PHASES)
    assert {c[5] for c in SAMPLE} == {0, 1, 2}
