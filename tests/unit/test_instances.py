"""PX4 SITL's multi-instance scheme as the CLI applies it: system N+1, ports 14550 / 14540+N / 14280+N, simulator
4560+N, a state directory per instance (instance 0 keeps the single vehicle's)."""

from __future__ import annotations

import pytest

from autopilot.cli.common import apply_instance, default_state_dir, ground_station_urls, load_params
from autopilot.cli.hil import sim_listen_address
from autopilot.cli.main import build_parser
from autopilot.core.params import Params


def _sil(*argv: str):
    return build_parser().parse_args(["sil", *argv])


def test_instance_one_is_system_two_on_14541_with_its_own_state(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    args = _sil("--instance", "1")
    assert ground_station_urls(args, headless=False) == (
        "udpout:127.0.0.1:14550", "udpout:127.0.0.1:14541", "udpin:127.0.0.1:14281")
    assert args.state_dir == tmp_path / "pyquad" / "sil-1"
    params = load_params(args.state_dir)
    apply_instance(params, args.instance)
    assert params["MAV_SYS_ID"] == 2
    assert not (args.state_dir / "params.params").exists()  # the default is not written


def test_instance_zero_is_the_single_vehicle_as_before(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    for args in (_sil(), _sil("--instance", "0")):
        assert ground_station_urls(args, headless=False) == (
            "udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540", "udpin:127.0.0.1:14280")
        assert args.state_dir == tmp_path / "pyquad" / "sil" == default_state_dir("sil")
    assert _sil("--state-dir", str(tmp_path / "x"), "--instance", "3").state_dir == tmp_path / "x"


def test_from_instance_ten_the_api_link_is_14549_as_px4():
    assert ground_station_urls(_sil("--instance", "9"), headless=False)[1] == "udpout:127.0.0.1:14549"
    assert ground_station_urls(_sil("--instance", "12"), headless=False) == (
        "udpout:127.0.0.1:14550", "udpout:127.0.0.1:14549", "udpin:127.0.0.1:14292")


@pytest.mark.parametrize("bad", ["-1", "250", "one"])
def test_an_instance_outside_the_system_ids_is_a_usage_error(bad, capsys):
    with pytest.raises(SystemExit) as e:
        _sil("--instance", bad)
    assert e.value.code == 2
    assert "instance must be a whole number 0..249" in capsys.readouterr().err


def test_a_system_id_in_the_state_file_wins_over_the_instance(tmp_path):
    Params(tmp_path / "params.params").set("MAV_SYS_ID", 42)
    params = load_params(tmp_path)
    apply_instance(params, 1)
    assert params["MAV_SYS_ID"] == 42


def test_hil_and_sim_take_the_instance():
    hil = build_parser().parse_args(["hil", "--sim", "tcp:127.0.0.1:4561", "--instance", "1"])
    assert ground_station_urls(hil, headless=False)[1] == "udpout:127.0.0.1:14541"
    assert hil.state_dir.name == "hil-1"
    assert sim_listen_address(build_parser().parse_args(["sim", "--instance", "2"])) == ("0.0.0.0", 4562)
    assert sim_listen_address(build_parser().parse_args(["sim"])) == ("0.0.0.0", 4560)
    assert sim_listen_address(build_parser().parse_args(["sim", "--tcp", "5000", "--instance", "2"])) == \
        ("0.0.0.0", 5000)


def test_the_params_file_names_its_vehicle(tmp_path):
    p = Params(tmp_path / "params.params")
    p.set("MAV_SYS_ID", 3)
    lines = [ln for ln in (tmp_path / "params.params").read_text().splitlines() if not ln.startswith("#")]
    assert all(ln.split("\t")[0] == "3" for ln in lines)


def test_swarm_options_and_refusals(capsys):
    from autopilot.cli.main import main
    from autopilot.cli.swarm import _blocks

    args = build_parser().parse_args(["swarm", "20"])
    assert (args.count, args.spacing_m, args.processes, args.batch_ticks, args.gcs_port, args.api_port) == \
        (20, 3.0, 1, 5, 14550, 14540)
    for bad in (["swarm", "0"], ["swarm", "3", "--spacing-m", "-1"], ["swarm", "251"]):
        with pytest.raises(SystemExit) as e:
            build_parser().parse_args(bad)
        assert e.value.code == 2
    capsys.readouterr()
    assert main(["swarm", "2", "--processes", "2", "--speed", "max", "--no-mavlink"]) == 1
    assert "--processes shares the wall clock" in capsys.readouterr().err
    assert _blocks(20, 2) == [range(0, 10), range(10, 20)]
    assert _blocks(5, 2) == [range(0, 3), range(3, 5)]


def test_the_hil_link_of_instance_n_speaks_as_system_n_plus_1():
    from pymavlink.dialects.v20 import common as mavlink

    from autopilot.hil.transport import HilSocket

    autopilot = HilSocket.udp_bind("127.0.0.1", 0, system=3)
    sim = HilSocket.udp_to("127.0.0.1", autopilot.local_address[1], system=3)
    try:
        beat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
        sim.send(beat)
        heard = autopilot.receive(timeout_s=2.0)
        assert [(m.get_type(), m.get_srcSystem(), m.get_srcComponent()) for m in heard] == [("HEARTBEAT", 3, 200)]
        autopilot.send(beat)  # to whoever wrote: the simulator
        back = sim.receive(timeout_s=2.0)
        assert [(m.get_srcSystem(), m.get_srcComponent()) for m in back] == [(3, 1)]
    finally:
        autopilot.close()
        sim.close()
