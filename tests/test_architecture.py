"""The layering of DESIGN.md, checked on every import of every module (function-level ones included).

core imports nothing of ours; estimation, control, navigation only core; drivers, flightlog, hil only core; sim
core and hil; mavlink core, navigation and flightlog; modes and commander core, navigation, control, estimation
(and each other); vehicle is the one wiring of the cascade; only runtime and cli see everything, and the
runtime not the cli; mavlink_gcs (the ground side) nothing of autopilot. No import cycles between modules;
jsbsim only in sim (the Pi flies without it); only the runtime constructs a Vehicle.

The checks run on the real tree and, to show they can fail, on small trees made to break each rule.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# part -> the parts of ours it may import (besides itself). The bare ``autopilot`` package (its __version__) is
# allowed everywhere: its __init__ imports nothing.
ALLOWED = {
    "core": set(),
    "estimation": {"core"},
    "control": {"core"},
    "navigation": {"core"},
    "drivers": {"core"},
    "flightlog": {"core"},
    "hil": {"core"},
    "sim": {"core", "hil"},
    "mavlink": {"core", "navigation", "flightlog"},
    "modes": {"core", "navigation", "control", "estimation"},
    "commander": {"core", "navigation", "control", "estimation", "modes"},
    "vehicle": {"core", "navigation", "control", "estimation", "modes", "commander"},
    "runtime": {"core", "estimation", "control", "navigation", "modes", "commander", "vehicle", "mavlink",
                "flightlog", "hil", "sim", "drivers"},
    "cli": {"core", "estimation", "control", "navigation", "modes", "commander", "vehicle", "runtime", "mavlink",
            "flightlog", "hil", "sim", "drivers"},
    "__main__": {"cli"},
}
ROOTS = ("autopilot", "mavlink_gcs")
# Inside the runtime, the parts that face the world (the scenario runner, the surroundings assemble() builds, the
# campaigns) use the bus and the command interface like MAVLink does: never the vehicle's insides.
FRONT_ENDS = {"autopilot.runtime.scenario": {"vehicle", "commander", "modes"},
              "autopilot.runtime.assemble": {"vehicle", "commander", "modes"},
              "autopilot.runtime.campaign": {"vehicle", "commander", "modes"},
              "autopilot.runtime.campaign_spec": {"vehicle", "commander", "modes"},
              "autopilot.runtime.campaign_report": {"vehicle", "commander", "modes"}}


def modules(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every package under ``root`` named in ROOTS."""
    found = {}
    for top in ROOTS:
        for f in sorted((root / top).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = f
    return found


def imported_names(name: str, path: Path) -> set[str]:
    """Every module name an ``import`` or ``from ... import`` anywhere in the file can mean (the module and
    module.attr, relative imports resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.add(module)
            out.update(f"{module}.{a.name}" for a in node.names)
    return out


def graph(root: Path) -> dict[str, set[str]]:
    """Module -> the modules of ours it imports."""
    mods = modules(root)
    edges: dict[str, set[str]] = {}
    for name, path in mods.items():
        targets = set()
        for imported in imported_names(name, path):
            while imported and imported not in mods:
                imported = imported.rpartition(".")[0]
            if imported and imported != name:
                targets.add(imported)
        edges[name] = targets
    return edges


def part(module: str) -> str:
    """autopilot.mavlink.services.telemetry -> mavlink; autopilot.vehicle -> vehicle; autopilot -> ''."""
    pieces = module.split(".")
    return pieces[1] if pieces[0] == "autopilot" and len(pieces) > 1 else ""


def layering_violations(edges: dict[str, set[str]]) -> list[str]:
    bad = []
    for src, targets in sorted(edges.items()):
        for dst in sorted(targets):
            if src.startswith("mavlink_gcs"):
                if dst.startswith("autopilot"):
                    bad.append(f"{src} imports {dst}: the ground side imports nothing from autopilot")
                continue
            if not dst.startswith("autopilot") or dst == "autopilot":
                continue
            s, d = part(src), part(dst)
            if d in FRONT_ENDS.get(src, ()):
                bad.append(f"{src} imports {dst}: it asks through the command interface and reads the bus")
            if not s or s == d:
                continue
            allowed = ALLOWED.get(s)
            if allowed is None:
                bad.append(f"{src}: autopilot.{s} is not a part DESIGN.md names")
            elif d not in allowed:
                may = ", ".join(sorted(allowed)) or "nothing of ours"
                bad.append(f"{src} imports {dst}: {s} may import only {may}")
    return bad


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found = []
    counter = 0
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    component = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        component.append(w)
                        if w == v:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
    return found


def jsbsim_outside_sim(root: Path) -> list[str]:
    return [name for name, path in modules(root).items()
            if part(name) != "sim" and any(m.split(".")[0] == "jsbsim" for m in imported_names(name, path))]


def vehicles_built_outside_runtime(root: Path) -> list[str]:
    bad = []
    for name, path in modules(root).items():
        if part(name) == "runtime" or not name.startswith("autopilot"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) == "Vehicle":
                bad.append(f"{name}:{node.lineno}")
    return bad


# --- the real tree ---------------------------------------------------------------------------------------------


def test_every_import_follows_the_layering():
    assert layering_violations(graph(REPO)) == []


def test_no_module_imports_itself_back_through_others():
    assert cycles(graph(REPO)) == []


def test_only_the_simulated_world_imports_jsbsim():
    assert jsbsim_outside_sim(REPO) == []


def test_only_the_runtime_constructs_a_vehicle():
    assert vehicles_built_outside_runtime(REPO) == []


def test_every_part_of_the_flight_stack_is_one_design_md_names():
    parts = {part(m) for m in modules(REPO) if m.startswith("autopilot.")}
    assert parts <= set(ALLOWED), parts - set(ALLOWED)


# --- the checks can fail ----------------------------------------------------------------------------------------


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in {"autopilot/__init__.py": "", "mavlink_gcs/__init__.py": "", **files}.items():
        f = tmp_path / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return tmp_path


@pytest.mark.parametrize("files, needle", [
    ({"autopilot/core/__init__.py": "",
      "autopilot/core/bus.py": "def f():\n    from autopilot.vehicle import Vehicle\n", "autopilot/vehicle.py": ""},
     "autopilot.core.bus imports autopilot.vehicle"),
    ({"autopilot/mavlink/__init__.py": "", "autopilot/mavlink/x.py": "from autopilot.commander import Commander\n",
      "autopilot/commander.py": ""}, "autopilot.mavlink.x imports autopilot.commander"),
    ({"autopilot/control/__init__.py": "", "autopilot/control/pid.py": "from ..estimation import madgwick\n",
      "autopilot/estimation/__init__.py": "", "autopilot/estimation/madgwick.py": ""}, "control may import only core"),
    ({"mavlink_gcs/cli.py": "import autopilot.core.frames\n", "autopilot/core/__init__.py": "",
      "autopilot/core/frames.py": ""}, "the ground side imports nothing from autopilot"),
    ({"autopilot/runtime/__init__.py": "", "autopilot/runtime/scenario.py": "from autopilot.commander import Result\n",
      "autopilot/commander.py": ""}, "it asks through the command interface"),
    ({"autopilot/plugins/__init__.py": "from autopilot.core import bus\n", "autopilot/core/__init__.py": "",
      "autopilot/core/bus.py": ""}, "not a part DESIGN.md names"),
])
def test_a_forbidden_import_is_found_even_inside_a_function(tmp_path, files, needle):
    problems = layering_violations(graph(_tree(tmp_path, files)))
    assert any(needle in p for p in problems), problems


def test_a_reintroduced_cycle_is_found(tmp_path):
    root = _tree(tmp_path, {
        "autopilot/cli/__init__.py": "",
        "autopilot/cli/common.py": "from autopilot.cli import run\n",
        "autopilot/cli/run.py": "def register():\n    from autopilot.cli.common import mavlink_url\n",
    })
    assert cycles(graph(root)) == [["autopilot.cli.common", "autopilot.cli.run"]]


def test_jsbsim_and_vehicle_construction_outside_their_places_are_found(tmp_path):
    root = _tree(tmp_path, {
        "autopilot/mavlink/__init__.py": "def f():\n    import jsbsim\n",
        "autopilot/cli/__init__.py": "from autopilot.vehicle import Vehicle\nv = Vehicle(None, None, None)\n",
        "autopilot/vehicle.py": "",
    })
    assert jsbsim_outside_sim(root) == ["autopilot.mavlink"]
    assert vehicles_built_outside_runtime(root) == ["autopilot.cli:2"]
