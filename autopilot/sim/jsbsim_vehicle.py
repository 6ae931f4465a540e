"""The simulated vehicle: JSBSim flying jsbsim_models' quadrotor, stepped in lockstep by the SIL runner.

The physics lives in the XML (jsbsim_models/aircraft/quadrotor/quadrotor.xml): rotor lag, thrust, reaction
torque, drag, wind and ground contact. This class only sets the four motor commands, runs JSBSim a whole
number of physics steps and converts its state to our frames and SI units (VehicleTruth).

Local frame: NED metres from ``origin``, flat earth (equirectangular from latitude and longitude with
the WGS-84 radii at the origin; z from the geodetic altitude, so the ground is flat). ``origin``'s altitude
is that of the CG resting on the ground: parked, the vehicle reads z = 0, and the ground itself is at
z = +REST_HEIGHT_M (``rest_height_m`` for another airframe).

Speed: step() is the SIL's inner loop. Property nodes are looked up once; step() and truth() use plain
floats and math, no numpy and no string property lookups.
"""

from __future__ import annotations

import math
import re
import tempfile
from pathlib import Path
from typing import Final

import jsbsim

from autopilot.core.frames import GRAVITY_M_S2, GeoOrigin
from autopilot.core.messages import MotorOutputs, VehicleTruth
from autopilot.sim.airframe import NOMINAL, Airframe
from jsbsim_models import MODEL_DIR

# save_state's: (truth, rotor speeds rad/s, rotor commands, wind NED m/s, steps).
SavedState = tuple[VehicleTruth, tuple[float, float, float, float], tuple[float, ...], tuple[float, ...], int]

FT: Final = 0.3048  # metres per foot
LBF: Final = 4.4482216152605  # newtons per pound-force
SLUG: Final = 14.593902937  # kilograms per slug
SLUG_FT2: Final = SLUG * FT * FT  # kg m^2 per slug ft^2

PX4_SITL_ORIGIN = (47.397742, 8.545594, 488.0)  # lat deg, lon deg, alt m: PX4 SITL's default home

_ROTORS = ("fl", "fr", "rr", "rl")  # the paper's order, as MotorOutputs
_tuple_new = tuple.__new__


class JSBSimQuad:
    """The paper's 1.5 kg quadrotor in JSBSim.

    Motor commands are MotorOutputs (front-left, front-right, rear-right, rear-left), each 0..1 as a
    fraction of the maximum rotor speed: w_ref = u * MAX_ROTOR_SPEED, the rotor follows with a
    first-order lag, thrust = MOTOR_CONSTANT * w^2. Spin seen from above: FL and RR clockwise, FR and RL
    counter-clockwise, so speeding FR and RL yaws nose-right (+r).

    The class constants repeat the XML's figures for the integrator (mixer scaling, hover feed-forward);
    tests check that they agree with the loaded model. They are the nominal airframe's: ``airframe`` (see
    ``autopilot.sim.airframe``) flies another mass, inertia, CG or per-motor thrust and lag, which the instance's
    ``airframe`` and ``rest_height_m`` describe.
    """

    # Final: the model's constants are read through the class (JSBSimQuad.MAX_ROTOR_SPEED), which a class compiled
    # by mypyc (tools/build_compiled.py) keeps only for Final attributes; plain ones become instance defaults.
    MASS_KG: Final = 1.5
    IXX_KG_M2: Final = 0.0458929
    IYY_KG_M2: Final = 0.0458929
    IZZ_KG_M2: Final = 0.0977
    ARM_XY_M: Final = 0.127279  # each rotor's |x| and |y| from the CG: sqrt(2) * 0.09 m arm (ardrone.xacro)
    MAX_ROTOR_SPEED: Final = 838.0  # rad/s
    MOTOR_CONSTANT: Final = 8.54858e-06  # N per (rad/s)^2
    MOMENT_CONSTANT: Final = 0.016  # m: reaction torque per newton of thrust
    TIME_CONSTANT_UP_S: Final = 0.0125
    TIME_CONSTANT_DOWN_S: Final = 0.025
    ROTOR_DRAG_COEFFICIENT: Final = 8.06428e-05  # N per (m/s) of in-plane airspeed per (rad/s) of rotor speed
    GRAVITY: Final = GRAVITY_M_S2  # JSBSim's WGS-84 gravity at the PX4 origin is within 0.01 % of it
    MAX_ROTOR_THRUST_N: Final = MOTOR_CONSTANT * MAX_ROTOR_SPEED**2  # 6.00 N
    MAX_THRUST_N: Final = 4.0 * MAX_ROTOR_THRUST_N  # 24.0 N, all four rotors
    HOVER_THRUST_FRACTION: Final = MASS_KG * GRAVITY / MAX_THRUST_N  # 0.613 of MAX_THRUST_N
    HOVER_COMMAND: Final = math.sqrt(HOVER_THRUST_FRACTION)  # 0.783: the motor command (speed fraction), hovering
    LEG_DEPTH_M: Final = 0.08  # legs' feet below the CG (half the 0.16 m body box)
    LEG_SPRING_N_M: Final = 3700.0  # per leg, as in the XML
    REST_HEIGHT_M: Final = LEG_DEPTH_M - MASS_KG * GRAVITY / (4.0 * LEG_SPRING_N_M)  # CG above the ground at rest
    # Per rotor, the paper's order (FL, FR, RR, RL): hub position (x forward, y right) from the CG, and the
    # sign of its reaction torque about body z (FRD) per newton of thrust: CW rotors -, CCW rotors +.
    ROTOR_XY_M: Final = ((ARM_XY_M, -ARM_XY_M), (ARM_XY_M, ARM_XY_M), (-ARM_XY_M, ARM_XY_M), (-ARM_XY_M, -ARM_XY_M))
    ROTOR_YAW_SIGN: Final = (-1.0, 1.0, -1.0, 1.0)

    def __init__(
        self,
        physics_hz: int = 1000,
        origin: tuple[float, float, float] = PX4_SITL_ORIGIN,
        wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        start_xy_m: tuple[float, float] = (0.0, 0.0),
        start_yaw_rad: float = 0.0,
        start_height_m: float = 0.0,
        start_motor_command: float = 0.0,
        airframe: Airframe = NOMINAL,
    ) -> None:
        """``origin`` is (lat deg, lon deg, alt m) of the local frame. The vehicle starts at rest, level,
        at ``start_xy_m`` (north, east), heading ``start_yaw_rad``, ``start_height_m`` above its resting
        height (0: on the ground), its rotors already at ``start_motor_command`` (HOVER_COMMAND with a
        height starts it hovering)."""
        if physics_hz <= 0 or physics_hz != int(physics_hz):
            raise ValueError(f"physics_hz must be a positive integer, got {physics_hz!r}")
        if not start_height_m >= 0.0:
            raise ValueError(f"start_height_m must be >= 0 (0: on the ground), got {start_height_m!r}")
        self.physics_hz = int(physics_hz)
        geo = GeoOrigin(*origin)  # the flight stack's own geodesy, so SIL's reported positions land exactly here
        self._lat0, self._lon0, self._alt0 = geo.lat_rad, geo.lon_rad, geo.alt_m
        self._m_per_rad_lat, self._m_per_rad_lon = geo.m_per_rad_lat, geo.m_per_rad_lon
        self._steps = 0
        self.airframe = airframe
        # The CG above the ground at rest: the feet are LEG_DEPTH_M below the rotors' centre, the legs compressed
        # by this airframe's weight.
        self.rest_height_m = (self.LEG_DEPTH_M - airframe.cg_z_m
                              - airframe.mass_kg * self.GRAVITY / (4.0 * self.LEG_SPRING_N_M))

        # debug_lvl (process-wide in JSBSim) 0 before the executive exists silences its banner;
        # set_debug_level the rest.
        jsbsim.FGJSBBase().debug_lvl = 0  # type: ignore[no-untyped-call]  # (JSBSim's own stub: no -> None)
        fdm = jsbsim.FGFDMExec(str(MODEL_DIR))
        fdm.set_debug_level(0)
        # root_dir puts JSBSim's engine and systems paths in our folder too: nothing outside it is read.
        if airframe.is_nominal:
            fdm.set_aircraft_path(str(MODEL_DIR / "aircraft"))
            loaded = fdm.load_model("quadrotor")
        else:
            # Another airframe: the model with its entities replaced, in a folder of its own (JSBSim reads the
            # file once, here).
            with tempfile.TemporaryDirectory(prefix="pyquad-airframe-") as tmp:
                folder = Path(tmp) / "aircraft" / "quadrotor"
                folder.mkdir(parents=True)
                (folder / "quadrotor.xml").write_text(airframe_model_xml(airframe), encoding="utf-8")
                fdm.set_aircraft_path(str(Path(tmp) / "aircraft"))
                loaded = fdm.load_model("quadrotor")
        if not loaded:
            raise RuntimeError(f"JSBSim could not load the quadrotor model from {MODEL_DIR}")
        dt = 1.0 / self.physics_hz
        fdm.set_dt(dt)
        # The motor lag's step factor 1 - exp(-dt/tau) is constant for a run: computed once here, from the
        # XML's time constants (times the airframe's per-motor scale), rather than by JSBSim at every physics step.
        for rotor, scale in zip(_ROTORS, airframe.tau, strict=True):
            for edge in ("up", "down"):
                tau = fdm[f"rotors/time-constant-{edge}-sec"] * scale
                fdm[f"rotors/{rotor}/lag-factor-{edge}"] = 1.0 - math.exp(-dt / tau)

        x0, y0 = start_xy_m
        fdm["ic/lat-geod-rad"] = self._lat0 + x0 / self._m_per_rad_lat
        fdm["ic/long-gc-rad"] = self._lon0 + y0 / self._m_per_rad_lon
        fdm["ic/terrain-elevation-ft"] = (self._alt0 - self.rest_height_m) / FT
        fdm["ic/h-agl-ft"] = (self.rest_height_m + start_height_m) / FT
        fdm["ic/psi-true-rad"] = start_yaw_rad % (2.0 * math.pi)
        self._fdm = fdm
        pm = fdm.get_property_manager()

        def node(name: str) -> jsbsim.FGPropertyNode:
            n = pm.get_node(name)
            if n is None:
                raise RuntimeError(f"JSBSim model has no property {name}")
            return n

        self._cmd = tuple(node(f"rotors/{r}/cmd-norm") for r in _ROTORS)
        self._speed = tuple(node(f"rotors/{r}/speed-rad_sec") for r in _ROTORS)
        self._external_fz = node("forces/fbz-external-lbs")  # minus the rotors' thrust: nothing else is external
        self._wind = (
            node("atmosphere/wind-north-fps"),
            node("atmosphere/wind-east-fps"),
            node("atmosphere/wind-down-fps"),
        )
        # The order truth() reads them in.
        self._getters = tuple(
            node(n).get_double_value
            for n in (
                "position/lat-geod-rad",
                "position/long-gc-rad",
                "position/geod-alt-ft",
                "velocities/v-north-fps",
                "velocities/v-east-fps",
                "velocities/v-down-fps",
                "attitude/phi-rad",
                "attitude/theta-rad",
                "attitude/psi-rad",
                "velocities/p-rad_sec",
                "velocities/q-rad_sec",
                "velocities/r-rad_sec",
                # Specific force from this frame's forces: accelerations/a-pilot-* are one frame stale
                # (JSBSim's Auxiliary model runs before the force models).
                "forces/fbx-total-lbs",
                "forces/fby-total-lbs",
                "forces/fbz-total-lbs",
                "forces/fbz-gear-lbs",
            )
        )
        self._n_per_lbf_kg = LBF / (node("inertia/mass-slugs").get_double_value() * SLUG)
        self._set_cmd = tuple(n.set_double_value for n in self._cmd)
        self._run = fdm.run

        # Before run_ic, so that the first derivatives JSBSim integrates already hold the rotors' thrust
        # (run_ic runs the model with dt = 0, which leaves the lag states where they are).
        u0 = min(max(float(start_motor_command), 0.0), 1.0)
        for cmd, speed in zip(self._cmd, self._speed, strict=True):
            cmd.set_double_value(u0)
            speed.set_double_value(u0 * self.MAX_ROTOR_SPEED)
        if not fdm.run_ic():
            raise RuntimeError("JSBSim refused the initial conditions")
        # run_ic resets the wind to the initial condition's, whose down component cannot be set; so the
        # wind goes in afterwards, and one run with dt = 0 brings the forces (drag) up to date with it.
        self.set_wind(*wind_ned_m_s)
        fdm.suspend_integration()
        fdm.run()
        fdm.resume_integration()

    # --- lockstep -------------------------------------------------------------------------------

    def step(self, motors: MotorOutputs, dt_s: float) -> VehicleTruth:
        """Hold ``motors`` for ``dt_s`` seconds (a whole number of physics steps) and return the truth."""
        steps_f = dt_s * self.physics_hz
        n = round(steps_f)
        if n < 1 or abs(steps_f - n) > 1e-6 * n:
            raise ValueError(f"dt_s={dt_s!r} is not a whole number of {self.physics_hz} Hz physics steps")
        fl, fr, rr, rl = motors.m_fl, motors.m_fr, motors.m_rr, motors.m_rl
        # NaN would poison the lag states for good; the XML clips anything else to 0..1.
        if fl != fl or fr != fr or rr != rr or rl != rl:
            raise ValueError(f"motor command is NaN: {motors!r}")
        s_fl, s_fr, s_rr, s_rl = self._set_cmd
        s_fl(fl)
        s_fr(fr)
        s_rr(rr)
        s_rl(rl)
        run = self._run
        for _ in range(n):
            run()
        self._steps += n
        return self.truth()

    def truth(self) -> VehicleTruth:
        """The current state in local NED / body FRD, SI units."""
        # Unrolled and built with tuple.__new__ (what VehicleTruth(...) does, less its Python-level call):
        # this runs once per control tick, and those two save a third of its time.
        g_lat, g_lon, g_alt, g_vn, g_ve, g_vd, g_phi, g_theta, g_psi, g_p, g_q, g_r, g_fx, g_fy, g_fz, g_gear = (
            self._getters
        )
        phi = g_phi()
        theta = g_theta()
        psi = g_psi()
        if psi > math.pi:
            psi -= 2.0 * math.pi
        cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
        cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
        cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
        crcp, srsp, crsp, srcp = cr * cp, sr * sp, cr * sp, sr * cp
        f = self._n_per_lbf_kg
        return _tuple_new(
            VehicleTruth,
            (
                self._steps / self.physics_hz,
                (g_lat() - self._lat0) * self._m_per_rad_lat,
                (g_lon() - self._lon0) * self._m_per_rad_lon,
                self._alt0 - g_alt() * FT,
                g_vn() * FT,
                g_ve() * FT,
                g_vd() * FT,
                crcp * cy + srsp * sy,
                srcp * cy - crsp * sy,
                crsp * cy + srcp * sy,
                crcp * sy - srsp * cy,
                phi,
                theta,
                psi,
                g_p(),
                g_q(),
                g_r(),
                g_fx() * f,
                g_fy() * f,
                g_fz() * f,
                g_gear() != 0.0,
            ),
        )

    # --- restarting from a saved state (the gym environment's resets) ------------------------------

    def save_state(self) -> SavedState:
        """What ``restore_state`` needs to put the vehicle back here: the truth, the rotors' speeds and commands,
        the wind, the step count. A plain tuple (floats), so it can be kept beside a copied flight stack."""
        wind = tuple(n.get_double_value() * FT for n in self._wind)
        return (self.truth(), self.rotor_speeds_rad_s, tuple(n.get_double_value() for n in self._cmd), wind,
                self._steps)

    def restore_state(self, state: SavedState) -> VehicleTruth:
        """Put the vehicle in ``state`` (from ``save_state``) through JSBSim's own ResetToInitialConditions,
        without loading the model again (a few hundred microseconds instead of tens of milliseconds). The same
        state gives the same flight afterwards, bit for bit: JSBSim's integrator history restarts with it."""
        truth, speeds, cmds, wind, steps = state
        fdm = self._fdm
        # JSBSim's initial-condition setters convert through the ICs already there (frames, geodesy), so the same
        # values set over different earlier ICs differ in the last bits; set again until they read back the same
        # (two passes in practice), and the ICs no longer remember what came before.
        names = ("ic/lat-geod-rad", "ic/long-gc-rad", "ic/h-agl-ft", "ic/phi-rad", "ic/theta-rad", "ic/psi-true-rad",
                 "ic/vn-fps", "ic/ve-fps", "ic/vd-fps", "ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec", "ic/u-fps",
                 "ic/v-fps", "ic/w-fps")
        before = None
        for _ in range(5):
            fdm["ic/lat-geod-rad"] = self._lat0 + truth.x_m / self._m_per_rad_lat
            fdm["ic/long-gc-rad"] = self._lon0 + truth.y_m / self._m_per_rad_lon
            fdm["ic/h-agl-ft"] = (self._alt0 - truth.z_m) / FT - fdm["ic/terrain-elevation-ft"]
            fdm["ic/phi-rad"] = truth.roll_rad
            fdm["ic/theta-rad"] = truth.pitch_rad
            fdm["ic/psi-true-rad"] = truth.yaw_rad % (2.0 * math.pi)
            fdm["ic/vn-fps"] = truth.vx_m_s / FT
            fdm["ic/ve-fps"] = truth.vy_m_s / FT
            fdm["ic/vd-fps"] = truth.vz_m_s / FT
            fdm["ic/p-rad_sec"] = truth.p_rad_s
            fdm["ic/q-rad_sec"] = truth.q_rad_s
            fdm["ic/r-rad_sec"] = truth.r_rad_s
            after = tuple(fdm[n] for n in names)
            if after == before:
                break
            before = after
        # As in __init__: the rotors' lag states before the reset, so the first derivatives already hold their
        # thrust; the wind after it (the reset puts the initial condition's back), then one run with dt = 0.
        for cmd, speed, u, w in zip(self._cmd, self._speed, cmds, speeds, strict=True):
            cmd.set_double_value(u)
            speed.set_double_value(w)
        fdm.reset_to_initial_conditions(0)
        for cmd, speed, u, w in zip(self._cmd, self._speed, cmds, speeds, strict=True):
            cmd.set_double_value(u)
            speed.set_double_value(w)
        self.set_wind(*wind)
        fdm.suspend_integration()
        fdm.run()
        fdm.resume_integration()
        self._steps = steps
        return self.truth()

    # --- environment and readouts ------------------------------------------------------------------

    def set_wind(self, north_m_s: float, east_m_s: float, down_m_s: float) -> None:
        """Steady wind in NED, m/s (the direction the air moves *to*); it acts through the drag."""
        for n, v in zip(self._wind, (north_m_s, east_m_s, down_m_s), strict=True):
            n.set_double_value(v / FT)

    @property
    def time_s(self) -> float:
        return self._steps / self.physics_hz

    @property
    def rotor_speeds_rad_s(self) -> tuple[float, float, float, float]:
        """Rotor speeds after the motor lag, the paper's order (FL, FR, RR, RL)."""
        fl, fr, rr, rl = (n.get_double_value() for n in self._speed)
        return fl, fr, rr, rl

    @property
    def thrust_n(self) -> float:
        """Total thrust of the four rotors, newtons: the force JSBSim applies."""
        return -self._external_fz.get_double_value() * LBF

    def get_property(self, name: str) -> float:
        """Any JSBSim property by name (slow: for tests and diagnostics, not the loop)."""
        return self._fdm[name]


_MODEL_XML = MODEL_DIR / "aircraft" / "quadrotor" / "quadrotor.xml"


def airframe_model_xml(airframe: Airframe) -> str:
    """The quadrotor model's XML with ``airframe``'s figures in its entities (MASS_KG, inertia, CG, K_<rotor>)."""
    text = _MODEL_XML.read_text(encoding="utf-8")
    values = {
        "MASS_KG": airframe.mass_kg,
        "IXX_SLUG_FT2": airframe.ixx_kg_m2 / SLUG_FT2,
        "IYY_SLUG_FT2": airframe.iyy_kg_m2 / SLUG_FT2,
        "IZZ_SLUG_FT2": airframe.izz_kg_m2 / SLUG_FT2,
        # JSBSim's structural frame is x aft, y right, z up; the airframe's offset is body FRD.
        "CG_X_M": -airframe.cg_x_m,
        "CG_Y_M": airframe.cg_y_m,
        "CG_Z_M": -airframe.cg_z_m,
        **{f"K_{r.upper()}": JSBSimQuad.MOTOR_CONSTANT * k for r, k in zip(_ROTORS, airframe.thrust, strict=True)},
    }
    for name, value in values.items():
        text, n = re.subn(rf'<!ENTITY {name} "[^"]*">', f'<!ENTITY {name} "{value!r}">', text)
        if n != 1:
            raise RuntimeError(f"the quadrotor model has no entity {name} to set")
    return text
