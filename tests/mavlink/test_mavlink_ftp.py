"""MAVLink FTP at the byte level: every opcode, every NAK, sequence numbers, retries, sessions, pacing, the tree's
walls, and @PARAM/param.pck read and written. Requests are real FILE_TRANSFER_PROTOCOL packets through the real
endpoint (``ftp_helpers.FtpClient``); the end-to-end clients are in ``test_mavlink_ftp_peers.py`` and
``tests/clients/test_ftp_clients.py``."""

from __future__ import annotations

import errno
import os
import struct
import time

import pytest
from pymavlink.mavftp import MAVFTP

from autopilot.core.params import INT32, Params
from autopilot.mavlink.services import ftp as F
from autopilot.mavlink.services.params import ParamService
from tests.mavlink.ftp_helpers import FtpClient, nuttx_crc32, pack_file

LOG = "/fs/microsd/log"


@pytest.fixture
def tree(tmp_path):
    logs = tmp_path / "log"
    (logs / "2026-12-21").mkdir(parents=True)
    log_bytes = os.urandom(5000)
    (logs / "2026-12-21" / "07_00_00.ulg").write_bytes(log_bytes)
    scratch = tmp_path / "ftp"
    scratch.mkdir()
    params = Params(tmp_path / "params.params")
    files = {"/etc/extras/hello.json": b'{"hello": 1}'}
    client = FtpClient(params, log_root=logs, scratch=scratch, files=files)
    return client, params, log_bytes, scratch, tmp_path


def nak(reply) -> int:
    assert reply.opcode == F.NAK, reply
    return reply.data[0]


def open_ro(c, path: str):
    r = c.one(F.OPEN_FILE_RO, data=path.encode())
    assert r.opcode == F.ACK, r
    return r.session, struct.unpack("<I", r.data)[0]


def read_all_plain(c, session: int, size: int) -> bytes:
    out = b""
    while True:
        r = c.one(F.READ_FILE, session=session, offset=len(out), size=239)
        if r.opcode == F.NAK:
            assert r.data[0] == F.EOF and len(out) == size
            return out
        assert r.offset == len(out) and 0 < r.size <= 239
        out += r.data


def listing(c, path: str) -> list[bytes]:
    entries: list[bytes] = []
    while True:
        r = c.one(F.LIST_DIRECTORY, data=path.encode(), offset=len(entries))
        if r.opcode == F.NAK:
            assert r.data[0] == F.EOF
            return entries
        entries += [e for e in r.data.split(b"\0") if e]


def test_every_reply_has_the_request_seq_plus_one_its_opcode_and_our_ids(tree):
    c, *_ = tree
    r = c.one(F.LIST_DIRECTORY, data=b"/", seq=0xFFFF)
    assert (r.seq, r.req_opcode, r.opcode) == (0, F.LIST_DIRECTORY, F.ACK)  # wraps
    assert r.src == (1, 1) and r.to == (255, 190)


def test_the_tree_lists_the_logs_the_metadata_and_param_pck(tree):
    c, *_ = tree
    assert set(listing(c, "/")) == {b"D@MAV_LOG", b"D@PARAM", b"Detc", b"Dfs"}
    assert listing(c, "/fs/microsd") == [b"Dftp", b"Dlog"]
    assert listing(c, LOG) == [b"D2026-12-21"]
    assert listing(c, LOG + "/2026-12-21") == [b"F07_00_00.ulg\t5000"]
    assert listing(c, "@MAV_LOG/2026-12-21") == [b"F07_00_00.ulg\t5000"]  # PX4's alias
    assert listing(c, "/etc/extras") == [b"Fhello.json\t12"]
    assert listing(c, "@PARAM") == [f"Fparam.pck\t{len(read_file(c, '@PARAM/param.pck'))}".encode()]
    # PX4's ListDirectoryWithTime (16): a UTC modification time after the size.
    r = c.one(F.LIST_DIRECTORY_WITH_TIME, data=(LOG + "/2026-12-21").encode())
    name, size, mtime = r.data.rstrip(b"\0")[1:].split(b"\t")
    assert r.data[:1] == b"F" and (name, size) == (b"07_00_00.ulg", b"5000") and abs(int(mtime) - time.time()) < 60
    # Past the last entry is EOF, as PX4.
    assert nak(c.one(F.LIST_DIRECTORY, data=LOG.encode(), offset=1)) == F.EOF


def test_a_long_directory_is_listed_in_pages_of_whole_entries(tree):
    c, _, _, scratch, _ = tree
    names = {f"file_with_a_long_name_{i:03d}.bin" for i in range(40)}
    for n in names:
        (scratch / n).write_bytes(b"x" * 7)
    pages = 0
    got: list[bytes] = []
    while True:
        r = c.one(F.LIST_DIRECTORY, data=b"/fs/microsd/ftp", offset=len(got))
        if r.opcode == F.NAK:
            break
        pages += 1
        assert r.size <= 239 and r.data.endswith(b"\0")
        got += [e for e in r.data.split(b"\0") if e]
    assert pages > 4 and {e.decode().split("\t")[0][1:] for e in got} == names


def test_a_log_reads_byte_exact_with_plain_reads_and_its_crc_is_px4s(tree):
    c, _, log_bytes, _, _ = tree
    path = LOG + "/2026-12-21/07_00_00.ulg"
    session, size = open_ro(c, path)
    assert size == 5000
    assert read_all_plain(c, session, size) == log_bytes
    assert nak(c.one(F.READ_FILE, session=session, offset=5000, size=239)) == F.EOF
    short = c.one(F.READ_FILE, session=session, offset=100, size=10)  # the size asked for
    assert short.data == log_bytes[100:110]
    assert c.one(F.TERMINATE_SESSION, session=session).opcode == F.ACK
    crc = c.one(F.CALC_FILE_CRC32, data=path.encode())
    assert struct.unpack("<I", crc.data)[0] == nuttx_crc32(log_bytes)


def test_a_burst_is_paced_over_ticks_byte_exact_and_ends_with_eof(tree):
    c, _, log_bytes, _, _ = tree
    session, size = open_ro(c, LOG + "/2026-12-21/07_00_00.ulg")
    first = c.request(F.BURST_READ_FILE, session=session, offset=0, size=239, seq=100)
    replies = list(first)
    per_tick = [len(first)]
    for _ in range(100):
        got = c.tick()
        per_tick.append(len(got))
        replies += got
        if got and got[-1].opcode == F.NAK:
            break
    assert max(per_tick) <= F.BURST_PER_TICK and sum(1 for n in per_tick if n) >= 5  # spread over ticks
    assert [r.seq for r in replies] == list(range(101, 101 + len(replies)))
    data = b"".join(r.data for r in replies[:-1])
    assert data == log_bytes and all(r.req_opcode == F.BURST_READ_FILE for r in replies)
    assert replies[-1].data[0] == F.EOF and not any(c.tick() for _ in range(3))  # and then quiet


def test_a_burst_honours_the_packet_size_asked_and_stops_at_the_chunk(tree):
    c, _, _, scratch, _ = tree
    big = os.urandom(F.BURST_CHUNK + 5000)
    (scratch / "big.bin").write_bytes(big)
    session, _ = open_ro(c, "/fs/microsd/ftp/big.bin")
    replies = c.request(F.BURST_READ_FILE, session=session, offset=0, size=80)  # pymavlink asks for 80 bytes
    for _ in range(2000):
        replies += c.tick()
        if replies and (replies[-1].burst_complete or replies[-1].opcode == F.NAK):
            break
    assert all(r.size == 80 for r in replies[:-1])
    assert replies[-1].burst_complete == 1 and sum(r.size for r in replies) >= F.BURST_CHUNK
    assert not any(c.tick() for _ in range(3))  # the client asks for the rest with a new burst
    got = b"".join(r.data for r in replies)
    assert got == big[:len(got)]


def test_write_read_back_truncate_rename_remove_in_the_scratch_directory(tree):
    c, _, _, scratch, _ = tree
    content = os.urandom(1000)
    r = c.one(F.CREATE_FILE, data=b"/fs/microsd/ftp/up.bin")
    assert r.opcode == F.ACK
    s = r.session
    for ofs in range(0, len(content), 239):
        w = c.one(F.WRITE_FILE, session=s, offset=ofs, data=content[ofs:ofs + 239])
        assert w.opcode == F.ACK and struct.unpack("<I", w.data)[0] == len(content[ofs:ofs + 239])
    assert c.one(F.TERMINATE_SESSION, session=s).opcode == F.ACK
    assert (scratch / "up.bin").read_bytes() == content
    s2, size = open_ro(c, "/fs/microsd/ftp/up.bin")
    assert read_all_plain(c, s2, size) == content
    c.one(F.TERMINATE_SESSION, session=s2)
    # OpenFileWO keeps what is there; a write in the middle changes only those bytes.
    r = c.one(F.OPEN_FILE_WO, data=b"/fs/microsd/ftp/up.bin")
    assert struct.unpack("<I", r.data)[0] == 1000
    c.one(F.WRITE_FILE, session=r.session, offset=10, data=b"ABC")
    c.one(F.TERMINATE_SESSION, session=r.session)
    assert (scratch / "up.bin").read_bytes() == content[:10] + b"ABC" + content[13:]
    assert c.one(F.TRUNCATE_FILE, data=b"/fs/microsd/ftp/up.bin", offset=100).opcode == F.ACK
    assert (scratch / "up.bin").stat().st_size == 100
    assert c.one(F.CREATE_DIRECTORY, data=b"/fs/microsd/ftp/sub").opcode == F.ACK
    assert nak(c.one(F.CREATE_DIRECTORY, data=b"/fs/microsd/ftp/sub")) == F.FILE_EXISTS
    assert c.one(F.RENAME, data=b"/fs/microsd/ftp/up.bin\0/fs/microsd/ftp/sub/moved.bin").opcode == F.ACK
    assert (scratch / "sub" / "moved.bin").stat().st_size == 100 and not (scratch / "up.bin").exists()
    r = c.one(F.REMOVE_DIRECTORY, data=b"/fs/microsd/ftp/sub")
    assert r.data[:2] == bytes([F.FAIL_ERRNO, errno.ENOTEMPTY])
    assert c.one(F.REMOVE_FILE, data=b"/fs/microsd/ftp/sub/moved.bin").opcode == F.ACK
    assert c.one(F.REMOVE_DIRECTORY, data=b"/fs/microsd/ftp/sub").opcode == F.ACK
    assert list(scratch.iterdir()) == []


@pytest.mark.parametrize("opcode, path, code", [
    (F.OPEN_FILE_RO, "/fs/microsd/log/nope.ulg", F.FILE_NOT_FOUND),
    (F.OPEN_FILE_RO, "/etc/passwd", F.FILE_NOT_FOUND),  # absolute paths are inside our tree, never the host's
    (F.OPEN_FILE_RO, "/fs/microsd/log/../../../etc/passwd", F.FILE_PROTECTED),
    (F.LIST_DIRECTORY, "/fs/microsd/ftp/..", F.FILE_PROTECTED),
    (F.CALC_FILE_CRC32, "@MAV_LOG/../params.params", F.FILE_PROTECTED),
    (F.CREATE_FILE, "/fs/microsd/log/new.ulg", F.FILE_PROTECTED),  # the logs are read-only
    (F.OPEN_FILE_WO, "/fs/microsd/log/2026-12-21/07_00_00.ulg", F.FILE_PROTECTED),
    (F.REMOVE_FILE, "/fs/microsd/log/2026-12-21/07_00_00.ulg", F.FILE_PROTECTED),
    (F.REMOVE_DIRECTORY, "/fs/microsd/log/2026-12-21", F.FILE_PROTECTED),
    (F.TRUNCATE_FILE, "/fs/microsd/log/2026-12-21/07_00_00.ulg", F.FILE_PROTECTED),
    (F.CREATE_FILE, "/etc/extras/hello.json", F.FILE_PROTECTED),  # the metadata too
    (F.CREATE_DIRECTORY, "/fs/newdir", F.FILE_PROTECTED),  # nothing writable outside the scratch directory
    (F.REMOVE_DIRECTORY, "/fs/microsd/ftp", F.FILE_PROTECTED),  # nor the scratch directory itself
    (F.REMOVE_FILE, "/fs/microsd/ftp/missing", F.FILE_NOT_FOUND),
    (F.TRUNCATE_FILE, "/fs/microsd/ftp/missing", F.FILE_NOT_FOUND),
    (F.LIST_DIRECTORY, "/nowhere", F.FILE_NOT_FOUND),
])
def test_refusals_name_the_spec_error_and_change_nothing(tree, opcode, path, code):
    c, _, log_bytes, scratch, tmp = tree
    before = sorted(p.relative_to(tmp) for p in tmp.rglob("*"))
    r = c.one(opcode, data=path.encode())
    assert nak(r) == code and r.req_opcode == opcode and r.size == 1
    assert sorted(p.relative_to(tmp) for p in tmp.rglob("*")) == before
    assert (tmp / "log" / "2026-12-21" / "07_00_00.ulg").read_bytes() == log_bytes


def test_session_data_size_and_opcode_errors(tree):
    c, *_ = tree
    assert nak(c.one(F.READ_FILE, session=7, offset=0, size=10)) == F.INVALID_SESSION
    assert nak(c.one(F.WRITE_FILE, session=7, data=b"x")) == F.INVALID_SESSION
    assert nak(c.one(F.BURST_READ_FILE, session=7)) == F.INVALID_SESSION
    assert nak(c.one(F.TERMINATE_SESSION, session=7)) == F.INVALID_SESSION
    assert nak(c.one(F.LIST_DIRECTORY, data=b"/", size=240)) == F.INVALID_DATA_SIZE
    assert nak(c.one(77)) == F.UNKNOWN_COMMAND
    session, _ = open_ro(c, "/etc/extras/hello.json")
    # A session belongs to whoever opened it: another ground station cannot read it or close it.
    assert nak(c.one(F.READ_FILE, session=session, size=10, gcs=c.other)) == F.INVALID_SESSION
    assert nak(c.one(F.TERMINATE_SESSION, session=session, gcs=c.other)) == F.INVALID_SESSION
    # Writing to a read session is EBADF; the rename without a new name EINVAL.
    assert c.one(F.WRITE_FILE, session=session, data=b"x").data[:2] == bytes([F.FAIL_ERRNO, errno.EBADF])
    assert c.one(F.RENAME, data=b"/fs/microsd/ftp/a").data[:2] == bytes([F.FAIL_ERRNO, errno.EINVAL])
    # An FTP packet for another system is not ours to answer.
    assert c.request(F.LIST_DIRECTORY, data=b"/", target=(2, 1)) == []


def test_sessions_run_out_come_back_and_reset_closes_them_all(tree):
    c, *_ = tree
    sessions = [open_ro(c, "/etc/extras/hello.json")[0] for _ in range(F.MAX_SESSIONS)]
    assert len(set(sessions)) == F.MAX_SESSIONS
    assert nak(c.one(F.OPEN_FILE_RO, data=b"/etc/extras/hello.json")) == F.NO_SESSIONS_AVAILABLE
    assert nak(c.one(F.CREATE_FILE, data=b"/fs/microsd/ftp/x")) == F.NO_SESSIONS_AVAILABLE
    assert c.one(F.TERMINATE_SESSION, session=sessions[0]).opcode == F.ACK
    again = open_ro(c, "/etc/extras/hello.json")[0]
    assert again not in sessions[1:]
    assert c.one(F.RESET_SESSIONS).opcode == F.ACK
    for s in [again, *sessions[1:]]:
        assert nak(c.one(F.READ_FILE, session=s, size=10)) == F.INVALID_SESSION
    assert len([open_ro(c, "/etc/extras/hello.json") for _ in range(F.MAX_SESSIONS)]) == F.MAX_SESSIONS


def test_the_session_asked_for_is_given_when_free_else_the_lowest_free(tree):
    c, *_ = tree
    r = c.one(F.OPEN_FILE_RO, session=226, data=b"/etc/extras/hello.json")  # MAVProxy picks its own ids
    assert (r.opcode, r.session) == (F.ACK, 226)
    r2 = c.one(F.OPEN_FILE_RO, session=226, data=b"/etc/extras/hello.json")  # taken: the lowest free
    assert (r2.opcode, r2.session) == (F.ACK, 0)
    assert c.one(F.READ_FILE, session=226, size=5).data == b'{"hel'
    assert c.one(F.READ_FILE, session=0, offset=5, size=5).data == b'lo": '


def test_a_retried_request_gets_the_same_reply_and_is_not_done_twice(tree):
    c, _, _, scratch, _ = tree
    first = c.one(F.CREATE_DIRECTORY, data=b"/fs/microsd/ftp/once", seq=40)
    again = c.one(F.CREATE_DIRECTORY, data=b"/fs/microsd/ftp/once", seq=40)  # the ACK was lost
    assert first.opcode == again.opcode == F.ACK and first.seq == again.seq == 41
    # A new request (next seq) is done: now it exists.
    assert nak(c.one(F.CREATE_DIRECTORY, data=b"/fs/microsd/ftp/once", seq=42)) == F.FILE_EXISTS
    (scratch / "f").write_bytes(b"1")
    assert c.one(F.REMOVE_FILE, data=b"/fs/microsd/ftp/f", seq=50).opcode == F.ACK
    assert c.one(F.REMOVE_FILE, data=b"/fs/microsd/ftp/f", seq=50).opcode == F.ACK  # not FileNotFound
    # The same seq from another ground station is its own request.
    assert nak(c.one(F.REMOVE_FILE, data=b"/fs/microsd/ftp/f", seq=50, gcs=c.other)) == F.FILE_NOT_FOUND
    # The same seq with another request (another of MAVProxy's transfers, which each count from 0) is done.
    (scratch / "g").write_bytes(b"1")
    assert c.one(F.CREATE_DIRECTORY, data=b"/fs/microsd/ftp/d1", seq=60).opcode == F.ACK
    assert c.one(F.REMOVE_FILE, data=b"/fs/microsd/ftp/g", seq=60).opcode == F.ACK
    assert (scratch / "d1").is_dir() and not (scratch / "g").exists()


def test_an_idle_session_is_closed(tree):
    c, *_ = tree
    session, _ = open_ro(c, "/etc/extras/hello.json")
    c.now_s += F.IDLE_CLOSE_S + 1
    c.tick()
    assert nak(c.one(F.READ_FILE, session=session, size=10)) == F.INVALID_SESSION
    assert any("closed" in text for text, _ in c.said)


def test_a_symlink_out_of_the_scratch_directory_is_a_wall(tree):
    c, _, _, scratch, tmp = tree
    (tmp / "secret").write_text("no")
    os.symlink(tmp / "secret", scratch / "link")
    os.symlink(tmp, scratch / "dirlink")
    assert nak(c.one(F.OPEN_FILE_RO, data=b"/fs/microsd/ftp/link")) == F.FILE_PROTECTED
    assert nak(c.one(F.LIST_DIRECTORY, data=b"/fs/microsd/ftp/dirlink")) == F.FILE_PROTECTED
    assert nak(c.one(F.CREATE_FILE, data=b"/fs/microsd/ftp/dirlink/params.params")) == F.FILE_PROTECTED


def test_without_logs_or_state_directory_only_the_virtual_files_are_there():
    c = FtpClient(Params())
    assert set(listing(c, "/")) == {b"D@PARAM"}
    assert nak(c.one(F.CREATE_FILE, data=b"/fs/microsd/ftp/x")) == F.FILE_PROTECTED


# --- @PARAM/param.pck ---

def read_file(c, path: str) -> bytes:
    session, size = open_ro(c, path)
    data = read_all_plain(c, session, size)
    c.one(F.TERMINATE_SESSION, session=session)
    return data


def test_param_pck_holds_every_parameter_as_param_value_sends_it(tree):
    c, params, *_ = tree
    params.set("MPC_XY_CRUISE", 3.3)
    params.set("COM_OBL_RC_ACT", 4)
    data = read_file(c, "@PARAM/param.pck")
    decoded = MAVFTP.ftp_param_decode(data)  # pymavlink's decoder, as MAVProxy's "param ftp" uses it
    assert decoded is not None and len(decoded.params) == len(params.table)
    sent: list = []
    values = ParamService(params, sent.append, lambda *a: None)
    for i, (name, value, ptype) in enumerate(decoded.params):
        pv = values.value_message(i)
        assert name.decode() == pv.param_id
        p = params.spec(name.decode())
        assert ptype == (3 if p.type == INT32 else 4)
        if p.type == INT32:  # PARAM_VALUE carries the int's bytes in its float
            assert struct.pack("<i", value) == struct.pack("<f", pv.param_value)
        else:
            assert struct.pack("<f", value) == struct.pack("<f", pv.param_value)
    assert dict((n.decode(), v) for n, v, _ in decoded.params)["MPC_XY_CRUISE"] == pytest.approx(3.3)
    magic, num, total = struct.unpack_from("<HHH", data)
    assert (magic, num, total) == (0x671B, len(params.table), len(params.table))


def test_param_pck_with_defaults_and_a_window(tree):
    c, params, *_ = tree
    params.set("MPC_XY_CRUISE", 3.0)
    decoded = MAVFTP.ftp_param_decode(read_file(c, "@PARAM/param.pck?withdefaults=1"))
    defaults = {n.decode(): v for n, v, _ in decoded.defaults}
    assert defaults["MPC_XY_CRUISE"] == pytest.approx(5.0) and len(defaults) == len(params.table)
    data = read_file(c, "@PARAM/param.pck?start=5&count=3")
    assert struct.unpack_from("<HHH", data) == (0x671B, 3, len(params.table))
    assert [n.decode() for n, _, _ in MAVFTP.ftp_param_decode(data).params] == params.names()[5:8]
    r = c.one(F.OPEN_FILE_RO, data=b"@PARAM/param.pck?withdefaults=2")
    assert r.data[:2] == bytes([F.FAIL_ERRNO, errno.EINVAL])


def test_no_record_value_straddles_a_239_byte_block(tree):
    c, params, *_ = tree
    data = read_file(c, "@PARAM/param.pck")
    i, prev = 6, ""
    while i < len(data):
        if data[i] == 0:
            i += 1
            continue
        common, length = data[i + 1] & 0x0F, (data[i + 1] >> 4) + 1
        value_at = i + 2 + length
        assert value_at // 239 == (value_at + 3) // 239, prev
        prev = prev[:common] + data[i + 2:value_at].decode()
        i = value_at + 4


def write_pack(c, pack: bytes, path: bytes = b"@PARAM/param.pck"):
    r = c.one(F.CREATE_FILE, data=path)
    assert r.opcode == F.ACK
    for ofs in range(0, len(pack), 239):
        assert c.one(F.WRITE_FILE, session=r.session, offset=ofs, data=pack[ofs:ofs + 239]).opcode == F.ACK
    return c.one(F.TERMINATE_SESSION, session=r.session)


def test_a_written_pack_sets_its_parameters_and_persists(tree):
    c, params, _, _, tmp = tree
    r = write_pack(c, pack_file([("MPC_XY_CRUISE", "f", 4.2), ("NAV_DLL_ACT", "i", 2)]))
    assert r.opcode == F.ACK
    assert params["MPC_XY_CRUISE"] == 4.2 and params["NAV_DLL_ACT"] == 2  # 4.2 as meant, not 4.19999980927
    assert Params(tmp / "params.params")["MPC_XY_CRUISE"] == 4.2  # saved
    # The whole table read back and written again (as MAVProxy's "param ftp" round trip) changes nothing.
    before = params.items()
    assert write_pack(c, read_file(c, "@PARAM/param.pck?withdefaults=1")).opcode == F.ACK
    assert params.items() == before


@pytest.mark.parametrize("pack, why", [
    (pack_file([("MPC_XY_CRUISE", "f", 4.0), ("MPC_THR_HOVER", "f", 0.95)]), "outside"),  # one out of range
    (pack_file([("MPC_XY_CRUISE", "f", 4.0), ("MPC_THR_MIN", "f", 0.5), ("MPC_THR_HOVER", "f", 0.3)]),
     "MPC_THR_MIN <= MPC_THR_HOVER"),  # each in range, the set breaks a rule
    (pack_file([("MPC_XY_CRUISE", "f", 4.0), ("NO_SUCH_PARAM", "f", 1.0)]), "no such parameter"),
    (pack_file([("MPC_XY_CRUISE", "f", 4.0), ("NAV_DLL_ACT", "f", 2.0)]), "INT32"),  # wrong type
    (pack_file([("MPC_XY_CRUISE", "f", 4.0)], count=2), "header says 2"),
    (pack_file([("MPC_XY_CRUISE", "f", 4.0), ("NAV_DLL_ACT", "i", 2)])[:-2], "truncated"),
    (b"\x00\x11" + pack_file([("MPC_XY_CRUISE", "f", 4.0)])[2:], "magic"),
])
def test_a_bad_pack_is_refused_whole_and_says_why(tree, pack, why):
    c, params, *_ = tree
    before = params.items()
    r = write_pack(c, pack)
    assert r.opcode == F.NAK and r.data[:2] == bytes([F.FAIL_ERRNO, errno.EINVAL])
    assert params.items() == before
    assert any(why in text and "nothing set" in text for text, _ in c.said), c.said


def test_an_unexpected_error_is_still_answered_with_fail(tree, monkeypatch):
    c, *_ = tree

    def broken(*args, **kwargs):
        raise ValueError("disk gone")

    monkeypatch.setattr(c.service, "_list", broken)
    r = c.one(F.LIST_DIRECTORY, data=b"/")
    assert nak(r) == F.FAIL and r.size == 1
    assert any("disk gone" in text for text, _ in c.said)
    assert c.one(F.CALC_FILE_CRC32, data=b"/etc/extras/hello.json").opcode == F.ACK  # and it serves on
