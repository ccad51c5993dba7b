"""Every allowed and every disallowed transition of the pod state machine."""

from __future__ import annotations

import itertools

import pytest

from firmware.vehicle.state_machine import ALLOWED, PodState, StateMachine, TransitionError

S = PodState
EXPECTED_ALLOWED = {
    (S.BOOT, S.SAFE), (S.BOOT, S.EMERGENCY_BRAKING),
    (S.SAFE, S.READY), (S.SAFE, S.EMERGENCY_BRAKING),
    (S.READY, S.SAFE), (S.READY, S.ACCELERATING), (S.READY, S.EMERGENCY_BRAKING),
    (S.ACCELERATING, S.COASTING), (S.ACCELERATING, S.BRAKING),
    (S.ACCELERATING, S.EMERGENCY_BRAKING),
    (S.COASTING, S.BRAKING), (S.COASTING, S.EMERGENCY_BRAKING),
    (S.BRAKING, S.STOPPED), (S.BRAKING, S.EMERGENCY_BRAKING),
    (S.STOPPED, S.SAFE), (S.STOPPED, S.EMERGENCY_BRAKING),
    (S.EMERGENCY_BRAKING, S.FAULT_LATCHED),
    (S.FAULT_LATCHED, S.SAFE),
}


def test_table_is_exactly_the_design() -> None:
    table = {(a, b) for a, targets in ALLOWED.items() for b in targets}
    assert table == EXPECTED_ALLOWED


@pytest.mark.parametrize("a, b", list(itertools.product(PodState, PodState)))
def test_every_pair(a: PodState, b: PodState) -> None:
    sm = StateMachine()
    sm.state = a
    if (a, b) in EXPECTED_ALLOWED:
        sm.go(b, 1, "test")
        assert sm.state is b and sm.history[-1][1:3] == (a, b)
    else:
        with pytest.raises(TransitionError):
            sm.go(b, 1, "test")
        assert sm.state is a


def test_launch_only_from_ready() -> None:
    for a in PodState:
        allowed = S.ACCELERATING in ALLOWED[a]
        assert allowed == (a is S.READY)


def test_no_way_out_of_emergency_but_the_latch() -> None:
    assert ALLOWED[S.EMERGENCY_BRAKING] == {S.FAULT_LATCHED}
    assert ALLOWED[S.FAULT_LATCHED] == {S.SAFE}


def test_state_values_match_the_dbc() -> None:
    from bus.dictionary import MessageDictionary

    choices = MessageDictionary().choices("VC_STATE", "state")
    assert {v: k for k, v in choices.items()} == {s.name.lower(): int(s) for s in PodState}
