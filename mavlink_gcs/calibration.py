"""Ground calibrations as QGroundControl's sensor page runs them on a PX4: PREFLIGHT_CALIBRATION, then PX4's
"[cal]" STATUSTEXT lines until "calibration done" (or failed, cancelled).

``calibrate(vehicle, sensor)``: gyro (param1 1), accel (param5 1, six sides), level (param5 2), mag (param2 1, six
sides turned about the vertical). Each "[cal]" line goes to ``on_line`` as it comes. With ``turn`` (a simulated
vehicle only) the ground station also plays the person who turns the vehicle: on each "[cal] pending: <sides>" it
asks the simulator's hands (MAV_CMD_USER_1, param1 2) to put it on the first pending side, on "[cal] Continue
rotation for ..." to turn it a full circle (param1 4), and at the end back on its legs (param1 0); a real vehicle
answers that command UNSUPPORTED. Interrupted (Ctrl-C), the calibration is cancelled (the all-zero
PREFLIGHT_CALIBRATION).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable

from pymavlink import mavutil

from mavlink_gcs.errors import Refused, UsageError, VehicleTimeout

M = mavutil.mavlink
SENSORS = {"gyro": (1, 0, 0, 0, 0, 0, 0), "accel": (0, 0, 0, 0, 1, 0, 0), "level": (0, 0, 0, 0, 2, 0, 0),
           "mag": (0, 1, 0, 0, 0, 0, 0), "baro": (0, 0, 1, 0, 0, 0, 0)}
SIDES = ("back", "front", "left", "right", "up", "down")  # PX4's order: MAV_CMD_USER_1's side numbers
MAV_CMD_SIM_HANDLE = M.MAV_CMD_USER_1


def calibrate(vehicle, sensor: str, turn: bool = False, timeout_s: float = 180.0,
              on_line: Callable[[str], None] = lambda line: None) -> list[str]:
    """Run one calibration to its end; returns the "[cal]" lines. Refused when the vehicle refuses it or the
    calibration fails or is cancelled; VehicleTimeout when it does not end within ``timeout_s``."""
    if sensor not in SENSORS:
        raise UsageError(f"calibrate: one of {', '.join(SENSORS)}, got {sensor!r}")
    lines: list[str] = []
    with vehicle.listen("STATUSTEXT", lambda m: m.text.startswith("[cal] ")) as inbox:
        vehicle.command(M.MAV_CMD_PREFLIGHT_CALIBRATION, *SENSORS[sensor], what=f"{sensor} calibration")
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                msg = inbox.poll(max(0.0, min(0.5, deadline - time.monotonic())))
                if msg is None:
                    if time.monotonic() >= deadline:
                        raise VehicleTimeout(f"{sensor} calibration: not done within {timeout_s:g} s")
                    continue
                line = msg.text
                lines.append(line)
                on_line(line)
                if turn and line.startswith("[cal] pending: "):
                    side = line[len("[cal] pending: "):].split()[0]
                    vehicle.command(MAV_CMD_SIM_HANDLE, 2, SIDES.index(side), 0, 1.5, what=f"turn to {side}")
                if turn and line.startswith("[cal] Continue rotation for "):
                    vehicle.command(MAV_CMD_SIM_HANDLE, 4, 1, 0, 4.0, what="turn it round")
                if line.startswith("[cal] calibration done"):
                    break
                if line.startswith(("[cal] calibration failed", "[cal] calibration cancelled")):
                    raise Refused(f"{sensor} calibration", "FAILED", line[len("[cal] "):])
        except KeyboardInterrupt:
            vehicle.command(M.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 0, 0, 0, what="cancel calibration")
            raise
        finally:
            if turn and sensor in ("accel", "mag"):
                with contextlib.suppress(Refused):
                    vehicle.command(MAV_CMD_SIM_HANDLE, 0, 0, 0, 1.5, what="put it back on its legs")
    return lines
