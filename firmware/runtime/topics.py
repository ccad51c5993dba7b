"""A small blackboard inside one node: the latest value of each topic and when it was set.

Device samples are published under their device's name; what a node publishes for its
observers has a declared name and type (``firmware.runtime.topic_types.TOPICS``), checked on
every publish when the blackboard is made with ``check=True`` (the sim harness and the tests
do). A log topic (declared with ``keep``) is written with ``append``: besides the newest
value it keeps the newest ``keep`` values in order, with a running count, so a reader that
remembers the count it has read up to (``log_since``) sees every value exactly once.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from typing import Any


def _check(name: str, value: Any) -> None:
    """``topic_types.check_topic``, imported on the first checked publish (the declarations
    pull in the estimators' types, which a node that never checks need not load)."""
    global _check
    from firmware.runtime.topic_types import check_topic

    _check = check_topic
    check_topic(name, value)


class Topics:
    def __init__(self, check: bool = False) -> None:
        self._values: dict[str, tuple[Any, int]] = {}
        #: log topics: the newest ``keep`` (value, t_ns) and how many were ever appended
        self._logs: dict[str, deque[tuple[Any, int]]] = {}
        self._appended: dict[str, int] = {}
        self.publishes = 0
        #: refuse a value of the wrong type for a declared topic (``topic_types``)
        self.check = check

    def publish(self, name: str, value: Any, t_ns: int) -> None:
        if self.check:
            _check(name, value)
        self._values[name] = (value, t_ns)
        self.publishes += 1

    def append(self, name: str, value: Any, t_ns: int) -> None:
        """Publish ``value`` and keep it in the topic's bounded log (its declared ``keep``)."""
        log = self._logs.get(name)
        if log is None:
            from firmware.runtime.topic_types import TOPICS

            spec = TOPICS.get(name)
            if spec is None or spec.keep <= 0:
                raise KeyError(f"topic {name!r} is not a declared log topic")
            log = self._logs[name] = deque(maxlen=spec.keep)
            self._appended[name] = 0
        self.publish(name, value, t_ns)
        log.append((value, t_ns))
        self._appended[name] += 1

    def appended(self, name: str) -> int:
        """How many values were ever appended to log topic ``name`` (0 before the first)."""
        return self._appended.get(name, 0)

    def log_since(self, name: str, count: int) -> tuple[list[tuple[Any, int]], int]:
        """The (value, t_ns) appended to ``name`` after the first ``count``, oldest first,
        and the new count. Raises ``OverflowError`` when some of them have already left the
        bounded log (the reader fell more than ``keep`` values behind)."""
        total = self._appended.get(name, 0)
        new = total - count
        if new <= 0:
            return [], total
        log = self._logs[name]
        if new > len(log):
            raise OverflowError(f"topic {name!r}: {new - len(log)} values left its log "
                                f"(keep {log.maxlen}) before they were read")
        return list(log)[len(log) - new:], total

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

    def __contains__(self, name: str) -> bool:
        return name in self._values


class TopicFeed:
    """The declared topics of one blackboard that changed since the last ``take``, as
    ``(name, value, t_ns, logged)`` items: every appended value of a log topic, the newest
    value of another. What the hybrid run's node process ships with each tick answer, and
    ``apply`` replays into a mirror blackboard on the other side."""

    def __init__(self, topics: Topics, names: Iterable[str]) -> None:
        self.topics = topics
        self.names = tuple(names)
        self._sent: dict[str, Any] = {}
        self._counts: dict[str, int] = {}

    def take(self) -> list[tuple[str, Any, int, bool]]:
        out: list[tuple[str, Any, int, bool]] = []
        t = self.topics
        for name in self.names:
            if name in t._logs:
                entries, self._counts[name] = t.log_since(name, self._counts.get(name, 0))
                out += [(name, v, ts, True) for v, ts in entries]
                continue
            entry = t._values.get(name)
            if entry is not None and entry[0] is not self._sent.get(name):
                self._sent[name] = entry[0]
                out.append((name, entry[0], entry[1], False))
        return out

    @staticmethod
    def apply(mirror: Topics, items: Iterable[tuple[str, Any, int, bool]]) -> None:
        for name, value, t_ns, logged in items:
            if logged:
                mirror.append(name, value, t_ns)
            else:
                mirror.publish(name, value, t_ns)
