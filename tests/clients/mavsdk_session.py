"""What the MAVSDK tests share: ``autopilot sil`` in a subprocess and one MAVSDK ground station, on its own event
loop, connected to it over UDP loopback. Every await goes through ``run`` with a wall-clock timeout."""

from __future__ import annotations

import asyncio
import subprocess
import sys
from pathlib import Path

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

from tests.processes import free_udp_port, stop

# The CLI through the interpreter the tests run under (a fresh clone's PATH has no ``autopilot``).
AUTOPILOT = [sys.executable, "-c", "import sys; from autopilot.cli.main import main; sys.exit(main())"]


class MavsdkStation:
    """A MAVSDK ground station on its own event loop, listening on ``udpin://127.0.0.1:port``, with the first
    autopilot it hears as ``system``. ``stop_vehicle`` (called by ``close``) ends whatever serves the vehicle."""

    def __init__(self, port: int, discover_s: float = 10.0, describe=lambda: "") -> None:
        self.port = port
        self.loop = asyncio.new_event_loop()
        self.sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            self.run(self.sdk.add_any_connection(f"udpin://127.0.0.1:{port}"), 5.0)
            system = self.run(self.sdk.first_autopilot(timeout_s=discover_s), discover_s + 5.0)
            assert system is not None, f"no autopilot heard{describe()}"
        except BaseException:
            self.close()
            raise
        self.system = system

    def run(self, coro, timeout_s: float):
        return self.loop.run_until_complete(asyncio.wait_for(coro, timeout_s))

    def until(self, subscription, condition, timeout_s: float):
        """The first value of ``subscription`` (an async generator) for which ``condition`` holds."""

        async def first():
            async for value in subscription:
                if condition(value):
                    return value
            return None

        try:
            return self.run(first(), timeout_s)
        finally:
            self.loop.run_until_complete(asyncio.wait_for(subscription.aclose(), 5.0))

    def stop_vehicle(self) -> None:
        pass

    def close(self) -> None:
        self.sdk.destroy()
        self.loop.close()
        self.stop_vehicle()


class MavsdkSil(MavsdkStation):
    """``autopilot sil SIL_ARGS --state-dir STATE_DIR --mavlink udpout:127.0.0.1:SEND_PORT`` and MAVSDK listening
    on ``listen_port`` (free by default). ``send_port`` differs from it when a relay sits between them, and
    ``mavlink=False`` leaves the CLI's own links (``--instance`` picks PX4's ports)."""

    def __init__(self, state_dir: Path, sil_args: list[str], *, listen_port: int | None = None,
                 send_port: int | None = None, mavlink: bool = True, discover_s: float = 10.0) -> None:
        self.state_dir = state_dir
        port = free_udp_port() if listen_port is None else listen_port
        link = ["--mavlink", f"udpout:127.0.0.1:{send_port or port}"] if mavlink else []
        self.log_path = state_dir / "sil.log"
        self.log = open(self.log_path, "w")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen([*AUTOPILOT, "sil", *sil_args, "--state-dir", str(state_dir), *link],
                                     stdout=self.log, stderr=subprocess.STDOUT)
        super().__init__(port, discover_s, lambda: f"; SIL log:\n{self.sil_log()}")

    def sil_log(self) -> str:
        self.log.flush()
        return self.log_path.read_text()[-3000:]

    def stop_vehicle(self) -> None:
        stop(self.proc)
        self.log.close()
