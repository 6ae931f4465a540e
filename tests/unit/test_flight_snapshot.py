"""A moment of a flight kept to fly again from (``autopilot.runtime.snapshot.FlightSnapshot``: the gym
environment's reset): every copy restored from it flies on to the bit as the others do (and as the original did,
but for JSBSim's integrator history, which a restore starts afresh), its parameter rules still refuse what they
refused, and it shares no state with the original.

CI runs tests/unit on the optional compiled build too (``tools/build_compiled.py``), where the copy works only
because the flight stack's classes are marked ``@mypyc_attr(serializable=True)`` (mypyc's ``__new__`` otherwise
runs ``__init__``, with no arguments) and the rules' checks are module-level functions (a compiled lambda does not
pickle): the last test checks every class of the compiled stack for the mark.
"""

from __future__ import annotations

import importlib
import math

import pytest

import autopilot.vehicle
from autopilot.core.params import ParamError
from autopilot.core.topics import T_STATUS
from autopilot.runtime.sil import Sil
from autopilot.runtime.snapshot import FlightSnapshot
from tools.build_compiled import COMPILED, expand

COMPILED_BUILD = (autopilot.vehicle.__file__ or "").endswith(".so")

# Two vehicles: the default (mocap, legacy sensors, the built-in slots) and one through other classes (GNSS with its
# heading, datasheet sensors, gusts, the Mahony estimator, the quaternion attitude controller).
CONFIGS = {
    "mocap": {},
    "gps-gusts-plugins": {"position_profile": "gps", "sensors": "datasheet", "wind_ned_m_s": (1.0, 2.0, 0.0),
                          "gusts": 1.0,
                          "plugins": {"attitude_estimator": "mahony", "attitude_controller": "quat"}},
}


def _climbing(config: str) -> Sil:
    """Armed and 1 s into a take-off to 5 m: the take-off mode, the trajectory and the controllers' integrators
    all hold state a copy must carry."""
    sil = Sil(seed=2, **CONFIGS[config])
    bus = sil.bus
    assert sil.run_until(lambda: bus.latest(T_STATUS).prearm_ok, timeout_s=60.0), bus.latest(T_STATUS).prearm_reason
    assert sil.commands.takeoff(5.0).ok and sil.commands.arm().ok
    sil.run_for(1.0)
    return sil


@pytest.mark.parametrize("config", CONFIGS)
def test_restored_copies_fly_on_from_the_moment_to_the_bit_and_as_the_original_did(config):
    sil = _climbing(config)
    snapshot = FlightSnapshot(sil)
    original = [sil.step() for _ in range(250)]  # 1 s on from the moment
    assert original[-1].z_m < original[0].z_m - 0.3  # climbing: a flight, not a vehicle at rest
    flights = []
    for _ in range(2):
        copy = snapshot.restore()
        assert copy is not sil and copy.vehicle is not sil.vehicle and copy.sim is sil.sim
        flights.append([copy.step() for _ in range(250)])
    assert flights[1] == flights[0]  # every truth, every field, exactly
    # The original's flight, but for JSBSim's integrator history, which a restore starts afresh (restore_state):
    # measured 1.2 mm (mocap) and 2.1 mm (the other) apart after the second.
    assert [t.timestamp_s for t in flights[0]] == [t.timestamp_s for t in original]
    assert max(math.dist((a.x_m, a.y_m, a.z_m), (b.x_m, b.y_m, b.z_m))
               for a, b in zip(flights[0], original, strict=True)) < 0.01


def test_the_copys_parameter_rules_refuse_as_before_and_its_changes_stay_its_own():
    sil = _climbing("mocap")
    copy = FlightSnapshot(sil).restore()
    params = copy.params
    assert params is not sil.params and copy.vehicle is not sil.vehicle
    # A rule over several parameters and one of the per-output rules (a bound argument), after the round trip.
    with pytest.raises(ParamError, match="MPC_THR_MIN <= MPC_THR_HOVER"):
        params.set("MPC_THR_MAX", 0.5)
    with pytest.raises(ParamError, match="PWM_MAIN_FUNC5 to be one of PX4's output functions"):
        params.set("PWM_MAIN_FUNC5", 3)
    assert params["MPC_THR_MAX"] == sil.params["MPC_THR_MAX"] and params["PWM_MAIN_FUNC5"] == 0
    # A change the rules allow reaches the copy's vehicle only.
    before = sil.params["MPC_XY_VEL_MAX"]
    params.set("MPC_XY_VEL_MAX", before + 1.0)
    assert params["MPC_XY_VEL_MAX"] == before + 1.0 and sil.params["MPC_XY_VEL_MAX"] == before


# Classes of the compiled modules a flight stack in a snapshot never holds, and why (the Protocols, exceptions and
# NamedTuples are not native classes: pickle copies those as in Python).
NOT_IN_A_SNAPSHOT = {
    "autopilot.sim.jsbsim_vehicle.JSBSimQuad": "the JSBSim executive: kept as it is, its state saved apart",
    "autopilot.flightlog.logger.FlightLogger": "an open file; a snapshot is taken of an unlogged Sil (the gym's)",
    "autopilot.flightlog.logger._OpenLog": "an open file (the logger's)",
    "autopilot.flightlog.ulog_writer.TopicFormat": "the log writer's",
    "autopilot.core.clock.WallClock": "the paced and hardware loops' clock, not lockstep SIL's",
    "autopilot.core.clock.Scheduler": "the hardware loop's",
    "autopilot.core.clock.RateGroup": "the hardware loop's",
}


def _native_classes() -> list[type]:
    found = []
    for path in expand(COMPILED):
        module = importlib.import_module(path.removesuffix(".py").replace("/", ".").removesuffix(".__init__"))
        for cls in list(vars(module).values()):
            if (isinstance(cls, type) and cls.__module__ == module.__name__ and hasattr(cls, "__mypyc_attrs__")
                    and not getattr(cls, "_is_protocol", False) and not issubclass(cls, BaseException)
                    and f"{cls.__module__}.{cls.__qualname__}" not in NOT_IN_A_SNAPSHOT):
                found.append(cls)
    return found


@pytest.mark.skipif(not COMPILED_BUILD, reason="checks the optional compiled build (PYTHONPATH=build/compiled): "
                    "pure Python's classes always unpickle without __init__")
def test_every_class_of_the_compiled_flight_stack_unpickles_without_its_init():
    """Unpickling makes an object with ``cls.__new__(cls)`` and sets its attributes: a compiled class not marked
    ``@mypyc_attr(serializable=True)`` runs ``__init__`` in its ``__new__``, which fails without its arguments or,
    with none needed, runs where Python's pickle would not."""
    classes = _native_classes()
    assert len(classes) > 50  # the flight stack's, not an empty search
    unmarked = []
    for cls in classes:
        name = f"{cls.__module__}.{cls.__qualname__}"
        try:
            bare = cls.__new__(cls)  # type: ignore[call-overload]
        except TypeError:
            unmarked.append(name)
            continue
        if cls.__init__ is object.__init__:
            continue  # no __init__ of its own: nothing to run
        try:
            made = cls()
        except TypeError:
            continue  # its __init__ needs arguments, and __new__ did without: marked
        # An __init__ that needs none: without the mark __new__ ran it, and the bare object has every attribute
        # a made one has.
        if set(made.__getstate__()) and set(bare.__getstate__()) == set(made.__getstate__()):
            unmarked.append(name)
    assert unmarked == [], ("mark these @mypyc_attr(serializable=True) (from mypy_extensions), or list them in "
                            "NOT_IN_A_SNAPSHOT with the reason")
