"""The benchmark table: ``python -m tools.bench [--quick] [--repeats N] [--sections 1,3,9] [--json FILE]``.

Ten measurements, each repeated but the last; the table gives the median over the repeats and the best repeat:

1. one control step of the flight stack (``Vehicle.step`` without the simulator's sensor models) while
   hovering in SIL, all ticks and those where the position controller is due (target median <= 20 us);
2. the Madgwick filter against imufusion and ahrs (``tools.bench.bench_madgwick``);
3. SIL speed: the shipped square scenario flown as ``autopilot sil --speed max --scenario`` flies it (the
   command's own construction and defaults, flight log on), next to JSBSim alone measured in the same run, and
   the ratio of the two;
4. the split of a SIL tick: JSBSim, sensor models, ``Vehicle.step``, the rest.
5. one frame of ``mavgcs watch`` (``tools.bench.bench_view``), 80x24 and 200x60.
6. the hardware drivers per sample on the register models, the loop rate left on a Pi 3 (``bench_drivers``).
7. HIL on loopback: the step round trip and the largest lockstep rate, simulator and autopilot as two processes
   (``bench_hil``).
8. the flight log: write cost per tick, size per minute of flight, download over loopback (``bench_logs``).
9. a vehicle at real time: ``autopilot sil`` hovering after a take-off from a ground station, process CPU and
   wake-ups a second, beside the same hover flown lockstep (CPU per simulated second) and the ratio of the two, one
   repeat of each interleaved (``bench_hover_cpu``; at most 5 repeats).
10. section 3's two figures in instructions under callgrind, a tick of the square's mission laps and of JSBSim
   alone, and their ratio: what the machine's load does not move (``bench_instructions``; valgrind; one run, ~2 min).

The table is Markdown, on stdout; progress goes to stderr. ``--json FILE`` also writes it as JSON (``to_json``:
every row with its figures and unit, the headline figures under ``summary``, the command, the machine, the
commit). ``--sections`` runs only some of the measurements. Nothing here asserts a speed: the figures are for
reading (tests never time anything).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

from autopilot.runtime.sil import Sil
from tools.bench import (
    bench_drivers,
    bench_hil,
    bench_hover_cpu,
    bench_instructions,
    bench_logs,
    bench_madgwick,
    bench_sil,
    bench_view,
)

US = 1e-3  # microseconds per nanosecond
SECTIONS = tuple(str(i) for i in range(1, 11))
JSON_SCHEMA = "pyquad-bench/1"
ROOT = Path(__file__).resolve().parents[2]


class Row:
    def __init__(self, section: str, name: str, median: float, best: float, unit: str, note: str = "",
                 digits: int = 2, key: str = "") -> None:
        self.section, self.name, self.median, self.best, self.unit, self.note = section, name, median, best, unit, note
        self.digits = digits
        self.key = key  # a headline figure's name in the JSON's summary ("" for the others)

    def cells(self) -> list[str]:
        f = f"{{:.{self.digits}f}}"
        return [self.section, self.name, f.format(self.median), f.format(self.best), self.unit, self.note]


def _percentile(values, q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def _over_runs(per_run: list[float], higher_is_better: bool = False) -> tuple[float, float]:
    return statistics.median(per_run), (max if higher_is_better else min)(per_run)


def control_step_rows(runs: list[bench_sil.HoverRun], timer_ns: float) -> list[Row]:
    def stat(select, reduce=statistics.median):
        per_run = []
        for r in runs:
            values = [v for v, due, fused in zip(r.vehicle_ns, r.position_due, r.fused, strict=True)
                      if select(due, fused)]
            per_run.append(reduce(values) * US)
        return _over_runs(per_run)

    r0 = runs[0]
    due_ticks = [fused for due, fused in zip(r0.position_due, r0.fused, strict=True) if due]
    divider = round(len(r0.position_due) / max(1, len(due_ticks)))
    fused_share = 100.0 * sum(due_ticks) / max(1, len(due_ticks))
    return [
        Row("1", "Vehicle.step, every tick (hover, HOLD)", *stat(lambda due, fused: True), "us/call",
            "target <= 20 us", key="vehicle_step_median_us"),
        Row("1", f"Vehicle.step, position controller due (1 tick in {divider})", *stat(lambda due, fused: due),
            "us/call", f"{fused_share:.0f} % of these ticks also fuse a position fix / baro sample"),
        Row("1", "Vehicle.step, IMU (+mag) only, no position controller",
            *stat(lambda due, fused: not due and not fused), "us/call",
            "estimator + commander + attitude/rate cascade + mixer"),
        Row("1", "Vehicle.step, 99th percentile, every tick",
            *stat(lambda due, fused: True, lambda v: _percentile(v, 0.99)), "us/call", "GC and cache misses live here"),
        Row("1", "perf_counter_ns pair (inside every figure, not subtracted)", timer_ns * US, timer_ns * US, "us"),
    ]


def madgwick_rows(rows) -> list[Row]:
    out = [Row("2", f"{name} ({n} calls/pass)", med, best, "us/call", digits=3) for name, med, best, n in rows]
    by = {name: (med, best) for name, med, best, _n in rows}
    ours = {"IMU": by.get("ours IMU (update_imu)"), "MARG": by.get("ours MARG (update_marg)")}
    for what, ref in (("IMU", "imufusion Ahrs.update_no_magnetometer"), ("MARG", "imufusion Ahrs.update")):
        if ref in by and ours[what]:
            out.append(Row("2", f"ours / imufusion, {what}", ours[what][0] / by[ref][0], ours[what][1] / by[ref][1],
                           "x", "target <= 3x (C reference)"))
    for what, ref in (("IMU", "ahrs Madgwick.updateIMU"), ("MARG", "ahrs Madgwick.updateMARG")):
        if ref in by and ours[what]:
            out.append(Row("2", f"ahrs / ours, {what}", by[ref][0] / ours[what][0], by[ref][1] / ours[what][1], "x",
                           "how many times faster than ahrs; target >= 20x", digits=1))
    return out


def speed_rows(runs: list[bench_sil.SpeedRun], laps: int) -> list[Row]:
    r0 = runs[0]
    sil = _over_runs([r.sil_rtf for r in runs], higher_is_better=True)
    jsb = _over_runs([r.jsbsim_rtf for r in runs], higher_is_better=True)
    ratio = _over_runs([r.sil_rtf / r.jsbsim_rtf for r in runs], higher_is_better=True)
    what = f"square.txt, square flown {laps}x at the default cruise, {r0.sim_s:.1f} s simulated, {r0.ticks} ticks"
    return [
        Row("3", f"SIL as `autopilot sil --speed max --scenario` runs it: {what}", *sil, "x real time",
            "the CLI's build and defaults (GPS, datasheet sensors), flight log on; CPU time; construction not timed", 1,
            key="sil_rtf"),
        Row("3", "JSBSimQuad.step alone, hover commands held, same ticks, same run", *jsb, "x real time",
            "4 physics steps (1 kHz) per 4 ms tick", 1, key="jsbsim_rtf"),
        Row("3", "SIL speed / JSBSim-alone speed", *ratio, "",
            "share of the SIL's time that is physics; must >= 0.35, goal >= 0.5", 3, key="sil_over_jsbsim"),
    ]


def split_rows(runs: list[bench_sil.HoverRun]) -> list[Row]:
    def mean_us(values) -> float:
        return statistics.fmean(values) * US

    parts = {
        "JSBSim step (JSBSimQuad.step)": [mean_us(r.jsbsim_ns) for r in runs],
        "sensor models (SensorSuite.sample)": [mean_us(r.sensors_ns) for r in runs],
        "Vehicle.step (flight stack)": [mean_us(r.vehicle_ns) for r in runs],
    }
    whole = [mean_us(r.tick_ns) for r in runs]
    rest = [w - sum(p[i] for p in parts.values()) for i, w in enumerate(whole)]
    rows = [Row("4", name, *_over_runs(v), "us/tick", "mean per tick") for name, v in parts.items()]
    rows.append(Row("4", "rest (services, truth publish, clock, wrapper overhead)", *_over_runs(rest), "us/tick",
                    "mean per tick"))
    rows.append(Row("4", "whole Sil.step", *_over_runs(whole), "us/tick", "mean per tick, hover"))
    return rows


def _number(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None  # JSON has no NaN


def _commit() -> str | None:
    """The checked-out commit, with ``-dirty`` if the work tree has changes; None outside a git checkout."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("-dirty" if dirty else "")


def machine_info() -> dict:
    cpu_model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu_model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "system": platform.system(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_model": cpu_model or platform.processor() or None,
        "cpu_count": os.cpu_count(),
        # Other work on the machine skews every figure: what the load was when the run ended.
        "load_average_1m": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }


def to_json(rows: list[Row], *, argv: list[str], repeats: int, quick: bool, duration_s: float,
            load_at_start: float | None = None) -> dict:
    """The table as a JSON document: schema ``pyquad-bench/1``."""
    machine = machine_info()
    machine["load_average_1m_at_start"] = load_at_start
    return {
        "schema": JSON_SCHEMA,
        "command": " ".join(["python", "-m", "tools.bench", *argv]),
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "commit": _commit(),
        "machine": machine,
        "repeats": repeats,
        "quick": quick,
        "duration_s": round(duration_s, 1),
        "rows": [{"section": r.section, "name": r.name, "median": _number(r.median), "best": _number(r.best),
                  "unit": r.unit, "note": r.note, "key": r.key or None} for r in rows],
        "summary": {r.key: {"median": _number(r.median), "best": _number(r.best), "unit": r.unit}
                    for r in rows if r.key},
    }


def markdown(rows: list[Row]) -> str:
    header = ["#", "measurement", "median", "best run", "unit", "note"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---", "---", "--:", "--:", "---", "---"]) + "|"]
    lines += ["| " + " | ".join(r.cells()) + " |" for r in rows]
    return "\n".join(lines)


def _sections(text: str) -> set[str]:
    chosen = {part.strip() for part in text.split(",") if part.strip()}
    if not chosen or not chosen <= set(SECTIONS):
        raise argparse.ArgumentTypeError(f"sections are numbers 1 to 10, comma-separated, not {text!r}")
    return chosen


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m tools.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer and shorter repeats (~15 s)")
    parser.add_argument("--repeats", type=int, help="repeats of every measurement (default 7, quick 3)")
    parser.add_argument("--sections", type=_sections, default=set(SECTIONS),
                        help="which measurements, e.g. 1,3,9 (default all)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the table as JSON to FILE")
    args = parser.parse_args(argv)
    quick, want = args.quick, args.sections
    repeats = args.repeats or (3 if quick else 7)
    if repeats < 1:
        parser.error("--repeats must be at least 1")
    hover_ticks = 500 if quick else 2500
    laps = 1 if quick else 5  # ~60 s simulated: take-off, 5 laps of the 4 m square at 2 m/s, landing
    flight_repeats = min(repeats, 2 if quick else 5)

    def progress(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    t0 = time.perf_counter()
    rows: list[Row] = []
    hover = None
    if want & {"1", "4"}:
        progress(f"1, 4: hover in SIL, {repeats} x {hover_ticks} ticks ...")
        hover = bench_sil.hover_costs(repeats, hover_ticks)
    if "1" in want:
        rows += control_step_rows(hover, bench_sil.timer_pair_ns())
    if "2" in want:
        progress(f"2: Madgwick, {repeats} passes ...")
        rows += madgwick_rows(bench_madgwick.run(repeats=repeats,
                                                 n_samples=1000 if quick else bench_madgwick.N_SAMPLES))
    if "3" in want:
        progress(f"3: square flight x{laps} as the CLI flies it, and JSBSim alone, {flight_repeats} repeats ...")
        rows += speed_rows(bench_sil.square_flight(flight_repeats, laps), laps)
    if "4" in want:
        rows += split_rows(hover)
    if "5" in want:
        rows += [Row("5", *row, digits=0) for row in bench_view.run(repeats)]  # mavgcs watch: one frame
    if "6" in want:
        rows += [Row("6", *row) for row in bench_drivers.rows(repeats)]  # hardware drivers, the Pi 3 estimate
    if "7" in want:
        rows += [Row("7", *row) for row in bench_hil.rows(repeats, quick)]  # HIL: round trip, lockstep rate
    if "8" in want:
        rows += [Row("8", *row) for row in bench_logs.rows(repeats, quick)]  # flight log: cost, size, download
    if "9" in want:
        hover_repeats = min(repeats, 5)  # ~50 s each: the live hover, then the same hover lockstep
        progress(f"9: hover CPU at 1x (autopilot sil + a pymavlink ground station), then lockstep, "
                 f"{hover_repeats} repeats ...")
        hover_s = 8.0 if quick else 20.0
        paced, lockstep = [], []
        for _ in range(hover_repeats):  # interleaved, so a busy spell of the machine hits both
            paced.append(bench_hover_cpu.hover_cpu(hover_s))
            lockstep.append(bench_hover_cpu.lockstep_cpu(hover_s))
        rows.append(Row("9", "autopilot sil at 1x, hovering, one GCS link: process CPU",
                        *_over_runs([100.0 * p.share for p in paced]), "% of a core",
                        "paced loop batches its due ticks between packets; must <= 10 %, goal <= 5 %",
                        1, key="hover_cpu_percent"))
        rows.append(Row("9", "its wake-ups (voluntary context switches)",
                        *_over_runs([p.wakeups_per_s for p in paced]), "per s",
                        f"one a batch of {1e3 * Sil.PACE_BATCH_S:.0f} ms ({1 / Sil.PACE_BATCH_S:.1f}/s), one a packet",
                        0))
        rows.append(Row("9", "the same hover lockstep (the CLI's vehicle, one GCS link)",
                        *_over_runs([100.0 * x for x in lockstep]), "% of a core per sim s",
                        "the ticks' own cost: what 1x would cost if waking were free", 2))
        rows.append(Row("9", "paced / lockstep, same repeat", *_over_runs(
            [p.share / x for p, x in zip(paced, lockstep, strict=True)]), "ratio",
            "what waking in real time adds (cold caches, a clocked-down CPU after each sleep)", 2,
            key="hover_paced_over_lockstep"))
    if "10" in want:
        progress("10: instructions (callgrind): the square and JSBSim alone, two processes each, ~2 min ...")
        rows += [Row("10", *row, digits=3 if row[3] == "" else 1,
                     key="sil_over_jsbsim_instructions" if row[3] == "" else "")
                 for row in bench_instructions.rows()]
    duration_s = time.perf_counter() - t0
    today = datetime.date.today().isoformat()
    cpu = platform.processor() or platform.machine()
    print(f"Benchmarks {today}, Python {platform.python_version()}, {cpu}, {platform.system()}; "
          f"median of {repeats} repeats ({flight_repeats} for the flights){', --quick' if quick else ''}; "
          f"the whole run took {duration_s:.0f} s; load average (1 min) {load_before:.2f} at the start, "
          f"{os.getloadavg()[0] if hasattr(os, 'getloadavg') else math.nan:.2f} at the end.\n")
    print(markdown(rows))
    if args.json is not None:
        doc = to_json(rows, argv=argv, repeats=repeats, quick=quick, duration_s=duration_s,
                      load_at_start=None if math.isnan(load_before) else load_before)
        args.json.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        progress(f"JSON: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
