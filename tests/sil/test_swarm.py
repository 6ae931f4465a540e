"""A swarm in lockstep: every vehicle on one clock, each flying exactly as it would alone, at its own spawn point."""

from __future__ import annotations

import hashlib
import struct

import pytest

from autopilot.core.frames import GeoOrigin
from autopilot.core.topics import T_STATUS, T_TRUTH
from autopilot.runtime.sil import Sil, profile_params
from autopilot.runtime.swarm import Swarm, spawn_origin
from autopilot.sim.jsbsim_vehicle import PX4_SITL_ORIGIN


class TruthHash:
    def __init__(self, bus) -> None:
        self.digest = hashlib.sha256()
        self.ticks = 0
        bus.subscribe(T_TRUTH, self._record)

    def _record(self, truth) -> None:
        self.digest.update(struct.pack("<20d?", *truth))
        self.ticks += 1


def _take_off(sil: Sil, run_until) -> None:
    c = sil.vehicle.commander
    assert run_until(lambda: c.prearm_check().ok, 20.0), c.prearm_check().reason
    assert sil.commands.arm().ok
    assert sil.commands.takeoff(2.5).ok


def test_one_vehicle_takes_off_the_others_stay_and_each_flies_as_alone():
    swarm = Swarm(3, seed=0, position_profile="mocap")
    hashes = [TruthHash(v.bus) for v in swarm.vehicles]
    _take_off(swarm[1], swarm.run_until)
    swarm.run_for(8.0)
    alts = [-v.truth.z_m for v in swarm.vehicles]
    assert abs(alts[1] - 2.5) < 0.3, alts
    assert abs(alts[0]) < 0.05 and abs(alts[2]) < 0.05, alts  # on the ground, disarmed
    assert [v.bus.latest(T_STATUS).armed for v in swarm.vehicles] == [False, True, False]
    assert len({v.now_s for v in swarm.vehicles}) == 1  # one clock
    # Vehicle 1 alone: its seed (0 + 1), its spawn point, the same commands at the same ticks.
    alone = Sil(profile_params("mocap"), seed=1, position_profile="mocap", origin=spawn_origin(PX4_SITL_ORIGIN, 1, 3.0))
    alone_hash = TruthHash(alone.bus)
    _take_off(alone, alone.run_until)
    alone.run_for(8.0)
    assert alone_hash.ticks == hashes[1].ticks
    assert alone_hash.digest.hexdigest() == hashes[1].digest.hexdigest()
    # Vehicle 0 is `autopilot sil`'s vehicle: the PX4 origin, seed 0, bit for bit.
    first = Sil(profile_params("mocap"), seed=0, position_profile="mocap")
    first_hash = TruthHash(first.bus)
    first.run_for(swarm.now_s - first.now_s)
    assert first_hash.digest.hexdigest() == hashes[0].digest.hexdigest()


def test_spawn_points_are_on_a_line_northward_spacing_apart():
    swarm = Swarm(3, seed=0, position_profile="mocap", spacing_m=5.0)
    base = GeoOrigin(*PX4_SITL_ORIGIN)
    north = [base.to_local(*v.origin)[0] for v in swarm.vehicles]
    east = [base.to_local(*v.origin)[1] for v in swarm.vehicles]
    assert north == pytest.approx([0.0, 5.0, 10.0], abs=1e-6)
    assert east == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    # Each estimator's origin is where it starts: local positions all near zero.
    swarm.run_for(1.0)
    for v in swarm.vehicles:
        assert abs(v.truth.x_m) < 0.01 and abs(v.truth.y_m) < 0.01


def test_a_swarm_refuses_what_it_cannot_fly():
    with pytest.raises(ValueError, match="at least one"):
        Swarm(0)
    fast = profile_params("mocap")
    fast.set("LOOP_HZ", 500)
    with pytest.raises(ValueError, match="LOOP_HZ must be the same"):
        Swarm(2, [profile_params("mocap"), fast])
    with pytest.raises(ValueError, match="spacing"):
        Swarm(2, spacing_m=float("nan"))


class _Link:
    """An idle callback over a real UDP socket on 127.0.0.1, counting its calls and the datagrams it takes."""

    def __init__(self) -> None:
        import socket

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.calls = 0
        self.taken: list[bytes] = []

    def poll(self, now_s: float) -> None:
        self.calls += 1
        try:
            while True:
                self.taken.append(self.sock.recv(100))
        except BlockingIOError:
            pass


@pytest.mark.parametrize("batch", [1, 5])
def test_paced_a_packet_wakes_only_its_vehicle_and_bursts_wake_the_loop_less(batch):
    import socket
    import threading

    swarm = Swarm(2, seed=0, position_profile="mocap")
    links = [_Link(), _Link()]
    for v, link in zip(swarm.vehicles, links, strict=True):
        v.idle.append(link.poll)
        v.wake_fds.append(lambda lk=link: [lk.sock.fileno()])
    waits = 0
    wake_map = swarm._wake_map

    def counted():
        nonlocal waits
        waits += 1
        return wake_map()

    swarm._wake_map = counted
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    timer = threading.Timer(0.15, lambda: sender.sendto(b"ping", links[1].sock.getsockname()))
    try:
        timer.start()
        swarm.run_paced(0.4, batch_ticks=batch)
        timer.join(timeout=5)
    finally:
        sender.close()
        for link in links:
            link.sock.close()
    assert swarm.ticks >= 100  # 0.4 s at 250 Hz
    assert links[1].taken == [b"ping"] and 1 <= links[1].calls <= 3
    assert links[0].calls == 0  # vehicle 0's link was never readable: never polled
    assert 0.8 < swarm.real_time_factor() < 1.02
    if batch == 1:
        assert waits >= 50  # a wait before most ticks (a loaded machine makes some late: no wait)
    else:
        assert waits <= 100 / 5 + 6  # one per burst of five, and the packet's


def test_the_tick_gate_holds_a_process_that_runs_ahead_of_another():
    from autopilot.runtime.swarm import TickGate

    clock = [0.0]
    counts = [0, 3]
    catch_up = []

    def sleep(s: float) -> None:  # the other process ticks on while we wait
        clock[0] += s
        counts[1] += 1
        catch_up.append(counts[1])

    gate = TickGate(counts, 0, slack_ticks=5, sleep=sleep, wall_clock=lambda: clock[0])
    gate(8)  # 3 >= 8 - 5: no wait
    assert catch_up == [] and counts[0] == 8
    gate(12)  # waits until the other has 7
    assert counts[1] == 7 and gate.held_s > 0
    gate.done()
    other = TickGate(counts, 1, slack_ticks=5, sleep=sleep, wall_clock=lambda: clock[0])
    before = clock[0]
    other(100)  # process 0 has ended: nobody to wait for
    assert clock[0] == before
    stuck = TickGate([0, 0], 0, slack_ticks=5, sleep=lambda s: clock.__setitem__(0, clock[0] + s),
                     wall_clock=lambda: clock[0], give_up_s=5.0)
    start = clock[0]
    stuck(50)  # the other never ticks (killed): given up after 5 s
    assert 5.0 <= clock[0] - start < 5.01
