"""The plug-in slots: every built-in is registered under its entry point and satisfies its slot's Protocol; names,
files and broken plug-ins are refused with one line; the vehicle builds what it is given and calls its hooks."""

from __future__ import annotations

import importlib.metadata
import textwrap

import pytest

from autopilot.core.params import Params
from autopilot.core.slots import DEFAULTS, SLOTS, PluginError, check, missing_members
from autopilot.runtime import plugins
from autopilot.vehicle import BUILTINS

BUILT_IN_NAMES = {
    "attitude_estimator": {"madgwick", "mahony", "vqf"},
    "position_estimator": {"kalman"},
    "rate_controller": {"pid"},
    "attitude_controller": {"euler", "quat"},
    "position_controller": {"pid"},
    "mixer": {"quad_x"},
}


@pytest.mark.parametrize("slot", list(SLOTS))
def test_every_built_in_is_registered_and_satisfies_its_protocol(slot):
    names = set(plugins.available(slot))
    assert BUILT_IN_NAMES[slot] <= names
    assert DEFAULTS[slot] in names
    params = Params()
    for name in sorted(BUILT_IN_NAMES[slot]):
        obj = plugins.load(slot, name)(params)
        assert isinstance(obj, SLOTS[slot]), (slot, name)
        assert missing_members(slot, obj) == []
    # The default name registers the very factory the vehicle flies when nobody chooses.
    assert plugins.load(slot, DEFAULTS[slot]) == BUILTINS[slot]


def test_names_and_slots_that_do_not_exist_are_refused_in_one_line():
    with pytest.raises(PluginError) as e:
        plugins.resolve({"attitude_estimator": "kalmann"})
    text = str(e.value)
    assert "\n" not in text and "'kalmann'" in text and "madgwick" in text  # says what is installed
    with pytest.raises(PluginError, match="no plug-in slot 'attitude'"):
        plugins.resolve({"attitude": "madgwick"})
    with pytest.raises(PluginError, match="SLOT=NAME"):
        plugins.parse_assignment("attitude_estimator")
    assert plugins.parse_assignment(" mixer = quad_x ") == ("mixer", "quad_x")


def test_plugins_file_and_the_command_line_override(tmp_path):
    f = tmp_path / "plugins.toml"
    f.write_text('[plugins]\nattitude_estimator = "mahony"\nattitude_controller = "quat"\n')
    assert plugins.read_file(f) == {"attitude_estimator": "mahony", "attitude_controller": "quat"}
    chosen = plugins.selection_from_args(["attitude_estimator=vqf"], [f])
    assert chosen == {"attitude_estimator": "vqf", "attitude_controller": "quat"}
    assert plugins.describe(chosen) == ["Plug-in attitude_estimator: vqf", "Plug-in attitude_controller: quat"]
    assert plugins.describe({}) == [] and plugins.describe({"mixer": "quad_x"}) == []
    bad = tmp_path / "bad.toml"
    bad.write_text('[plugins]\nestimator = "mahony"\n')
    with pytest.raises(PluginError, match="no slot 'estimator'"):
        plugins.read_file(bad)
    bad.write_text('[plugins]\nmixer = 3\n')
    with pytest.raises(PluginError, match="mixer must be a name"):
        plugins.read_file(bad)
    bad.write_text('[plugins\n')
    with pytest.raises(PluginError, match="bad.toml"):
        plugins.read_file(bad)


@pytest.fixture
def broken_package(tmp_path, monkeypatch):
    """A 'pip-installed' package on sys.path with three broken plug-ins: one whose module does not import, one that
    is not a controller, one whose constructor raises."""
    (tmp_path / "broken_plugins.py").write_text(textwrap.dedent('''
        class NotAController:
            def __init__(self, params):
                pass
            def reset(self):
                pass

        def raising(params):
            raise RuntimeError("gain table missing")
    '''))
    info = tmp_path / "broken_plugins-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugins\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[pyquad.attitude_controller]\n"
        "missing = no_such_module_here:Controller\n"
        "wrong = broken_plugins:NotAController\n"
        "raising = broken_plugins:raising\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    return tmp_path


def test_broken_plugins_are_refused_in_one_line(broken_package):
    from autopilot.runtime.sil import Sil

    assert {"missing", "wrong", "raising"} <= set(plugins.available("attitude_controller"))
    with pytest.raises(PluginError) as e:
        plugins.resolve({"attitude_controller": "missing"})
    assert "does not load" in str(e.value) and "no_such_module_here" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(PluginError) as e:
        Sil(plugins={"attitude_controller": "wrong"})
    assert str(e.value) == ("plug-in attitude_controller=NotAController: NotAController is not a AttitudeController "
                            "(missing params_updated, update)")
    with pytest.raises(PluginError, match="construction failed: RuntimeError: gain table missing"):
        Sil(plugins={"attitude_controller": "raising"})


def test_check_names_what_is_missing():
    class Half:
        def update(self, sp, att):
            return None

    with pytest.raises(PluginError, match=r"missing params_updated, reset"):
        check("attitude_controller", Half(), "half")
    with pytest.raises(PluginError, match="does not exist"):
        check("nope", Half())


def test_the_vehicle_flies_the_given_factories_and_calls_their_hooks():
    """A plug-in's object is what the vehicle calls: built once from the parameters, params_updated on a change,
    reset when the controllers are reset."""
    from autopilot.runtime.sil import Sil

    calls = []

    class Recording:
        def __init__(self, params):
            from autopilot.control.attitude_quat import QuaternionAttitudeController

            calls.append(("built", params["MC_ROLL_P"]))
            self.inner = QuaternionAttitudeController.from_params(params)

        def update(self, sp, att):
            calls.append("update")
            return self.inner.update(sp, att)

        def reset(self):
            calls.append("reset")

        def params_updated(self, params):
            calls.append(("params", params["MC_ROLL_P"]))

    from autopilot.vehicle import Vehicle

    sil = Sil()
    v = Vehicle(sil.params, sil.sensors, sil.motors, plugins={"attitude_controller": Recording})
    assert isinstance(v.attitude_control, Recording) and calls == [("built", 6.5)]
    sil.params.set("MC_ROLL_P", 5.0)
    assert calls[-1] == ("params", 5.0)
    v.reset_controllers()
    assert calls[-1] == "reset"
