"""Accuracy as a distribution over seeds (issue 11 item 6): every experiment on every seed, on a process pool.

``python -m tools.experiments --seeds 0:50 --out DIR [--workers N] [--robustness]`` flies the paper's five
experiments on each seed with the ``calibrated`` sensor grade (the datasheet chips after the product's own ground
calibrations: accelerometer six sides, level horizon, magnetometer, baro with a GNSS; see
``autopilot.runtime.sil.calibrate_on_the_ground``), for three configurations:

- ``mocap``: motion capture, the attitude filter as it flies by default (Madgwick fed the accelerometer minus
  the position estimate's acceleration, ``ATT_ACC_COMP = 1``): the must / goal table;
- ``mocap_plain``: the same with plain Madgwick (``ATT_ACC_COMP = 0``), reported beside it;
- ``gps``: the GPS profile (baro height), with its own limits on altitude and position hold.

``--robustness`` adds a table on ``--robustness-seeds``: airframes (mass +-15 %, the CG 2 cm off, one motor 5 %
weak), a 3 m/s wind with Dryden gusts, and an ATT_BETA sweep.

The calibration is the costly part of a run (about 4 s of CPU and 108 s of simulated time against about 1 s for
a flight). It runs once per seed and world (profile, wind, airframe), and each flight of that seed runs in a fork
of the calibrated process: it starts from exactly the state its own calibration would have left (the clock, the
board 108 s warmer, the random streams), so it is the same flight as calibrating before it, bit for bit (a test
checks). Storing only the calibration's parameters and flying a fresh vehicle is not the same: the gyro's
start-up calibration is then as fresh as the board, and seed 1's rate step reads 0.07 deg/s instead of 0.39.
Parameters of a configuration (ATT_ACC_COMP, ATT_BETA) are set after the calibration, as over MAVLink.

Writes ``DIR/results.json`` (per configuration and experiment: median, p95, worst, worst_seed, the paper's figure,
must and goal, how many runs failed), ``DIR/runs.csv`` (one row per run), ``DIR/results.md`` and one PNG of the
distributions per configuration.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import pickle
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from autopilot.sim.airframe import NOMINAL, Airframe
from tools.experiments import paper

GRADE = "calibrated"
WIND_NED = (0.0, 3.0, 0.0)  # 3 m/s toward the east, as the single-seed table's wind variant
ROOT = Path(__file__).resolve().parents[2]

# name: (unit, the paper's figure, must, goal). Must: beat the paper; goal: half the paper's figure (issue 11 item
# 6). The paper gives no figure for the square; its must / goal are ours (cross-track, as the single-seed table).
LIMITS = {
    "roll_rate_step": ("deg/s", 0.2, 0.2, 0.1),
    "roll_angle_step": ("deg", 0.35, 0.35, 0.17),
    "position_hold": ("m", 0.4, 0.4, 0.2),
    "altitude_hold": ("m", 0.05, 0.05, 0.025),
    "square_trajectory": ("m", math.nan, 0.5, 0.2),
}
# With GPS (1.5 m of horizontal and vertical wander, the baro for height) the paper's figures are out of reach;
# the limits are for the p95 of altitude and position hold.
GPS_MUST = {"altitude_hold": 0.5, "position_hold": 1.5}


@dataclass(frozen=True)
class Config:
    name: str
    label: str
    profile: str = "mocap"
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gusts: float = 0.0
    airframe: Airframe = NOMINAL
    params: dict = field(default_factory=dict)

    def setup(self, calibration: dict | None) -> paper.Setup:
        return paper.Setup(airframe=self.airframe, gusts=self.gusts, params=self.params, calibration=calibration)


MAIN = (
    Config("mocap", "mocap, Madgwick + acceleration compensation (ATT_ACC_COMP 1, the default)"),
    Config("mocap_plain", "mocap, plain Madgwick (ATT_ACC_COMP 0)", params={"ATT_ACC_COMP": 0}),
    Config("gps", "GPS profile (baro height), ATT_ACC_COMP 1", profile="gps"),
)
# ATT_BETA's range (0..0.1 rad/s, narrowed from 0..1 to what flies: at 0.3 the square failed on every seed, at 1
# nothing finished); the sweep spans it, log-spaced where the behaviour changes.
BETA_SWEEP = (0.0, 0.005, 0.015, 0.05, 0.1)
ROBUSTNESS = (
    Config("mass+15%", "mass +15 % (1.725 kg)", airframe=Airframe(mass_kg=1.725)),
    Config("mass-15%", "mass -15 % (1.275 kg)", airframe=Airframe(mass_kg=1.275)),
    Config("cg_2cm", "CG 2 cm forward", airframe=Airframe(cg_x_m=0.02)),
    Config("motor_weak", "front-right motor 5 % weak", airframe=Airframe(thrust=(1.0, 0.95, 1.0, 1.0))),
    Config("wind_gusts", "3 m/s wind with Dryden gusts", wind=WIND_NED, gusts=1.0),
    *(Config(f"beta_{b:g}", f"ATT_BETA {b:g}", params={"ATT_BETA": b}) for b in BETA_SWEEP),
)


def code_version() -> str:
    """A digest of everything a flight depends on (the flight stack, the simulator, the model, the experiments):
    a stored calibration is used only by the code that made it."""
    digest = hashlib.sha256()
    files = sorted([*(ROOT / "autopilot").rglob("*.py"), *(ROOT / "jsbsim_models").rglob("*.xml"),
                    *(ROOT / "tools" / "experiments").glob("*.py")])
    for f in files:
        digest.update(str(f.relative_to(ROOT)).encode())
        digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


def parse_seeds(text: str) -> list[int]:
    """``0:50`` (50 seeds, 0-49), ``3`` or ``0,4,7``."""
    try:
        if ":" in text:
            a, b = (int(x) for x in text.split(":"))
            seeds = list(range(a, b))
        else:
            seeds = [int(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"seeds: expected START:STOP or N,N,..., got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"seeds: expected a non-empty range of seeds >= 0, got {text!r}")
    return seeds


# --- runs ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """One seed's flights that share a ground calibration: the same world (profile, wind, airframe), any
    parameters of their own set after it."""

    seed: int
    flights: tuple[tuple[Config, str], ...]  # (configuration, experiment)


def _world(config: Config) -> tuple:
    return (config.profile, config.wind, config.gusts, config.airframe)


def calibrated_sil(seed: int, config: Config):
    """A vehicle of ``config``'s world on ``seed`` through the product's ground calibrations (``Sil`` with the
    calibrated grade runs them: about 108 s of simulated time, the board warming meanwhile)."""
    from autopilot.runtime.sil import Sil, profile_params

    return Sil(profile_params(config.profile), seed=seed, position_profile=config.profile, wind_ned_m_s=config.wind,
               sensors=GRADE, airframe=config.airframe, gusts=config.gusts)


def fly_on(sil, seed: int, config: Config, experiment: str) -> dict:
    """One experiment on this (calibrated) vehicle; a row of runs.csv. A flight that cannot finish is a row with
    its reason and an infinite error: it counts as the worst, never as missing."""
    start = time.process_time()
    row = {"config": config.name, "experiment": experiment, "seed": seed}
    try:
        setup = paper.Setup(params=config.params, sil=sil)
        flight = paper.EXPERIMENTS[experiment](seed=seed, profile=config.profile, wind=config.wind, sensors=GRADE,
                                               setup=setup)
        f = flight.figures
        row.update(error=f["steady_state_error"], failed="",
                   overshoot_pct=f.get("overshoot_pct", math.nan), rise_time_s=f.get("rise_time_s", math.nan),
                   settling_time_s=f.get("settling_time_s", math.nan))
        if experiment == "square_trajectory":
            row["all_points_passed"] = bool(f["all_points_passed"])
            if not f["all_points_passed"]:
                row["failed"] = "a point of the square was not passed"
                row["error"] = math.inf
    except Exception as e:  # noqa: BLE001 -- a failed flight is a result, with its reason
        row.update(error=math.inf, failed=f"{type(e).__name__}: {e}")
    row["cpu_s"] = round(time.process_time() - start, 2)
    return row


def fly_task(task: Task) -> list[dict]:
    """Calibrate once, then fly each of the task's flights in a fork of the calibrated process: every flight starts
    from exactly the state an inline calibration leaves (same clock, same warm board, same random streams), as if
    it had calibrated on its own, at the cost of one calibration."""
    rows = []
    start = time.process_time()
    try:
        sil = calibrated_sil(task.seed, task.flights[0][0])
    except Exception as e:  # noqa: BLE001
        return [{"config": c.name, "experiment": x, "seed": task.seed, "error": math.inf,
                 "failed": f"calibration: {type(e).__name__}: {e}", "cpu_s": 0.0} for c, x in task.flights]
    cal_cpu = round(time.process_time() - start, 2)
    for config, experiment in task.flights:
        rows.append(_in_fork(lambda c=config, x=experiment: fly_on(sil, task.seed, c, x)))
        rows[-1]["calibration_cpu_s"] = cal_cpu
    return rows


def _in_fork(work) -> dict:
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: fly, hand the row back, leave without running the parent's exit handlers
        code = 0
        try:
            os.close(read_fd)
            data = pickle.dumps(work())
            with os.fdopen(write_fd, "wb") as w:
                w.write(data)
        except BaseException:  # noqa: BLE001
            code = 1
        finally:
            os._exit(code)
    os.close(write_fd)
    with os.fdopen(read_fd, "rb") as r:
        data = r.read()
    _, status = os.waitpid(pid, 0)
    if not data:
        raise RuntimeError(f"a flight's process ended without a result (status {status})")
    return pickle.loads(data)


def plan_tasks(plan: list[tuple[str, Config, list[int]]], experiments: tuple[str, ...]) -> list[Task]:
    """One task per seed and world: the configurations that differ only by parameters share its calibration."""
    groups: dict[tuple, list[tuple[Config, str]]] = {}
    for _, config, seeds in plan:
        for seed in seeds:
            groups.setdefault((seed, _world(config)), []).extend((config, e) for e in experiments)
    return [Task(seed, tuple(flights)) for (seed, _), flights in groups.items()]


# --- statistics ----------------------------------------------------------------------------------------------


def summarise(rows: list[dict], experiment: str, limits: tuple[str, float, float, float]) -> dict:
    """median / p95 / worst over the seeds (numpy's linear percentile; a failed run is +inf)."""
    unit, ref, must, goal = limits
    rows = sorted((r for r in rows if r["experiment"] == experiment), key=lambda r: r["seed"])
    values = np.array([r["error"] for r in rows], dtype=float)
    out = {"unit": unit, "paper": ref, "must": must, "goal": goal, "runs": len(rows),
           "failed": sum(1 for r in rows if r["failed"])}
    if not rows:
        return out
    big = 1e300  # percentiles of +inf are NaN in numpy; a failure stays the largest value and is read back as inf
    finite = np.where(np.isfinite(values), values, big)

    def back(v: float) -> float:
        return math.inf if v >= big * 0.5 else float(v)

    worst = int(np.argmax(finite))
    out.update(median=back(np.percentile(finite, 50)), p95=back(np.percentile(finite, 95)),
               worst=back(finite[worst]), worst_seed=rows[worst]["seed"])
    out["p95_meets_must"] = bool(out["p95"] <= must) if not math.isnan(must) else None
    out["p95_meets_goal"] = bool(out["p95"] <= goal) if not math.isnan(goal) else None
    return out


def limits_for(config: Config, experiment: str) -> tuple[str, float, float, float]:
    unit, ref, must, goal = LIMITS[experiment]
    if config.profile == "gps":
        return unit, ref, GPS_MUST.get(experiment, math.nan), math.nan
    return unit, ref, must, goal


# --- plots ---------------------------------------------------------------------------------------------------


def plot_distributions(path: Path, config: Config, rows: list[dict], table: dict) -> None:
    """One panel per experiment in ``table``: the runs' errors, a 5-95 % box, the paper / must / goal / p95 lines."""
    from tools.experiments.report import plt  # Agg already chosen there

    names = list(table)
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 4.0), squeeze=False)
    try:
        for ax, name in zip(axes[0], names, strict=True):
            vals = [r["error"] for r in rows if r["experiment"] == name]
            finite = [v for v in vals if math.isfinite(v)]
            s = table[name]
            if finite:
                ax.boxplot(finite, whis=(5, 95), widths=0.5)
                jitter = np.random.default_rng(0).uniform(-0.15, 0.15, len(finite))
                ax.plot(1.0 + jitter, finite, "o", color="C0", alpha=0.5, markersize=3)
            for key, style in (("paper", "k--"), ("must", "r:"), ("goal", "g:")):
                v = s.get(key)
                if v is not None and math.isfinite(v):
                    ax.axhline(v, linestyle=style[1:], color=style[0], label=f"{key} {v:g}")
            if s.get("p95") is not None and math.isfinite(s["p95"]):
                ax.axhline(s["p95"], color="C1", label=f"p95 {s['p95']:.3g}")
            failed = len(vals) - len(finite)
            ax.set_title(name.replace("_", " ") + (f"\n({failed} failed)" if failed else ""), fontsize="small")
            ax.set_ylabel(s["unit"])
            ax.set_xticks([])
            ax.set_ylim(bottom=0.0)
            ax.legend(fontsize="x-small", loc="upper right")
            ax.grid(True, alpha=0.3)
        fig.suptitle(f"{config.label}: {len(set(r['seed'] for r in rows))} seeds, {GRADE} sensors")
        fig.tight_layout()
        fig.savefig(path, dpi=90)
    finally:
        plt.close(fig)


# --- the whole run -------------------------------------------------------------------------------------------


def _markdown(results: dict) -> str:
    from tools.experiments.report import markdown_table

    cols = ("experiment", "unit", "median", "p95", "worst", "worst_seed", "paper", "must", "goal", "failed",
            "p95_meets_must", "p95_meets_goal")
    parts = [f"# Accuracy over seeds {results['seeds_text']} ({results['grade']} sensors"
             f"{'' if results['complete'] else '; run not finished'})\n",
             f"`{results['command']}`, code version {results['code_version']}\n"]
    for section in ("configs", "robustness"):
        for name, table in results.get(section, {}).items():
            parts.append(f"\n## {table['label']} ({name}; seeds {table['seeds_text']})\n")
            parts.append(markdown_table(cols, [{"experiment": e, **s} for e, s in table["experiments"].items()]))
    return "\n".join(parts)


def run(out: Path, seeds: list[int], workers: int = 2, robustness: bool = False,
        robustness_seeds: list[int] | None = None, configs: tuple[Config, ...] = MAIN,
        experiments: tuple[str, ...] | None = None, command: str = "", say=print) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    experiments = tuple(experiments or paper.EXPERIMENTS)
    version = code_version()
    rob_seeds = list(robustness_seeds if robustness_seeds is not None else seeds[:8])
    plan: list[tuple[str, Config, list[int]]] = [("configs", c, seeds) for c in configs]
    if robustness:
        plan += [("robustness", c, rob_seeds) for c in ROBUSTNESS]
    started = time.perf_counter()
    # Seed by seed, so that a run stopped early has whole seeds: the results are written after every task.
    tasks = sorted(plan_tasks(plan, experiments), key=lambda t: t.seed)
    total = sum(len(t.flights) for t in tasks)
    rows: list[dict] = []
    meta = {"grade": GRADE, "code_version": version, "command": command,
            "calibration": "once per seed and world, each flight in a fork of the calibrated process",
            "percentile": "numpy linear interpolation over the seeds; a failed run counts as +inf"}
    results: dict = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for i, task_rows in enumerate(pool.map(fly_task, tasks, chunksize=1), 1):
            rows += task_rows
            for row in task_rows:
                if row["failed"]:
                    say(f"{row['config']} {row['experiment']} seed {row['seed']}: {row['failed']}")
            say(f"[{len(rows)}/{total}] seed {task_rows[0]['seed']} done ({time.perf_counter() - started:.0f} s)")
            meta["wall_s"] = round(time.perf_counter() - started)
            results = write_report(out, plan, rows, experiments, meta, complete=i == len(tasks),
                                   plots=i == len(tasks) or i % 10 == 0)
    return results


def write_report(out: Path, plan, rows: list[dict], experiments: tuple[str, ...], meta: dict, complete: bool,
                 plots: bool) -> dict:
    """results.json / results.md / runs.csv (and the plots) over the runs so far; each table says its seeds."""
    main_seeds = sorted({r["seed"] for r in rows if r["config"] == plan[0][1].name})
    results: dict = {**meta, "complete": complete, "seeds": main_seeds,
                     "seeds_text": _seeds_text(main_seeds)}
    for section, cfg, _ in plan:
        mine = [r for r in rows if r["config"] == cfg.name]
        done = sorted({r["seed"] for r in mine})
        table = {e: summarise(mine, e, limits_for(cfg, e)) for e in experiments}
        results.setdefault(section, {})[cfg.name] = {"label": cfg.label, "profile": cfg.profile, "seeds": done,
                                                      "seeds_text": _seeds_text(done), "experiments": table}
        if plots and mine:
            plot_distributions(out / f"distribution_{cfg.name}.png", cfg, mine, table)
    # The table at the top level: per experiment for the default configuration (mocap, compensated).
    results["experiments"] = results["configs"][plan[0][1].name]["experiments"]
    _write(out / "results.json", json.dumps(_json_safe(results), indent=2) + "\n")
    _write(out / "results.md", _markdown(results))
    fields = ["config", "experiment", "seed", "error", "failed", "overshoot_pct", "rise_time_s", "settling_time_s",
              "all_points_passed", "cpu_s", "calibration_cpu_s"]
    tmp = out / "runs.csv.tmp"
    with tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(sorted(rows, key=lambda r: (r["config"], r["experiment"], r["seed"])))
    os.replace(tmp, out / "runs.csv")
    return results


def _seeds_text(seeds: list[int]) -> str:
    if not seeds:
        return "none"
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else "inf"
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return _json_safe(v.item())
    return v


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
