"""No value a parameter's range and the set's rules allow can leave a controller inconsistent: the vehicle takes
every such change without an error, flies on it, and boots from a state directory holding it."""

from __future__ import annotations

import random

import pytest

from autopilot.core.params import RULES, TABLE, ParamError, Params
from autopilot.runtime.sil import Sil

HARDWARE_ONLY = {"IMU_RATE_HZ", "IMU_MPU_DLPF", "IMU_GYRO_FS", "IMU_ACCEL_FS", "SENS_BOARD_ROT", "PWM_MAIN_RATE",
                 "PWM_MAIN_MIN", "PWM_MAIN_MAX", "PWM_MAIN_DISARM", "PCA_CH_MOT1", "PCA_CH_MOT2", "PCA_CH_MOT3",
                 "PCA_CH_MOT4", "PWM_MAIN_FUNC1", "PWM_MAIN_FUNC2", "PWM_MAIN_FUNC3", "PWM_MAIN_FUNC4"}


def _ends(p) -> list[float]:
    return [p.min, p.max] if p.type == "REAL32" else sorted({int(p.min), int(p.max)})


def test_every_range_end_the_rules_allow_is_taken_by_the_running_vehicle():
    sil = Sil(seed=0)
    sil.run_for(0.2)
    refused, taken = [], 0
    for spec in TABLE:
        for value in _ends(spec):
            before = dict(sil.params.items())
            try:
                sil.params.set(spec.name, value)
            except ParamError as e:
                assert "refused, the set needs" in str(e), e  # only a rule may refuse a value inside the range
                assert dict(sil.params.items()) == before
                refused.append(spec.name)
                continue
            taken += 1
            sil.run_for(0.02)  # the controllers fly on it
            sil.params.set(spec.name, spec.default)
    assert taken > 2 * len(TABLE) - 20, refused


@pytest.mark.parametrize("seed", range(3))
def test_a_random_set_that_keeps_the_rules_boots_and_ticks(tmp_path, seed):
    rng = random.Random(seed)
    state = tmp_path / "params.params"
    for _attempt in range(200):
        values = {}
        for spec in TABLE:
            if spec.name in HARDWARE_ONLY or spec.name in ("LOOP_HZ", "POS_LOOP_HZ"):
                continue
            # A rule on this parameter alone is a set of values inside its range (e.g. RTL_APPR_FORCE 1, an output
            # function between PX4's groups): drawn again until it holds, so that the draw tests the rules between
            # parameters, not the odds of landing on an allowed value of each.
            own = [r for r in RULES if r.names == (spec.name,)]
            for _ in range(100):
                v = rng.uniform(spec.min, spec.max)
                values[spec.name] = round(v) if spec.type == "INT32" else v
                if all(r.holds({spec.name: values[spec.name]}) for r in own):
                    break
        p = Params()
        if p.broken_rule({**dict(p.items()), **values}) is None:
            break
    else:
        pytest.fail("no random set kept the rules")
    Params(state).set_many(values)
    booted = Params(state)
    assert booted.warnings == []
    sil = Sil(booted, seed=seed)
    sil.run_for(0.5)
    assert sil.ticks == round(0.5 * sil.loop_hz)
