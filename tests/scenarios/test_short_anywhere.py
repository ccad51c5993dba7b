"""An internal short at a random time on a random HV cell of a running pod: found, and the
pod brakes to a stop naming that cell.

The draws are seeded (the test is deterministic) but nothing about them is chosen: times
span the standstill, the launch ramp and the cruise of the nominal profile. 0.05 and
0.5 ohm are held to 0.5 s. The 1 ohm draw falls on the first launch ramp 3 s after a cold
boot, where the model does not know the cells' resistances yet: measured with the joint step
test, z reaches -6.40 against -6.5 two seconds into the ramp; the filter then learns the
undetected step as a lower resistance, and at the current cut the cell sits 9-14 mV under
its model but with that resistance still uncertain to 4 mV per 100 A the test stays at
z = -4.8. The earlier line test flagged this draw at the cut by chance of its window; the
bench's cold starts are found more often with the joint test (``make bench-bms``,
``icc.cold_start``). The miss is real and kept visible: a strict xfail, which fails the day
the draw is found, so this docstring and docs/cell_faults.md get updated."""

from __future__ import annotations

import numpy as np
import pytest

from harness.run import SimRun
from harness.scenario import Scenario, load_scenario

_rng = np.random.default_rng(20261220)
_DRAWS = [(float(_rng.uniform(2.0, 10.0)), int(_rng.integers(0, 108)), r, bound)
          for r, bound in ((0.05, 0.5), (0.5, 0.5), (1.0, 12.0))]
CASES = [pytest.param(*d, marks=pytest.mark.xfail(
    strict=True, reason="1 ohm on the first launch ramp after a cold boot: missed "
    "(z -6.40 on the ramp, -4.8 at the cut; see the module docstring)")) if d[2] == 1.0
    else d for d in _DRAWS]


@pytest.mark.slow
@pytest.mark.parametrize(("at_s", "cell", "ohms", "bound_s"), CASES)
def test_a_short_anywhere_stops_the_pod_and_names_the_cell(at_s: float, cell: int,
                                                           ohms: float, bound_s: float) -> None:
    raw = load_scenario("cell_internal_short").model_dump(exclude_none=True)
    raw["faults"] = [{"at_s": round(at_s, 3), "kind": "cell_internal_short",
                      "target": f"hv:{cell}", "params": {"resistance_ohm": ohms}}]
    raw["seed"] = 1000 + cell
    raw["expect"]["max_detection_latency_s"] = bound_s
    sc = Scenario.model_validate(raw)
    res = SimRun(sc).run()
    s = res.summary
    assert res.failed_expectations == [], res.failed_expectations
    assert s["emergency"]["reason"] == "cell_internal_short"
    assert s["node_detail"]["power"]["flagged_cell"] == cell
    (f,) = s["faults"]
    assert 0.0 <= f["detected_t_s"] - f["injected_t_s"] <= bound_s, f
    assert f["brake_cmd_t_s"] is not None and abs(s["final_speed_mps"]) <= 0.05
