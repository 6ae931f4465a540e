"""``autopilot sim`` and ``autopilot hil`` refuse bad options with one readable line and a non-zero exit."""

from __future__ import annotations

import socket

import pytest

from autopilot.cli import main as common


@pytest.mark.parametrize("argv, says", [
    (["hil", "--sim", "http://10.0.0.1:4560"], "simulator URL 'http://10.0.0.1:4560': expected tcp:HOST:PORT"),
    (["hil", "--sim", "tcp:10.0.0.1"], "expected tcp:HOST:PORT"),
    (["hil", "--sim", "udp:0.0.0.0:4560", "--origin", "91,8.5,488"], "origin out of range"),
    (["hil", "--sim", "udp:0.0.0.0:4560", "--timeout-s", "0"], "expected a positive number of seconds"),
    (["sim", "--udp", "4560"], "expected HOST:PORT"),
    (["sim", "--tcp", "127.0.0.1:99999"], "expected HOST:PORT or PORT"),
    (["sim", "--tcp", "4560", "--udp", "10.0.0.2:4560"], "not allowed with argument"),
])
def test_bad_options_are_usage_errors(argv, says, capsys):
    with pytest.raises(SystemExit) as e:
        common.main(argv)
    assert e.value.code == 2 and says in capsys.readouterr().err


def test_a_step_rate_the_physics_cannot_follow_fails_before_listening(capsys):
    assert common.main(["sim", "--rate", "300", "--tcp", "127.0.0.1:0", "--quiet"]) == common.EXIT_FAILED
    err = capsys.readouterr().err
    assert err.startswith("autopilot: physics rate 1000 Hz must be a multiple of") and err.count("\n") == 1


def test_a_port_already_taken_is_one_line_and_exit_1(capsys):
    taken = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    taken.bind(("127.0.0.1", 0))
    taken.listen(1)
    try:
        code = common.main(["sim", "--tcp", f"127.0.0.1:{taken.getsockname()[1]}", "--quiet"])
    finally:
        taken.close()
    err = capsys.readouterr().err
    assert code == common.EXIT_FAILED and err.startswith("autopilot: ") and "in use" in err and err.count("\n") == 1
