"""The ULog encoder against PX4's own reader (pyulog), and our numpy reader against both."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyulog import ULog

from autopilot.core.messages import ImuSample, PositionFix, VehicleStatus, VehicleTruth
from autopilot.flightlog import ulog_writer as ulog
from mavlink_gcs import ulog as reader

TOPICS = {"sensor_imu": ImuSample, "vehicle_status": VehicleStatus, "sim_truth": VehicleTruth,
          "position_fix": PositionFix}


def imu(t: float, k: float) -> ImuSample:
    return ImuSample(t, 0.01 * k, -0.02 * k, 0.3, 0.1, -0.2, -9.81 + 0.001 * k, 25.0 + k)


def truth(t: float, k: float) -> VehicleTruth:
    return VehicleTruth(t, 1.0 + k, -2.0 * k, -2.5, 0.1, 0.2, -0.3, 1.0, 0.0, 0.0, 0.0, 0.01 * k, -0.02, 3.0,
                        0.1, 0.2, 0.3, 0.0, 0.0, -9.81, k % 2 == 0)


def build(messages, params=(("LOOP_HZ", 250, True), ("ATT_BETA", 0.015, False)), start_us=1_000_000,
          changes=(), texts=()) -> tuple[bytes, dict[str, ulog.TopicFormat]]:
    formats = {name: ulog.TopicFormat(name, t) for name, t in TOPICS.items()}
    out = bytearray(ulog.file_header(start_us) + ulog.flag_bits())
    out += ulog.info("sys_name", "pyquad") + ulog.info("ver_sw_release", 0x000100FF, "uint32_t")
    out += ulog.info("time_ref_utc", 0, "int32_t") + ulog.info_multiple("notes", "first") + \
        ulog.info_multiple("notes", "second", continued=True)
    for fmt in formats.values():
        out += fmt.format_message()
    for name, value, is_int in params:
        out += ulog.parameter(name, value, is_int) + ulog.parameter_default(name, value, is_int)
    encoders = {}
    for msg_id, fmt in enumerate(formats.values()):
        out += ulog.add_logged(fmt.name, msg_id)
        encoders[fmt.name] = fmt.encoder(msg_id)
    for topic, m in messages:
        out += encoders[topic](m)
    for name, value, is_int in changes:
        out += ulog.parameter(name, value, is_int)
    for level, t_us, text in texts:
        out += ulog.logging(level, t_us, text)
    out += ulog.sync()
    return bytes(out), formats


def write(tmp_path, data: bytes, name="log.ulg"):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def test_pyulog_reads_back_topics_fields_timestamps_info_and_params(tmp_path):
    imus = [imu(1.0 + 0.004 * k, k) for k in range(50)]
    truths = [truth(1.0 + 0.004 * k, k) for k in range(50)]
    status = [VehicleStatus(1.02, "HOLD", True, False, False, True, ""),
              VehicleStatus(1.04, "TAKEOFF", True, False, True, False, "gyro calibrating")]
    fix = PositionFix(1.1, 1.0, 2.0, -3.0, num_sats=7)
    messages = [("sensor_imu", m) for m in imus] + [("sim_truth", m) for m in truths] + \
        [("vehicle_status", m) for m in status] + [("position_fix", fix)]
    data, _ = build(messages, changes=[("ATT_BETA", 0.1, False)],
                    texts=[(ulog.WARNING, 1_100_000, "Failsafe: offboard lost"), (ulog.INFO_LEVEL, 1_200_000, "ok")])
    log = ULog(str(write(tmp_path, data)))

    assert not log.file_corruption
    assert log.start_timestamp == 1_000_000
    assert {d.name for d in log.data_list} == set(TOPICS)
    got = log.get_dataset("sensor_imu").data
    assert list(got) == ["timestamp", *ImuSample._fields[1:]]
    np.testing.assert_array_equal(got["timestamp"], [round(m.timestamp_s * 1e6) for m in imus])
    for field in ImuSample._fields[1:]:
        np.testing.assert_array_equal(got[field], np.array([getattr(m, field) for m in imus], dtype=np.float32))
    tr = log.get_dataset("sim_truth").data
    np.testing.assert_array_equal(tr["on_ground"], [int(m.on_ground) for m in truths])
    np.testing.assert_array_equal(tr["x_m"], np.array([m.x_m for m in truths], dtype=np.float32))
    st = log.get_dataset("vehicle_status").data
    mode = [bytes(st[f"mode[{i}]"][1:2].astype(np.uint8)).decode() for i in range(ulog.STR_LEN)]
    assert "".join(mode).rstrip("\0") == "TAKEOFF"
    np.testing.assert_array_equal(st["armed"], [1, 1])
    pf = log.get_dataset("position_fix").data
    assert pf["num_sats"].tolist() == [7] and math.isnan(pf["vx_m_s"][0])
    assert log.msg_info_dict["sys_name"] == "pyquad"
    assert log.get_version_info() == (0, 1, 0, 255)
    assert log.msg_info_multiple_dict["notes"] == [["first", "second"]]
    assert log.initial_parameters == {"LOOP_HZ": 250, "ATT_BETA": pytest.approx(0.015)}
    assert isinstance(log.initial_parameters["LOOP_HZ"], int)
    assert [(name, round(v, 6)) for _t, name, v in log.changed_parameters] == [("ATT_BETA", 0.1)]
    assert log.get_default_parameters(0)["LOOP_HZ"] == 250
    assert [(m.log_level_str(), m.timestamp, m.message) for m in log.logged_messages] == [
        ("WARNING", 1_100_000, "Failsafe: offboard lost"), ("INFO", 1_200_000, "ok")]


def test_our_reader_agrees_with_pyulog(tmp_path):
    messages = [("sensor_imu", imu(2.0 + 0.004 * k, k)) for k in range(30)] + \
        [("vehicle_status", VehicleStatus(2.0, "POSITION", False, True, False, False, "no samples"))]
    data, _ = build(messages, texts=[(ulog.ERROR, 2_000_000, "Logging failed: test")])
    path = write(tmp_path, data)
    ours, theirs = reader.read(path), ULog(str(path))
    assert ours.start_us == theirs.start_timestamp and ours.last_timestamp_us == theirs.last_timestamp
    assert ours.info == theirs.msg_info_dict
    assert ours.params == theirs.initial_parameters
    for ds in theirs.data_list:
        mine = ours.data[ds.name]
        for field, column in ds.data.items():
            if "[" not in field:
                np.testing.assert_array_equal(mine[field].astype(column.dtype), column)
    assert ours.topic("vehicle_status")["mode"].tolist() == ["POSITION"]
    assert ours.topic("vehicle_status")["prearm_reason"].tolist() == ["no samples"]
    assert ours.topic("sensor_imu")["t_s"][0] == pytest.approx(1.0)
    assert ours.messages == [reader.LogLine(2_000_000, "ERROR", "Logging failed: test")]
    assert not ours.truncated and not ours.corrupt


def test_a_log_cut_anywhere_reads_up_to_its_last_whole_message(tmp_path):
    imus = [imu(0.004 * k, k) for k in range(20)]
    full, formats = build([("sensor_imu", m) for m in imus], texts=())
    one = len(formats["sensor_imu"].encoder(0)(imus[0]))
    data_end = len(full) - len(ulog.sync())
    data_start = data_end - one * len(imus)
    for cut in range(data_start, data_end + 1, 7):  # inside and between messages
        path = write(tmp_path, full[:cut], f"cut{cut}.ulg")
        whole = (cut - data_start) // one
        theirs = ULog(str(path))
        n_theirs = len(theirs.get_dataset("sensor_imu").data["timestamp"]) if whole else 0
        ours = reader.read(path)
        assert n_theirs == whole
        assert len(ours.data["sensor_imu"]) == whole
        assert ours.truncated == ((cut - data_start) % one != 0)
        if whole:
            np.testing.assert_array_equal(ours.data["sensor_imu"]["timestamp"],
                                          [round(m.timestamp_s * 1e6) for m in imus[:whole]])


def test_values_a_float32_cannot_hold_are_clamped_not_dropped(tmp_path):
    fmt = ulog.TopicFormat("position_fix", PositionFix)
    odd = PositionFix(float("nan"), 1e39, -1e39, 3.0, num_sats=2.0**40)  # NaN time, float overflow, int too big
    late = PositionFix(-5.0, 1.0, 2.0, 3.0, num_sats=3.0)  # negative time; an int field given a float
    out = bytearray(ulog.file_header(0) + ulog.flag_bits() + fmt.format_message() + ulog.add_logged(fmt.name, 0))
    encode = fmt.encoder(0)
    out += encode(odd) + encode(late)
    got = ULog(str(write(tmp_path, bytes(out)))).get_dataset("position_fix").data
    assert got["timestamp"].tolist() == [0, 0]
    assert got["x_m"][0] == np.inf and got["y_m"][0] == -np.inf and got["z_m"][0] == 3.0
    assert got["num_sats"].tolist() == [2**31 - 1, 3]


def test_strings_are_cut_at_a_character_boundary():
    fmt = ulog.TopicFormat("vehicle_status", VehicleStatus, str_lengths={"prearm_reason": 5})
    values = fmt.coerce(VehicleStatus(1.0, "HOLD", False, True, False, False, "abcdé"))  # é is 2 bytes
    assert values[VehicleStatus._fields.index("prearm_reason")] == b"abcd"


def test_what_cannot_be_logged_is_refused_by_name():
    class NoTime(tuple):
        _fields = ("x",)

    with pytest.raises(TypeError, match="timestamp_s"):
        ulog.TopicFormat("x", NoTime)
    with pytest.raises(ValueError, match="topic name"):
        ulog.TopicFormat("bad name", ImuSample)
    encode = ulog.TopicFormat("sensor_imu", ImuSample).encoder(0)
    with pytest.raises(TypeError, match="ImuSample"):
        encode(VehicleStatus(0.0, "HOLD", False, True, False, False, ""))


def test_reader_refuses_what_is_not_a_ulog_naming_the_file(tmp_path):
    path = write(tmp_path, b"not a log at all", "x.ulg")
    with pytest.raises(reader.ULogError, match="x.ulg"):
        reader.read(path)
    with pytest.raises(reader.ULogError, match="missing.ulg"):
        reader.read(tmp_path / "missing.ulg")


def test_appender_writes_the_encoders_bytes_and_leaves_the_buffer_whole_on_a_refusal():
    # What the flight log's bus writers use (in place, no bytes objects a message): the encoder's bytes exactly, the
    # unusual values too (they take the encoder's coercion), and a message of another type refused with the buffer
    # as it was.
    cases = {
        "position_fix": [PositionFix(1.25, 1.0, -2.0, 3.0, 0.1, 0.2, 0.3, 0.5, 0.7, 9),
                         PositionFix(float("nan"), 1e39, -1e39, 3.0, num_sats=2.0**40),
                         PositionFix(-5.0, 1.0, 2.0, 3.0, num_sats=3.0)],
        "sim_truth": [truth(0.004 * k, k) for k in range(3)],
        "vehicle_status": [VehicleStatus(2.0, "HOLD", True, False, False, True, "ok")],
    }
    for name, messages in cases.items():
        fmt = ulog.TopicFormat(name, TOPICS[name])
        encode, append = fmt.encoder(3), fmt.appender(3)
        buf = bytearray(b"before")
        for m in messages:
            append(buf, m)
        assert bytes(buf) == b"before" + b"".join(encode(m) for m in messages)
        with pytest.raises(TypeError):
            append(buf, ImuSample(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0))
        assert bytes(buf) == b"before" + b"".join(encode(m) for m in messages)


def test_a_message_with_strings_encodes_as_its_coerced_values_whatever_its_strings():
    # The fast path (ASCII strings that fit) and the coerced one give the same bytes: too long, not ASCII, not a str.
    fmt = ulog.TopicFormat("vehicle_status", VehicleStatus, str_lengths={"prearm_reason": 5})
    encode = fmt.encoder(2)
    for reason in ("", "ok", "abcde", "abcdef", "abcdé", 42):
        m = VehicleStatus(1.5, "HOLD", True, False, False, True, reason)
        got = encode(m)
        assert got[5:] == fmt._struct.pack(*fmt.coerce(m))
