import pytest

from autopilot.control.mixer import Mixer
from autopilot.core.messages import MotorOutputs, TorqueSetpoint
from autopilot.core.motor_order import PX4_QUAD_X, from_px4_quad_x, px4_motor, to_px4_quad_x


def test_paper_order_to_px4_quad_x():
    m = MotorOutputs(3.0, 0.1, 0.2, 0.3, 0.4)  # FL, FR, RR, RL
    assert to_px4_quad_x(m) == (0.2, 0.4, 0.1, 0.3)  # FR, RL, FL, RR


def test_px4_quad_x_to_paper_order_keeps_the_timestamp():
    m = from_px4_quad_x([0.2, 0.4, 0.1, 0.3, 0.9, 0.9], 7.5)  # extra outputs (servos) are not motors
    assert m == MotorOutputs(7.5, 0.1, 0.2, 0.3, 0.4)


def test_round_trip_is_identity():
    m = MotorOutputs(1.0, 0.11, 0.22, 0.33, 0.44)
    assert from_px4_quad_x(to_px4_quad_x(m), 1.0) == m


def test_too_few_outputs_refused():
    with pytest.raises(ValueError, match="four"):
        from_px4_quad_x((0.1, 0.2, 0.3), 0.0)


def test_table_fields_follow_the_functions():
    m = MotorOutputs(0.0, 0.1, 0.2, 0.3, 0.4)
    assert tuple(getattr(m, field) for _pos, _spin, field in PX4_QUAD_X) == to_px4_quad_x(m)


def _px4_response(**torque) -> tuple[float, ...]:
    """Each PX4 output's change from hover for a small torque demand, through the real mixer."""
    mixer = Mixer(thr_mdl_fac=0.0)
    hover, _ = mixer.mix(TorqueSetpoint(0.0, 0.0, 0.0, 0.0, 0.5))
    moved, _ = mixer.mix(TorqueSetpoint(0.0, thrust=0.5, **{"roll": 0.0, "pitch": 0.0, "yaw": 0.0, **torque}))
    return tuple(b - a for a, b in zip(to_px4_quad_x(hover), to_px4_quad_x(moved), strict=True))


def test_table_spins_match_the_mixer():
    # Positive yaw (nose right) is the reaction to the counter-clockwise rotors speeding up.
    d = _px4_response(yaw=0.05)
    assert all((d[i] > 0) == (spin == "CCW") for i, (_pos, spin, _f) in enumerate(PX4_QUAD_X))


def test_table_positions_match_the_mixer():
    # Positive roll (right side down) needs more thrust on the left; positive pitch (nose up) at the front.
    roll, pitch = _px4_response(roll=0.05), _px4_response(pitch=0.05)
    for i, (position, _spin, _f) in enumerate(PX4_QUAD_X):
        assert (roll[i] > 0) == position.endswith("left")
        assert (pitch[i] > 0) == position.startswith("front")


def test_px4_motor_numbers_our_motors_as_px4_counts_them():
    # FL, FR, RR, RL -> PX4 quad-X outputs 2, 0, 3, 1, counted from 1 (MAV_CMD_INJECT_FAILURE, the failsafe messages)
    assert [px4_motor(i) for i in range(4)] == [3, 1, 4, 2]
    for i in range(4):  # the inverse of from_px4_quad_x: that output lands on our motor i
        outputs = [0.0] * 4
        outputs[px4_motor(i) - 1] = 1.0
        assert from_px4_quad_x(outputs, 0.0)[1 + i] == 1.0
