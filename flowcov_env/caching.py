"""The one cache of the step: values that are pure functions of their key (a time, a table's size).

A deterministic current makes the currents at the RK4 stages, w(t) and the warped partition's panels pure
functions of the time, and every episode visits the same times, so :class:`StepModel` keeps them in one
:class:`TimeCache` that its :class:`~flowcov_env.partition.FastPartition` shares. Keys are tuples whose first
entry names the kind of value (``("stages", t)``, ``("w", t)``, ``("panels", t, n_panels)``).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any

__all__ = ["TimeCache"]


class TimeCache:
    """A bounded mapping: when ``capacity`` entries are held, the next new one empties it first.

    Emptying (rather than evicting one by one) keeps a lookup a dict lookup; an episode's times fit
    many times over, so in practice it never empties.
    """

    def __init__(self, capacity: int = 32768) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be ≥ 1, got {capacity}")
        self.capacity = int(capacity)
        self._values: dict[Hashable, Any] = {}

    def __len__(self) -> int:
        return len(self._values)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._values

    def get(self, key: Hashable) -> Any:
        """The value under ``key``, or None."""
        return self._values.get(key)

    def put(self, key: Hashable, value: Any) -> Any:
        """Keep ``value`` under ``key`` (emptying the cache first when it is full); returns ``value``."""
        if key not in self._values and len(self._values) >= self.capacity:
            self._values.clear()
        self._values[key] = value
        return value

    def get_or_compute(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        """The value under ``key``, computed and kept if it is not there."""
        value = self._values.get(key)
        return self.put(key, compute()) if value is None else value

    def has_room(self, count: int) -> bool:
        """Whether ``count`` more entries fit without emptying the cache."""
        return len(self._values) + count <= self.capacity
