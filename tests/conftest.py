"""How the suite shares the machine's cores (pytest-xdist: `-n auto --dist loadgroup` in pyproject's addopts).

Each test file is one unit of work, run whole by one worker: a module's fixture (tests/clients/test_mavsdk.py's
one flight, in order) is set up once, as in a serial run. A few files share a group and so a worker, one after
the other:

- ``cores``: the files that keep both cores busy on their own (a pool of two flights, Ray, a swarm of vehicles)
  and the ones that time the wall clock (SkipIfStarved: a vehicle paced to real time, measured). Run beside each
  other, a two-core file would starve the timing of the other worker's paced vehicle; in one group they take
  turns, and beside each of them the other worker runs one process at a time.

While a test of a ``TIMED`` file runs, the other worker starts no test (``_cores_to_the_timed``): it finishes the
one it is in, then waits. The machine's other users may still starve a timing (SkipIfStarved says so); this
suite's own second worker does not.

The heaviest units are handed out first (``FIRST``), so that the last unit to start is a short one and both
workers finish together.

How many workers (``-n auto``): two for a run of directories (``pytest``, ``pytest tests/sil``); none for a run of
named files or tests (``pytest tests/unit/test_x.py``), which then runs in this process, in file order, as before:
starting two workers costs more than such a run takes. ``-n 0`` / ``-n 2`` on the command line, or
PYTEST_XDIST_AUTO_NUM_WORKERS, decide instead.
"""

from __future__ import annotations

import fcntl
import os
import signal
import time

import pytest
from pymavlink import mavutil

# A suite started in the background of a non-interactive shell (`cmd &` in a script) inherits SIGINT ignored, and so
# would every process it starts: Python then installs no KeyboardInterrupt, and the tests that press Ctrl-C on a CLI
# (tests/hil, tests/gcs_view) wait for an exit that never comes. A handler here (in each worker too) is not
# inherited through exec, so the CLIs start with SIGINT at its default, as from a terminal.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

WORKERS = 2  # the CI machine's cores; the groups below are made for two

CORES = "cores"
GROUPS = {
    # Two processes of their own: a pool of two (seeds, the plug-in's campaign), Ray's two workers, a swarm.
    "tests/sil/test_seed_distribution.py": CORES,
    "tests/sil/test_example_plugin.py": CORES,
    "tests/sil/test_campaign.py": CORES,
    "tests/gcs/test_swarm_gcs.py": CORES,
    # The simulator and the autopilot as two processes at --speed max, each with a wall-clock timeout: in the
    # first two-worker run (the machine at a load of 11 besides) all four HIL pairs timed out, while the other
    # worker was in this group's Ray, pools or swarm; serially, on the same machine, three of them had too.
    "tests/hil/test_hil_processes.py": CORES,
    "tests/hil/test_hil_silence.py": CORES,
    # Timing a vehicle paced to real time against the wall clock.
    "tests/mavlink/test_paced_ground_station.py": CORES,
    "tests/sil/test_paced_wait.py": CORES,
}

# The files that measure wall-clock timing (SkipIfStarved): each of their tests runs with the other worker idle.
TIMED = {"tests/mavlink/test_paced_ground_station.py", "tests/sil/test_paced_wait.py"}
LOCK_WAIT_S = 600.0  # longer than any one test; past it a timed test runs anyway (and may skip, starved)

# The units of work that take longest (seconds of wall time in a serial run, --durations), heaviest first.
FIRST = [
    CORES,
    "tests/clients/test_mavsdk.py",
    "tests/clients/test_mavsdk_calibration.py",
    "tests/gcs/test_calibrate_cli.py",
    "tests/logs/test_logs_end_to_end.py",
    "tests/sil/test_experiments.py",
    "tests/gcs/test_cli_end_to_end.py",
]


def _lock(fd: int, how: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            fcntl.flock(fd, how | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)


@pytest.fixture(autouse=True)
def _cores_to_the_timed(request, tmp_path_factory):
    """A readers-writer lock between the workers, on files in the session's temporary directory (both workers'
    basetemps are in it): a timed test holds ``run`` exclusively, any other test shares it. A timed test first
    takes ``turn``, which every other test passes through on its way in, so the other worker cannot keep
    ``run`` shared for ever by starting one test after another."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield  # one process: nothing runs beside the test
        return
    shared = tmp_path_factory.getbasetemp().parent
    timed = request.node.nodeid.split("::", 1)[0] in TIMED
    with open(shared / "cores.turn", "a") as turn, open(shared / "cores.run", "a") as run:
        if timed:
            got_turn = _lock(turn.fileno(), fcntl.LOCK_EX, LOCK_WAIT_S)
            got_run = _lock(run.fileno(), fcntl.LOCK_EX, LOCK_WAIT_S)
        else:
            got_turn = _lock(turn.fileno(), fcntl.LOCK_SH, LOCK_WAIT_S)
            got_run = _lock(run.fileno(), fcntl.LOCK_SH, LOCK_WAIT_S)
            if got_turn:
                fcntl.flock(turn.fileno(), fcntl.LOCK_UN)
        try:
            yield
        finally:
            if got_run:
                fcntl.flock(run.fileno(), fcntl.LOCK_UN)
            if timed and got_turn:
                fcntl.flock(turn.fileno(), fcntl.LOCK_UN)


@pytest.fixture(autouse=True)
def _pymavlink_dialect_restored():
    """``mavutil.mavlink_connection(dialect=...)`` sets the dialect of every later connection in the process: after
    a test that named "common", a station that names none in the same worker cannot decode development-only
    messages (CURRENT_MODE), and pymavlink hands those on undecoded without checking their signature. Each test
    starts from the dialect the process started with."""
    module, dialect, mavlink20 = mavutil.mavlink, mavutil.current_dialect, os.environ.get("MAVLINK20")
    yield
    mavutil.mavlink, mavutil.current_dialect = module, dialect
    if mavlink20 is None:
        os.environ.pop("MAVLINK20", None)
    else:
        os.environ["MAVLINK20"] = mavlink20


def _unit(item: pytest.Item) -> str:
    path = item.nodeid.split("::", 1)[0]
    return GROUPS.get(path, path)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # An xdist worker runs with dist "no" and loadgroup set (xdist's remote.setup_config).
    if not (getattr(config.option, "loadgroup", False) or getattr(config.option, "dist", "no") == "loadgroup"):
        return  # a serial run: file order, no groups
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(_unit(item)))
    rank = {unit: i for i, unit in enumerate(FIRST)}
    # A stable sort: within a unit the tests keep their order (a module's flight is a sequence).
    items.sort(key=lambda item: rank.get(_unit(item), len(FIRST)))


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None  # xdist's own reading of it
    here = config.invocation_params.dir
    named_files = bool(config.args) and all((here / arg.split("::", 1)[0]).is_file() for arg in config.args)
    if named_files or (os.cpu_count() or 1) < 2:
        return 0
    return WORKERS
