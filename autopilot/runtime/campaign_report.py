"""A campaign's outputs from its rows: ``runs.csv``, ``runs.parquet`` (pyarrow, if installed), ``report.md`` and its
PNG plots (matplotlib, if installed). Every file is written to a temporary file, fsynced and renamed.

The report: outcomes, success (completed and not crashed) per value of each varied factor, each metric's
distribution, the medians per factor value, the worst runs with their inputs (seed included: replay one with
``autopilot campaign replay SPEC --run K``), and the runs that failed or crashed with their first error line.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from autopilot.core.params import atomic_write_bytes, atomic_write_text
from autopilot.runtime.campaign_spec import Row, Spec, factor_value

if TYPE_CHECKING:
    from matplotlib.figure import Figure


# The metrics the report looks at, with the unit they are shown in (angles in degrees, for people).
SHOWN = (("track_xy_rms_m", "m", 1.0), ("track_xy_max_m", "m", 1.0), ("track_z_max_m", "m", 1.0),
         ("pos_est_err_max_m", "m", 1.0), ("att_est_err_rms_rad", "deg", 180.0 / math.pi),
         ("att_est_err_max_rad", "deg", 180.0 / math.pi), ("max_tilt_rad", "deg", 180.0 / math.pi),
         ("sim_time_s", "s", 1.0), ("wall_time_s", "s", 1.0), ("cpu_time_s", "s", 1.0))
WORST_BY = "track_xy_max_m"
WORST_COUNT = 5


def write_csv(spec: Spec, rows: list[Row], path: Path) -> Path:
    names = [c for c, _ in spec.columns()]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(names)
    for row in rows:
        # repr of a float reads back as the same float: the CSV holds the journal's numbers exactly.
        writer.writerow([repr(v) if isinstance(v, float) else v for v in (row[c] for c in names)])
    atomic_write_text(path, out.getvalue())
    return path


def write_parquet(spec: Spec, rows: list[Row], path: Path) -> Path | None:
    """None when pyarrow is not installed (``pip install -e '.[campaign]'``)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    types = {"int": pa.int64(), "float": pa.float64(), "string": pa.string(), "bool": pa.bool_()}
    schema = pa.schema([(c, types[t]) for c, t in spec.columns()])
    table = pa.Table.from_pylist([{c: r[c] for c in schema.names} for r in rows], schema=schema)
    buffer = pa.BufferOutputStream()
    pq.write_table(table, buffer)
    atomic_write_bytes(path, buffer.getvalue().to_pybytes())
    return path


def success(row: Row) -> bool:
    return row["outcome"] == "completed" and not row["vehicle_crashed"]


def _finite(values: Iterable[object]) -> list[float]:
    return sorted(v for v in values if isinstance(v, (int, float)) and math.isfinite(v))


def _quantile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return math.nan
    i = q * (len(sorted_values) - 1)
    lo = math.floor(i)
    hi = min(lo + 1, len(sorted_values) - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (i - lo)


def _values(rows: list[Row], key: str) -> list[Any]:
    """The values a factor takes in the rows, in a stable order."""
    return sorted({factor_value(r, key) for r in rows}, key=lambda v: (str(type(v)), v))


def _fmt(v: object) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    if isinstance(v, float):
        return "—" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _table(header: list[str], body: list[list[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in body]
    return lines


def write_report(spec: Spec, rows: list[Row], out_dir: Path, parquet_written: bool = True) -> list[Path]:
    varied = [c for c in spec.varied if c != "seed"]
    n = len(rows)
    counts = {o: sum(r["outcome"] == o for r in rows) for o in ("completed", "failed", "crashed")}
    crashed = sum(bool(r["vehicle_crashed"]) for r in rows)
    good = sum(success(r) for r in rows)
    lines = [f"# Campaign {spec.name}", "",
             f"Spec `{spec.path}` ({spec.sample}), {n} runs: {counts['completed']} completed, {counts['failed']} "
             f"failed, {counts['crashed']} crashed (an exception); {crashed} with the vehicle crashed. "
             f"Success (completed, not crashed): {good}/{n} = {100.0 * good / n if n else 0:.1f} %.", ""]
    if not parquet_written:
        lines += ["runs.parquet not written: pyarrow is not installed (pip install -e '.[campaign]').", ""]
    lines += ["## Success per factor", ""]
    if varied:
        body = []
        for c in varied:
            for value in _values(rows, c):
                these = [r for r in rows if factor_value(r, c) == value]
                ok = sum(success(r) for r in these)
                body.append([c, value, len(these), f"{100.0 * ok / len(these):.1f} %"])
        lines += _table(["factor", "value", "runs", "success"], body)
    else:
        lines.append("No factor but the seed varies.")
    lines += ["", "## Metrics (completed runs)", ""]
    done = [r for r in rows if r["outcome"] == "completed"]
    body = []
    for name, unit, k in SHOWN:
        vs = _finite(r[name] * k for r in done)
        body.append([f"{name} ({unit})", len(vs), _quantile(vs, 0.5), _quantile(vs, 0.95), vs[-1] if vs else math.nan])
    lines += _table(["metric", "runs", "median", "p95", "max"], body)
    if varied:
        lines += ["", "## Medians per factor value (completed runs)", ""]
        shown = SHOWN[:-2]
        body = []
        for c in varied:
            for value in _values(rows, c):
                these = [r for r in done if factor_value(r, c) == value]
                body.append([c, value, *(_quantile(_finite(r[m] * k for r in these), 0.5) for m, _, k in shown)])
        lines += _table(["factor", "value", *(f"{m} ({u})" for m, u, _ in shown)], body)
    lines += ["", f"## Worst runs by {WORST_BY}", ""]
    worst = sorted((r for r in done if math.isfinite(r[WORST_BY])), key=lambda r: -r[WORST_BY])[:WORST_COUNT]
    inputs = ["seed", *varied]
    lines += _table(["run", *inputs, WORST_BY, "failsafes", "vehicle crashed"],
                    [[r["run"], *(factor_value(r, c) for c in inputs), r[WORST_BY], r["failsafes"],
                      r["vehicle_crashed"]] for r in worst])
    lines += ["", "Replay one with its flight log: `autopilot campaign replay SPEC --run K`.", ""]
    bad = [r for r in rows if r["outcome"] != "completed"]
    if bad:
        lines += ["## Runs that did not complete", ""]
        lines += _table(["run", *inputs, "outcome", "error (last line)"],
                        [[r["run"], *(factor_value(r, c) for c in inputs), r["outcome"],
                          (r["error"].strip().splitlines() or [""])[-1].replace("|", "/")] for r in bad])
        lines.append("")
    written = []
    plots = _plots(spec, rows, varied, worst, out_dir)
    if plots is None:
        lines += ["Plots not drawn: matplotlib is not installed (pip install -e '.[gcs]').", ""]
    else:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in plots] + [""]
        written += plots
    report = out_dir / "report.md"
    atomic_write_text(report, "\n".join(lines))
    return [report, *written]


def _plots(spec: Spec, rows: list[Row], varied: list[str], worst: list[Row], out_dir: Path) -> list[Path] | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    out = []
    done = [r for r in rows if r["outcome"] == "completed"]

    def save(fig: Figure, name: str) -> None:
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=90)
        plt.close(fig)
        atomic_write_bytes(out_dir / name, buffer.getvalue())
        out.append(out_dir / name)

    shown = SHOWN[:-2]
    fig, axes = plt.subplots(2, 4, figsize=(14, 6))
    for ax, (name, unit, k) in zip(axes.flat, shown, strict=False):
        if varied:  # one histogram per value of the first varied factor, overlaid
            c = varied[0]
            for value in _values(rows, c):
                ax.hist(_finite(r[name] * k for r in done if factor_value(r, c) == value), bins=20, alpha=0.5,
                        label=_fmt(value))
            ax.legend(fontsize=7, title=c, title_fontsize=7)
        else:
            ax.hist(_finite(r[name] * k for r in done), bins=20)
        ax.set_title(f"{name} ({unit})", fontsize=9)
    fig.suptitle(f"{spec.name}: metric distributions over {len(done)} completed runs")
    fig.tight_layout()
    save(fig, "metrics.png")

    if varied:
        fig, axes = plt.subplots(1, len(varied), figsize=(4 * len(varied), 3.5), squeeze=False)
        for ax, c in zip(axes.flat, varied, strict=True):
            values = _values(rows, c)
            rates = [100.0 * sum(success(r) for r in rows if factor_value(r, c) == v)
                     / max(1, sum(factor_value(r, c) == v for r in rows)) for v in values]
            ax.bar([_fmt(v) for v in values], rates)
            ax.set_ylim(0, 105)
            ax.set_ylabel("success (%)")
            ax.set_title(c, fontsize=9)
        fig.tight_layout()
        save(fig, "success_by_factor.png")

    if worst:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        labels = [f"run {r['run']}\nseed {r['seed']}" for r in worst]
        ax.bar(labels, [r[WORST_BY] for r in worst])
        ax.set_ylabel(f"{WORST_BY}")
        ax.set_title(f"worst {len(worst)} runs by {WORST_BY}", fontsize=9)
        fig.tight_layout()
        save(fig, "worst_runs.png")
    return out
