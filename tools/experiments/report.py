"""Plots and result tables for the experiments that reproduce the paper's figures 6-10.

``plot_experiment`` draws one PNG per experiment from panels: ``TimePanel`` (setpoint, truth and
estimate against time) and ``TrackPanel`` (a top-down track against the path, for the square).
``write_results`` writes ``results.json`` (the rows), ``results_tables.json`` (the extra tables) and
``results.md`` (all of them as Markdown tables).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; no display on a CI box or a Pi
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

EXPERIMENTS = ("roll_rate_step", "roll_angle_step", "position_hold", "square_trajectory", "altitude_hold")

COLUMNS = (
    "experiment",
    "steady_state_error",
    "unit",
    "paper",
    "must",
    "goal",
    "overshoot_pct",
    "rise_time_s",
    "settling_time_s",
    "max_cross_track_m",
    "pass",
)


# --- plots -----------------------------------------------------------------------------------------


@dataclass
class TimePanel:
    """One quantity against time. Arrays of equal length; ``None`` leaves a line out."""

    title: str
    t: Any
    truth: Any
    setpoint: Any = None
    estimate: Any = None
    ylabel: str = ""


@dataclass
class TrackPanel:
    """A top-down view: the track (x, y) and the path it should follow (vertices, start included).

    Drawn as the seed's figures are, x to the right and y up; pass north/east or convert before.
    """

    title: str
    x: Any
    y: Any
    path_xy: Any = None
    estimate_x: Any = None
    estimate_y: Any = None
    xlabel: str = "x, m"
    ylabel: str = "y, m"


def plot_experiment(path_png: str | os.PathLike, title: str, *panels: TimePanel | TrackPanel) -> Path:
    """Draw the panels (two columns when there are several) into ``path_png``; returns the path."""
    if not panels:
        raise ValueError("plot_experiment needs at least one panel")
    ncols = 1 if len(panels) == 1 else 2
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.0 * ncols, 4.0 * nrows), squeeze=False)
    try:
        for ax, panel in zip(axes.flat, panels, strict=False):
            if isinstance(panel, TrackPanel):
                _draw_track(ax, panel)
            else:
                _draw_time(ax, panel)
        for ax in list(axes.flat)[len(panels) :]:
            ax.set_visible(False)
        fig.suptitle(title)
        fig.tight_layout()
        path = Path(path_png)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=100)
    finally:
        plt.close(fig)
    return path


def _draw_time(ax, p: TimePanel) -> None:
    if p.setpoint is not None:
        ax.plot(p.t, np.broadcast_to(np.asarray(p.setpoint, dtype=float), np.shape(p.t)), "k--", label="setpoint")
    ax.plot(p.t, p.truth, "C0", label="truth")
    if p.estimate is not None:
        ax.plot(p.t, p.estimate, "C1", alpha=0.8, label="estimate")
    ax.set_title(p.title)
    ax.set_xlabel("t, s")
    ax.set_ylabel(p.ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")


def _draw_track(ax, p: TrackPanel) -> None:
    if p.path_xy is not None:
        path = np.asarray(p.path_xy, dtype=float)
        ax.plot(path[:, 0], path[:, 1], "k--o", markersize=4, label="path")
    ax.plot(p.x, p.y, "C0", label="truth")
    if p.estimate_x is not None and p.estimate_y is not None:
        ax.plot(p.estimate_x, p.estimate_y, "C1", alpha=0.8, label="estimate")
    ax.set_title(p.title)
    ax.set_xlabel(p.xlabel)
    ax.set_ylabel(p.ylabel)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")


# --- tables ----------------------------------------------------------------------------------------


@dataclass
class ResultRow:
    """One experiment's figures. ``paper``: the paper's reported accuracy; ``must``: the limit that
    passes; ``goal``: what we aim for; all in ``unit``. ``passed`` None: steady_state_error <= must."""

    experiment: str
    steady_state_error: float
    unit: str
    paper: float = math.nan
    must: float = math.nan
    goal: float = math.nan
    overshoot_pct: float = math.nan
    rise_time_s: float = math.nan
    settling_time_s: float = math.nan
    max_cross_track_m: float = math.nan
    passed: bool | None = field(default=None)

    def __post_init__(self) -> None:
        if self.experiment not in EXPERIMENTS:
            raise ValueError(f"unknown experiment {self.experiment!r}; one of {', '.join(EXPERIMENTS)}")
        if self.passed is None:
            self.passed = bool(self.steady_state_error <= self.must)  # NaN on either side fails

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["pass"] = d.pop("passed")
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ResultRow:
        d = dict(d)
        if "pass" in d:
            d["passed"] = d.pop("pass")
        return cls(**d)


def _json_safe(v: Any) -> Any:
    """JSON has no NaN or infinity: write null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return _json_safe(v.item())
    if isinstance(v, Mapping):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    return v


def _cell(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, (bool, np.bool_)):
        return "PASS" if v else "FAIL"
    if isinstance(v, (float, np.floating)):
        return "—" if math.isnan(v) else f"{float(v):.3g}"
    return str(v).replace("|", "\\|")


def markdown_table(columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(_cell(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_results(
    out_dir: str | os.PathLike,
    rows: Sequence[ResultRow | Mapping[str, Any]],
    extra_tables: Mapping[str, Sequence[Mapping[str, Any]]] | None = None,
) -> Path:
    """Write results.json, results_tables.json and results.md into ``out_dir``; returns the .md path.

    ``extra_tables``: title -> rows (dicts); a table's columns are its rows' keys in first-seen order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result_rows = [r if isinstance(r, ResultRow) else ResultRow.from_dict(r) for r in rows]
    dicts = [r.as_dict() for r in result_rows]
    extra = dict(extra_tables or {})
    _write_atomic(out / "results.json", json.dumps(_json_safe(dicts), indent=2) + "\n")
    _write_atomic(out / "results_tables.json", json.dumps(_json_safe(extra), indent=2) + "\n")
    parts = ["# Results\n", markdown_table(COLUMNS, dicts)]
    for title, table_rows in extra.items():
        columns: list[str] = []
        for r in table_rows:
            columns += [k for k in r if k not in columns]
        parts += [f"\n## {title}\n", markdown_table(columns, table_rows) if columns else "(no rows)\n"]
    md = out / "results.md"
    _write_atomic(md, "\n".join(parts))
    return md


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
