"""The control step alone: estimator + cascade + mixer, the pure classes without the wiring.

``Vehicle.step`` also runs the commander, the modes and the bus; this measures the part the issue's
20 us budget names. Inputs are recorded from a SIL hover (so the filters see real sensor data), then
replayed through fresh instances built exactly as ``Vehicle`` builds them, timing each tick.
"""

from __future__ import annotations

import statistics
import time

from autopilot.core.messages import FlightMode
from autopilot.estimation.linear_accel import remove_acceleration
from autopilot.runtime.sil import Sil
from autopilot.vehicle import Vehicle


class _NoSource:
    def read(self, now_s):
        raise RuntimeError("replay only")


class _NoSink:
    def write(self, motors) -> None:
        pass


def record(seconds: float = 10.0, seed: int = 0) -> tuple[list, Vehicle]:
    """(readings, trajectory setpoint) per tick from a hover in HOLD, and the vehicle that flew it."""
    sil = Sil(seed=seed)
    c = sil.vehicle.commander
    sil.run_until(lambda: c.prearm_check().ok, 10.0)
    c.arm()
    c.takeoff(2.5)
    sil.run_until(lambda: c.mode.name is FlightMode.HOLD, 20.0)
    sil.run_for(2.0)
    ticks = []
    source = sil.sensors

    class Tap:
        def read(self, now_s):
            r = source.read(now_s)
            ticks.append([r, None])
            return r

    sil.vehicle.source = Tap()
    sil.services.append(lambda now_s: ticks and ticks[-1].__setitem__(1, sil.vehicle.trajectory_sp))
    sil.run_for(seconds)
    return [t for t in ticks if t[1] is not None], sil.vehicle


def replay(ticks, flown: Vehicle) -> list[float]:
    """Nanoseconds per tick of estimator + cascade + mixer over the recorded inputs."""
    v = Vehicle(flown.p, _NoSource(), _NoSink())
    f, est = v.attitude_filter, v.position_estimator
    f.reset(flown.attitude_filter.quaternion)
    v.gyro_cal.bias, v.gyro_cal.done = flown.gyro_cal.bias, True
    att_c, rate_c, pos_c, alt_c, mixer = v.attitude_control, v.rate_control, v.position_control, \
        v.altitude_control, v.mixer
    divider, dt = v.pos_divider, 1.0 / v.loop_hz
    bx, by, bz = v.gyro_cal.bias
    lp = None
    tilt = (0.0, 0.0)
    sat = None
    out = []
    clock = time.perf_counter_ns
    from autopilot.core.messages import AttitudeSetpoint

    for k, (r, traj) in enumerate(ticks):
        start = clock()
        imu = r.imu
        gx, gy, gz = imu.gyro_x - bx, imu.gyro_y - by, imu.gyro_z - bz
        ax, ay, az = imu.accel_x, imu.accel_y, imu.accel_z
        if lp is not None:
            ax, ay, az = remove_acceleration(ax, ay, az, f.quaternion, (lp.ax_m_s2, lp.ay_m_s2, lp.az_m_s2))
        if r.mag is not None:
            f.update_marg(gx, gy, gz, ax, ay, az, r.mag.x_ga, r.mag.y_ga, r.mag.z_ga, dt)
        else:
            f.update_imu(gx, gy, gz, ax, ay, az, dt)
        att = f.estimate(imu.timestamp_s, gx, gy, gz)
        est.predict(imu.timestamp_s, imu.accel_x, imu.accel_y, imu.accel_z, (att.qw, att.qx, att.qy, att.qz), dt)
        if r.position is not None:
            est.fuse_position(r.position, imu.timestamp_s)
        if r.baro is not None:
            est.fuse_baro(r.baro, imu.timestamp_s)
        lp = est.output(imu.timestamp_s)
        thrust = alt_c.update(traj.z_m, lp.z_m, lp.vz_m_s, dt, traj.vz_m_s, att.roll_rad, att.pitch_rad)
        if k % divider == 0:
            tilt = pos_c.update(traj, lp, att.yaw_rad, dt * divider)
        att_sp = AttitudeSetpoint(imu.timestamp_s, tilt[0], tilt[1], traj.yaw_rad, 0.0, thrust)
        rate_sp = att_c.update(att_sp, att)
        torque = rate_c.update(rate_sp, att.rollspeed_rad_s, att.pitchspeed_rad_s, att.yawspeed_rad_s, dt, sat)
        motors, sat = mixer.mix(torque)
        out.append(clock() - start)
    return out


def run(repeats: int = 5, seconds: float = 10.0) -> dict[str, list[float]]:
    """Per repeat: median and mean microseconds per tick."""
    ticks, flown = record(seconds)
    medians, means = [], []
    for _ in range(repeats):
        ns = replay(ticks, flown)
        medians.append(statistics.median(ns) / 1000.0)
        means.append(statistics.fmean(ns) / 1000.0)
    return {"median_us": medians, "mean_us": means}


if __name__ == "__main__":
    result = run()
    print(f"estimator + cascade + mixer: median {statistics.median(result['median_us']):.2f} us per tick, "
          f"mean {statistics.median(result['mean_us']):.2f} us (position fixes fused inside)")
