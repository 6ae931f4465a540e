"""Per-call cost of our Madgwick against x-io's C library (imufusion) and the ``ahrs`` package.

Every filter is fed the same pre-built Python tuples (a tumbling motion at 250 Hz with noise) in the same
run; each timing is one pass over all samples, repeated, and the median pass is reported per call. The
loop itself costs something too; its row ("loop only") is measured the same way and is *not* subtracted.

imufusion's Ahrs is not Madgwick's filter (it is x-io's later complementary AHRS), but it is the same
author's C implementation of the same job, so it is the fair "how fast could this be" reference. It is set
up as close to ours as it allows: NED, gyro range and both rejections off, the start-up ramp skipped. It
takes deg/s and g, so its samples are converted beforehand, outside the timing.

    python -m tools.bench.bench_madgwick
"""

from __future__ import annotations

import math
import random
import statistics
import time

from autopilot.estimation.madgwick import Madgwick

N_SAMPLES = 4000
DT = 0.004


def _samples(n: int = N_SAMPLES) -> list[tuple[tuple[float, float, float], ...]]:
    """(gyro rad/s, accel m/s^2, mag gauss) tuples in FRD; the values only need to be plausible."""
    rng = random.Random(0)
    out = []
    for i in range(n):
        t = i * DT
        roll, pitch = 0.3 * math.sin(0.9 * t), 0.2 * math.cos(0.6 * t)
        gyro = (0.27 * math.cos(0.9 * t) + rng.gauss(0, 0.01), -0.12 * math.sin(0.6 * t) + rng.gauss(0, 0.01),
                0.1 + rng.gauss(0, 0.01))
        acc = (9.81 * math.sin(pitch) + rng.gauss(0, 0.1), -9.81 * math.sin(roll) * math.cos(pitch) + rng.gauss(0, 0.1),
               -9.81 * math.cos(roll) * math.cos(pitch) + rng.gauss(0, 0.1))
        mag = (0.2 + rng.gauss(0, 0.005), 0.05 * math.sin(t) + rng.gauss(0, 0.005), 0.45 + rng.gauss(0, 0.005))
        out.append((gyro, acc, mag))
    return out


def _time_pass(fn, data) -> float:
    t0 = time.perf_counter()
    fn(data)
    return (time.perf_counter() - t0) / len(data) * 1e6


def _candidates(beta: float = 0.1):
    """(name, function running one pass over the samples); each builds its filter once."""
    ours_imu = Madgwick(beta=beta)
    ours_imu.reset((1.0, 0.0, 0.0, 0.0))
    ours_marg = Madgwick(beta=beta, use_mag=True)
    ours_marg.reset((1.0, 0.0, 0.0, 0.0))

    def loop_only(data):
        for _g, _a, _m in data:
            pass

    def our_imu(data, u=ours_imu.update_imu):
        for g, a, _m in data:
            u(g[0], g[1], g[2], a[0], a[1], a[2], DT)

    def our_marg(data, u=ours_marg.update_marg):
        for g, a, m in data:
            u(g[0], g[1], g[2], a[0], a[1], a[2], m[0], m[1], m[2], DT)

    rows = [("loop only", loop_only, None), ("ours IMU (update_imu)", our_imu, None),
            ("ours MARG (update_marg)", our_marg, None)]

    try:
        import imufusion
    except ImportError:  # the benchmark still runs where the dev extra is not installed
        imufusion = None
    if imufusion is not None:
        fusion = imufusion.Ahrs()
        fusion.set_settings(imufusion.AhrsSettings(
            sample_rate=1.0 / DT, convention=imufusion.CONVENTION_NED, gain=0.5, gyroscope_range=0.0,
            acceleration_rejection=0.0, magnetic_rejection=0.0, rejection_timeout=0))
        fusion.skip_startup()
        to_deg = 180.0 / math.pi

        def fusion_units(data):
            return [(tuple(v * to_deg for v in g), tuple(v / 9.81 for v in a), m) for g, a, m in data]

        def fusion_imu(data, u=fusion.update_no_magnetometer):
            for g, a, _m in data:
                u(g, a)

        def fusion_marg(data, u=fusion.update):
            for g, a, m in data:
                u(g, a, m)

        rows += [("imufusion Ahrs.update_no_magnetometer", fusion_imu, fusion_units),
                 ("imufusion Ahrs.update", fusion_marg, fusion_units)]

    try:
        from ahrs.filters import Madgwick as AhrsMadgwick
    except ImportError:
        AhrsMadgwick = None
    if AhrsMadgwick is not None:
        import numpy as np

        theirs = AhrsMadgwick(gain=beta, Dt=DT)

        def ahrs_imu(data, u=theirs.updateIMU):
            q = np.array([1.0, 0.0, 0.0, 0.0])
            for g, a, _m in data:
                q = u(q, g, a)

        def ahrs_marg(data, u=theirs.updateMARG):
            q = np.array([1.0, 0.0, 0.0, 0.0])
            for g, a, m in data:
                q = u(q, g, a, m)

        rows += [("ahrs Madgwick.updateIMU", ahrs_imu, None), ("ahrs Madgwick.updateMARG", ahrs_marg, None)]
    return rows


def run(repeats: int = 7, n_samples: int = N_SAMPLES) -> list[tuple[str, float, float, int]]:
    """Rows (name, median us per call, fastest pass us per call, calls per pass).

    The passes of all filters are interleaved, so that a slow spell of the machine hits them alike.
    The ahrs package is ~100x slower, so it gets a tenth of the samples per pass.
    """
    data = _samples(n_samples)
    cands = _candidates()
    inputs = []
    for name, _fn, convert in cands:
        d = convert(data) if convert else data
        inputs.append(d[: max(50, len(d) // 10)] if name.startswith("ahrs") else d)
    times: list[list[float]] = [[] for _ in cands]
    for _ in range(repeats):
        for i, (_name, fn, _c) in enumerate(cands):
            times[i].append(_time_pass(fn, inputs[i]))
    return [(name, statistics.median(ts), min(ts), len(inputs[i]))
            for i, ((name, _f, _c), ts) in enumerate(zip(cands, times, strict=True))]


def main() -> None:
    rows = run()
    by_name = {r[0]: r[1] for r in rows}
    print(f"{'filter':40s} {'median us/call':>15s} {'best us/call':>13s} {'calls':>6s}")
    for name, med, best, n in rows:
        print(f"{name:40s} {med:15.3f} {best:13.3f} {n:6d}")
    imu, marg = by_name["ours IMU (update_imu)"], by_name["ours MARG (update_marg)"]
    for ref, ours, what in [("imufusion Ahrs.update_no_magnetometer", imu, "IMU"),
                            ("imufusion Ahrs.update", marg, "MARG")]:
        if ref in by_name:
            print(f"{what}: ours / imufusion = {ours / by_name[ref]:.2f}x (target <= 3x)")
    for ref, ours, what in [("ahrs Madgwick.updateIMU", imu, "IMU"), ("ahrs Madgwick.updateMARG", marg, "MARG")]:
        if ref in by_name:
            print(f"{what}: ahrs / ours = {by_name[ref] / ours:.0f}x faster (target >= 20x)")


if __name__ == "__main__":
    main()
