"""How the suite shares the machine's cores (pytest-xdist, ``-n 2 --dist loadgroup`` in pyproject's addopts).

Each test file is one unit of work, run whole by one worker: a module's fixture (tests/clients/test_mavsdk.py's
one flight, in order) is set up once, as in a serial run. A few files share a group and so a worker, one after
the other:

- ``cores``: the files that keep both cores busy on their own (a pool of two flights, Ray, a swarm of vehicles)
  and the ones that time the wall clock (SkipIfStarved: a vehicle paced to real time, measured). Run beside each
  other, a two-core file would starve the timing of the other worker's paced vehicle; in one group they take
  turns, and beside each of them the other worker runs one process at a time.

The heaviest units are handed out first (``FIRST``), so that the last unit to start is a short one and both
workers finish together.

How many workers (``-n auto``): two for a run of directories (``pytest``, ``pytest tests/sil``); none for a run of
named files or tests (``pytest tests/unit/test_x.py``), which then runs in this process, in file order, as before:
starting two workers costs more than such a run takes. ``-n 0`` / ``-n 2`` on the command line, or
PYTEST_XDIST_AUTO_NUM_WORKERS, decide instead.
"""

from __future__ import annotations

import os

import pytest

WORKERS = 2  # the CI machine's cores; the groups below are made for two

CORES = "cores"
GROUPS = {
    # Two processes of their own: a pool of two (seeds, the plug-in's campaign), Ray's two workers, a swarm.
    "tests/sil/test_seed_distribution.py": CORES,
    "tests/sil/test_example_plugin.py": CORES,
    "tests/sil/test_campaign.py": CORES,
    "tests/gcs/test_swarm_gcs.py": CORES,
    # Timing a vehicle paced to real time against the wall clock.
    "tests/mavlink/test_paced_ground_station.py": CORES,
    "tests/sil/test_paced_wait.py": CORES,
}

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
