"""tools.bench's instruction counts (section 10): two processes under callgrind, one flying more than the other; the
difference is what the ticks between them cost."""

import json
import math

import pytest

from tools.bench import __main__ as bench
from tools.bench import bench_instructions

# .ci/run installs valgrind where it is missing, so CI always runs these.
needs_valgrind = pytest.mark.skipif(bench_instructions.valgrind() is None, reason="valgrind is not installed")


@needs_valgrind
def test_the_difference_of_two_processes_is_the_ticks_between_them():
    short = bench_instructions.count("jsbsim", "100")
    long = bench_instructions.count("jsbsim", "2100")
    assert (short.ticks, long.ticks) == (100, 2100)
    per_tick = (long.instructions - short.instructions) / 2000
    # Four JSBSim steps and the wrapper's truth a tick: ~190k pure, ~175k compiled. The start-up both processes
    # count (~600M) cancels out but for its wobble (~10M, 5k a tick here); a child that flew nothing gives ~0.
    assert 100e3 < per_tick < 400e3, per_tick


@needs_valgrind
def test_a_failed_child_is_one_readable_error():
    with pytest.raises(RuntimeError, match="callgrind run nothing 1 failed"):
        bench_instructions.count("nothing", "1")


def test_without_valgrind_the_rows_say_so_and_carry_no_figure(monkeypatch):
    monkeypatch.setattr(bench_instructions, "valgrind", lambda: None)
    rows = bench_instructions.rows()
    assert [r[0] for r in rows] == [name for name, _unit in bench_instructions.ROWS]
    assert all(math.isnan(r[1]) and "valgrind is not installed" in r[4] for r in rows)
    doc = bench.to_json([bench.Row("10", *r) for r in rows], argv=["--sections", "10"], repeats=1, quick=False,
                        duration_s=0.0)
    assert [r["median"] for r in json.loads(json.dumps(doc, allow_nan=False))["rows"]] == [None, None, None]
