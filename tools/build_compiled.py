"""``python -m tools.build_compiled [--out DIR] [--jobs N]``: the optional compiled build of the flight stack, mypyc
over the same ``.py`` files into a separate directory (default ``build/compiled``).

The source stays the one truth and the default install (``pip install -e .``) stays pure Python: the build copies
``autopilot/`` into DIR and compiles the copy there, so the worktree never holds a ``.so`` (an extension module
beside its ``.py`` would win the import and silently make every run compiled). To run anything on the compiled
build, put DIR first on ``PYTHONPATH``::

    PYTHONPATH=build/compiled .venv/bin/python -m pytest tests/unit -q
    PYTHONPATH=build/compiled .venv/bin/python -m tools.trajectory_hash

DIR holds a ``sitecustomize.py`` that imports the ``autopilot`` package from DIR at interpreter start-up, before
Python puts the working directory (or pytest its rootdir) at the head of ``sys.path``: once the package is
imported, every ``autopilot.*`` import resolves through its ``__path__``, so the tests, the subprocesses they start
(the ``autopilot`` CLI, ``python -m autopilot``) and ``tools.*`` all run the compiled copy. Without the variable
nothing changes. ``DIR/BUILD.json`` lists the compiled modules and the sha256 of every copied source, so a stale
build is detected (``python -m tools.build_compiled --check``) rather than measured.

Which modules are compiled and which are not, and why, is ``COMPILED`` / ``LEFT_OUT`` below.

Pickling (the Gymnasium environment's reset unpickles a snapshot of the flight stack, ``autopilot.runtime.snapshot``):
a mypyc class's ``__new__`` runs its ``__init__`` unless the class is marked ``@mypyc_attr(serializable=True)``
(mypy_extensions), so unpickling one whose ``__init__`` needs arguments fails (``__init__() missing required
argument``) and one whose ``__init__`` needs none runs it where Python's pickle would not. Every class of the flight
stack a ``Sil`` holds carries the mark (``tests/unit/test_flight_snapshot.py`` checks, on this build, that every
native class of the compiled modules does or is listed there as never in a snapshot). A callable it holds must be
a module-level function (compiled, pickled by its name): a compiled lambda is an object pickle cannot copy
(``type object '__mypyc_lambda__0_obj' has no attribute '__mypyc_attrs__'``), which is why the parameter rules'
checks in ``core/params.py`` are functions.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "build" / "compiled"

# The flight stack as the lockstep SIL runs it, tick by tick (paths relative to the repository root).
COMPILED = [
    "autopilot/core",
    "autopilot/control",
    "autopilot/estimation",
    "autopilot/navigation",
    "autopilot/commander.py",
    "autopilot/modes",
    "autopilot/vehicle.py",
    "autopilot/sim/sensors.py",
    "autopilot/sim/jsbsim_vehicle.py",
    "autopilot/sim/battery.py",
    "autopilot/sim/wind.py",
    "autopilot/sim/world.py",
    "autopilot/sim/airframe.py",
    "autopilot/sim/handling.py",
    "autopilot/sim/failures.py",
    "autopilot/flightlog/logger.py",
    "autopilot/flightlog/ulog_writer.py",
]

# Tests that cannot run on the compiled build, as they test through Python's dynamism rather than the behaviour:
# they subclass a compiled class in the test (mypyc: "interpreted classes cannot inherit from compiled"), replace
# a compiled method on an instance (its attributes are read-only), fake a package's absence after compiled code
# imported it (the module object is cached in C), or check the identity of a returned NamedTuple (mypyc rebuilds
# it from the native tuple on the way out: equal, not the same object). .ci/run deselects them.
NOT_ON_COMPILED = [
    "tests/unit/test_attitude_plugins.py::test_vqf_missing_package_is_one_readable_line",
    "tests/unit/test_clock.py::test_scheduler_records_start_jitter_and_keeps_the_grid",
    "tests/unit/test_mixer.py::test_non_finite_input_refused_with_last_output",
    "tests/unit/test_position_estimator.py::"
    "test_baro_reference_frame_starts_at_zero_and_the_fix_bias_takes_the_difference",
    "tests/unit/test_position_estimator.py::"
    "test_a_lost_baro_hands_the_reference_to_the_fix_and_takes_it_back_without_a_jump",
]

# Left interpreted, with the reason (they run at start-up or on a ground station's request, not per tick, or
# mypyc cannot compile them as they are).
LEFT_OUT: dict[str, str] = {
    "autopilot/core/slots.py": "the plug-in slots' Protocols spell optional arguments `x: float = ...`; compiled, "
                               "the default is type-checked at import (TypeError: float expected, got ellipsis)",
}


def expand(paths: list[str]) -> list[str]:
    """The .py files under ``paths`` (relative to the repository root), less LEFT_OUT."""
    files: list[str] = []
    for path in paths:
        p = ROOT / path
        found = sorted(p.rglob("*.py")) if p.is_dir() else [p]
        files += [str(f.relative_to(ROOT)) for f in found if "__pycache__" not in f.parts]
    return [f for f in files if f not in LEFT_OUT]

SITECUSTOMIZE = '''\
"""Written by tools/build_compiled.py: with this directory on PYTHONPATH, the compiled copy of ``autopilot``."""
import sys as _sys
from pathlib import Path as _Path

_here = str(_Path(__file__).resolve().parent)
if _here not in _sys.path:
    _sys.path.insert(0, _here)
import autopilot as _autopilot  # noqa: E402  (pinned now, before the working directory joins sys.path)

if not _autopilot.__file__ or not _autopilot.__file__.startswith(_here):
    raise ImportError(f"the compiled build in {_here} did not win the import of autopilot ({_autopilot.__file__})")
'''


def _sources(base: Path) -> dict[str, str]:
    return {str(p.relative_to(base)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((base / "autopilot").rglob("*.py")) if "__pycache__" not in p.parts}


def stale(out: Path = DEFAULT_OUT) -> str | None:
    """None when ``out`` holds a build of the current sources, else why not."""
    info = out / "BUILD.json"
    if not info.exists():
        return f"no compiled build in {out} (python -m tools.build_compiled)"
    built = json.loads(info.read_text())["sources"]
    now = _sources(ROOT)
    changed = sorted(k for k in set(built) | set(now) if built.get(k) != now.get(k))
    if changed:
        return f"the compiled build in {out} is stale ({len(changed)} sources changed, e.g. {changed[0]})"
    return None


def build(out: Path, modules: list[str], jobs: int) -> None:
    # A fresh copy of the sources; out/build (mypyc's C files, gcc's objects) is kept, so that a rebuild after a
    # small change recompiles only the modules whose C changed.
    for old in ("autopilot", "jsbsim_models", "sitecustomize.py", "BUILD.json"):
        if (out / old).is_dir():
            shutil.rmtree(out / old)
        else:
            (out / old).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copytree(ROOT / "autopilot", out / "autopilot", ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    # jsbsim_models: the airframe's XML package, which jsbsim_vehicle imports (copied so that mypy finds it).
    shutil.copytree(ROOT / "jsbsim_models", out / "jsbsim_models", ignore=shutil.ignore_patterns("__pycache__"))
    # mypyc reads [tool.mypy] (strict, the untyped packages' overrides) from the build directory's pyproject.
    shutil.copy(ROOT / "pyproject.toml", out / "pyproject.toml")
    # mypycify + build_ext (what the `mypyc` command does) but with one C file per module (multi_file), so that
    # gcc compiles them in parallel (-j) and a change recompiles less.
    setup = out / "setup_mypyc.py"
    setup.write_text("from setuptools import setup\nfrom mypyc.build import mypycify\n"
                     f"setup(name='pyquad_compiled', ext_modules=mypycify({modules!r}, opt_level='3', "
                     "multi_file=True))\n")
    cmd = [sys.executable, setup.name, "build_ext", "--inplace", "-j", str(jobs)]
    print("build_compiled:", " ".join(cmd), f"(in {out})", flush=True)
    # -Wno-tautological-compare: mypyc turns a NaN test (x != x) into the same C comparison, which gcc warns
    # about, and mypyc compiles with -Werror.
    env = dict(os.environ, CFLAGS=(os.environ.get("CFLAGS", "") + " -Wno-tautological-compare").strip())
    subprocess.run(cmd, cwd=out, env=env, check=True)
    (out / "sitecustomize.py").write_text(SITECUSTOMIZE)
    extensions = sorted(str(p.relative_to(out)) for p in out.rglob("*.so"))
    (out / "BUILD.json").write_text(json.dumps(
        {"modules": modules, "extensions": extensions, "sources": _sources(out)}, indent=1) + "\n")
    print(f"build_compiled: {len(extensions)} extension modules in {out}; run with PYTHONPATH={out}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.build_compiled", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--check", action="store_true", help="only say whether the build is current")
    parser.add_argument("--deselect", action="store_true",
                        help="only print pytest's --deselect arguments for NOT_ON_COMPILED")
    parser.add_argument("modules", nargs="*", help=f"paths to compile (default: {' '.join(COMPILED)})")
    args = parser.parse_args(argv)
    if args.deselect:
        print(" ".join(f"--deselect={t}" for t in NOT_ON_COMPILED))
        return 0
    if args.check:
        why = stale(args.out)
        print(why or f"the compiled build in {args.out} is current")
        return 1 if why else 0
    build(args.out.resolve(), expand(args.modules or COMPILED), args.jobs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
