"""Clocks, tick statistics, rate groups and the fixed-rate scheduler (with fake timers: nothing waits)."""

from __future__ import annotations

import math

import pytest

from autopilot.core import clock as clock_module
from autopilot.core.clock import RateGroup, Scheduler, SimClock, TickStats, WallClock

# --- SimClock ----------------------------------------------------------------------------------------


def test_sim_clock_moves_only_when_advanced():
    c = SimClock(start_s=2.0)
    assert c.now() == 2.0
    assert c.now() == 2.0
    c.advance(0.004)
    c.advance(0.0)
    assert c.now() == pytest.approx(2.004)


@pytest.mark.parametrize("dt", [-0.001, math.nan])
def test_sim_clock_refuses_to_go_back_or_to_nan(dt):
    c = SimClock(1.0)
    with pytest.raises(ValueError, match="forward"):
        c.advance(dt)
    assert c.now() == 1.0


def test_sim_clock_sleep_jumps_forward_never_back():
    c = SimClock(1.0)
    c.sleep_until(3.5)
    assert c.now() == 3.5
    c.sleep_until(2.0)
    assert c.now() == 3.5


# --- WallClock (time module replaced: no real waiting) -----------------------------------------------


class FakeTime:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t
        self.sleeps: list[float] = []

    def monotonic(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s


@pytest.fixture
def fake_time(monkeypatch):
    fake = FakeTime()
    monkeypatch.setattr(clock_module.time, "monotonic", fake.monotonic)
    monkeypatch.setattr(clock_module.time, "sleep", fake.sleep)
    return fake


def test_wall_clock_counts_from_construction(fake_time):
    c = WallClock()
    assert c.now() == 0.0
    fake_time.t += 1.5
    assert c.now() == pytest.approx(1.5)


def test_wall_clock_sleeps_the_remaining_time_only(fake_time):
    c = WallClock()
    fake_time.t += 0.3
    c.sleep_until(1.0)
    assert fake_time.sleeps == [pytest.approx(0.7)]
    assert c.now() == pytest.approx(1.0)
    c.sleep_until(0.5)  # already past: no sleep at all
    assert len(fake_time.sleeps) == 1


def test_real_wall_clock_never_runs_backwards():
    c = WallClock()
    readings = [c.now() for _ in range(1000)]
    assert readings == sorted(readings)
    assert readings[0] >= 0.0


# --- TickStats ------------------------------------------------------------------------------------------


def test_tick_stats_count_overruns_max_and_mean():
    s = TickStats(period_s=0.004)
    assert (s.ticks, s.mean_duration_s, s.load) == (0, 0.0, 0.0)
    for duration, jitter in [(0.001, 0.0), (0.005, -0.0002), (0.004, 0.0001), (0.006, 0.0)]:
        s.record(duration, jitter)
    assert s.ticks == 4
    assert s.overruns == 2  # exactly one period is not an overrun
    assert s.max_duration_s == 0.006
    assert s.max_jitter_s == pytest.approx(0.0002)  # early counts as much as late
    assert s.mean_duration_s == pytest.approx(0.004)
    assert s.load == pytest.approx(1.0)


# --- RateGroup -------------------------------------------------------------------------------------------


def test_rate_group_runs_every_nth_tick():
    g = RateGroup(250, 50)
    assert g.divider == 5
    assert g.rate_hz == 50
    assert [t for t in range(16) if g.due(t)] == [0, 5, 10, 15]


def test_rate_group_at_the_loop_rate_runs_every_tick():
    g = RateGroup(250, 250)
    assert all(g.due(t) for t in range(10))


@pytest.mark.parametrize(("loop_hz", "rate_hz"), [(250, 60), (250, 100), (250, 500), (250, 0.0001 + 50)])
def test_rate_group_refuses_rates_that_do_not_divide_the_loop(loop_hz, rate_hz):
    with pytest.raises(ValueError, match="whole number"):
        RateGroup(loop_hz, rate_hz)


# --- Scheduler ---------------------------------------------------------------------------------------------


class FakeTimer:
    """A CPU timer whose ticks take whatever the test says."""

    def __init__(self, durations) -> None:
        self.durations = list(durations)
        self.t = 0.0
        self._started = False

    def __call__(self) -> float:
        if self._started:
            self.t += self.durations.pop(0)
        self._started = not self._started
        return self.t


@pytest.mark.parametrize("hz", [0, -250, math.nan, math.inf])
def test_scheduler_refuses_a_bad_rate(hz):
    with pytest.raises(ValueError, match="positive"):
        Scheduler(SimClock(), hz)


def test_scheduler_calls_fn_on_the_period_grid_with_the_tick_count():
    clock = SimClock()
    sched = Scheduler(clock, 250, timer=FakeTimer([0.001] * 5))
    calls = []
    for _ in range(5):
        sched.run_tick(lambda tick, now: calls.append((tick, now)))
    assert [t for t, _ in calls] == [0, 1, 2, 3, 4]
    assert [now for _, now in calls] == pytest.approx([0.0, 0.004, 0.008, 0.012, 0.016])
    assert sched.tick == 5
    assert sched.stats.ticks == 5
    assert sched.stats.overruns == 0
    assert sched.stats.max_jitter_s == 0.0


def test_scheduler_counts_overruns_measured_by_its_timer():
    clock = SimClock()
    durations = [0.001, 0.0041, 0.002, 0.010, 0.003]
    sched = Scheduler(clock, 250, timer=FakeTimer(durations))
    for _ in durations:
        sched.run_tick(lambda tick, now: None)
    assert sched.stats.overruns == 2
    assert sched.stats.max_duration_s == pytest.approx(0.010)
    assert sched.stats.mean_duration_s == pytest.approx(sum(durations) / 5)


class LateClock(SimClock):
    """Wakes up ``late_s`` after the time asked for, as a busy host does."""

    def __init__(self, late_s: float) -> None:
        super().__init__()
        self.late_s = late_s

    def sleep_until(self, t_s: float) -> None:
        super().sleep_until(t_s + self.late_s)


def test_scheduler_records_start_jitter_and_keeps_the_grid():
    clock = LateClock(0.0005)
    sched = Scheduler(clock, 100, timer=FakeTimer([0.0] * 4))
    starts = []
    for _ in range(4):
        sched.run_tick(lambda tick, now: starts.append(now))
    assert sched.stats.max_jitter_s == pytest.approx(0.0005)
    # Lateness does not accumulate: every start is 0.5 ms after its slot on the 10 ms grid.
    assert starts == pytest.approx([0.0005, 0.0105, 0.0205, 0.0305])


def test_scheduler_skips_ahead_after_a_stall_instead_of_bursting():
    clock = SimClock()
    sched = Scheduler(clock, 100, timer=FakeTimer([0.0] * 4))
    starts = []

    def stall_once(tick, now):
        starts.append(now)
        if tick == 0:
            clock.advance(0.5)  # e.g. a debugger stop

    for _ in range(4):
        sched.run_tick(stall_once)
    assert starts[0] == 0.0
    assert starts[1] == pytest.approx(0.5)  # late, and the jitter says so
    assert sched.stats.max_jitter_s == pytest.approx(0.49)
    # Then one period after the late tick, not the 48 missed slots back to back.
    assert starts[2:] == pytest.approx([0.51, 0.52])
