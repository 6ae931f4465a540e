"""The tilt monitor in flight (estimation/gyro_bias.TiltMonitor, wired in vehicle.py): a gyro that gains 0.1 rad/s on
every axis (MAV_CMD_INJECT_FAILURE's gyro WRONG) while the vehicle keeps accelerating, on the offboard leg of the
paper's square, is found from the motion capture fixes, learned and flown on; healthy aggressive flights are never
judged off. Lockstep SIL; every figure is the simulator's truth or the monitor's own judgement.

Before the monitor (the commit before it), the same offboard flight crashed 24.6 m from where the gyro failed,
touching down at 6.0 m/s, the ground station told nothing; on the mission leg (seed 2) 163.6 m at 21.4 m/s."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from autopilot.core import failures as F
from autopilot.estimation import gyro_bias as gb
from autopilot.runtime import scenario
from autopilot.runtime.sil import Sil
from tools import fault_campaign as fc

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_saturation as ts  # noqa: E402  (the MAVSDK example's flight, as the saturation test flies it)


class Watch:
    """Every tick: the largest error the monitor judged, and whether it engaged (kept across its resets)."""

    def __init__(self, sil: Sil) -> None:
        self.mon = sil.vehicle.tilt_monitor
        self.max_deg, self.engaged = 0.0, False
        sil.services.append(self)

    def __call__(self, now_s: float) -> None:
        self.max_deg = max(self.max_deg, self.mon.max_error_deg)
        self.engaged = self.engaged or self.mon.engaged


@pytest.mark.parametrize("phase", ["offboard", "mission"])
def test_a_gyro_bias_step_while_accelerating_is_learned_and_the_vehicle_flies_on(phase):
    row = fc.fly("mocap", F.UNIT_GYRO, 0, F.WRONG, phase, 0)
    print(fc.table([row]).splitlines()[-1])
    assert row.within_bound, row.why
    assert row.outcome == "flew on"
    # 3.1 m (offboard) and 4.8 m (mission) measured: the leg flown, not a drift (24.6 m and 110.6 m before)
    assert row.max_horizontal_m < 6.0
    assert row.max_tilt_deg < 45.0
    assert row.touchdown_m_s < 1.5  # 0.7 m/s: a normal landing
    assert any("position fixes' motion" in t for t in row.told), row.told
    assert row.failsafe_s < 3.0  # told 1.8-2.1 s after the failure


def test_the_mavsdk_velocity_example_with_its_180_degree_turns_is_never_judged_off():
    watch: list[Watch] = []
    orig = ts.Record

    class Recorded(orig):  # type: ignore[misc,valid-type]
        def __init__(self, sil: Sil) -> None:
            super().__init__(sil)
            watch.append(Watch(sil))

    ts.Record = Recorded
    try:
        sil, *_ = ts.fly_mavsdk_velocity_example(0)
    finally:
        ts.Record = orig
    w = watch[0]
    assert not w.engaged
    assert w.max_deg < 0.6 * gb.FAULT_DEG  # 3.1 deg measured (seeds 0-4: 1.6-3.1): 30 deg tilts, 180 deg turns


@pytest.mark.parametrize("sensors", ["legacy", "calibrated"])
def test_the_papers_square_is_never_judged_off(sensors):
    sil = Sil(seed=2, position_profile="mocap", sensors=sensors)
    w = Watch(sil)
    square = Path(fc.__file__).resolve().parent / "scenarios" / "square.txt"
    scenario.run(sil, scenario.load(square), str(square), log=lambda line: None)
    assert not w.engaged
    assert w.max_deg < 0.6 * gb.FAULT_DEG  # 2.2 (legacy) and 3.1 deg (calibrated) measured
    assert w.max_deg > 0.0  # it was judged: in the air on valid fixes
