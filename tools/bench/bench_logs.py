"""What the flight log costs: ``python -m tools.bench.bench_logs [--quick]``.

1. Write cost per tick: the vehicle hovers in SIL (HOLD, 2.5 m, armed, so logging) and one tick's bus
   messages are recorded; then (a) those ticks are encoded into a buffer by the logger's own encoders (the
   work inside the bus callbacks) and (b) the same bytes are written to a file in 64 kB chunks as the
   logger flushes them, both per tick; and (c) ``Sil.step`` with the logger on against the same run with
   ``SDLOG_MODE`` -1 (the whole difference: encoding, buffering, flushing, the extra callbacks).
2. Log size: bytes per minute of flight, hovering and flying the paper's square (``square.txt``), and the
   three biggest topics.
3. Download: what serving costs the vehicle per tick (``LogService.tick``, PER_TICK chunks read and
   encoded), and the rate over loopback: ``autopilot sil`` as a process (``--speed 1`` and ``--speed max``)
   serving a 2 MB log to ``mavlink_gcs.logs.download`` on a bare pymavlink connection, kB/s. Paced, the
   loop also ticks its services while it waits for the next tick, so the idle time serves more.

Medians over repeats; nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from autopilot.core.messages import FlightMode
from autopilot.flightlog.logger import FlightLogger
from autopilot.runtime import scenario
from autopilot.runtime.assemble import flight_logger
from autopilot.runtime.sil import Sil

SQUARE = Path(__file__).resolve().parents[1] / "scenarios" / "square.txt"
UTC = 1_700_000_000.0


def _hovering(tmp: Path, log: bool) -> tuple[Sil, FlightLogger]:
    sil = Sil(seed=0)
    if not log:
        sil.params.set("SDLOG_MODE", -1)
    logger = flight_logger(sil, tmp / "log", lambda: UTC)
    c = sil.vehicle.commander
    sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    c.arm()
    c.takeoff(2.5)
    sil.run_until(lambda: c.mode is c.modes[FlightMode.HOLD], timeout_s=20)
    sil.run_for(2.0)
    return sil, logger


def _step_ns(sil: Sil, ticks: int) -> float:
    times = []
    for _ in range(ticks):
        t0 = time.perf_counter_ns()
        sil.step()
        times.append(time.perf_counter_ns() - t0)
    return statistics.fmean(times)


def write_cost(repeats: int, ticks: int) -> dict[str, tuple[float, float]]:
    """(median, best) microseconds per tick: encode, file write, and the whole Sil.step difference."""
    with tempfile.TemporaryDirectory() as d:
        sil, logger = _hovering(Path(d), True)
        log = logger._open
        tick_messages: list[list[tuple]] = []
        current: list[tuple] = []
        for name, encode in log.encoders.items():
            sil.vehicle.bus.subscribe(name, lambda m, e=encode: current.append((e, m)))
        for _ in range(ticks):
            current = []
            sil.step()
            tick_messages.append(current)
        logger.close()
        encode_us, write_us = [], []
        for _ in range(repeats):
            buf = bytearray()
            t0 = time.perf_counter_ns()
            for tick in tick_messages:
                for encode, m in tick:
                    buf.extend(encode(m))
            encode_us.append((time.perf_counter_ns() - t0) / ticks / 1e3)
            with open(Path(d) / "w.bin", "wb") as f:
                t0 = time.perf_counter_ns()
                for i in range(0, len(buf), 64 * 1024):
                    f.write(buf[i:i + 64 * 1024])
                    f.flush()
                write_us.append((time.perf_counter_ns() - t0) / ticks / 1e3)
        on, off = [], []
        sil_on, logger_on = _hovering(Path(d) / "on", True)
        sil_off, _ = _hovering(Path(d) / "off", False)
        assert logger_on.active
        for _ in range(repeats):
            on.append(_step_ns(sil_on, ticks) / 1e3)
            off.append(_step_ns(sil_off, ticks) / 1e3)
        logger_on.close()
    diff = [a - b for a, b in zip(on, off, strict=True)]
    return {"encode": (statistics.median(encode_us), min(encode_us)),
            "write": (statistics.median(write_us), min(write_us)),
            "on": (statistics.median(on), min(on)), "off": (statistics.median(off), min(off)),
            "diff": (statistics.median(diff), min(diff))}


def _per_minute(path: Path) -> tuple[float, float, str]:
    """MB per minute of the log's own span, its span in s, and its three biggest topics."""
    from mavlink_gcs.ulog import read

    log = read(path)
    span_s = (log.last_timestamp_us - log.start_us) / 1e6
    size = path.stat().st_size
    by_topic = sorted(((a.nbytes + 5 * len(a), n) for n, a in log.data.items()), reverse=True)[:3]
    top = ", ".join(f"{n} {b / size * 100:.0f} %" for b, n in by_topic)
    return size / 1e6 / (span_s / 60.0), span_s, top


def size_per_minute() -> dict[str, tuple[float, str]]:
    """MB per minute of flight, hovering and in the square scenario, and the biggest topics."""
    out = {}
    with tempfile.TemporaryDirectory() as d:
        sil, logger = _hovering(Path(d) / "hover", True)
        sil.run_for(60.0)
        mb, span, top = _per_minute(logger.stop())
        out["hover"] = (mb, f"{span:.0f} s armed; biggest: {top}")
        sil = Sil(seed=0)
        logger = flight_logger(sil, Path(d) / "square" / "log", lambda: UTC)
        scenario.run(sil, scenario.load(SQUARE), str(SQUARE), log=lambda s: None)
        logger.close()
        mb, span, top = _per_minute(logger.logs_written[0])
        out["square"] = (mb, f"square.txt, {span:.0f} s armed")
    return out


def download_rate(speed: str, repeats: int, size: int = 2_000_000) -> tuple[float, float, int]:
    """(median, best) kB/s and the LOG_REQUEST_DATA count of the last run, over UDP loopback."""
    from pymavlink import mavutil

    from mavlink_gcs import logs

    rates, requests = [], 0
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "log" / "2024-01-01" / "00_00_00.ulg"
        path.parent.mkdir(parents=True)
        path.write_bytes(os.urandom(size))
        gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
        port = gcs.port.getsockname()[1]
        proc = subprocess.Popen([sys.executable, "-m", "autopilot", "sil", "--speed", speed, "--quiet",
                                 "--mavlink", f"udpout:127.0.0.1:{port}", "--state-dir", d],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            if gcs.wait_heartbeat(timeout=30) is None:
                raise RuntimeError("no heartbeat from autopilot sil")
            entries = logs.list_logs(gcs)
            for i in range(repeats):
                got = logs.download(gcs, 0, Path(d) / f"got{i}.ulg", entries[0].size, timeout_s=10)
                if (Path(d) / f"got{i}.ulg").read_bytes() != path.read_bytes():
                    raise RuntimeError("downloaded log differs from the file")
                rates.append(got.rate_bytes_s / 1e3)
                requests = got.requests
        finally:
            gcs.close()
            proc.terminate()
            proc.wait(timeout=10)
    return statistics.median(rates), max(rates), requests


def serve_cost(repeats: int, ticks: int = 200) -> tuple[float, float]:
    """(median, best) microseconds of one LogService.tick sending its PER_TICK LOG_DATA (read, encode; no
    socket): what a download adds to a tick of the vehicle's loop."""
    from autopilot.flightlog.store import LogStore
    from autopilot.mavlink.endpoint import Endpoint
    from autopilot.mavlink.services.logs import PER_TICK, TO_END, LogService

    per = []
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "2024-01-01" / "00_00_00.ulg"
        path.parent.mkdir(parents=True)
        path.write_bytes(os.urandom(PER_TICK * 90 * ticks * 2))
        ep = Endpoint()
        service = LogService(LogStore(d), ep.send)
        for _ in range(repeats):
            service._request_data(0, 0, TO_END)
            t0 = time.perf_counter_ns()
            for _ in range(ticks):
                service.tick(0.0)
            per.append((time.perf_counter_ns() - t0) / ticks / 1e3)
            ep.drain()
    return statistics.median(per), min(per)


def rows(repeats: int = 7, quick: bool = False) -> list[tuple[str, float, float, str, str]]:
    """Rows for the benchmark table: (measurement, median, best, unit, note)."""
    ticks = 500 if quick else 2500
    c = write_cost(repeats, ticks)
    out = [
        ("flight log: encode one tick's messages (hover)", *c["encode"], "us/tick", "the logger's bus callbacks"),
        ("flight log: write the bytes to the file, 64 kB chunks", *c["write"], "us/tick", "page cache, no fsync"),
        ("Sil.step with the logger on", *c["on"], "us/tick", "hover, armed"),
        ("Sil.step with SDLOG_MODE -1", *c["off"], "us/tick", "same flight, no log"),
        ("  difference: what logging costs a tick", *c["diff"], "us/tick", "period 4000 us at 250 Hz"),
    ]
    from autopilot.mavlink.services.logs import PER_TICK

    out.append(("log download: LogService.tick, vehicle side", *serve_cost(repeats), "us/tick",
                f"{PER_TICK} LOG_DATA read + encoded (no socket): {PER_TICK * 90 * 250 / 1e3:.0f} kB/s at 250 Hz"))
    for what, (mb, note) in size_per_minute().items():
        out.append((f"flight log size, {what}", mb, mb, "MB/min", note))
    for speed in ("1", "max"):
        med, best, requests = download_rate(speed, 1 if quick else min(repeats, 3))
        out.append((f"log download over UDP loopback, autopilot sil --speed {speed}", med, best, "kB/s",
                    f"2 MB log, mavlink_gcs.logs, {requests} requests"))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.bench_logs", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeats", type=int, default=None)
    args = parser.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 7)
    print("| measurement | median | best | unit | note |\n|---|--:|--:|---|---|")
    for name, med, best, unit, note in rows(repeats, args.quick):
        print(f"| {name} | {med:.2f} | {best:.2f} | {unit} | {note} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
