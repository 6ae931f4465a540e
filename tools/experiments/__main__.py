"""Reproduce the paper's figures 6-10: ``python -m tools.experiments --out DIR``.

Writes one PNG per experiment and ``results.json`` / ``results.md``: the default table (Madgwick in the
loop, mocap position, no wind) against the paper's figures and our thresholds, then the same
experiments with the GPS profile and with a 3 m/s steady wind.

With ``--attitude-estimator madgwick,mahony,vqf`` (or ``--attitude-controller euler,quat``, or any slot with
``--compare SLOT=A,B``) it instead flies those plug-ins side by side on the same seeds (``--seeds``) and writes
``comparison.md`` / ``comparison.json`` (``tools.experiments.compare``); the default run is unchanged.

``--seeds 0:50`` flies every experiment on every seed instead, with the calibrated sensors, on a process pool
(``--workers``), and writes the distributions (``tools/experiments/seeds.py``); ``--robustness`` adds airframe,
gust and ATT_BETA variations.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from autopilot.sim.sensors import DEFAULT_GRADE, SENSOR_GRADES
from tools.experiments import compare, paper
from tools.experiments.report import ResultRow, TimePanel, TrackPanel, plot_experiment, write_results

WIND_NED = (0.0, 3.0, 0.0)  # 3 m/s blowing toward the east


def _plot(flight: paper.Flight, path: Path, label: str) -> None:
    t, s = flight.t, flight.series
    name = flight.name
    if name in ("position_hold", "square_trajectory"):
        # Seed orientation: x east to the right, y north up.
        track = TrackPanel("track (seed frame)", s["y_truth"], s["x_truth"],
                           path_xy=None if "path" not in s else np.asarray(s["path"])[:, ::-1],
                           estimate_x=s["y_estimate"], estimate_y=s["x_estimate"], xlabel="x (east), m",
                           ylabel="y (north), m")
        panels = [track,
                  TimePanel("north", t, s["x_truth"], s["x_setpoint"], s["x_estimate"], "m"),
                  TimePanel("east", t, s["y_truth"], s["y_setpoint"], s["y_estimate"], "m"),
                  TimePanel("altitude", t, s["alt_truth"], None, None, "m")]
    else:
        unit = {"roll_rate_step": "deg/s", "roll_angle_step": "deg", "altitude_hold": "m"}[name]
        panels = [TimePanel(name.replace("_", " "), t, s["truth"], s["setpoint"], s["estimate"], unit)]
    plot_experiment(path, f"{name} ({label})", *panels)


def _row(flight: paper.Flight, with_targets: bool) -> ResultRow:
    unit, ref, must, goal = paper.TARGETS[flight.name]
    f = flight.figures
    row = ResultRow(
        flight.name, f["steady_state_error"], unit, paper=ref,
        must=must if with_targets else math.nan, goal=goal if with_targets else math.nan,
        overshoot_pct=f.get("overshoot_pct", math.nan), rise_time_s=f.get("rise_time_s", math.nan),
        settling_time_s=f.get("settling_time_s", math.nan), max_cross_track_m=f.get("max_cross_track_m", math.nan),
    )
    if flight.name == "square_trajectory":
        row.passed = bool(row.passed and f["all_points_passed"])
    return row


def run(out: Path, seed: int = 0, quiet: bool = False, sensors: str = DEFAULT_GRADE,
        variants: int = 3) -> list[ResultRow]:
    out.mkdir(parents=True, exist_ok=True)
    say = (lambda s: None) if quiet else (lambda s: print(s, flush=True))
    rows: list[ResultRow] = []
    extra: dict[str, list[dict]] = {}
    all_variants = [("mocap, no wind", "mocap", (0.0, 0.0, 0.0), ""),
                ("gps, no wind", "gps", (0.0, 0.0, 0.0), "_gps"),
                ("mocap, 3 m/s wind", "mocap", WIND_NED, "_wind")]
    for label, profile, wind, suffix in all_variants[:variants]:
        table = []
        for name, fly in paper.EXPERIMENTS.items():
            start = time.perf_counter()
            flight = fly(seed=seed, profile=profile, wind=wind, sensors=sensors)
            _plot(flight, out / f"{name}{suffix}.png", label)
            row = _row(flight, with_targets=not suffix)
            say(f"{label:18} {name:18} error {row.steady_state_error:.3f} {row.unit}"
                f"  ({time.perf_counter() - start:.1f} s)")
            if suffix:
                d = row.as_dict()
                for k in ("must", "goal", "pass"):
                    d.pop(k)
                if name == "square_trajectory":
                    d["all_points_passed"] = bool(flight.figures["all_points_passed"])
                table.append(d)
            else:
                rows.append(row)
                if name == "square_trajectory":
                    extra.setdefault("square trajectory details (mocap, no wind)", []).append(
                        {k: flight.figures[k] for k in ("max_cross_track_m", "rms_cross_track_m", "final_hold_error_m",
                                                        "mission_time_s", "all_points_passed")})
        if suffix:
            extra[f"{label} (no thresholds yet)"] = table
    md = write_results(out, rows, extra)
    say(f"wrote {md}")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.experiments", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="directory for the plots and results")
    parser.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    parser.add_argument("--sensors", choices=sorted(SENSOR_GRADES), default=DEFAULT_GRADE,
                        help=f"sensor grade (default {DEFAULT_GRADE})")
    parser.add_argument("--only", choices=("mocap", "all"), default="all",
                        help="mocap: the default table alone (no GPS and wind variants)")
    parser.add_argument("--attitude-estimator", metavar="A,B,...",
                        help="compare these attitude-estimator plug-ins (e.g. madgwick,mahony,vqf) instead")
    parser.add_argument("--attitude-controller", metavar="A,B,...",
                        help="compare these attitude-controller plug-ins (e.g. euler,quat) instead")
    parser.add_argument("--compare", metavar="SLOT=A,B,...", help="compare these plug-ins of any slot instead")
    parser.add_argument("--seeds", type=_seeds_arg, metavar="A:B",
                        help="accuracy as a distribution: every experiment on seeds A..B-1 (or N,N,...), calibrated "
                             "sensors; results.json holds median / p95 / worst per experiment. With a comparison: "
                             "the seeds it flies (default 0,1,2)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes for --seeds")
    parser.add_argument("--robustness", action="store_true",
                        help="with --seeds: airframe, gust and ATT_BETA variations on --robustness-seeds")
    parser.add_argument("--robustness-seeds", type=_seeds_arg, metavar="A:B",
                        help="seeds of the robustness table (default: the first 8 of --seeds)")
    parser.add_argument("--experiments",
                        help="a comma-separated subset of " + ",".join(paper.EXPERIMENTS) + " (default: all five; "
                             f"a comparison: {','.join(compare.DEFAULT_EXPERIMENTS)})")
    parser.add_argument("--configs", default="mocap,mocap_plain,gps",
                        help="with --seeds: which of mocap, mocap_plain, gps (default all three)")
    parser.add_argument("--profile", choices=("mocap", "gps"), default="mocap", help="a comparison's position profile")
    args = parser.parse_args(argv)
    asked = [(slot, text) for slot, text in (("attitude_estimator", args.attitude_estimator),
                                             ("attitude_controller", args.attitude_controller)) if text]
    if args.compare:
        slot, _, text = args.compare.partition("=")
        asked.append((slot.strip(), text))
    if asked:
        return _compare(parser, args, asked)
    if args.seeds is not None:
        return _distribution(args, argv)
    rows = run(args.out, args.seed, sensors=args.sensors, variants=1 if args.only == "mocap" else 3)
    failed = [r.experiment for r in rows if not r.passed]
    if failed:
        print(f"experiments: above the 'must' threshold: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _compare(parser, args, asked) -> int:
    from autopilot.core.slots import SLOTS, PluginError
    from autopilot.runtime.plugins import load

    seeds = args.seeds if args.seeds is not None else [0, 1, 2]
    experiments = [x.strip() for x in (args.experiments or ",".join(compare.DEFAULT_EXPERIMENTS)).split(",")
                   if x.strip()]
    unknown = [x for x in experiments if x not in paper.EXPERIMENTS]
    if unknown or not seeds:
        parser.error(f"unknown experiment {unknown[0]!r}" if unknown else "no seeds")
    for slot, text in asked:
        names = [x.strip() for x in text.split(",") if x.strip()]
        if slot not in SLOTS or not names:
            parser.error(f"no plug-in slot {slot!r} (slots: {', '.join(SLOTS)})" if slot not in SLOTS
                         else f"{slot}: no plug-in names")
        try:
            for name in names:
                load(slot, name)  # a bad name is refused before anything flies
        except PluginError as e:
            print(f"experiments: {e}", file=sys.stderr)
            return 2
        out = args.out if len(asked) == 1 else args.out / slot
        compare.compare(out, slot, names, seeds, experiments, args.profile, args.sensors)
    return 0


def _seeds_arg(text: str) -> list[int]:
    from tools.experiments.seeds import parse_seeds

    try:
        return parse_seeds(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _distribution(args, argv) -> int:
    from tools.experiments import seeds

    by_name = {c.name: c for c in seeds.MAIN}
    try:
        configs = tuple(by_name[n] for n in args.configs.split(","))
        experiments = None if not args.experiments else tuple(args.experiments.split(","))
        if experiments and (bad := [e for e in experiments if e not in paper.EXPERIMENTS]):
            raise KeyError(bad[0])
    except KeyError as e:
        print(f"python -m tools.experiments: unknown name {e.args[0]!r}", file=sys.stderr)
        return 2
    command = "python -m tools.experiments " + " ".join(argv if argv is not None else sys.argv[1:])
    results = seeds.run(args.out, args.seeds, workers=max(1, args.workers), robustness=args.robustness,
                        robustness_seeds=args.robustness_seeds, configs=configs,
                        experiments=experiments, command=command)
    print(f"wrote {args.out / 'results.json'}, {args.out / 'results.md'}, {args.out / 'runs.csv'}")
    for name, s in results["experiments"].items():
        print(f"{name:18} median {s['median']:.3g} p95 {s['p95']:.3g} worst {s['worst']:.3g} (seed {s['worst_seed']})"
              f"  paper {s['paper']:g} must {s['must']:g} goal {s['goal']:g}")
    missed = [n for n, s in results["experiments"].items() if s["p95_meets_must"] is False]
    if missed:
        print(f"experiments: p95 above the 'must' threshold: {', '.join(missed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
