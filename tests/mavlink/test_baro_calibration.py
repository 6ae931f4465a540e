"""The barometer calibration over MAVLink (PREFLIGHT_CALIBRATION param3 = 1), as PX4's: three seconds of pressure
and GNSS altitude on the ground, the pressure offset that puts the baro on the GNSS altitude in CAL_BARO0_OFF;
refused without a GNSS fix ("GPS required for baro cal")."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import development as mavlink

from autopilot.core.frames import isa_altitude_m, isa_pressure_pa
from autopilot.core.topics import T_BARO, T_POSITION_FIX
from autopilot.mavlink.server import MavlinkServer
from autopilot.runtime.sil import Sil
from tests.mavlink.helpers import UNIX_TIME_S, BytesGcs, MemoryTransport, Rig, of_type

M = mavlink
CAL = M.MAV_CMD_PREFLIGHT_CALIBRATION
BARO = (0, 0, 1, 0, 0, 0, 0)
SEED = 6  # its barometer reads 67 Pa (5.6 m) off: worth calibrating


def rig_for(seed: int, profile: str) -> Rig:
    sil = Sil(seed=seed, position_profile=profile, sensors="datasheet")
    transport = MemoryTransport()
    server = MavlinkServer(sil.bus, sil.commands, sil.params, sil.origin, transport=transport,
                           unix_time_s=lambda: UNIX_TIME_S, raise_errors=True, handling=sil.handling)
    sil.services.append(server.poll)
    r = Rig(sil=sil, server=server, transport=transport, gcs=BytesGcs(), echoed=[])
    r.ready()
    return r


def command(*params):
    return M.MAVLink_command_long_message(1, 1, CAL, 0, *params)


def cal_lines(msgs) -> list[str]:
    """The "[cal]" texts, a long one's chunks (one id, numbered by chunk_seq) joined again."""
    texts: list[str] = []
    open_ids: dict[int, int] = {}
    for t in of_type(msgs, "STATUSTEXT"):
        if t.id and t.id in open_ids:
            texts[open_ids[t.id]] += t.text
            continue
        if t.id:
            open_ids[t.id] = len(texts)
        texts.append(t.text)
    return [t for t in texts if t.startswith("[cal] ")]


def test_baro_calibration_puts_the_baro_on_the_gnss_altitude():
    rig = rig_for(SEED, "gps")
    sil = rig.sil
    baro = sil.suite.baro
    assert abs(baro.offset_pa) > 60.0
    sent = rig.send(command(*BARO))
    assert [a.result for a in of_type(sent, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
    fixes: list[float] = []
    unsubscribe = sil.bus.subscribe(T_POSITION_FIX, lambda fix: fixes.append(fix.z_m))
    sent += rig.run(3.0)
    unsubscribe()
    sent += rig.run(0.5)
    gps_error = sum(fixes) / len(fixes) - sil.truth.z_m  # what the GNSS was off (down) over the three seconds
    assert cal_lines(sent) == ["[cal] calibration started: 2 baro", "[cal] progress <100>",
                               "[cal] calibration done: baro"]
    truth_alt = sil.origin[2] - sil.truth.z_m
    # The offset that puts the raw pressure on the GNSS altitude: the chip's own, plus what the GNSS is off.
    expected = baro.offset_pa + isa_pressure_pa(truth_alt) - isa_pressure_pa(truth_alt - gps_error)
    assert sil.params["CAL_BARO0_OFF"] == pytest.approx(expected, abs=1.5)  # 0.1 m: the baro's noise, drift
    # Before, the baro read the chip's 5 m off; now what is left is the GNSS's error.
    raw = sil.bus.latest(T_BARO)
    corrected = isa_altitude_m(raw.pressure_pa - sil.params["CAL_BARO0_OFF"])
    assert abs(raw.alt_m - truth_alt) > 4.0
    assert corrected - truth_alt == pytest.approx(-gps_error, abs=0.5)


def test_baro_calibration_without_gnss_fails_as_px4_and_changes_nothing():
    rig = rig_for(SEED, "mocap")  # motion capture: no GNSS altitude
    sent = rig.send(command(*BARO))
    assert [a.result for a in of_type(sent, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
    sent += rig.run(3.5)
    assert cal_lines(sent)[-1] == "[cal] calibration failed: GPS required for baro cal"
    assert rig.sil.params["CAL_BARO0_OFF"] == 0.0
