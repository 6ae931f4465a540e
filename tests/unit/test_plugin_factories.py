"""A plug-in given to the runtime as a factory (``Sil(plugins={"rate_controller": MyClass})``), beside names:
resolved as itself, named by its qualified name at boot, refused in one line when it is not callable."""

from __future__ import annotations

import pytest

from autopilot.core.slots import DEFAULTS, PluginError
from autopilot.runtime.plugins import chosen, describe, resolve


class MyRates:
    def __init__(self, params: object) -> None:
        self.params = params

    @classmethod
    def build(cls, params: object) -> MyRates:
        return cls(params)


def test_a_factory_is_resolved_as_itself_beside_a_name():
    factories = resolve({"rate_controller": MyRates, "attitude_estimator": "mahony"})
    assert factories["rate_controller"] is MyRates
    assert factories["attitude_estimator"] is not MyRates and callable(factories["attitude_estimator"])


def test_a_factory_is_named_by_its_qualified_name_and_told_at_boot():
    names = chosen({"rate_controller": MyRates})
    assert names == {**DEFAULTS, "rate_controller": "MyRates"}
    assert describe({"rate_controller": MyRates.build}) == ["Plug-in rate_controller: MyRates.build"]
    assert describe({"rate_controller": "pid"}) == []  # the default, by name: nothing to tell


def test_neither_a_name_nor_callable_is_refused_in_one_line():
    with pytest.raises(PluginError, match=r"^plug-in rate_controller: 3 is neither a name nor a factory"):
        resolve({"rate_controller": 3})  # type: ignore[dict-item]
    with pytest.raises(PluginError, match="no plug-in slot 'rates'"):
        resolve({"rates": MyRates})
