"""The health and sequence watches live in ``firmware.runtime.health_watch`` and the watch task
in ``firmware.runtime.node`` (the node base class builds every node's ``HealthWatch``); these
names stay importable from here."""

from firmware.runtime.health_watch import MAX_EVENTS, HealthWatch, SequenceWatch
from firmware.runtime.node import watch_task

__all__ = ["MAX_EVENTS", "HealthWatch", "SequenceWatch", "watch_task"]
