"""A moment of a lockstep SIL flight, kept to fly again from: the whole flight stack and the sensor models pickled
(the JSBSim executive left out, its state saved beside them). ``restore()`` gives a new ``Sil`` at that moment,
flying on the same JSBSim executive; the same moment flies on bit for bit the same (the gym environment's reset:
``autopilot.runtime.gym_env``).

Pickled, not rebuilt: a copy costs milliseconds where a new vehicle costs its construction, its warm-up flight and
the JSBSim model's load. Unpickling calls no ``__init__``, in pure Python as on the optional compiled build
(``tools/build_compiled.py``): there the flight stack's classes are marked ``@mypyc_attr(serializable=True)``,
without which mypyc's ``__new__`` runs ``__init__`` (with no arguments: most of them need some), and the
parameter rules' checks are module-level functions (a compiled lambda does not pickle).
"""

from __future__ import annotations

import gc
import io
import pickle
import types
from typing import IO, Any

from autopilot.runtime.sil import Sil
from autopilot.sim.jsbsim_vehicle import JSBSimQuad, SavedState


class _SnapshotPickler(pickle.Pickler):
    """Pickles the flight stack and the sensor models, leaving out the JSBSim vehicle (kept as it is, its state
    saved apart) and plain functions (module-level, stateless: shared). A closure would keep a reference into the
    original stack, so it is refused here rather than silently shared. (Compiled, a module-level function is a
    builtin, which pickle saves by its name: shared too.)"""

    def __init__(self, file: IO[bytes], sim: JSBSimQuad, functions: list[types.FunctionType]) -> None:
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self._sim, self._functions = sim, functions

    def persistent_id(self, obj: Any) -> Any:  # (pickle's own signature)
        if obj is self._sim:
            return "sim"
        if isinstance(obj, types.FunctionType):
            if obj.__closure__:
                raise TypeError(f"the flight stack holds a closure ({obj.__qualname__}): it cannot be copied whole")
            self._functions.append(obj)
            return len(self._functions) - 1
        return None


class _SnapshotUnpickler(pickle.Unpickler):
    def __init__(self, file: IO[bytes], sim: JSBSimQuad, functions: list[types.FunctionType]) -> None:
        super().__init__(file)
        self._sim, self._functions = sim, functions

    def persistent_load(self, pid: Any) -> Any:
        return self._sim if pid == "sim" else self._functions[pid]


class FlightSnapshot:
    """``sil`` as it is now; ``restore()`` any number of times. The original may fly on meanwhile: the copies
    share nothing with it but the JSBSim executive (which each restore puts back) and module-level functions."""

    def __init__(self, sil: Sil) -> None:
        self._sim = sil.sim
        self._functions: list[types.FunctionType] = []
        buf = io.BytesIO()
        try:
            _SnapshotPickler(buf, self._sim, self._functions).dump(sil)
        except (AttributeError, pickle.PicklingError) as e:
            # What pickle says names the object, not how to fix its class: say that too.
            raise TypeError(f"the flight stack cannot be copied: {e} (compiled, a callable it holds must be a "
                            "module-level function, a class of it needs @mypyc_attr(serializable=True))") from e
        self._data = buf.getvalue()
        self._sim_state: SavedState = self._sim.save_state()

    @property
    def size_bytes(self) -> int:
        return len(self._data)

    def restore(self) -> Sil:
        """A new flight stack at the snapshot's moment, JSBSim put back there (``JSBSimQuad.restore_state``)."""
        # Thousands of small objects at once: the cyclic collector would run several times inside the load (and
        # did, doubling it at random); one collection afterwards would cost the same, so none.
        enabled = gc.isenabled()
        gc.disable()
        try:
            sil: Sil = _SnapshotUnpickler(io.BytesIO(self._data), self._sim, self._functions).load()
        except TypeError as e:
            # Compiled, an unmarked class's __new__ calls its __init__ with no arguments: name the fix.
            raise TypeError(f"the flight stack cannot be restored: {e} (compiled, a class of the flight stack "
                            "needs @mypyc_attr(serializable=True))") from e
        finally:
            if enabled:
                gc.enable()
        sil.sensors.truth = self._sim.restore_state(self._sim_state)
        return sil
