"""tools.bench's instruction counts (section 10): counted under callgrind from a flight's first tick to its last, so
they scale with the ticks flown and not with the process's start-up."""

import pytest

from tools.bench import bench_instructions

pytestmark = pytest.mark.skipif(bench_instructions.valgrind() is None, reason="valgrind is not installed")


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


def test_a_failed_child_is_one_readable_error():
    with pytest.raises(RuntimeError, match="callgrind run nothing 1 failed"):
        bench_instructions.count("nothing", "1")
