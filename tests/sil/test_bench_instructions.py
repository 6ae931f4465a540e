"""tools.bench's instruction counts (section 10): counted under callgrind from a flight's first tick to its last, so
they scale with the ticks flown and not with the process's start-up."""

import json
import math

import pytest

from tools.bench import __main__ as bench
from tools.bench import bench_instructions

needs_valgrind = pytest.mark.skipif(bench_instructions.valgrind() is None, reason="valgrind is not installed")


@needs_valgrind
def test_the_count_is_of_the_ticks_flown_not_of_the_start_up():
    short = bench_instructions.count("jsbsim", "20")
    long = bench_instructions.count("jsbsim", "40")
    assert (short.ticks, long.ticks) == (20, 40)
    per_tick = (long.instructions - short.instructions) / 20
    # Four JSBSim steps and the wrapper's truth a tick: ~190k pure, ~175k compiled. Start-up counted (the imports,
    # JSBSim's model load: ~600M) or nothing counted would be far outside.
    assert 100e3 < per_tick < 400e3, per_tick
    # Counted from the first tick: twice the ticks, twice the instructions (within the 0.3 % that the same run
    # varies by from process to process).
    assert long.instructions == pytest.approx(2 * short.instructions, rel=0.02)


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
