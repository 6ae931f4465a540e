"""ORBIT in lockstep SIL (seed 0, the default GPS profile): DO_ORBIT's parameters through the command interface,
as the MAVLink service passes them. The vehicle takes off to 10 m, is sent round a centre 15 m north and 5 m east
of it (radius 10 m clockwise at 2 m/s, facing the centre), then, without leaving the mode, round the same centre
counter-clockwise on 6 m at 1.5 m/s, its front along the circle.

Checked against the simulator's truth, from 10 s after reaching each circle: the radius error, the angular
speed about the centre (v / r, its sign the direction), the altitude and the heading. The comment beside each bound
is what seed 0 flies."""

from __future__ import annotations

import math

import pytest

from autopilot.core.messages import FlightMode
from autopilot.core.topics import T_ORBIT
from autopilot.runtime.sil import Sil

ALT_M = 10.0


def fly_circle(sil: Sil, center: tuple[float, float], seconds: float):
    """Until the mode reaches the circle, then 10 s to settle, then ``seconds`` of samples (t, distance, bearing,
    z, yaw) every 0.1 s."""
    mode = sil.vehicle.commander.mode
    assert sil.run_until(lambda: not mode.approaching, 30.0), "never reached the circle"
    sil.run_for(10.0)
    out = []
    for _ in range(round(seconds / 0.1)):
        sil.run_for(0.1)
        t = sil.truth
        dx, dy = t.x_m - center[0], t.y_m - center[1]
        out.append((sil.now_s, math.hypot(dx, dy), math.atan2(dy, dx), t.z_m, t.yaw_rad))
    return out


def angular_speed(samples) -> float:
    turned = sum(math.remainder(b[2] - a[2], 2 * math.pi) for a, b in zip(samples[:-1], samples[1:], strict=True))
    return turned / (samples[-1][0] - samples[0][0])


def heading_error_deg(samples, wanted) -> float:
    """The mean |heading - wanted(bearing)|."""
    errs = [abs(math.remainder(s[4] - wanted(s[2]), 2 * math.pi)) for s in samples]
    return math.degrees(sum(errs) / len(errs))


@pytest.fixture(scope="module")
def flight():
    sil = Sil(seed=0)
    c, cmd = sil.vehicle.commander, sil.vehicle.commands
    assert sil.run_until(lambda: c.prearm_check().ok, 20.0), c.prearm_check().reason
    assert cmd.arm().ok and cmd.takeoff(ALT_M).ok
    assert sil.run_until(lambda: c.mode.name is FlightMode.HOLD, 30.0)
    return sil


def test_clockwise_facing_the_centre(flight):
    sil = flight
    cmd, pos = sil.vehicle.commands, sil.vehicle.local_position
    center, z = (pos.x_m + 15.0, pos.y_m + 5.0), pos.z_m
    assert cmd.orbit(10.0, 2.0, 0, *center, z).ok
    assert sil.vehicle.commander.mode.name is FlightMode.ORBIT
    status = sil.bus.latest(T_ORBIT)
    assert (status.radius_m, status.x_m, status.y_m, status.z_m) == pytest.approx((10.0, *center, z))
    samples = fly_circle(sil, center, 30.0)
    radius_err = [abs(s[1] - 10.0) for s in samples]
    # Outside the circle by the velocity loop's lag behind a turning velocity (no acceleration feed-forward).
    assert sum(radius_err) / len(radius_err) < 0.3  # 0.20 m (seed 3: 0.21)
    assert max(radius_err) < 0.5  # 0.33 m
    assert angular_speed(samples) == pytest.approx(0.2, rel=0.03)  # 0.198 rad/s: clockwise, v / r
    assert max(abs(s[3] - z) for s in samples) < 0.2  # 0.01 m
    # Facing the centre; most of the error is the heading estimate's own (seed 3: 0.5 deg).
    assert heading_error_deg(samples, lambda bearing: bearing + math.pi) < 5.0  # 2.4 deg


def test_counter_clockwise_front_along_the_circle_after_a_change(flight):
    sil = flight
    cmd, status = sil.vehicle.commands, sil.bus.latest(T_ORBIT)
    center = (status.x_m, status.y_m)
    assert cmd.orbit(-6.0, 1.5, 3).ok  # centre and altitude kept: NaN
    status = sil.bus.latest(T_ORBIT)
    assert status.radius_m == -6.0 and (status.x_m, status.y_m) == pytest.approx(center)
    samples = fly_circle(sil, center, 30.0)
    radius_err = [abs(s[1] - 6.0) for s in samples]
    assert sum(radius_err) / len(radius_err) < 0.3  # 0.17 m (seed 3: 0.21)
    assert max(radius_err) < 0.5  # 0.33 m (seed 3: 0.40)
    assert angular_speed(samples) == pytest.approx(-0.25, rel=0.03)  # -0.246 rad/s: counter-clockwise, 1.5 / 6
    # Counter-clockwise the motion is (uy, -ux) from the centre's bearing: 90 degrees to its left.
    assert heading_error_deg(samples, lambda bearing: bearing - math.pi / 2) < 7.0  # 4.8 deg (seed 3: 0.3)
