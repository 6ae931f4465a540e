"""MAVLink over UDP loopback at real-time pacing, as a ground station sees it:
``python -m tools.bench.bench_mavlink``. Full parameter download, a 500-item mission upload and
COMMAND_ACK latency, with the SIL paced by ``Sil.run_paced`` (links polled while it waits) and pymavlink
as the ground station in a thread (in a process of its own for the 250 Hz ATTITUDE run, which counts loop
overruns). Medians of repeated runs; nothing here asserts a speed."""

from __future__ import annotations

import multiprocessing
import statistics
import threading
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import development as M

from autopilot.mavlink.server import MavlinkServer
from autopilot.runtime.sil import Sil


def _rig():
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = gcs.port.getsockname()[1]
    sil = Sil(seed=0)
    server = MavlinkServer(sil.bus, sil.commands, sil.params, sil.origin, urls=[f"udpout:127.0.0.1:{port}"])
    sil.services.append(server.poll)
    sil.idle.append(server.poll)
    sil.wake_fds.append(server.transport.fds)  # as assemble() wires it: a packet wakes the waiting loop
    return gcs, sil, server


def _waypoints(origin, n):
    items = []
    for i in range(n):
        lat, lon, _ = origin.to_global(float(i % 20), float(i // 20), 0.0)
        items.append(M.MAVLink_mission_item_int_message(1, 1, i, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                         M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.5, 0.0, float("nan"),
                                                         round(lat * 1e7), round(lon * 1e7), 2.5, 0))
    return items


def measure() -> dict[str, float]:
    gcs, sil, server = _rig()
    out: dict[str, float] = {}

    def station():
        if not gcs.wait_heartbeat(timeout=10):
            return
        t0 = time.perf_counter()
        gcs.mav.param_request_list_send(1, 1)
        seen, count = set(), None
        while time.perf_counter() - t0 < 10 and (count is None or len(seen) < count):
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if m is not None:
                seen.add(m.param_index)
                count = m.param_count
        out["params_s"] = time.perf_counter() - t0
        items = _waypoints(server.origin, 500)
        t0 = time.perf_counter()
        gcs.mav.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
        while time.perf_counter() - t0 < 20:
            m = gcs.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=1.0)
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                out["mission500_s"] = time.perf_counter() - t0
                break
            gcs.mav.send(items[m.seq])
        lat = []
        for i in range(20):
            time.sleep(0.0013 * (i % 4))  # land at different phases of the 4 ms tick
            t0 = time.perf_counter()
            gcs.mav.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0))
            while time.perf_counter() - t0 < 2:
                m = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
                if m is not None and m.command == M.MAV_CMD_DO_SET_MODE:
                    lat.append(time.perf_counter() - t0)
                    break
        out["ack_median_ms"] = statistics.median(lat) * 1e3 if lat else float("nan")

    th = threading.Thread(target=station, daemon=True)
    th.start()
    sil.run_paced(seconds=60.0, stop=lambda: not th.is_alive())
    th.join(timeout=5)
    server.close()
    gcs.close()
    return out


def _attitude_station(gcs, seconds: float, results) -> None:
    """The ground station's side, in its own process: a thread of ours would take the GIL from the loop
    and make the overruns it is meant to count."""
    if not gcs.wait_heartbeat(timeout=10):
        results.put({})
        return
    gcs.mav.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                M.MAVLINK_MSG_ID_ATTITUDE, 4000, 0, 0, 0, 0, 0))
    time.sleep(1.0)
    while gcs.recv_match(blocking=False) is not None:  # what queued before the window does not count
        pass
    count, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if gcs.recv_match(type="ATTITUDE", blocking=True, timeout=0.5) is not None:
            count += 1
    results.put({"attitude": count, "window_s": time.perf_counter() - t0})


def attitude_at_loop_rate(seconds: float = 10.0) -> dict[str, float]:
    """ATTITUDE asked at 250 Hz (SET_MESSAGE_INTERVAL 4000 us), paced at real time: how many arrive, and how
    many ticks took longer than the 4 ms period (an overrun: the loop fell behind the wall clock)."""
    gcs, sil, server = _rig()
    ctx = multiprocessing.get_context("fork")  # the child takes the bound ground-station socket with it
    results = ctx.Queue()
    station = ctx.Process(target=_attitude_station, args=(gcs, seconds, results), daemon=True)
    station.start()
    durations = []
    step = sil.step

    def timed_step():
        t = time.perf_counter()
        result = step()
        durations.append(time.perf_counter() - t)
        return result

    sil.step = timed_step
    got: dict = {}

    def done() -> bool:
        if not got and not results.empty():
            got.update(results.get())
        return bool(got) or not station.is_alive()

    sil.run_paced(seconds=seconds + 15.0, stop=done)
    station.join(timeout=5)
    server.close()
    gcs.close()
    period = 1.0 / sil.loop_hz
    first, durations = durations[0], durations[1:]  # the first tick imports and builds what the rest reuse
    return {"attitude_hz": got.get("attitude", 0) / got.get("window_s", float("nan")), "first_tick_ms": first * 1e3,
            "overruns": float(sum(d > period for d in durations)), "ticks": float(len(durations)),
            "tick_p99_ms": sorted(durations)[int(0.99 * len(durations))] * 1e3,
            "tick_max_ms": max(durations) * 1e3}


if __name__ == "__main__":
    runs = [measure() for _ in range(3)]
    print("| measurement (real-time pacing, UDP loopback) | median of 3 | runs |\n|---|--:|---|")
    for key, label in (("params_s", "full parameter download, s"), ("mission500_s", "500-item mission upload, s"),
                       ("ack_median_ms", "DO_SET_MODE -> COMMAND_ACK, median of 20, ms")):
        values = [r.get(key, float("nan")) for r in runs]
        print(f"| {label} | {statistics.median(values):.3f} | {', '.join(f'{v:.3f}' for v in values)} |")
    a = attitude_at_loop_rate()
    print(f"| ATTITUDE at 250 Hz requested: received | {a['attitude_hz']:.1f} Hz | |")
    print(f"| ... loop overruns (tick > 4 ms) / ticks after the first | {a['overruns']:.0f} / {a['ticks']:.0f} | "
          f"first tick {a['first_tick_ms']:.1f} ms, p99 tick "
          f"{a['tick_p99_ms']:.2f} ms, longest {a['tick_max_ms']:.2f} ms |")
