"""Lockstep simulated clock: every wait in the firmware goes through here."""

from __future__ import annotations

from collections.abc import Callable

from sim_backend.world import World


class SimClock:
    """``sleep_until(t)`` advances the world, every device model and the CAN bus to ``t``
    and returns at once. Single-threaded and deterministic.

    ``pacer`` (optional, from ``--realtime``) is called with the target time after the
    world has advanced; it may sleep on the wall clock to keep pace. It never changes
    what is simulated.
    """

    def __init__(self, world: World, pacer: Callable[[int], None] | None = None) -> None:
        self.world = world
        self._now = world.t_ns
        self.pacer = pacer
        self._advance: list[Callable[[int], None]] = []

    def add_advance_hook(self, fn: Callable[[int], None]) -> None:
        """Hooks run after the world, in registration order (the CAN bus goes here)."""
        self._advance.append(fn)

    def now_ns(self) -> int:
        return self._now

    def sleep_until(self, t_ns: int) -> None:
        if t_ns <= self._now:
            return
        self.world.advance_to(t_ns)
        for fn in self._advance:
            fn(t_ns)
        self._now = t_ns
        if self.pacer is not None:
            self.pacer(t_ns)
