"""The simulated airframe's physical figures: an immutable ``Airframe``, so a run can fly an imperfect vehicle.

The default is the paper's 1.5 kg quadrotor exactly as ``jsbsim_models/aircraft/quadrotor/quadrotor.xml`` has it;
any other value is written into a copy of that model (its XML entities) that JSBSim loads instead. The flight stack
is not told: its parameters (hover thrust, gains) stay those of the nominal airframe, as on a real vehicle whose
payload or motors differ from what it was tuned for.

Conventions: mass in kg; inertia about the CG in kg m^2 (body axes); the CG offset is where the centre of mass
sits relative to the frame's geometric centre (the rotors' centre), body FRD metres (x forward, y right, z down);
per-motor scales in the paper's order (front-left, front-right, rear-right, rear-left): ``thrust`` multiplies the
motor constant (a weak motor or a worn propeller; its reaction torque scales with it), ``tau`` multiplies both
time constants of the rotor-speed lag (a sluggish ESC or motor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

ROTOR_NAMES = ("fl", "fr", "rr", "rl")  # the paper's order
# The CLI's one-line form names a motor 1-4 in the same order: motor1 = front-left ... motor4 = rear-left.
_MOTOR_KEYS = {f"motor{i + 1}_{what}": (what, i) for i in range(4) for what in ("thrust", "tau")}


@dataclass(frozen=True, slots=True)
@mypyc_attr(serializable=True)
class Airframe:
    mass_kg: float = 1.5
    ixx_kg_m2: float = 0.0458929
    iyy_kg_m2: float = 0.0458929
    izz_kg_m2: float = 0.0977
    cg_x_m: float = 0.0
    cg_y_m: float = 0.0
    cg_z_m: float = 0.0
    thrust: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    tau: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        for name in ("mass_kg", "ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"airframe {name} must be a positive number, got {v!r}")
        for name in ("cg_x_m", "cg_y_m", "cg_z_m"):
            v = getattr(self, name)
            # Beyond 5 cm the CG is outside the rotors' reach on a 0.127 m arm frame for any sane trim.
            if not (math.isfinite(v) and abs(v) <= 0.05):
                raise ValueError(f"airframe {name} must be within +-0.05 m, got {v!r}")
        for name, lo, hi in (("thrust", 0.5, 1.5), ("tau", 0.2, 5.0)):
            scales = getattr(self, name)
            if len(scales) != 4:
                raise ValueError(f"airframe {name} needs four per-motor scales, got {scales!r}")
            for i, s in enumerate(scales):
                if not (math.isfinite(s) and lo <= s <= hi):
                    raise ValueError(f"airframe motor{i + 1}_{name} must be within {lo}..{hi}, got {s!r}")
        object.__setattr__(self, "thrust", tuple(float(s) for s in self.thrust))
        object.__setattr__(self, "tau", tuple(float(s) for s in self.tau))

    @property
    def is_nominal(self) -> bool:
        return self == NOMINAL

    @classmethod
    def parse(cls, text: str) -> Airframe:
        """``mass=1.7,cg_x_m=0.02,motor2_thrust=0.95``: fields of the nominal airframe replaced by name (``mass`` is
        ``mass_kg``, ``motorN_thrust`` / ``motorN_tau`` one motor's scale, N 1-4 front-left clockwise). Raises
        ValueError with one readable line."""
        changes: dict[str, float] = {}
        thrust = list(NOMINAL.thrust)
        tau = list(NOMINAL.tau)
        names = {f.name for f in fields(cls)} - {"thrust", "tau"}
        aliases = {"mass": "mass_kg", "ixx": "ixx_kg_m2", "iyy": "iyy_kg_m2", "izz": "izz_kg_m2",
                   "cg_x": "cg_x_m", "cg_y": "cg_y_m", "cg_z": "cg_z_m"}
        for item in filter(None, (p.strip() for p in text.split(","))):
            key, sep, value = item.partition("=")
            key = key.strip()
            try:
                number = float(value)
            except ValueError:
                number = math.nan
            if not sep or not math.isfinite(number):
                raise ValueError(f"airframe: expected NAME=NUMBER, got {item!r}")
            if key in _MOTOR_KEYS:
                what, i = _MOTOR_KEYS[key]
                (thrust if what == "thrust" else tau)[i] = number
            elif aliases.get(key, key) in names:
                changes[aliases.get(key, key)] = number
            else:
                known = sorted(names | set(aliases) | {"motor1..4_thrust", "motor1..4_tau"})
                raise ValueError(f"airframe: unknown name {key!r} (one of {', '.join(known)})")
        return replace(NOMINAL, **changes, thrust=(thrust[0], thrust[1], thrust[2], thrust[3]),
                       tau=(tau[0], tau[1], tau[2], tau[3]))

    def describe(self) -> str:
        """The differences from the nominal airframe, in ``parse``'s form ("nominal" if none)."""
        parts = [f"{f.name}={getattr(self, f.name):g}" for f in fields(self)
                 if f.name not in ("thrust", "tau") and getattr(self, f.name) != getattr(NOMINAL, f.name)]
        for what in ("thrust", "tau"):
            parts += [f"motor{i + 1}_{what}={s:g}" for i, s in enumerate(getattr(self, what)) if s != 1.0]
        return ",".join(parts) or "nominal"


NOMINAL = Airframe()
