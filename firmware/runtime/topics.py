"""A small blackboard inside one node: the latest value of each topic and when it was set."""

from __future__ import annotations

from typing import Any


class Topics:
    def __init__(self) -> None:
        self._values: dict[str, tuple[Any, int]] = {}
        self.publishes = 0

    def publish(self, name: str, value: Any, t_ns: int) -> None:
        self._values[name] = (value, t_ns)
        self.publishes += 1

    def get(self, name: str, default: Any = None) -> Any:
        v = self._values.get(name)
        return default if v is None else v[0]

    def stamp(self, name: str) -> int | None:
        v = self._values.get(name)
        return None if v is None else v[1]

    def age_ns(self, name: str, now_ns: int) -> int | None:
        t = self.stamp(name)
        return None if t is None else now_ns - t

    def names(self) -> list[str]:
        return sorted(self._values)
