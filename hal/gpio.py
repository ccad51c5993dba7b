"""GPIO lines with timestamped edge events (gpiod v2 style)."""

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True, slots=True)
class EdgeEvent:
    """An edge seen on a line, stamped with the time it happened (kernel timestamp)."""

    t_ns: int
    rising: bool


class GpioLine(Protocol):
    name: str

    def get(self) -> bool: ...

    def set(self, value: bool) -> None: ...

    def read_edge_events(self) -> list[EdgeEvent]:
        """Every edge since the last call, oldest first. Never blocks."""
        ...
