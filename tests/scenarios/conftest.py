"""One run per built-in scenario per test session, shared by every scenario test module.

A scenario run costs tens of seconds of wall time (the simulation runs at a few times
realtime); the safety-chain tests and the fault matrix look at the same runs, so each runs
once. Only what the tests read is kept (the CAN log of a whole run is large).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest

from harness.run import SimRun
from harness.scenario import load_scenario


@dataclass(frozen=True)
class ScenarioRun:
    name: str
    summary: dict[str, Any]
    failed_expectations: list[str]
    #: frames on the bus per arbitration ID
    frame_counts: Counter[int]


_RUNS: dict[str, ScenarioRun] = {}


def run_builtin(name: str) -> ScenarioRun:
    if name not in _RUNS:
        res = SimRun(load_scenario(name)).run()
        _RUNS[name] = ScenarioRun(name, res.summary, list(res.failed_expectations),
                                  Counter(m.arbitration_id for m in res.can_log))
    return _RUNS[name]


@pytest.fixture(scope="session")
def builtin_run() -> Callable[[str], ScenarioRun]:
    """``builtin_run(name)``: the (cached) result of the built-in scenario ``name``."""
    return run_builtin
