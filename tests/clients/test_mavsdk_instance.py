"""``autopilot sil --instance 1`` on PX4 SITL's own ports: MAVSDK listening on 14541 (instance 1's API port, as
for a second PX4 SITL) finds system 2, which reports MAV_SYS_ID 2."""

from __future__ import annotations

import socket

import pytest
from mavsdk.asyncio.plugins.param import ParamAsync

from tests.clients.mavsdk_session import MavsdkSil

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
    session = MavsdkSil(tmp_path, ["--instance", "1", "--profile", "mocap", "--sensors", "legacy", "--duration",
                                   "120"], listen_port=API_PORT_1, mavlink=False, discover_s=30.0)
    try:
        assert session.run(session.system.get_system_id(), 5.0) == 2
        assert session.run(ParamAsync(session.system).get_param_int("MAV_SYS_ID"), 15.0) == 2
    finally:
        session.close()
    log_path = session.log_path
    assert "MAVLink (system 2, PX4 quadrotor): udpout:127.0.0.1:14550, udpout:127.0.0.1:14541" in log_path.read_text()
