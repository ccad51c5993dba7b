"""The pod state machine with an explicit table of allowed transitions.

Anything not in the table is refused (``TransitionError``), so a bug cannot, say, launch
from ``fault_latched`` or release the brakes by skipping a state.
"""

from __future__ import annotations

from enum import IntEnum


class PodState(IntEnum):
    # values are the DBC's VC_STATE.state choices
    BOOT = 0
    SAFE = 1
    READY = 2
    ACCELERATING = 3
    COASTING = 4
    BRAKING = 5
    STOPPED = 6
    EMERGENCY_BRAKING = 7
    FAULT_LATCHED = 8


S = PodState
ALLOWED: dict[PodState, frozenset[PodState]] = {
    S.BOOT: frozenset({S.SAFE, S.EMERGENCY_BRAKING}),
    S.SAFE: frozenset({S.READY, S.EMERGENCY_BRAKING}),
    S.READY: frozenset({S.SAFE, S.ACCELERATING, S.EMERGENCY_BRAKING}),
    S.ACCELERATING: frozenset({S.COASTING, S.BRAKING, S.EMERGENCY_BRAKING}),
    S.COASTING: frozenset({S.BRAKING, S.EMERGENCY_BRAKING}),
    S.BRAKING: frozenset({S.STOPPED, S.EMERGENCY_BRAKING}),
    S.STOPPED: frozenset({S.SAFE, S.EMERGENCY_BRAKING}),
    S.EMERGENCY_BRAKING: frozenset({S.FAULT_LATCHED}),
    S.FAULT_LATCHED: frozenset({S.SAFE}),
}
MOVING = frozenset({S.ACCELERATING, S.COASTING, S.BRAKING})


class TransitionError(RuntimeError):
    pass


class StateMachine:
    def __init__(self) -> None:
        self.state = PodState.BOOT
        self.history: list[tuple[int, PodState, PodState, str]] = []

    def can(self, target: PodState) -> bool:
        return target in ALLOWED[self.state]

    def go(self, target: PodState, t_ns: int, why: str = "") -> None:
        if target not in ALLOWED[self.state]:
            raise TransitionError(f"{self.state.name} -> {target.name} is not allowed ({why})")
        self.history.append((t_ns, self.state, target, why))
        self.state = target

    @property
    def name(self) -> str:
        return self.state.name.lower()
