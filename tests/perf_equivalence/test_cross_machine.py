"""The golden digest and the "same seed, same bytes" promise hold on any machine of the kind.

Another CPU may give numpy's vectorised maths (exp, log, sin, ... picked by the CPU's SIMD
extensions) and BLAS products results that differ in their last bit. This test makes such a
machine: every float64 result of those numpy functions is moved by one unit in the last
place, and the seeded run must still give the same CAN frames and the same quantised
telemetry. It also checks that the perturbation really reached the simulation (the raw
float64 telemetry differs), so it cannot pass by perturbing nothing.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from tests.perf_equivalence.golden_run import run_digest

#: numpy functions whose float64 results may differ across CPUs or BLAS builds
PERTURBED = ("exp", "expm1", "log", "log1p", "log10", "sin", "cos", "tan", "arcsin", "arccos",
             "arctan", "arctan2", "sinh", "cosh", "tanh", "power", "hypot", "dot", "inner",
             "matmul", "einsum")


def _one_ulp_up(fn: Callable[..., Any]) -> Callable[..., Any]:
    def nudged(*args: Any, **kwargs: Any) -> Any:
        r = fn(*args, **kwargs)
        if isinstance(r, np.ndarray) and r.dtype == np.float64:
            if kwargs.get("out") is not None:
                np.nextafter(r, np.inf, out=r)
                return r
            return np.nextafter(r, np.inf)
        if isinstance(r, np.float64):
            return np.float64(np.nextafter(r, np.inf))
        return r

    return nudged


@pytest.fixture
def another_cpu(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    for name in PERTURBED:
        monkeypatch.setattr(np, name, _one_ulp_up(getattr(np, name)))
    yield


def _raw_telemetry_sha(scenario: str, duration_s: float, seed: int) -> str:
    from harness.run import SimRun
    from harness.scenario import load_scenario

    sc = load_scenario(scenario).model_copy(update={"duration_s": duration_s, "seed": seed})
    tel = SimRun(sc).run().telemetry
    assert tel is not None
    return hashlib.sha256(np.ascontiguousarray(tel.table()).tobytes()).hexdigest()


def test_last_bit_differences_do_not_reach_the_digest(request: pytest.FixtureRequest) -> None:
    args = ("short_run", 3.0, 5)
    here = run_digest(*args)
    raw_here = _raw_telemetry_sha(*args)
    request.getfixturevalue("another_cpu")
    there = run_digest(*args)
    raw_there = _raw_telemetry_sha(*args)
    assert raw_here != raw_there, "the perturbation reached nothing: the test would be vacuous"
    assert there == here
