"""The simulated LiPo: current from the motor commands, coulomb counting, voltage sag, and in SIL."""

from __future__ import annotations

import pytest

from autopilot.core.messages import MotorOutputs
from autopilot.runtime.sil import Sil
from autopilot.sim.battery import LipoBattery, cell_ocv_v


def motors(u: float) -> MotorOutputs:
    return MotorOutputs(0.0, u, u, u, u)


def test_a_full_pack_at_rest_reads_4_2_v_per_cell_less_the_idle_sag():
    b = LipoBattery(cells=4, internal_resistance_ohm=0.02, idle_current_a=0.5)
    s = b.state()
    assert s.remaining == 1.0 and s.consumed_mah == 0.0
    assert s.voltage_v == pytest.approx(4 * 4.2 - 0.5 * 0.02)
    assert LipoBattery(cells=3).state().voltage_v < s.voltage_v


def test_current_goes_as_the_cube_of_the_motor_command():
    b = LipoBattery(full_current_a=40.0, idle_current_a=0.5)
    b.update(0.0, motors(1.0), 0.0)
    assert b.current_a == pytest.approx(40.5)
    b.update(0.0, motors(0.5), 0.0)
    assert b.current_a == pytest.approx(0.5 + 40.0 / 8)
    b.update(0.0, MotorOutputs(0.0, 1.0, 0.0, 0.0, 0.0), 0.0)  # one motor alone draws a quarter
    assert b.current_a == pytest.approx(0.5 + 10.0)
    b.update(0.0, motors(1.7), 0.0)  # commands are clamped to 0..1
    assert b.current_a == pytest.approx(40.5)


def test_charge_is_counted_in_mah():
    b = LipoBattery(capacity_mah=5000.0, full_current_a=9.5, idle_current_a=0.5)
    for _ in range(360):
        b.update(0.0, motors(1.0), 1.0)  # 10 A for 360 s = 1 Ah
    assert b.consumed_mah == pytest.approx(1000.0)
    assert b.remaining == pytest.approx(0.8)


def test_voltage_sags_by_i_r_under_load_and_falls_as_the_pack_drains():
    b = LipoBattery(internal_resistance_ohm=0.03, full_current_a=30.0, idle_current_a=0.0)
    b.update(0.0, motors(0.0), 0.0)
    at_rest = b.voltage_v
    b.update(0.0, motors(1.0), 0.0)
    assert at_rest - b.voltage_v == pytest.approx(30.0 * 0.03)
    readings = []
    for _ in range(24):  # 30 A for 30 s is 1/20 of 5000 mAh: empty after 20
        b.update(0.0, motors(1.0), 30.0)
        readings.append(b.voltage_v)
    assert all(a > c for a, c in zip(readings[:20], readings[1:20], strict=False))
    assert readings[20:] == [readings[19]] * 4
    assert b.remaining == 0.0 and b.consumed_mah > b.capacity_mah  # over-drained: clamped at empty


def test_the_cell_curve_is_monotonic_between_3_3_and_4_2_v():
    values = [cell_ocv_v(i / 100) for i in range(101)]
    assert values[0] == 3.3 and values[-1] == 4.2
    assert all(a < c for a, c in zip(values, values[1:], strict=False))
    assert cell_ocv_v(-1.0) == 3.3 and cell_ocv_v(2.0) == 4.2


def test_initial_charge_and_reset():
    b = LipoBattery(capacity_mah=4000.0, charge=0.5)
    assert b.remaining == pytest.approx(0.5) and b.consumed_mah == pytest.approx(2000.0)
    b.update(1.0, motors(1.0), 10.0)
    assert b.remaining < 0.5
    b.reset()
    assert b.remaining == pytest.approx(0.5)


@pytest.mark.parametrize("kwargs", [dict(cells=0), dict(capacity_mah=0.0), dict(internal_resistance_ohm=-1.0),
                                    dict(full_current_a=-1.0)])
def test_bad_configuration_is_refused(kwargs):
    with pytest.raises(ValueError):
        LipoBattery(**kwargs)


def test_in_sil_the_hover_draws_what_a_1_5_kg_quad_draws():
    sil = Sil(seed=0)
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    idle = sil.battery.state()
    assert idle.current_a == pytest.approx(sil.battery.idle_current_a)  # disarmed: motors stopped
    assert c.arm().ok and c.takeoff(2.0).ok
    sil.run_for(8.0)
    hover = sil.battery.state()
    # ~190 W for 1.5 kg on 4S: 10-16 A, and the pack sags under it.
    assert 10.0 < hover.current_a < 16.0
    assert hover.voltage_v < idle.voltage_v - hover.current_a * sil.battery.r_ohm * 0.9
    assert hover.consumed_mah > idle.consumed_mah + 8.0 * 10.0 / 3.6 * 0.9
