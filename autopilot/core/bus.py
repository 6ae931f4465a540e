"""Named topics inside one process: the latest value of each, plus subscribers.

The bus is what makes a new consumer free: it subscribes, and nothing upstream changes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

Callback = Callable[[Any], None]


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

        def unsubscribe() -> None:
            callbacks = list(self._subscribers.get(topic, ()))
            if callback in callbacks:
                callbacks.remove(callback)
                self._subscribers[topic] = callbacks

        return unsubscribe

    def topics(self) -> list[str]:
        return sorted(self._latest)
