"""The scenario's SOC and SOH expectations, checked against a run summary."""

from __future__ import annotations

import pytest

from harness.scenario import Scenario, ScenarioError, load_scenario
from harness.summary import CanSummary, RunSummary, SocSummary, evaluate_expectations


def _summary(over: float | None, flags: list[tuple[int, str]]) -> RunSummary:
    soc = SocSummary(rmse_pct=2.0, max_error_pct=5.0, max_overestimate_pct=over)
    return RunSummary(scenario="x", seed=0, can=CanSummary(frames=1), soc=soc,
                      node_detail={"power": {"soh": {"flags": [
                          {"cell": c, "kind": k, "first_t_s": 1.0} for c, k in flags]}}})


def _scenario(**expect: object) -> Scenario:
    return Scenario.model_validate({"name": "x", "expect": {"no_node_crash": False, **expect}})


def _results(sc: Scenario, s: RunSummary) -> dict[str, bool]:
    return {r["key"]: r["pass"] for r in evaluate_expectations(sc, s, set(), None)}


def test_soc_limits_pass_and_fail() -> None:
    sc = _scenario(soc_max_overestimate_pct=1.0, soc_max_rmse_pct=3.0, soc_max_error_pct=4.0)
    got = _results(sc, _summary(-2.0, []))
    assert got == {"soc_max_overestimate_pct": True, "soc_max_rmse_pct": True,
                   "soc_max_error_pct": False}
    assert _results(sc, _summary(1.5, []))["soc_max_overestimate_pct"] is False
    # a run without the figure never passes a numeric check
    assert _results(sc, _summary(None, []))["soc_max_overestimate_pct"] is False


def test_soh_flags_must_name_exactly_the_cells() -> None:
    sc = _scenario(soh_flags=["17:connection"])
    assert _results(sc, _summary(0.0, [(17, "connection")]))["soh_flags"] is True
    assert _results(sc, _summary(0.0, [(17, "resistance_high")]))["soh_flags"] is False
    assert _results(sc, _summary(0.0, [(17, "connection"), (3, "capacity_low")])
                    )["soh_flags"] is False
    assert _results(_scenario(soh_flags=[]), _summary(0.0, []))["soh_flags"] is True


def test_a_bad_soh_flag_is_refused() -> None:
    with pytest.raises(ValueError, match="<cell>:<kind>"):
        _scenario(soh_flags=["17:loose"])


@pytest.mark.parametrize("name", ["nominal", "cell_aged", "tab_loosening"])
def test_the_builtin_scenarios_declare_them(name: str) -> None:
    sc = load_scenario(name)
    assert sc.expect.soh_flags is not None
    if name == "nominal":
        assert sc.expect.soc_max_overestimate_pct == 1.0 and sc.expect.soh_flags == []
    else:
        assert sc.expect.emergency is False  # never taken for an internal short
        assert sc.faults[0].kind == name


def test_the_new_fault_params_are_checked() -> None:
    bad = "name: x\nduration_s: 5\nfaults:\n  - {at_s: 1, kind: cell_aged, target: 'hv:1', " \
          "params: {capacity_fraction: 1.5}}\n"
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.yaml"
        p.write_text(bad)
        with pytest.raises(ScenarioError, match="capacity_fraction"):
            load_scenario(str(p))
