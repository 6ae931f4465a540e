"""``autopilot campaign``: fly a campaign of lockstep SIL runs from a TOML spec, and refly one of its runs.

    autopilot campaign run SPEC --out DIR [--workers N] [--ray [ADDRESS]]
    autopilot campaign replay SPEC --run K [--out DIR]
    autopilot campaign compare DIR_A DIR_B

``run`` flies every run of SPEC (``autopilot.runtime.campaign_spec``) that DIR's journal does not have yet, on a
process pool of N workers (default: every core) or on Ray (``--ray``: a local Ray; ``--ray ADDRESS``: that
cluster), then writes DIR/runs.parquet, runs.csv, report.md and the plots. Killed, it resumes where it stopped
when run again with the same SPEC and DIR. ``replay`` flies run K again with its flight log in
DIR/replay-K/log and, when DIR holds the campaign, says whether its row is the same (exit 1 if not). ``compare``
checks that two folders of the same spec (the pool's and Ray's, two machines') hold the same rows, run for run, every
column but the machine's times (exit 1 if not), and prints each one's runs per CPU-hour.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from autopilot.cli.common import EXIT_FAILED, EXIT_OK

LOCAL_RAY = "local"


def _workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of workers >= 1, got {text!r}")
    return n


def _run_index(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected a run index >= 0, got {text!r}")
    return n


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    campaign = sub.add_parser("campaign", help="fly a campaign of SIL runs from a TOML spec (and replay one)")
    what = campaign.add_subparsers(dest="campaign_command", required=True)
    run = what.add_parser("run", help="fly the spec's runs; resumes a killed campaign in the same --out")
    run.add_argument("spec", type=Path, help="the campaign's TOML file (examples/campaign_beta.toml)")
    run.add_argument("--out", type=Path, required=True, help="the campaign's folder: journal, rows, report")
    run.add_argument("--workers", type=_workers, help="worker processes (default: every core); local Ray's CPUs")
    run.add_argument("--ray", nargs="?", const=LOCAL_RAY, metavar="ADDRESS",
                     help="run on Ray: a local Ray, or the cluster at ADDRESS (auto, ray://HOST:10001)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=cmd_run)
    replay = what.add_parser("replay", help="fly one run of the spec again, with its flight log")
    replay.add_argument("spec", type=Path)
    replay.add_argument("--run", type=_run_index, required=True, metavar="K", help="the run's index (the row's run)")
    replay.add_argument("--out", type=Path, default=Path("."),
                        help="where the flight log goes (DIR/replay-K/log); the campaign's folder to compare rows")
    replay.set_defaults(func=cmd_replay)
    compare = what.add_parser("compare", help="check two folders of one spec hold the same rows, run for run")
    compare.add_argument("a", type=Path, metavar="DIR_A", help="a campaign's --out folder")
    compare.add_argument("b", type=Path, metavar="DIR_B", help="another --out folder of the same spec")
    compare.set_defaults(func=cmd_compare)


def cmd_run(args: argparse.Namespace) -> int:
    import io

    from autopilot.runtime.campaign import SIL_KEYWORDS, run_campaign
    from autopilot.runtime.campaign_spec import load_spec

    spec = load_spec(args.spec, SIL_KEYWORDS)
    executor = "ray" if args.ray is not None else "pool"
    address = None if args.ray in (None, LOCAL_RAY) else args.ray
    try:
        rows = run_campaign(spec, args.out, args.workers, executor, address,
                            progress=io.StringIO() if args.quiet else sys.stderr)
    except KeyboardInterrupt:
        print(f"autopilot campaign: interrupted; the finished runs are in {args.out}; the same command resumes",
              file=sys.stderr)
        return EXIT_FAILED
    done = sum(r["outcome"] == "completed" for r in rows)
    print(f"{len(rows)} runs ({done} completed) -> {args.out / 'report.md'}")
    return EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    from autopilot.runtime.campaign import JOURNAL, SIL_KEYWORDS, Journal, replay, same_row
    from autopilot.runtime.campaign_spec import METRICS, load_spec

    spec = load_spec(args.spec, SIL_KEYWORDS)
    row, log_dir = replay(spec, args.run, args.out)
    print(f"run {args.run}: " + ", ".join(f"{k} {v}" for k, v in spec.runs[args.run].inputs))
    for column, _ in METRICS:
        if column != "error":
            print(f"  {column}: {row[column]!r}")
    if row["error"]:
        print("  error: " + row["error"].strip().splitlines()[-1])
    logs = sorted(str(p) for p in log_dir.rglob("*.ulg")) if log_dir.exists() else []
    print(f"flight log: {logs[-1]}" if logs else f"flight log: none in {log_dir} (the run never armed)")
    if not (args.out / JOURNAL).exists():
        return EXIT_OK
    journal = Journal(args.out, spec)
    journal.close()
    old = journal.rows.get(args.run)
    if old is None:
        print(f"the campaign in {args.out} has not flown run {args.run} yet")
        return EXIT_OK
    diff = same_row(old, row)
    if diff:
        print(f"NOT the campaign's row: {', '.join(diff)} differ", file=sys.stderr)
        return EXIT_FAILED
    print(f"the campaign's row, every column but the machine's wall_time_s and cpu_time_s identical "
          f"({args.out / JOURNAL})")
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    from autopilot.runtime.campaign import JOURNAL, Comparison, cpu_throughput, read_journal

    (head_a, rows_a), (head_b, rows_b) = read_journal(args.a), read_journal(args.b)
    if head_a["spec_sha256"] != head_b["spec_sha256"]:
        print(f"{args.a} and {args.b} hold different campaigns ({head_a.get('campaign')!r}, "
              f"{head_b.get('campaign')!r}: another spec digest in {JOURNAL})", file=sys.stderr)
        return EXIT_FAILED
    for folder, rows in ((args.a, rows_a), (args.b, rows_b)):
        n, cpu_s, per_hour = cpu_throughput(rows.values())
        print(f"{folder}: {len(rows)} of {head_a['runs']} runs; {cpu_s:.0f} s of CPU in its runs, "
              f"{per_hour:.0f} runs per CPU-hour")
    c = Comparison(rows_a, rows_b)
    for k, columns in list(c.differ.items())[:10]:
        print(f"  run {k}: {', '.join(columns)} differ", file=sys.stderr)
    if len(c.differ) > 10:
        print(f"  ... and {len(c.differ) - 10} runs more", file=sys.stderr)
    for folder, only in ((args.a, c.only_a), (args.b, c.only_b)):
        if only:
            print(f"  only {folder} has runs {_ranges(only)}", file=sys.stderr)
    if not c.identical:
        print(f"NOT the same: {len(c.differ)} of {len(c.common)} common runs differ", file=sys.stderr)
        return EXIT_FAILED
    print(f"the same {len(c.common)} rows, run for run, every column but the machine's wall_time_s and cpu_time_s")
    return EXIT_OK


def _ranges(runs: list[int]) -> str:
    """[0, 1, 2, 5] -> "0-2, 5" (sorted input)."""
    spans: list[list[int]] = []
    for k in runs:
        if spans and k == spans[-1][1] + 1:
            spans[-1][1] = k
        else:
            spans.append([k, k])
    return ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in spans)
