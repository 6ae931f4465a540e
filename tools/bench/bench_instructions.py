"""The SIL tick and JSBSim alone in instructions (``valgrind --tool=callgrind``): the same figure on a busy machine as
on a quiet one.

Timed figures on a shared virtual machine move by half from one process to the next (``tools.bench`` sections 3 and
4, run after run); an instruction count does not: the same interpreter, sources and inputs execute the same
instructions, whatever else the machine runs (here repeatable to within 0.5 %). It is not a time: a cache miss costs
no instruction, and JSBSim alone has the caches to itself (in the SIL its step takes 1.1-1.7 times as long,
section 4 against 3), so the timed ratio is lower than this one. It complements the timed ratio, it does not replace it.

Each figure is the difference of two whole processes under callgrind, one flying more than the other, divided by the
ticks between them: start-up (imports, JSBSim's model load, the vehicle's construction) is the same in both and
cancels out, but for its own wobble from process to process, some ten million instructions, which the ticks between
them make small (0.5 % here). (Counting only inside a marker function, ``--toggle-collect``, needs the interpreter's
symbols: Debian's ``/usr/bin/python3`` is stripped, and there callgrind counted nothing.)

- the SIL: ``square.txt`` as ``autopilot sil --speed max --scenario`` flies it (``bench_sil.square_flight``'s
  vehicle: the CLI's build and defaults, flight log on), its square flown three times against once: two laps of
  the mission;
- JSBSim alone: ``JSBSimQuad.step`` with hover commands held, as section 3 runs it, 11,000 ticks against 1,000.

    python -m tools.bench --sections 10          (the rows; ~2 min on 2 cores)
    python -m tools.bench.bench_instructions     (the same, printed)

Run with ``PYTHONPATH=build/compiled`` to count the compiled build (the child processes inherit it).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[2]
SIL_LAPS = (1, 3)
JSBSIM_TICKS = (1000, 11000)
_COLLECTED = re.compile(r"^==\d+== Collected : (\d+)$", re.MULTILINE)


class Count(NamedTuple):
    instructions: int  # the whole process's
    ticks: int  # what it flew


class Instructions(NamedTuple):
    sil_per_tick: float  # a tick of the laps of the square's mission between the two flights
    jsbsim_per_tick: float  # JSBSimQuad.step alone, a tick (4 physics steps)
    lap_ticks: int  # the ticks of the laps between the two flights

    @property
    def ratio(self) -> float:
        """JSBSim alone's instructions over the SIL's: the instruction share of the physics."""
        return self.jsbsim_per_tick / self.sil_per_tick


def valgrind() -> str | None:
    return shutil.which("valgrind")


def count(*child_args: str, timeout_s: float = 900.0) -> Count:
    """One child process (``python -m tools.bench.bench_instructions --child ...``) under callgrind."""
    exe = valgrind()
    if exe is None:
        raise RuntimeError("valgrind is not installed (Debian: apt install valgrind)")
    with tempfile.TemporaryDirectory() as tmp:
        done = subprocess.run(
            [exe, "--tool=callgrind", f"--callgrind-out-file={tmp}/out", sys.executable, "-m",
             "tools.bench.bench_instructions", "--child", *child_args],
            cwd=ROOT, env=dict(os.environ, PYTHONHASHSEED="0"), capture_output=True, text=True, timeout=timeout_s)
    found = _COLLECTED.findall(done.stderr)
    if done.returncode != 0 or len(found) != 1:
        raise RuntimeError(f"callgrind run {' '.join(child_args)} failed (exit {done.returncode}): "
                           f"{done.stderr.strip().splitlines()[-1:] or ['no output']}")
    return Count(int(found[0]), int(done.stdout.split()[-1]))


def measure(jobs: int = os.cpu_count() or 1) -> Instructions:
    """The four processes, ``jobs`` at a time (side by side they count what they count alone)."""
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        few, more = pool.map(lambda laps: count("sil", str(laps)), SIL_LAPS)
        short, long = pool.map(lambda ticks: count("jsbsim", str(ticks)), JSBSIM_TICKS)
    laps = more.ticks - few.ticks
    if laps <= 0:
        raise RuntimeError(f"the laps added no ticks ({few.ticks} and {more.ticks})")
    return Instructions((more.instructions - few.instructions) / laps,
                        (long.instructions - short.instructions) / (long.ticks - short.ticks), laps)


def _child_sil(laps: int) -> int:
    """Fly the square ``laps`` times as section 3 does; the ticks flown."""
    from autopilot.runtime import scenario
    from tools.bench.bench_sil import SQUARE, cli_square_vehicle, square_steps

    with cli_square_vehicle() as (sil, say):
        scenario.run(sil, square_steps(laps), str(SQUARE), log=say)
    return sil.ticks


def _child_jsbsim(ticks: int) -> int:
    from tools.bench.bench_sil import jsbsim_alone

    jsbsim_alone(ticks)
    return ticks


ROWS = (  # (name, unit) of the three rows
    ("SIL tick, square.txt's mission laps as the CLI flies them (callgrind)", "k instructions"),
    ("JSBSimQuad.step alone, hover commands held (callgrind)", "k instructions"),
    ("JSBSim alone / SIL, in instructions", ""),
)


def rows() -> list[tuple[str, float, float, str, str]]:
    """(name, median, best, unit, note) for ``tools.bench``: one run, so median and best are the one figure."""
    if valgrind() is None:
        return [(name, math.nan, math.nan, unit, "valgrind is not installed: no figure") for name, unit in ROWS]
    m = measure()
    import autopilot.vehicle  # what the children import too (they inherit PYTHONPATH)

    build = "compiled build" if autopilot.vehicle.__file__.endswith(".so") else "pure Python"
    figures = (m.sil_per_tick / 1e3, m.jsbsim_per_tick / 1e3, m.ratio)
    notes = (f"{build}; 3 laps less 1 ({m.lap_ticks} ticks)", "4 physics steps (1 kHz) per tick",
             "the machine's load does not move it; not a time (section 3 is)")
    return [(name, x, x, unit, note) for (name, unit), x, note in zip(ROWS, figures, notes, strict=True)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.bench_instructions",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--child", nargs=2, metavar=("WHAT", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        what, n = args.child
        children = {"sil": _child_sil, "jsbsim": _child_jsbsim}
        if what not in children or not n.isdigit():
            parser.error(f"--child sil|jsbsim N, not {what} {n}")
        print(children[what](int(n)))
        return 0
    m = measure()
    print(f"SIL tick {m.sil_per_tick / 1e3:.1f}k instructions, JSBSim alone {m.jsbsim_per_tick / 1e3:.1f}k, "
          f"ratio {m.ratio:.3f} (the laps between: {m.lap_ticks} ticks)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
