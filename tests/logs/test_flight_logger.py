"""The flight logger on a lockstep SIL flight: a file per flight, from arming to disarming, with the truth flown."""

from __future__ import annotations

import numpy as np
import pytest
from pyulog import ULog

from autopilot.core.messages import FlightMode
from autopilot.core.topics import T_TRUTH
from autopilot.flightlog.store import LogStore
from autopilot.navigation.mission import Command, Mission, MissionItem
from autopilot.runtime.assemble import flight_logger
from autopilot.runtime.sil import Sil
from mavlink_gcs import ulog as reader

UTC = 1_700_000_000.0  # 2023-11-14 22:13:20 UTC


def rig(tmp_path, **kwargs):
    sil = Sil(seed=0)
    logger = flight_logger(sil, tmp_path / "log", lambda: UTC, **kwargs)
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    return sil, logger


def fly(sil, hold_s: float = 2.0) -> None:
    c = sil.vehicle.commander
    if c.mode is not c.modes[FlightMode.HOLD]:
        assert c.set_mode(FlightMode.HOLD).ok  # after a landing: arming is refused in LAND
    assert c.arm().ok
    assert c.takeoff(2.0).ok
    assert sil.run_until(lambda: c.mode is c.modes[FlightMode.HOLD], timeout_s=20)
    sil.run_for(hold_s)
    assert c.set_mode(FlightMode.LAND).ok
    assert sil.run_until(lambda: not c.armed, timeout_s=30)
    sil.run_for(0.1)


def test_a_log_opens_on_arming_closes_on_disarming_and_holds_the_truth_flown(tmp_path):
    sil, logger = rig(tmp_path)
    flown = []
    sil.vehicle.bus.subscribe(T_TRUTH, flown.append)
    sil.run_for(0.5)
    assert not logger.active and logger.logs_written == []
    c = sil.vehicle.commander
    c.arm()
    sil.run_for(0.05)  # the next vehicle_status (position-loop rate) starts it
    assert logger.active
    path = logger.path
    assert path == tmp_path / "log" / "2023-11-14" / "22_13_20.ulg"
    armed_from = len(flown)
    c.takeoff(2.0)
    assert sil.run_until(lambda: c.mode is c.modes[FlightMode.HOLD], timeout_s=20)
    sil.run_for(1.0)
    c.set_mode(FlightMode.LAND)
    assert sil.run_until(lambda: not c.armed, timeout_s=30)
    sil.run_for(0.1)
    assert not logger.active and logger.logs_written == [path]
    disarmed_at = len(flown)
    sil.run_for(1.0)  # nothing more is written once closed
    size = path.stat().st_size

    log = ULog(str(path))
    assert not log.file_corruption
    got = log.get_dataset("sim_truth").data
    # The log holds the truth from (about) the arming to the disarming, each sample as published.
    by_time = {round(m.timestamp_s * 1e6): m for m in flown}
    assert set(got["timestamp"]) <= set(by_time)
    logged = [by_time[t] for t in got["timestamp"]]
    for field in ("x_m", "y_m", "z_m", "roll_rad", "q_rad_s"):
        np.testing.assert_array_equal(got[field], np.array([getattr(m, field) for m in logged], dtype=np.float32))
    first = flown.index(logged[0])
    assert armed_from - 60 <= first <= armed_from + 1  # the latest truth at the start, then every tick
    assert flown.index(logged[-1]) in range(disarmed_at - 30, disarmed_at)
    assert np.all(np.diff(got["timestamp"]) > 0)
    assert got["z_m"].min() < -1.8  # it flew
    names = {d.name for d in log.data_list}
    assert {"sensor_imu", "vehicle_attitude", "vehicle_local_position", "vehicle_status", "trajectory_setpoint",
            "vehicle_attitude_setpoint", "vehicle_rates_setpoint", "vehicle_torque_setpoint", "actuator_motors",
            "loop_timing", "sim_truth"} <= names
    assert log.initial_parameters["LOOP_HZ"] == 250
    assert log.msg_info_dict["ver_hw"] == "SimSensors" and log.msg_info_dict["utc_start_us"] == UTC * 1e6
    assert path.stat().st_size == size
    assert logger.dropped == {}


def test_one_log_per_flight_numbered_oldest_first(tmp_path):
    sil, logger = rig(tmp_path)
    fly(sil, 0.5)
    fly(sil, 0.5)
    entries = logger.store.entries()
    assert [e.path for e in entries] == logger.logs_written and len(entries) == 2
    assert entries[1].path.name == "22_13_20_1.ulg"  # the same second: a suffix, never an overwrite
    assert [e.time_utc for e in entries] == [int(UTC), int(UTC)]
    assert all(e.size == e.path.stat().st_size for e in entries)
    for e in entries:
        assert reader.read(e.path).has("sim_truth")


def test_a_crash_leaves_a_readable_prefix(tmp_path):
    sil, logger = rig(tmp_path, chunk_bytes=8 * 1024)
    c = sil.vehicle.commander
    c.arm()
    c.takeoff(2.0)
    sil.run_for(3.0)
    assert logger.active
    # The process dies here: nothing more is flushed. What is on disk is what a crash leaves.
    snapshot = tmp_path / "crashed.ulg"
    snapshot.write_bytes(logger.path.read_bytes())
    theirs, ours = ULog(str(snapshot)), reader.read(snapshot)
    assert not theirs.file_corruption and not ours.corrupt
    t = theirs.get_dataset("sim_truth").data["timestamp"]
    assert (t[-1] - t[0]) / 1e6 > 2.0  # most of the 3 s are there
    assert len(ours.data["sim_truth"]) == len(t)


def test_sdlog_mode_off_logs_nothing_and_mode_2_logs_from_boot_to_shutdown(tmp_path):
    sil, logger = rig(tmp_path / "off")
    sil.params.set("SDLOG_MODE", -1)
    fly(sil, 0.2)
    assert logger.logs_written == [] and not (tmp_path / "off" / "log").exists()

    sil = Sil(seed=0)
    sil.params.set("SDLOG_MODE", 2)
    logger = flight_logger(sil, tmp_path / "boot" / "log", lambda: UTC)
    sil.run_for(0.1)
    assert logger.active  # from boot
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    fly(sil, 0.2)
    assert logger.active  # not closed by the disarm
    logger.close()
    assert not logger.active and len(logger.logs_written) == 1
    status = reader.read(logger.logs_written[0]).topic("vehicle_status")
    assert status["armed"][0] == 0 and status["armed"].any() and status["armed"][-1] == 0


def test_sdlog_mode_1_logs_from_boot_until_the_first_disarming_then_per_flight(tmp_path):
    sil = Sil(seed=0)
    sil.params.set("SDLOG_MODE", 1)
    logger = flight_logger(sil, tmp_path / "log", lambda: UTC)
    sil.run_for(0.1)
    assert logger.active
    c = sil.vehicle.commander
    assert sil.run_until(lambda: c.prearm_check().ok, timeout_s=10)
    fly(sil, 0.2)
    assert not logger.active and len(logger.logs_written) == 1
    fly(sil, 0.2)
    assert not logger.active and len(logger.logs_written) == 2
    first, second = (reader.read(p).topic("vehicle_status")["armed"] for p in logger.logs_written)
    assert first[0] == 0 and first.any()  # began disarmed, at boot
    assert second[0] == 1  # began at the arming


def test_parameters_changes_messages_and_mission_are_in_the_log(tmp_path):
    sil, logger = rig(tmp_path)
    mission = Mission([MissionItem(0, Command.TAKEOFF, 0.0, 0.0, -2.0),
                       MissionItem(1, Command.WAYPOINT, 3.0, 1.0, -2.0), MissionItem(2, Command.LAND, 3.0, 1.0)])
    c = sil.commands
    assert c.set_mission(mission).ok
    c.arm()
    sil.run_for(0.1)
    sil.params.set("MPC_XY_CRUISE", 3.0)
    logger.log_text(sil.now_s, "Takeoff detected")
    c.disarm(force=True)
    sil.run_for(0.1)
    log = reader.read(logger.logs_written[0])
    assert log.params["MPC_XY_CRUISE"] == pytest.approx(5.0)
    assert [(name, round(v, 3)) for _t, name, v in log.param_changes] == [("MPC_XY_CRUISE", 3.0)]
    # Ours, and the commander's: its announcements reach the log by the bus, with or without a MAVLink link.
    assert [m.text for m in log.messages] == ["Takeoff detected", "Disarmed"]
    items = log.topic("mission_item")
    assert items["seq"].tolist() == [0, 1, 2]
    assert items["command"].tolist() == ["takeoff", "waypoint", "land"]
    np.testing.assert_array_equal(items["x_m"][:2], [0.0, 3.0])


def test_a_log_that_cannot_be_written_is_reported_and_the_flight_goes_on(tmp_path):
    blocker = tmp_path / "log"
    blocker.write_text("a file where the log directory should be")
    said = []
    sil, logger = rig(tmp_path, say=lambda text, severity: said.append((severity, text)))
    fly(sil, 0.2)  # the flight itself is unaffected
    assert logger.logs_written == [] and not logger.active
    assert "cannot start a log" in logger.error and str(blocker) in logger.error
    assert said and said[0][0] == 3 and said[0][1].startswith("Logging failed")


def test_old_log_directories_go_first_beyond_sdlog_dirs_max(tmp_path):
    root = tmp_path / "log"
    for day in ("2023-11-10", "2023-11-11", "2023-11-12"):
        (root / day).mkdir(parents=True)
        (root / day / "10_00_00.ulg").write_bytes(b"old")
    sil, logger = rig(tmp_path)
    sil.params.set("SDLOG_DIRS_MAX", 2)
    fly(sil, 0.2)
    assert sorted(d.name for d in root.iterdir()) == ["2023-11-12", "2023-11-14"]


def test_without_utc_logs_are_numbered_by_session(tmp_path):
    store = LogStore(tmp_path)
    first = store.new_path(None)
    assert first == tmp_path / "sess001" / "log001.ulg"
    first.parent.mkdir()
    first.write_bytes(b"x")
    assert store.new_path(None, session=first.parent) == tmp_path / "sess001" / "log002.ulg"
    assert store.new_path(None) == tmp_path / "sess002" / "log001.ulg"
    assert [e.time_utc for e in store.entries()] == [0]


def test_each_topic_is_logged_at_its_own_rate_and_the_raw_samples_every_one(tmp_path):
    """INTERVALS_S: the estimates, setpoints, motors and truth at 100 or 50 Hz on a schedule (each logged message
    one that was published, with its own timestamp), the raw sensor samples and the loop's timing every one."""
    from autopilot.flightlog.logger import INTERVALS_S

    sil, logger = rig(tmp_path)
    published: dict[str, list] = {}
    for name in ("sensor_imu", "sensor_mag", "sensor_baro", "loop_timing", "vehicle_attitude", "sim_truth",
                 "actuator_motors", "vehicle_local_position", "trajectory_setpoint", "battery_status"):
        sil.bus.subscribe(name, published.setdefault(name, []).append)
    fly(sil, hold_s=3.0)
    log = ULog(str(logger.logs_written[-1]))
    start, end = log.start_timestamp, log.last_timestamp

    def stamps(name):
        return log.get_dataset(name).data["timestamp"]

    def published_in_log(name):
        # What was published while the log was open: the log closes on the disarmed status, before that tick's
        # loop timing.
        return [round(m.timestamp_s * 1e6) for m in published[name] if start <= round(m.timestamp_s * 1e6) < end]

    for name in ("sensor_imu", "sensor_mag", "sensor_baro", "loop_timing"):  # every message
        got, sent = list(stamps(name)), published_in_log(name)
        # At most two more: the latest when the log opened, and the closing tick's (published before its status).
        assert set(sent) <= set(got) and len(got) - len(sent) <= 2, name
    span_s = (end - start) / 1e6
    assert span_s > 8.0  # take-off, 3 s of hold, landing
    for name, rate_hz in (("vehicle_attitude", 100), ("sim_truth", 100), ("actuator_motors", 100),
                          ("vehicle_local_position", 50), ("trajectory_setpoint", 50), ("battery_status", 5)):
        assert INTERVALS_S[name] == pytest.approx(1.0 / rate_hz)
        got = stamps(name)
        # Only messages that were published (the first: the latest when the log opened).
        assert set(got[1:]) <= set(published_in_log(name)) | {end}, name
        assert np.all(np.diff(got) > 0)
        # The schedule keeps the average rate whatever the tick rate (250 Hz: every 2.5th tick at 100 Hz) ...
        # (the first, the latest when the log opened, comes on top)
        assert abs(len(got) - rate_hz * span_s) <= 2, name
        # ... and no gap is longer than the interval plus one tick.
        assert np.max(np.diff(got)) <= 1e6 / rate_hz + 4000 + 1, name
    assert len(published_in_log("vehicle_attitude")) > 2.3 * len(stamps("vehicle_attitude"))  # it did thin them


def test_with_no_intervals_every_message_published_is_logged(tmp_path):
    sil, logger = rig(tmp_path, intervals_s={})
    flown = []
    sil.bus.subscribe(T_TRUTH, flown.append)
    fly(sil, hold_s=0.5)
    log = ULog(str(logger.logs_written[-1]))
    got = log.get_dataset("sim_truth").data["timestamp"]
    # The first is the latest truth when the log opened (published before this test listened), then every one.
    sent = [round(m.timestamp_s * 1e6) for m in flown if got[1] <= round(m.timestamp_s * 1e6) <= got[-1]]
    assert list(got[1:]) == sent and len(sent) > 250 * 5


def test_odd_messages_on_a_bus_topic_are_coerced_or_counted_and_the_log_goes_on(tmp_path):
    """The bus writers pack each message in place (``TopicFormat.packer``); what that refuses goes the careful way:
    a NaN time or an out-of-range value is coerced as the encoder does, a message of another type is counted in
    ``dropped``; the log stays readable and the messages after are logged."""
    from autopilot.core.messages import PositionFix, VehicleStatus
    from autopilot.core.topics import T_POSITION_FIX

    sil, logger = rig(tmp_path)
    path = logger.start(sil.now_s)
    assert path is not None
    bus = sil.bus
    bus.publish(T_POSITION_FIX, PositionFix(float("nan"), 1e39, -1e39, 3.0, num_sats=2.0**40))
    bus.publish(T_POSITION_FIX, VehicleStatus(sil.now_s, "HOLD", False, True, False, False, ""))
    bus.publish(T_POSITION_FIX, PositionFix(sil.now_s + 1.0, 1.0, 2.0, 3.0, num_sats=7))
    logger.stop()
    assert logger.dropped == {T_POSITION_FIX: 1}
    got = ULog(str(path)).get_dataset(T_POSITION_FIX).data
    assert got["timestamp"][-2:].tolist() == [0, round((sil.now_s + 1.0) * 1e6)]
    assert got["x_m"][-2] == np.inf and got["y_m"][-2] == -np.inf and got["num_sats"][-2] == 2**31 - 1
    assert got["x_m"][-1] == 1.0 and got["num_sats"][-1] == 7
