"""Campaigns: the runs of a spec (``autopilot.runtime.campaign_spec``) flown in lockstep SIL on a process pool or on
Ray, one row per run, journaled so that a killed campaign resumes where it stopped.

    spec = load_spec("examples/campaign_beta.toml", sil_keywords=SIL_KEYWORDS)
    rows = run_campaign(spec, Path("out"), workers=2)          # or executor="ray", ray_address=None (a local Ray)

Each run builds its own ``Sil`` from its inputs (``campaign_spec.sil_keywords``, the one mapping), flies the
scenario with the scenario runner, and measures what the bus shows while it flies (``Meter``): a run is a pure
function of its inputs, so the same row comes out of a pool worker, a Ray worker on another machine, or
``replay`` (all but the machine's ``wall_time_s`` and ``cpu_time_s``). A run that raises is a row with outcome
``crashed`` and the traceback.

The journal (``DIR/journal.jsonl``) is append-only: a header line (the spec's digest, so another spec's journal is
never resumed), then one JSON row per finished run, each written, flushed and fsynced before the next is taken.
A kill can cut only the last line; it is dropped at the next start (the journal rewritten atomically without it)
and that run is flown again. The outputs (``runs.csv``, ``runs.parquet``, ``report.md``, the plots) are made
from the journal at the end, each written to a temporary file, fsynced and renamed.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import math
import os
import struct
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from autopilot.core.params import atomic_write_text
from autopilot.core.topics import (
    T_ANNOUNCEMENT,
    T_ATTITUDE,
    T_LOCAL_POSITION,
    T_MISSION_ITEM_REACHED,
    T_STATUS,
    T_TRAJECTORY_SP,
    T_TRUTH,
)
from autopilot.runtime import scenario
from autopilot.runtime.campaign_spec import (
    MACHINE_COLUMNS,
    METRICS,
    Row,
    Run,
    Spec,
    SpecError,
    airframe_of,
    sil_keywords,
)
from autopilot.runtime.sil import Sil, profile_params

if TYPE_CHECKING:
    from autopilot.core.messages import Announcement, AttitudeEstimate, LocalPosition, TrajectorySetpoint, VehicleTruth

SIL_KEYWORDS = tuple(inspect.signature(Sil).parameters)
JOURNAL = "journal.jsonl"
CRASH_TOUCHDOWN_M_S = 3.0  # a drop from 0.46 m: what a small quad's legs take (tools/fault_campaign.py's bound)
_TRUTH_STRUCT = struct.Struct("<20d?")  # every field of a VehicleTruth, as tools/trajectory_hash packs it
ON_SIDE_RAD = math.radians(60.0)  # on the ground tilted more than this: on its side, not on its legs


class Meter:
    """The run's metrics, measured from the bus as the vehicle publishes: each estimate and setpoint is compared
    with the simulator's truth of the same tick (the physics step comes after the vehicle's step)."""

    def __init__(self, sil: Sil) -> None:
        self.sil = sil
        self.n_track = self.sum_xy2 = self.max_xy = self.sum_z2 = self.max_z = 0.0
        self.n_z = 0
        self.max_pos_est = 0.0
        self.n_att = 0
        self.sum_att2 = self.max_att = self.max_tilt = 0.0
        self.target_times: list[float] = []
        self.failsafes: list[str] = []
        self.touchdown = math.nan
        self.on_side = False
        self._was_on_ground = True
        self.truth_hash = hashlib.sha256()
        bus = sil.bus
        self.bus = bus
        bus.subscribe(T_ATTITUDE, self._attitude)
        bus.subscribe(T_LOCAL_POSITION, self._position)
        bus.subscribe(T_TRAJECTORY_SP, self._setpoint)
        bus.subscribe(T_ANNOUNCEMENT, self._announcement)
        bus.subscribe(T_MISSION_ITEM_REACHED, lambda m: self.target_times.append(m.timestamp_s))
        bus.subscribe(T_TRUTH, self._truth)

    def _airborne(self) -> bool:
        s = self.bus.latest(T_STATUS)
        return s is not None and s.armed and not s.landed

    def _attitude(self, a: AttitudeEstimate) -> None:
        t = self.sil.truth
        tilt = math.acos(max(-1.0, min(1.0, math.cos(t.roll_rad) * math.cos(t.pitch_rad))))
        if tilt > self.max_tilt:
            self.max_tilt = tilt
        if not self._airborne():
            return
        # The angle of the rotation from the estimate to the truth: 2 acos |<q_est, q_true>|.
        dot = abs(a.qw * t.qw + a.qx * t.qx + a.qy * t.qy + a.qz * t.qz)
        err = 2.0 * math.acos(min(1.0, dot))
        self.n_att += 1
        self.sum_att2 += err * err
        if err > self.max_att:
            self.max_att = err

    def _position(self, p: LocalPosition) -> None:
        if not self._airborne():
            return
        t = self.sil.truth
        err = math.sqrt((p.x_m - t.x_m) ** 2 + (p.y_m - t.y_m) ** 2 + (p.z_m - t.z_m) ** 2)
        if err > self.max_pos_est:
            self.max_pos_est = err

    def _setpoint(self, sp: TrajectorySetpoint) -> None:
        if not self._airborne():
            return
        t = self.sil.truth
        if not (math.isnan(sp.x_m) or math.isnan(sp.y_m)):
            d2 = (t.x_m - sp.x_m) ** 2 + (t.y_m - sp.y_m) ** 2
            self.n_track += 1
            self.sum_xy2 += d2
            self.max_xy = max(self.max_xy, math.sqrt(d2))
        if not math.isnan(sp.z_m):
            dz = abs(t.z_m - sp.z_m)
            self.n_z += 1
            self.sum_z2 += dz * dz
            self.max_z = max(self.max_z, dz)

    def _announcement(self, a: Announcement) -> None:
        if a.text.startswith("Failsafe"):
            self.failsafes.append(a.text)

    def _truth(self, t: VehicleTruth) -> None:
        self.truth_hash.update(_TRUTH_STRUCT.pack(*t))
        if t.on_ground and not self._was_on_ground:
            v = math.sqrt(t.vx_m_s ** 2 + t.vy_m_s ** 2 + t.vz_m_s ** 2)
            self.touchdown = v if math.isnan(self.touchdown) else max(self.touchdown, v)
        if t.on_ground and math.acos(max(-1.0, min(1.0, math.cos(t.roll_rad) * math.cos(t.pitch_rad)))) > ON_SIDE_RAD:
            self.on_side = True
        self._was_on_ground = t.on_ground

    def metrics(self) -> Row:
        def rms(total: float, n: float) -> float:
            return math.sqrt(total / n) if n else math.nan

        def most(value: float, n: float) -> float:
            return value if n else math.nan

        return {
            "track_xy_rms_m": rms(self.sum_xy2, self.n_track), "track_xy_max_m": most(self.max_xy, self.n_track),
            "track_z_rms_m": rms(self.sum_z2, self.n_z), "track_z_max_m": most(self.max_z, self.n_z),
            "pos_est_err_max_m": most(self.max_pos_est, self.n_att),
            "att_est_err_rms_rad": rms(self.sum_att2, self.n_att),
            "att_est_err_max_rad": most(self.max_att, self.n_att),
            "max_tilt_rad": self.max_tilt,
            "targets_reached": len(self.target_times), "target_times_s": json.dumps(self.target_times),
            "failsafes": len(self.failsafes), "failsafe_texts": json.dumps(self.failsafes),
            "touchdown_max_m_s": self.touchdown,
            "vehicle_crashed": bool(self.touchdown > CRASH_TOUCHDOWN_M_S or self.on_side),
            "sim_time_s": self.sil.now_s,
            "truth_sha256": self.truth_hash.hexdigest(),
        }


def build_sil(run: Run) -> Sil:
    """The run's simulator, from its inputs through ``sil_keywords`` (the one mapping)."""
    kwargs, values = sil_keywords(run.values)
    if "airframe" in kwargs:
        kwargs["airframe"] = airframe_of(kwargs["airframe"])
    params = profile_params(kwargs["position_profile"])
    if values:
        params.set_many(values)
    return Sil(params, **kwargs)


def _fly(run: Run, log_dir: Path | None = None) -> Row:
    sil = build_sil(run)
    meter = Meter(sil)
    log = None
    if log_dir is not None:
        from autopilot.runtime.assemble import flight_logger

        log = flight_logger(sil, log_dir)
    name = str(run.values["scenario"])
    try:
        scenario.run(sil, scenario.parse(run.scenario_text, name), name)
        outcome, error = "completed", ""
    except scenario.ScenarioError as e:
        outcome, error = "failed", str(e)
    finally:
        if log is not None:
            log.close()
    return {"outcome": outcome, "error": error, **meter.metrics()}


def fly_row(run: Run, log_dir: Path | None = None) -> Row:
    """One run's row; never raises: an exception is the outcome ``crashed`` with its traceback."""
    start, cpu_start = time.perf_counter(), time.process_time()
    try:
        result = _fly(run, log_dir)
    except Exception:
        result = {"outcome": "crashed", "error": traceback.format_exc()}
    row = {"run": run.index, **run.values}
    for column, kind in _METRIC_TYPES.items():
        row[column] = result.get(column, _EMPTY[kind])
    row["wall_time_s"] = time.perf_counter() - start
    row["cpu_time_s"] = time.process_time() - cpu_start
    return row


_METRIC_TYPES = dict(METRICS)
_EMPTY = {"float": math.nan, "int": 0, "string": "", "bool": False}


# --- the journal ---------------------------------------------------------------------------------------------


class Journal:
    """``DIR/journal.jsonl``: the header, then one row per finished run, fsynced one by one."""

    def __init__(self, out_dir: Path, spec: Spec) -> None:
        self.path = out_dir / JOURNAL
        self.rows: dict[int, Row] = {}
        header = {"campaign": spec.name, "spec_sha256": spec.digest, "runs": len(spec.runs)}
        out_dir.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            text = self.path.read_text()
            lines = text.split("\n")
            whole, cut = lines[:-1], lines[-1]  # a kill mid-write leaves a last line without its newline
            try:
                first = json.loads(whole[0]) if whole else None
            except json.JSONDecodeError:
                first = None
            if first is None or first.get("spec_sha256") != spec.digest:
                raise SpecError(f"{out_dir}: holds another campaign ({first.get('campaign') if first else '?'}); "
                                f"give a new --out, or remove {self.path}")
            for line in whole[1:]:
                row = json.loads(line)
                self.rows[row["run"]] = row
            if cut:
                atomic_write_text(self.path, "\n".join(whole) + "\n")
        else:
            atomic_write_text(self.path, json.dumps(header) + "\n")
        self._file = open(self.path, "a")  # noqa: SIM115  (held open for the campaign; closed by close())

    def append(self, row: Row) -> None:
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows[row["run"]] = row

    def close(self) -> None:
        self._file.close()


# --- executors -----------------------------------------------------------------------------------------------


def _exit_with_parent(parent_pid: int, every_s: float = 1.0) -> None:
    """A pool worker's initializer: end the worker when the campaign's process is gone (a kill -9 leaves the
    workers of a process pool waiting for work forever otherwise)."""
    import threading

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(every_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def pool_map(runs: list[Run], workers: int, mp_context: str = "spawn") -> Iterator[Row]:
    """Rows as runs finish, at most ``workers`` runs in flight (so a kill loses at most that many). A worker that
    dies (a segfault, the OOM killer) makes crashed rows of the runs in flight and a new pool flies the rest."""
    import concurrent.futures as cf
    import multiprocessing
    from concurrent.futures.process import BrokenProcessPool

    todo = list(reversed(runs))
    while todo:
        with cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(mp_context),
                                    initializer=_exit_with_parent, initargs=(os.getpid(),)) as pool:
            flying: dict[cf.Future[Row], Run] = {}
            try:
                while todo or flying:
                    while todo and len(flying) < workers:
                        run = todo.pop()
                        flying[pool.submit(fly_row, run)] = run
                    done, _ = cf.wait(flying, return_when=cf.FIRST_COMPLETED)
                    for future in done:
                        row = future.result()  # a dead worker raises here, its run still in flight
                        del flying[future]
                        yield row
            except BrokenProcessPool as e:
                for run in flying.values():
                    yield fly_row_failed(run, f"the worker process died: {e}")


def fly_row_failed(run: Run, why: str) -> Row:
    row = {"run": run.index, **run.values}
    row.update({c: _EMPTY[k] for c, k in _METRIC_TYPES.items()})
    row.update(outcome="crashed", error=why, wall_time_s=math.nan, cpu_time_s=math.nan)
    return row


def ray_map(runs: list[Run], workers: int | None, address: str | None) -> Iterator[Row]:
    """Rows as runs finish on Ray: the cluster at ``address`` ("auto", "ray://host:10001"), or a local Ray of
    ``workers`` CPUs. Each run is a task of one CPU; the nodes need pyquad installed (``pip install
    pyquad-autopilot[sim]``); the scenario's text travels with the run."""
    try:
        import ray
    except ImportError:
        raise SpecError("--ray needs Ray: pip install -e '.[campaign]'") from None
    if address is not None:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(fly_row)
        flying = {remote.remote(run): run for run in runs}
        while flying:
            (done,), _ = ray.wait(list(flying), num_returns=1)
            run = flying.pop(done)
            try:
                row = ray.get(done)
            except ray.exceptions.RayError as e:  # the task's worker or node died (after Ray's own retries)
                row = fly_row_failed(run, f"the Ray task failed: {type(e).__name__}: {e}")
            yield row
    finally:
        ray.shutdown()


# --- the campaign --------------------------------------------------------------------------------------------


class Progress:
    """A progress bar on stderr: runs done, their rate and the ETA (a line per update when not a terminal)."""

    def __init__(self, total: int, done: int, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.start = clock()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.show()

    def add(self, row: Row) -> None:
        self.done += 1
        self.show(row)

    def show(self, row: Row | None = None) -> None:
        elapsed = self.clock() - self.start
        new = self.done - self.start_done
        rate = new / elapsed if elapsed > 0 and new else math.nan
        eta = (self.total - self.done) / rate if rate > 0 else math.nan
        width = 30
        filled = int(width * self.done / self.total) if self.total else width
        bar = "#" * filled + "." * (width - filled)
        last = f"  run {row['run']} {row['outcome']}" if row is not None else ""
        text = (f"[{bar}] {self.done}/{self.total} runs  {rate:.2f} runs/s  ETA {_duration(eta)}{last}"
                if new else f"[{bar}] {self.done}/{self.total} runs")
        self.stream.write(("\r" + text + "\033[K") if self.tty else text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--"
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def default_workers() -> int:
    """Every core this process may run on (a container's or a taskset's, not the machine's)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def run_campaign(spec: Spec, out_dir: Path, workers: int | None = None, executor: str = "pool",
                 ray_address: str | None = None, progress: TextIO | None = None,
                 mp_context: str = "spawn") -> list[Row]:
    """Fly the runs the journal in ``out_dir`` does not have yet, then write the outputs; returns every row, by
    run index. ``executor``: "pool" (a process pool of ``workers``, default every core) or "ray"."""
    workers = workers or default_workers()
    journal = Journal(out_dir, spec)
    try:
        todo = [r for r in spec.runs if r.index not in journal.rows]
        bar = Progress(len(spec.runs), len(spec.runs) - len(todo), progress)
        if todo:
            rows: Iterable[Row] = (ray_map(todo, None if ray_address else workers, ray_address)
                                    if executor == "ray" else pool_map(todo, workers, mp_context))
            for row in rows:
                journal.append(row)
                bar.add(row)
        bar.close()
    finally:
        journal.close()
    rows = [journal.rows[r.index] for r in spec.runs]
    write_outputs(spec, rows, out_dir)
    return rows


def write_outputs(spec: Spec, rows: list[Row], out_dir: Path) -> list[Path]:
    """runs.csv, runs.parquet (if pyarrow is there), report.md and its plots; each atomically."""
    from autopilot.runtime.campaign_report import write_csv, write_parquet, write_report

    written = [write_csv(spec, rows, out_dir / "runs.csv")]
    parquet = write_parquet(spec, rows, out_dir / "runs.parquet")
    if parquet is not None:
        written.append(parquet)
    written.extend(write_report(spec, rows, out_dir, parquet_written=parquet is not None))
    return written


def replay(spec: Spec, index: int, out_dir: Path) -> tuple[Row, Path]:
    """Fly run ``index`` again with its flight log in ``out_dir/replay-<index>/log``; (its row, the log folder)."""
    if not 0 <= index < len(spec.runs):
        raise SpecError(f"{spec.path}: run {index} does not exist (the campaign has runs 0..{len(spec.runs) - 1})")
    log_dir = out_dir / f"replay-{index}" / "log"
    return fly_row(spec.runs[index], log_dir), log_dir


def same_row(a: Row, b: Row) -> list[str]:
    """The columns in which two rows of the same run differ, the machine's times aside (NaN equals NaN)."""
    diff = []
    for key in a.keys() | b.keys():
        if key in MACHINE_COLUMNS:
            continue
        x, y = a.get(key), b.get(key)
        both_nan = isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y)
        if x != y and not both_nan:
            diff.append(key)
    return sorted(diff)


def read_journal(out_dir: Path) -> tuple[dict[str, object], dict[int, Row]]:
    """A campaign folder's journal, read only (nothing rewritten, unlike ``Journal``): its header and its rows by
    run index, a last line cut by a kill left out."""
    path = out_dir / JOURNAL
    try:
        lines = path.read_text().split("\n")[:-1]  # the last piece: empty, or a line cut mid-write
    except OSError as e:
        raise SpecError(f"{out_dir}: no campaign journal ({e.strerror or e})") from None
    try:
        header = json.loads(lines[0]) if lines else None
        rows = [json.loads(line) for line in lines[1:]]
    except json.JSONDecodeError as e:
        raise SpecError(f"{path}: not a campaign journal ({e})") from None
    if not isinstance(header, dict) or "spec_sha256" not in header:
        raise SpecError(f"{path}: not a campaign journal (no header line)")
    return header, {row["run"]: row for row in rows}


class Comparison:
    """Two campaign folders' rows, run by run (``same_row``): which runs differ and in what, which only one has."""

    def __init__(self, a: dict[int, Row], b: dict[int, Row]) -> None:
        self.common = sorted(a.keys() & b.keys())
        self.only_a = sorted(a.keys() - b.keys())
        self.only_b = sorted(b.keys() - a.keys())
        self.differ = {k: d for k in self.common if (d := same_row(a[k], b[k]))}

    @property
    def identical(self) -> bool:
        return not (self.differ or self.only_a or self.only_b)


def cpu_throughput(rows: Iterable[Row]) -> tuple[int, float, float]:
    """(runs timed, their CPU seconds summed, runs per CPU-hour): each run's own process time in its worker, the
    campaign's start (imports, a Ray's start) and the machine's other work left out."""
    times = [float(r["cpu_time_s"]) for r in rows if math.isfinite(float(r["cpu_time_s"]))]
    total = sum(times)
    return len(times), total, 3600.0 * len(times) / total if total > 0 else math.nan
