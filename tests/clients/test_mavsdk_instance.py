"""``autopilot sil --instance 1`` on PX4 SITL's own ports: MAVSDK listening on 14541 (instance 1's API port, as
for a second PX4 SITL) finds system 2, which reports MAV_SYS_ID 2."""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.param import ParamAsync

from tests.processes import stop

API_PORT_1 = 14541


def _port_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


@pytest.mark.skipif(not _port_free(API_PORT_1), reason="something on this machine listens on 14541 already")
def test_mavsdk_on_14541_sees_system_2(tmp_path):
    log_path = tmp_path / "sil.log"
    loop = asyncio.new_event_loop()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))

    def run(coro, timeout_s: float):
        return loop.run_until_complete(asyncio.wait_for(coro, timeout_s))

    with open(log_path, "w") as log:
        run(sdk.add_any_connection(f"udpin://127.0.0.1:{API_PORT_1}"), 5.0)
        proc = subprocess.Popen(
            [sys.executable, "-m", "autopilot", "sil", "--instance", "1", "--profile", "mocap", "--sensors", "legacy",
             "--state-dir", str(tmp_path / "state"), "--duration", "120"],
            stdout=log, stderr=subprocess.STDOUT)
        try:
            system = run(sdk.first_autopilot(timeout_s=30.0), 40.0)
            assert system is not None, log_path.read_text()[-2000:]
            assert run(system.get_system_id(), 5.0) == 2
            assert run(ParamAsync(system).get_param_int("MAV_SYS_ID"), 15.0) == 2
        finally:
            stop(proc)
            sdk.destroy()
            loop.close()
    assert "MAVLink (system 2, PX4 quadrotor): udpout:127.0.0.1:14550, udpout:127.0.0.1:14541" in log_path.read_text()
