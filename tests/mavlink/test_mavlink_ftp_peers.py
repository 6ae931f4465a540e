"""MAVLink FTP end to end over UDP loopback with pymavlink's own client (``pymavlink.mavftp``, the code behind
MAVProxy's ftp module and ``mavftp.py``), against the vehicle's server on a paced lockstep SIL: list, download a log
byte-exact (bursts, with pymavlink's gap reads), CRC, upload and read back, refusals, and param.pck: what FTP reads
is what PARAM_VALUE says, and a pack written takes effect. Every wait has a wall-clock timeout (pymavlink's own,
and ``WALL_S`` on ours)."""

from __future__ import annotations

import logging
import struct
import time

import pytest
from pymavlink import mavutil
from pymavlink.mavftp import MAVFTP, FtpError, MAVFTPSettings

from tests.mavlink.ftp_helpers import FtpVehicle, nuttx_crc32, pack_file

WALL_S = 20.0
LOG = "/fs/microsd/log/2026-12-21/07_00_00.ulg"


class Peer:
    def __init__(self, tmp) -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
        port = self.conn.port.getsockname()[1]
        self.vehicle = FtpVehicle(tmp, f"udpout:127.0.0.1:{port}", log_size=30_000)
        hb = self.conn.wait_heartbeat(timeout=WALL_S)
        assert hb is not None and self.conn.target_system == 1
        # pymavlink's defaults, but 1 s (not 3.7 s) of silence ends an operation that has no positive completion
        # (rm, mkdir, ...): on loopback a reply takes a few ms.
        settings = MAVFTPSettings([("debug", int, 0), ("pkt_loss_tx", int, 0), ("pkt_loss_rx", int, 0),
                                   ("max_backlog", int, 5), ("burst_read_size", int, 80), ("write_size", int, 80),
                                   ("write_qsize", int, 5), ("idle_detection_time", float, 1.0),
                                   ("read_retry_time", float, 0.5), ("retry_time", float, 0.3)])
        self.ftp = MAVFTP(self.conn, 1, 1, settings)
        self.tmp = tmp

    def run(self, *args: str, timeout_s: float = WALL_S):
        ret = self.ftp.cmd_ftp(list(args))
        if args[0] in ("get", "put", "getparams"):
            ret = self.ftp.process_ftp_reply(args[0], timeout=timeout_s)
        return ret

    def close(self) -> None:
        try:
            self.vehicle.close()
        finally:
            self.conn.close()


@pytest.fixture(scope="module")
def peer(tmp_path_factory):
    p = Peer(tmp_path_factory.mktemp("ftp_peer"))
    yield p
    p.close()


def test_the_log_directory_lists_with_sizes(peer):
    ret = peer.run("list", "/fs/microsd/log/2026-12-21")
    assert ret.error_code == FtpError.Success
    entries = {e.name: (e.is_dir, e.size_b) for e in peer.ftp.list_result}
    assert entries == {"07_00_00.ulg": (False, 30_000)}
    peer.run("list", "/")
    assert {e.name for e in peer.ftp.list_result if e.is_dir} >= {"fs", "etc", "@PARAM"}


def test_a_log_downloads_byte_exact_by_burst_and_its_crc_matches(peer, capsys):
    local = peer.tmp / "got.ulg"
    start = time.monotonic()
    ret = peer.run("get", LOG, str(local))
    took = time.monotonic() - start
    assert ret.error_code == FtpError.Success
    assert local.read_bytes() == peer.vehicle.log_bytes
    assert peer.run("crc", LOG).error_code == FtpError.Success
    with capsys.disabled():
        print(f"\npymavlink mavftp: {len(peer.vehicle.log_bytes)} bytes in {took:.2f} s wall")


def test_the_crc_reply_is_px4s_crc32(peer):
    # pymavlink only logs the CRC: read the reply off the wire ourselves.
    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append
    logging.getLogger().addHandler(handler)
    old = logging.getLogger().level
    logging.getLogger().setLevel(logging.INFO)
    try:
        assert peer.run("crc", LOG).error_code == FtpError.Success
    finally:
        logging.getLogger().removeHandler(handler)
        logging.getLogger().setLevel(old)
    said = " ".join(r.getMessage() for r in records)
    assert f"0x{nuttx_crc32(peer.vehicle.log_bytes):08x}" in said, said


def test_upload_and_read_back_in_the_scratch_directory(peer):
    content = bytes(range(256)) * 20
    local = peer.tmp / "up.bin"
    local.write_bytes(content)
    assert peer.run("put", str(local), "/fs/microsd/ftp/up.bin").error_code == FtpError.Success
    assert (peer.vehicle.scratch / "up.bin").read_bytes() == content
    back = peer.tmp / "back.bin"
    assert peer.run("get", "/fs/microsd/ftp/up.bin", str(back)).error_code == FtpError.Success
    assert back.read_bytes() == content
    assert peer.run("rename", "/fs/microsd/ftp/up.bin", "/fs/microsd/ftp/up2.bin").error_code == FtpError.Success
    assert peer.run("rm", "/fs/microsd/ftp/up2.bin").error_code == FtpError.Success
    assert not any(peer.vehicle.scratch.iterdir())


def test_refusals_reach_the_client_as_the_spec_errors(peer):
    assert peer.run("rm", LOG).error_code == FtpError.FileProtected
    assert peer.run("rm", "/fs/microsd/log/../../secret").error_code == FtpError.FileProtected
    assert peer.run("mkdir", "/fs/microsd/ftp/d").error_code == FtpError.Success
    assert peer.run("mkdir", "/fs/microsd/ftp/d").error_code == FtpError.FileExists
    assert peer.run("rmdir", "/fs/microsd/ftp/d").error_code == FtpError.Success
    assert peer.run("list", "/fs/nothing").error_code == FtpError.FileNotFound
    assert peer.vehicle.log_bytes == (peer.tmp / "log" / "2026-12-21" / "07_00_00.ulg").read_bytes()


def param_values(conn) -> dict[str, tuple[int, float]]:
    """The whole PARAM_VALUE list: name -> (type, float field)."""
    conn.mav.param_request_list_send(1, 1)
    got: dict[str, tuple[int, float]] = {}
    deadline = time.monotonic() + WALL_S
    count = None
    while count is None or len(got) < count:
        assert time.monotonic() < deadline, f"{len(got)} of {count} PARAM_VALUE"
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if m is not None:
            got[m.param_id] = (m.param_type, m.param_value)
            count = m.param_count
    return got


def test_param_pck_equals_the_param_value_list(peer):
    local = peer.tmp / "param.pck"
    assert peer.run("get", "@PARAM/param.pck?withdefaults=1", str(local)).error_code == FtpError.Success
    packed = MAVFTP.ftp_param_decode(local.read_bytes())
    listed = param_values(peer.conn)
    assert len(packed.params) == len(listed) == len(peer.vehicle.sil.params.table)
    differences = []
    for name, value, ptype in packed.params:
        kind, wire = listed[name.decode()]
        if kind == 6:  # INT32, bytewise
            same = ptype == 3 and struct.pack("<i", value) == struct.pack("<f", wire)
        else:
            same = ptype == 4 and struct.pack("<f", value) == struct.pack("<f", wire)
        if not same:
            differences.append(name)
    assert not differences


def test_a_written_pack_takes_effect_and_a_bad_one_is_refused_whole(peer):
    params = peer.vehicle.sil.params
    good = peer.tmp / "good.pck"
    good.write_bytes(pack_file([("MPC_XY_CRUISE", "f", 2.7), ("MIS_TAKEOFF_ALT", "f", 3.5)]))
    assert peer.run("put", str(good), "@PARAM/param.pck").error_code == FtpError.Success
    assert (params["MPC_XY_CRUISE"], params["MIS_TAKEOFF_ALT"]) == (2.7, 3.5)
    # The change is announced as PARAM_SET's are: the new value in a PARAM_VALUE.
    deadline = time.monotonic() + WALL_S
    while time.monotonic() < deadline:
        m = peer.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if m is not None and m.param_id == "MIS_TAKEOFF_ALT":
            assert m.param_value == pytest.approx(3.5)
            break
    else:
        raise AssertionError("no PARAM_VALUE for MIS_TAKEOFF_ALT")
    before = params.items()
    bad = peer.tmp / "bad.pck"
    bad.write_bytes(pack_file([("MPC_XY_CRUISE", "f", 2.9), ("MIS_TAKEOFF_ALT", "f", 1000.0)]))
    peer.run("put", str(bad), "@PARAM/param.pck")
    # pymavlink's put does not look at the TerminateSession's NAK (the byte-level tests do), and its waits drop
    # every other message: the refusal shows in the values, which did not change, and in what the operator is
    # told (the announcement STATUSTEXT carries).
    assert params.items() == before
    refusals = [t for t in peer.vehicle.said if "param.pck refused" in t]
    assert refusals and "MIS_TAKEOFF_ALT" in refusals[-1], peer.vehicle.said


def test_getparams_saves_the_values_and_defaults_files(peer):
    """pymavlink's ``getparams`` (``mavftp.py getparams VALUES DEFAULTS``): param.pck with defaults, decoded and
    written as two parameter files."""
    values, defaults = peer.tmp / "values.param", peer.tmp / "defaults.param"
    assert peer.run("getparams", str(values), str(defaults)).error_code == FtpError.Success
    params = peer.vehicle.sil.params

    def read(path):
        rows = [line.split(",") for line in path.read_text().splitlines() if line and not line.startswith("#")]
        return {name: float(value) for name, value, *_ in rows}

    got, got_defaults = read(values), read(defaults)
    assert set(got) == set(got_defaults) == set(params.names())
    for p in params.table:
        assert got[p.name] == pytest.approx(params[p.name], rel=1e-6), p.name
        assert got_defaults[p.name] == pytest.approx(p.default, rel=1e-6), p.name
