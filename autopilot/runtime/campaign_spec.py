"""Campaign specs: a TOML file that names the runs of a campaign, and the row each run writes. Pure: no flight.

A spec sets each factor to one value or a list of values; a grid flies every combination, a random sample flies
``runs`` draws (seeded, so the same spec is the same runs everywhere)::

    scenario = "../tools/scenarios/square.txt"   # scenario files, relative to the spec (autopilot.runtime.scenario)
    seed = [0, 1, 2, 3]            # or { start = 0, count = 1000 }: the sensor-noise seeds
    profile = "mocap"              # position sensor: mocap, gps
    sensors = "legacy"             # sensor grade: ideal, legacy, datasheet, calibrated
    wind = [0.0, 0.0, 0.0]         # steady wind N, E, D in m/s; a list of such triples varies it
    params.ATT_BETA = [0.015, 0.05]            # any parameter of the table, checked with the table's rules
    airframe.mass = [1.3, 1.5, 1.7]            # the airframe JSBSim flies (autopilot.sim.airframe: mass, cg_x_m,
                                               # motor2_thrust, ...); the flight stack is not told
    plugin.attitude_estimator = ["madgwick", "mahony"]   # Sil(plugins={...}): the plug-in in a slot

    [campaign]                     # last: in TOML every key after a [table] line belongs to that table
    name = "beta"                  # the report's title (default: the file's name)
    sample = "grid"                # or "random", with runs = N and sample_seed = S

In a random sample a numeric factor may also be ``{ uniform = [lo, hi] }``. The factors' order above is the
order of the grid (the last one varies fastest) and of the row's input columns.

A bad spec raises ``SpecError`` with one line naming the file, the TOML line and the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import random
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.core.params import ParamError, Params
from autopilot.core.slots import PluginError
from autopilot.runtime.plugins import load as load_plugin
from autopilot.runtime.scenario import ScenarioError
from autopilot.runtime.scenario import parse as parse_scenario
from autopilot.sim.airframe import Airframe

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, as a package
    import tomli as tomllib  # type: ignore[no-redef]

# A factor's value as TOML gave it (a number, a string, the wind's [n, e, d]): the spec checks each by hand.
Value = Any
Factors = dict[str, Any]  # key -> the list of its values, or a _Uniform range
# One run's row: its inputs and metrics by column name (numbers, strings, None), as the outputs write them.
Row = dict[str, Any]

PROFILES = ("mocap", "gps")
GRADES = ("ideal", "legacy", "datasheet", "calibrated")  # autopilot.sim.sensors.SENSOR_GRADES (the sim is not pure)
DEFAULTS = {"profile": "mocap", "sensors": "legacy", "wind": (0.0, 0.0, 0.0)}  # Sil's own defaults
SAMPLES = ("grid", "random")
FACTORS = ("scenario", "seed", "profile", "sensors", "wind")
MAX_RUNS = 1_000_000
# The Sil keyword argument each family of dotted keys becomes (sil_keywords); a Sil without it refuses the key.
FAMILIES = {"params": None, "airframe": "airframe", "plugin": "plugins"}
FEATURES = {"airframe": "airframe variation", "plugins": "plug-in slots"}


class SpecError(ValueError):
    """A spec that cannot be flown; the message is one line: file, TOML line, key, why."""


@dataclass(frozen=True)
class Run:
    """One run: its index in the campaign, its inputs (column -> value, in column order) and the scenario's text
    (shipped with the run, so a worker on another machine needs no file of ours)."""

    index: int
    inputs: tuple[tuple[str, Value], ...]
    scenario_text: str

    @property
    def values(self) -> dict[str, Value]:
        return dict(self.inputs)


@dataclass(frozen=True)
class Spec:
    path: str
    name: str
    sample: str
    runs: tuple[Run, ...]
    varied: tuple[str, ...]  # the factors (spec keys) that take more than one value
    input_columns: tuple[str, ...]
    digest: str  # sha256 of every run's inputs and scenario text: a journal of another spec is not resumed

    def columns(self) -> list[tuple[str, str]]:
        """(name, type) of every column of a row, in order: ``run``, the inputs, then ``METRICS``."""
        types = {"scenario": "string", "seed": "int", "profile": "string", "sensors": "string"}
        inputs = [(c, types.get(c, "string" if c.startswith("plugin.") else "float")) for c in self.input_columns]
        return [("run", "int"), *inputs, *METRICS]


# The row's outcome and metrics, (column, type). Errors are taken while airborne (armed, not landed); positions
# from the simulator's truth against the vehicle's setpoints and estimates at the tick they were made.
METRICS: tuple[tuple[str, str], ...] = (
    ("outcome", "string"),  # completed (the scenario ran to its end), failed (a step failed), crashed (an exception)
    ("error", "string"),  # the scenario's error line, or the traceback; "" when completed
    ("track_xy_rms_m", "float"),  # horizontal distance, truth to the position setpoint
    ("track_xy_max_m", "float"),
    ("track_z_rms_m", "float"),  # altitude, truth to the setpoint
    ("track_z_max_m", "float"),
    ("pos_est_err_max_m", "float"),  # the position estimate's distance from the truth
    ("att_est_err_rms_rad", "float"),  # the attitude estimate's angle from the truth
    ("att_est_err_max_rad", "float"),
    ("max_tilt_rad", "float"),  # the truth's largest tilt (the whole run)
    ("targets_reached", "int"),  # mission items reached
    ("target_times_s", "string"),  # JSON list: the simulated time each mission item was reached
    ("failsafes", "int"),  # the commander's "Failsafe: ..." announcements
    ("failsafe_texts", "string"),  # JSON list of them
    ("touchdown_max_m_s", "float"),  # the fastest ground contact after being airborne (NaN: none)
    ("vehicle_crashed", "bool"),  # a touchdown faster than 3 m/s, or on its side on the ground
    ("sim_time_s", "float"),  # simulated time at the end of the scenario (or of the failure)
    ("truth_sha256", "string"),  # the simulator's truth hashed tick by tick (as tools/trajectory_hash): the flight
    ("wall_time_s", "float"),  # the run's wall time, building the simulator included
    ("cpu_time_s", "float"),  # the worker's CPU time for the run: the cost, whatever else the machine is doing
)
MACHINE_COLUMNS = ("wall_time_s", "cpu_time_s")  # facts about the machine, not the flight: not compared
OUTCOMES = ("completed", "failed", "crashed")


def load_spec(path: str | Path, sil_keywords: Iterable[str] | None = None) -> Spec:
    """Read and expand the spec file at ``path``; scenario files are read relative to it."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise SpecError(f"{path}: cannot read it: {getattr(e, 'strerror', None) or e}") from None
    return parse_spec(text, str(path), lambda name: (path.parent / name).read_text(), sil_keywords)


def parse_spec(text: str, name: str, read_scenario: Callable[[str], str],
               sil_keywords: Iterable[str] | None = None) -> Spec:
    """Expand the spec's runs. ``read_scenario(path_as_written)`` gives a scenario file's text; ``sil_keywords``:
    the keyword arguments the simulator takes (``Sil``'s signature), to refuse what it cannot fly yet (None: no
    check)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{name}: {e}") from None
    where = _Where(text, name)
    options = data.pop("campaign", {})
    if not isinstance(options, dict):
        raise where.error("campaign", "must be a table ([campaign])")
    sample = _option(options, "sample", str, "grid", where)
    if sample not in SAMPLES:
        raise where.error("campaign.sample", f"must be one of {', '.join(SAMPLES)}, not {sample!r}")
    title = _option(options, "name", str, Path(name).stem, where)
    unknown = sorted(set(options) - {"sample", "name", "runs", "sample_seed"})
    if unknown:
        factor = unknown[0] in FACTORS or unknown[0] in FAMILIES
        raise where.error(f"campaign.{unknown[0]}", "a factor inside [campaign]: put the factors before the [campaign] "
                          "table (in TOML every key after a [table] line belongs to that table)" if factor else
                          "unknown option (known: name, sample, runs, sample_seed)")
    factors = _factors(data, where)
    keywords = None if sil_keywords is None else set(sil_keywords)
    for key in factors:
        family = key.split(".", 1)[0]
        kw = FAMILIES.get(family)
        if kw is not None and keywords is not None and kw not in keywords:
            raise where.error(key, f"needs {FEATURES[kw]} (Sil(..., {kw}=...)), which this build does not have yet")
    scenarios = {}
    for s in factors["scenario"]:
        try:
            scenarios[s] = read_scenario(s)
        except (OSError, UnicodeDecodeError) as e:
            raise where.error("scenario", f"cannot read {s}: {getattr(e, 'strerror', None) or e}") from None
        try:
            parse_scenario(scenarios[s], s)
        except ScenarioError as e:
            raise where.error("scenario", str(e)) from None
    columns = _input_columns(factors)
    combos: Iterable[Sequence[Value]]
    if sample == "grid":
        if "runs" in options or "sample_seed" in options:
            raise where.error("campaign.runs" if "runs" in options else "campaign.sample_seed",
                              'only for sample = "random" (a grid flies every combination)')
        for key, values in factors.items():
            if isinstance(values, _Uniform):
                raise where.error(key, 'uniform = [lo, hi] needs sample = "random" (a grid needs a list)')
        count = math.prod(len(v) for v in factors.values())
        if count > MAX_RUNS:
            raise where.error(next(iter(factors)), f"the grid has {count} runs, more than {MAX_RUNS}")
        combos = itertools.product(*factors.values())
    else:
        runs = _option(options, "runs", int, None, where)
        if runs is None or not 1 <= runs <= MAX_RUNS:
            raise where.error("campaign.runs", f'sample = "random" needs runs = N, 1..{MAX_RUNS}')
        rng = random.Random(_option(options, "sample_seed", int, 0, where))
        combos = ([v.draw(rng) if isinstance(v, _Uniform) else rng.choice(v) for v in factors.values()]
                  for _ in range(runs))
    out = []
    checked: dict[tuple[tuple[str, Value], ...], str | None] = {}
    for index, combo in enumerate(combos):
        chosen = dict(zip(factors, combo, strict=True))
        _check_params(chosen, where, checked)
        inputs = tuple((c, v) for c, v in _columns_of(chosen))
        out.append(Run(index, inputs, scenarios[chosen["scenario"]]))
    varied = tuple(k for k in factors if len({factor_value(r.values, k) for r in out}) > 1)
    digest = hashlib.sha256(json.dumps([[list(r.inputs), r.scenario_text] for r in out]).encode()).hexdigest()
    return Spec(name, title, sample, tuple(out), varied, tuple(columns), digest)


def sil_keywords(inputs: Mapping[str, Value]) -> tuple[dict[str, Any], dict[str, float]]:
    """The one mapping of a run's inputs onto the simulator: (``Sil`` keyword arguments, parameter values to set on
    the profile's fresh parameters). ``airframe.X`` -> ``airframe={"X": v}``, ``plugin.S`` -> ``plugins={"S": v}``."""
    kwargs: dict[str, Any] = {"seed": int(inputs["seed"]), "position_profile": inputs["profile"],
                              "sensors": inputs["sensors"],
                              "wind_ned_m_s": (inputs["wind_n_m_s"], inputs["wind_e_m_s"], inputs["wind_d_m_s"])}
    params: dict[str, float] = {}
    for key, value in inputs.items():
        family, _, rest = key.partition(".")
        if family == "params":
            params[rest] = value
        elif (keyword := FAMILIES.get(family)) is not None:  # (the families but params, handled above)
            kwargs.setdefault(keyword, {})[rest] = value
    return kwargs, params


def factor_value(row: Mapping[str, Value], key: str) -> Value:
    """A factor's value in a row (or a run's inputs): the wind is its three columns, (N, E, D)."""
    if key == "wind":
        return (row["wind_n_m_s"], row["wind_e_m_s"], row["wind_d_m_s"])
    return row[key]


# --- inside ---------------------------------------------------------------------------------------------------


class _Uniform:
    def __init__(self, lo: float, hi: float) -> None:
        self.lo, self.hi = lo, hi

    def draw(self, rng: random.Random) -> float:
        return rng.uniform(self.lo, self.hi)


class _Where:
    """Finds the TOML line that sets a dotted key, for the error line (tomllib keeps no positions)."""

    _HEADER = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
    _KEY = re.compile(r'^\s*((?:[A-Za-z0-9_-]+|"[^"]*")(?:\s*\.\s*(?:[A-Za-z0-9_-]+|"[^"]*"))*)\s*=')

    def __init__(self, text: str, name: str) -> None:
        self.name = name
        self.lines: dict[str, int] = {}
        table = ""
        for lineno, line in enumerate(text.splitlines(), start=1):
            if m := self._HEADER.match(line):
                table = self._dotted(m.group(1))
                self.lines.setdefault(table, lineno)
            elif m := self._KEY.match(line):
                key = self._dotted(m.group(1))
                self.lines.setdefault(f"{table}.{key}" if table else key, lineno)

    @staticmethod
    def _dotted(text: str) -> str:
        return ".".join(p.strip().strip('"') for p in re.findall(r'"[^"]*"|[^.]+', text))

    def error(self, key: str, why: str) -> SpecError:
        line, parent = self.lines.get(key), key
        while line is None and "." in parent:  # a key of an inline table, or a missing one: its table's line
            line = self.lines.get(parent := parent.rpartition(".")[0])
        return SpecError(f"{self.name}:{line if line is not None else '?'}: {key}: {why}")


def _option(options: dict[str, Value], key: str, kind: type, default: Value, where: _Where) -> Value:
    value = options.get(key, default)
    if value is not default and (not isinstance(value, kind) or isinstance(value, bool)):
        raise where.error(f"campaign.{key}", f"must be {'a whole number' if kind is int else 'a string'}")
    return value


def _as_list(value: Value) -> list[Value]:
    return value if isinstance(value, list) else [value]


def _number(key: str, v: Value, where: _Where) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise where.error(key, f"expected a finite number, got {v!r}")
    return float(v)


def _nonempty(key: str, values: list[Value], where: _Where) -> list[Value]:
    if not values:
        raise where.error(key, "an empty list flies nothing")
    if len({json.dumps(v) for v in values}) != len(values):
        raise where.error(key, "a value is listed twice")
    return values


def _factors(data: dict[str, Value], where: _Where) -> Factors:
    """key -> the values it takes (or a uniform range), in the grid's order."""
    known = FACTORS
    for key in data:
        if key not in known and key not in FAMILIES:
            raise where.error(key, f"unknown key (known: {', '.join(known)}, params.NAME, airframe.NAME, "
                                   "plugin.SLOT, [campaign])")
    out: Factors = {}
    if "scenario" not in data:
        raise SpecError(f"{where.name}: scenario: missing (the scenario file(s) to fly)")
    scenarios = _as_list(data["scenario"])
    if not all(isinstance(s, str) and s for s in scenarios):
        raise where.error("scenario", "expected a file name or a list of them")
    out["scenario"] = _nonempty("scenario", scenarios, where)
    seed = data.get("seed", 0)
    if isinstance(seed, dict):
        if set(seed) != {"start", "count"} or not all(isinstance(v, int) and not isinstance(v, bool)
                                                         for v in seed.values()) or seed["count"] < 1:
            raise where.error("seed", "a range is { start = N, count = M } with M >= 1")
        seeds = list(range(seed["start"], seed["start"] + min(seed["count"], MAX_RUNS + 1)))
    else:
        seeds = _as_list(seed)
        if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
            raise where.error("seed", "expected whole numbers")
    if any(s < 0 for s in seeds):
        raise where.error("seed", "seeds are whole numbers >= 0")
    out["seed"] = _nonempty("seed", seeds, where)
    for key, choices in (("profile", PROFILES), ("sensors", GRADES)):
        values = _as_list(data.get(key, DEFAULTS[key]))
        for v in values:
            if v not in choices:
                raise where.error(key, f"{v!r} is not one of {', '.join(choices)}")
        out[key] = _nonempty(key, values, where)
    wind = data.get("wind", list(DEFAULTS["wind"]))
    winds = [wind] if isinstance(wind, list) and not any(isinstance(w, list) for w in wind) else _as_list(wind)
    for w in winds:
        if not isinstance(w, list) or len(w) != 3:
            raise where.error("wind", "expected [north, east, down] in m/s, or a list of such")
    out["wind"] = _nonempty("wind", [tuple(_number("wind", v, where) for v in w) for w in winds], where)
    for family in FAMILIES:
        table = data.get(family, {})
        if not isinstance(table, dict):
            raise where.error(family, f"expected {family}.NAME = value(s)")
        for sub, value in table.items():
            key = f"{family}.{sub}"
            if isinstance(value, dict):
                if set(value) != {"uniform"} or not isinstance(value["uniform"], list) or len(value["uniform"]) != 2:
                    raise where.error(key, "a range is { uniform = [lo, hi] }")
                if family == "plugin":
                    raise where.error(key, "a plug-in is a name, not a range")
                lo, hi = (_number(key, v, where) for v in value["uniform"])
                if not lo < hi:
                    raise where.error(key, f"uniform needs lo < hi, got [{lo:g}, {hi:g}]")
                out[key] = _Uniform(lo, hi)
                continue
            values = _as_list(value)
            if family == "plugin":
                if not all(isinstance(v, str) and v for v in values):
                    raise where.error(key, "expected a plug-in name or a list of them")
            else:
                values = [_number(key, v, where) for v in values]
            out[key] = _nonempty(key, values, where)
    for key, values in out.items():
        family, _, rest = key.partition(".")
        if family == "params":
            try:
                Params().spec(rest)
            except ParamError as e:
                raise where.error(key, str(e)) from None
        elif family == "airframe":
            for v in (values.lo, values.hi) if isinstance(values, _Uniform) else values:
                try:
                    Airframe.parse(f"{rest}={v!r}")
                except ValueError as e:
                    raise where.error(key, str(e)) from None
        elif family == "plugin":
            for name in values:
                try:
                    load_plugin(rest, name)  # a name that cannot fly is refused before any run
                except PluginError as e:
                    raise where.error(key, str(e)) from None
    return out


def airframe_of(values: Mapping[str, float]) -> Airframe:
    """A run's ``airframe.NAME`` values as the airframe JSBSim flies (``Airframe.parse``'s names)."""
    return Airframe.parse(",".join(f"{name}={v!r}" for name, v in values.items()))


def _input_columns(factors: Mapping[str, Value]) -> list[str]:
    cols: list[str] = []
    for key in factors:
        cols.extend(("wind_n_m_s", "wind_e_m_s", "wind_d_m_s") if key == "wind" else (key,))
    return cols


def _columns_of(chosen: Mapping[str, Value]) -> Iterable[tuple[str, Value]]:
    for key, value in chosen.items():
        if key == "wind":
            yield from zip(("wind_n_m_s", "wind_e_m_s", "wind_d_m_s"), value, strict=True)
        else:
            yield key, value


def _check_params(chosen: Mapping[str, Value], where: _Where,
                  checked: dict[tuple[tuple[str, Value], ...], str | None]) -> None:
    """Each run's parameter values, validated as one set (ranges and the table's rules) as the vehicle will."""
    values = {k[len("params."):]: v for k, v in chosen.items() if k.startswith("params.")}
    if not values:
        return
    key = tuple(sorted(values.items()))
    if key not in checked:  # a grid repeats the same sets over seeds: check each once
        try:
            Params().set_many(values)
            checked[key] = None
        except ParamError as e:
            checked[key] = str(e)
    why = checked[key]
    if why is not None:
        first = next(k for k in chosen if k.startswith("params."))
        raise where.error(first, why)
