"""MAVLink FTP and component metadata with the ground stations' own clients, over UDP loopback, against the
vehicle's server on a lockstep SIL paced to real time (``FtpVehicle``):

- MAVSDK (v4, the C++ library through ctypes): ``Ftp`` list / download (burst and plain) / upload / CRC compare /
  refusals; PX4's ``test_param_ftp.py`` flows (download ``@PARAM/param.pck?withdefaults=1`` and compare with the
  param plugin's ``get_all_params``; upload a one-parameter pack to ``@PARAM`` and read it back through the param
  plugin); ``ComponentMetadata`` fetching our parameter metadata as QGroundControl does.
- MAVProxy's ftp module (``ftp list``, ``ftp get``), as an operator types it.

Every await and wait has a wall-clock timeout.
"""

from __future__ import annotations

import asyncio
import json
import struct
import time

import pytest
from mavsdk.asyncio.plugins.component_metadata import ComponentMetadataAsync
from mavsdk.asyncio.plugins.ftp import FtpAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.plugins.component_metadata import ComponentMetadataError, ComponentMetadataResult, MetadataType
from mavsdk.plugins.ftp import FtpError, FtpResult
from pymavlink.mavftp import MAVFTP

from autopilot.core.params import INT32
from tests.clients.mavsdk_session import MavsdkStation
from tests.mavlink.ftp_helpers import FtpVehicle, pack_file
from tests.processes import free_udp_port

LOG = "/fs/microsd/log/2026-12-21/07_00_00.ulg"
AUTOPILOT_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1, as PX4


class Station(MavsdkStation):
    def __init__(self, tmp) -> None:
        port = free_udp_port()
        self.vehicle = FtpVehicle(tmp, f"udpout:127.0.0.1:{port}", log_size=50_000)
        self.tmp = tmp
        super().__init__(port)
        self.ftp = FtpAsync(self.system)
        self.param = ParamAsync(self.system)
        self.metadata = ComponentMetadataAsync(self.system)

    def transfer(self, generator, timeout_s: float = 30.0):
        async def last():
            results = [result async for result, _ in generator]
            return results[-1] if results else None

        return self.run(last(), timeout_s)

    def stop_vehicle(self) -> None:
        self.vehicle.close()


@pytest.fixture(scope="module")
def station(tmp_path_factory):
    s = Station(tmp_path_factory.mktemp("ftp_mavsdk"))
    yield s
    s.close()


def test_mavsdk_lists_the_log_directory(station):
    listing = station.run(station.ftp.list_directory("/fs/microsd/log/2026-12-21"), 10.0)
    entries = {(e.name, e.size_bytes) for e in listing.entries}
    assert ("07_00_00.ulg", 50_000) in entries


@pytest.mark.parametrize("burst", [True, False])
def test_mavsdk_downloads_a_log_byte_exact_and_agrees_on_its_crc(station, burst, capsys):
    local = station.tmp / f"dl_burst_{burst}"
    local.mkdir()
    start = time.monotonic()
    assert station.transfer(station.ftp.download(LOG, str(local), burst)) == FtpResult.SUCCESS
    took = time.monotonic() - start
    assert (local / "07_00_00.ulg").read_bytes() == station.vehicle.log_bytes
    # MAVSDK computes the local file's CRC32 and asks ours (CalcFileCRC32): the same algorithm, or False.
    assert station.run(station.ftp.are_files_identical(str(local / "07_00_00.ulg"), LOG), 10.0) is True
    with capsys.disabled():
        print(f"\nMAVSDK download, burst={burst}: 50000 bytes in {took:.2f} s wall")


def test_mavsdk_uploads_into_the_scratch_directory_and_reads_it_back(station):
    local = station.tmp / "up.bin"
    content = bytes(range(256)) * 13
    local.write_bytes(content)
    assert station.transfer(station.ftp.upload(str(local), "/fs/microsd/ftp")) == FtpResult.SUCCESS
    assert (station.vehicle.scratch / "up.bin").read_bytes() == content
    assert station.run(station.ftp.are_files_identical(str(local), "/fs/microsd/ftp/up.bin"), 10.0) is True
    station.run(station.ftp.remove_file("/fs/microsd/ftp/up.bin"), 10.0)
    assert not (station.vehicle.scratch / "up.bin").exists()


def test_mavsdk_hears_the_refusals(station):
    with pytest.raises(FtpError) as e:
        station.run(station.ftp.remove_file(LOG), 10.0)
    assert e.value.result == FtpResult.FILE_PROTECTED
    with pytest.raises(FtpError) as e:
        station.run(station.ftp.remove_file("/fs/microsd/ftp/missing"), 10.0)
    assert e.value.result == FtpResult.FILE_DOES_NOT_EXIST
    assert (station.tmp / "log" / "2026-12-21" / "07_00_00.ulg").read_bytes() == station.vehicle.log_bytes


def test_px4s_param_ftp_download_equals_the_param_plugins_list(station):
    """PX4's test_parameters_download_via_ftp, with MAVSDK as its AutopilotTester uses it."""
    local = station.tmp / "param_ftp"
    local.mkdir()
    result = station.transfer(station.ftp.download("@PARAM/param.pck?withdefaults=1", str(local), True))
    assert result == FtpResult.SUCCESS
    data = (local / "param.pck?withdefaults=1").read_bytes()
    magic, num, total = struct.unpack_from("<HHH", data)
    assert magic == 0x671C and num == total
    packed = {n.decode(): (t, v) for n, v, t in MAVFTP.ftp_param_decode(data).params}
    listed = station.run(station.param.get_all_params(), 30.0)
    expected = {p.name: (3, p.value) for p in listed.int_params}
    expected.update({p.name: (4, struct.unpack("<f", struct.pack("<f", p.value))[0]) for p in listed.float_params})
    assert len(expected) == len(station.vehicle.sil.params.table)
    assert packed == expected


def test_px4s_param_ftp_upload_takes_effect(station):
    """PX4's test_parameters_upload_via_ftp, on its parameter (MPC_XY_P, PX4's name and unit: 1/s)."""
    name = "MPC_XY_P"
    original = station.run(station.param.get_param_float(name), 10.0)
    local = station.tmp / "param.pck"
    local.write_bytes(pack_file([(name, "f", original + 1.0)]))
    assert station.transfer(station.ftp.upload(str(local), "@PARAM")) == FtpResult.SUCCESS
    assert station.run(station.param.get_param_float(name), 10.0) == pytest.approx(original + 1.0)
    assert station.vehicle.sil.params[name] == pytest.approx(original + 1.0)
    # A pack with one bad value is refused whole: MAVSDK hears the refusal, the good value is not set either.
    local.write_bytes(pack_file([(name, "f", original), ("MPC_THR_HOVER", "f", 5.0)]))
    with pytest.raises(FtpError) as e:
        station.transfer(station.ftp.upload(str(local), "@PARAM"))
    assert e.value.result != FtpResult.SUCCESS
    assert station.run(station.param.get_param_float(name), 10.0) == pytest.approx(original + 1.0)


def test_mavsdk_fetches_our_parameter_metadata(station):
    station.run(station.metadata.request_autopilot_component(), 10.0)

    # Asked for until it is there rather than through subscribe_metadata_available: that subscription's callback
    # keeps firing on MAVSDK's thread after the update we wanted, and unsubscribing from it there raced a callback
    # in flight (a segfault in mavsdk 4.1's ctypes trampoline, one run in ten: the core's backtrace was in it).
    async def parameters():
        while True:
            try:
                return await station.metadata.get_metadata(AUTOPILOT_COMPID, MetadataType.PARAMETER)
            except ComponentMetadataError as e:
                if e.result != ComponentMetadataResult.NOT_AVAILABLE:  # not yet fetched; anything else fails
                    raise
            await asyncio.sleep(0.2)

    update = station.run(parameters(), 30.0)
    doc = json.loads(update.json_metadata)
    by_name = {p["name"]: p for p in doc["parameters"]}
    table = station.vehicle.sil.params.table
    assert set(by_name) == {p.name for p in table}
    for p in table:
        entry = by_name[p.name]
        assert entry["type"] == ("Int32" if p.type == INT32 else "Float")
        assert (entry["min"], entry["max"], entry["default"]) == (p.min, p.max, p.default)
        assert entry.get("units", "") == p.unit and entry["shortDesc"] == p.doc and entry["group"]


# --- MAVProxy's ftp module ---

@pytest.fixture(scope="module")
def mavproxy(tmp_path_factory):
    from tests.clients.test_mavproxy import MavProxy

    tmp = tmp_path_factory.mktemp("ftp_mavproxy")
    port = free_udp_port()
    vehicle = FtpVehicle(tmp, f"udpout:127.0.0.1:{port}", log_size=40_000)
    proxy = MavProxy(port, tmp, modules="link,param,ftp,misc")  # with ftp loaded, as MAVProxy's startup uses it
    try:
        # MAVProxy's startup: the parameters come by FTP (@PARAM/param.pck?withdefaults=1), every one of them.
        found = proxy.expect(r"Received (\d+) parameters( \(ftp\))?", 30.0)
        assert found and found.group(2) and int(found.group(1)) == len(vehicle.sil.params.table), proxy.output()
        yield proxy, vehicle, tmp
    finally:
        proxy.close()
        vehicle.close()


def test_mavproxy_lists_and_downloads_a_log_byte_exact_with_its_crc(mavproxy):
    proxy, vehicle, tmp = mavproxy
    proxy.send("ftp list /fs/microsd/log/2026-12-21")
    assert proxy.expect(r"07_00_00\.ulg\s+40000", 15.0), proxy.output()
    proxy.send(f"ftp get {LOG} {tmp / 'got.ulg'}")
    assert proxy.expect(r"Wrote 40000 bytes", 30.0), proxy.output()
    # MAVProxy prints that line before it closes (flushes) the file: wait for the close.
    got = tmp / "got.ulg"
    deadline = time.monotonic() + 10.0
    while got.read_bytes() != vehicle.log_bytes and time.monotonic() < deadline:
        time.sleep(0.05)
    assert got.read_bytes() == vehicle.log_bytes
    proxy.send(f"ftp crc {LOG}")
    from tests.mavlink.ftp_helpers import nuttx_crc32

    assert proxy.expect(f"0x{nuttx_crc32(vehicle.log_bytes):08x}", 15.0), proxy.output()


def test_mavproxy_is_refused_a_log_removal(mavproxy):
    proxy, vehicle, tmp = mavproxy
    proxy.send(f"ftp rm {LOG}")
    assert proxy.expect(r"(?i)remove failed|protected", 15.0), proxy.output()
    assert (tmp / "log" / "2026-12-21" / "07_00_00.ulg").read_bytes() == vehicle.log_bytes


def test_mavproxy_param_ftp_downloads_the_whole_table(mavproxy):
    """MAVProxy's "param ftp" (what its startup does when the ftp module is loaded): @PARAM/param.pck?withdefaults=1,
    decoded by MAVProxy itself, every parameter."""
    proxy, vehicle, _ = mavproxy
    proxy.send("param ftp")
    found = proxy.expect(r"Received (\d+) parameters \(ftp\)", 20.0)
    assert found and int(found.group(1)) == len(vehicle.sil.params.table), proxy.output()
    proxy.send("param show MPC_XY_CRUISE")
    found = proxy.expect(r"MPC_XY_CRUISE\s+([0-9.]+)", 10.0)
    assert found and float(found.group(1)) == pytest.approx(vehicle.sil.params["MPC_XY_CRUISE"]), proxy.output()
