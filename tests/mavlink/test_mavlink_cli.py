"""``autopilot sil``'s MAVLink wiring: which links it opens, and that a ground station hears it."""

from __future__ import annotations

import socket

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.cli import main as common
from tests.mavlink.helpers import BytesGcs


@pytest.fixture
def opened(monkeypatch):
    """Record the URLs the CLI opens links for, without opening sockets."""
    urls: list[list[str]] = []

    class Recording:
        def __init__(self, given):
            urls.append(list(given))

        def receive(self):
            return []

        def send(self, packets):
            pass

        def close(self):
            pass

    monkeypatch.setattr("autopilot.mavlink.server.Transport", Recording)
    return urls


def test_an_interactive_run_opens_px4_sitls_ports(opened, tmp_path):
    """QGroundControl's and the offboard API's, which we send to, and the payload link PX4 SITL listens on."""
    assert common.main(["sil", "--speed", "max", "--duration", "0.1", "--quiet", "--state-dir", str(tmp_path)]) == 0
    assert opened == [["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540", "udpin:127.0.0.1:14280"]]


def test_links_given_replace_the_defaults_and_no_mavlink_opens_none(opened, tmp_path):
    base = ["sil", "--speed", "max", "--duration", "0.1", "--quiet", "--state-dir", str(tmp_path)]
    assert common.main([*base, "--mavlink", "udpin:0.0.0.0:14551", "--mavlink", "tcpin:127.0.0.1:5760"]) == 0
    assert common.main([*base, "--no-mavlink"]) == 0
    assert opened == [["udpin:0.0.0.0:14551", "tcpin:127.0.0.1:5760"]]


def test_a_scenario_run_opens_no_link_unless_asked(opened, tmp_path):
    scenario = tmp_path / "wait.txt"
    scenario.write_text("wait prearm 10\n")
    base = ["sil", "--speed", "max", "--scenario", str(scenario), "--quiet", "--state-dir", str(tmp_path)]
    assert common.main(base) == 0
    assert opened == []
    assert common.main([*base, "--mavlink", "udpout:127.0.0.1:14560"]) == 0
    assert opened == [["udpout:127.0.0.1:14560"]]


@pytest.mark.parametrize("url", ["bogus", "udpout:127.0.0.1", "udpin::14550", "tcpin:host:port"])
def test_a_bad_url_is_a_usage_error(url, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        common.main(["sil", "--mavlink", url, "--state-dir", str(tmp_path)])
    assert e.value.code == 2 and "MAVLink URL" in capsys.readouterr().err


def test_a_ground_station_on_a_given_port_hears_the_vehicle(tmp_path):
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.setblocking(False)
    port = listener.getsockname()[1]
    try:
        code = common.main(["sil", "--speed", "max", "--duration", "1.5", "--quiet", "--state-dir", str(tmp_path),
                         "--mavlink", f"udpout:127.0.0.1:{port}"])
        assert code == 0
        packets = []  # all queued by now: the run has ended
        for _ in range(10_000):
            try:
                packets.append(listener.recv(2048))
            except BlockingIOError:
                break
        beats = [m for m in BytesGcs().decode(packets) if m.get_type() == "HEARTBEAT"]
        assert len(beats) == 2  # t = 0 and t = 1 s of the 1.5 s flown
        assert (beats[0].type, beats[0].autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    finally:
        listener.close()
