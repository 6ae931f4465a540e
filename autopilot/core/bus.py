"""Named topics inside one process: the latest value of each, plus subscribers.

The bus is what makes a new consumer free: it subscribes, and nothing upstream changes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from mypy_extensions import mypyc_attr  # serializable=True: compiled, pickled as in Python (runtime/snapshot.py)

Callback = Callable[[Any], None]


@mypyc_attr(serializable=True)
class Bus:
    def __init__(self) -> None:
        self._latest: dict[str, Any] = {}
        self._subscribers: dict[str, list[Callback]] = {}

    def publish(self, topic: str, message: Any) -> None:
        self._latest[topic] = message
        for callback in self._subscribers.get(topic, ()):
            callback(message)

    def latest(self, topic: str, default: Any = None) -> Any:
        return self._latest.get(topic, default)

    def subscribe(self, topic: str, callback: Callback) -> Callable[[], None]:
        """Call ``callback(message)`` on every publish; returns a function that unsubscribes.

        The subscriber lists are replaced, never changed in place, so a callback may subscribe or
        unsubscribe during a publish without making the others miss that message.
        """
        self._subscribers[topic] = [*self._subscribers.get(topic, ()), callback]
        return _Unsubscribe(self, topic, callback)

    def topics(self) -> list[str]:
        return sorted(self._latest)


@mypyc_attr(serializable=True)
class _Unsubscribe:
    """What ``Bus.subscribe`` returns: an object rather than a closure, so that a bus and its subscribers can be
    copied whole (the gym environment's snapshot, ``pickle``) and the copy's unsubscribe acts on the copy."""

    __slots__ = ("_bus", "_topic", "_callback")

    def __init__(self, bus: Bus, topic: str, callback: Callback) -> None:
        self._bus, self._topic, self._callback = bus, topic, callback

    def __call__(self) -> None:
        subscribers = self._bus._subscribers
        callbacks = list(subscribers.get(self._topic, ()))
        if self._callback in callbacks:
            callbacks.remove(self._callback)
            subscribers[self._topic] = callbacks
