"""Scenario files: built-ins found by name, bad files refused with the field named."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.scenario import ScenarioError, builtin_names, load_scenario


def test_builtin_nominal_by_name() -> None:
    assert "nominal" in builtin_names()
    sc = load_scenario("nominal")
    assert sc.name == "nominal" and sc.track.length_m == 1250


def test_every_builtin_validates() -> None:
    for name in builtin_names():
        assert load_scenario(name).name == name


@pytest.mark.parametrize("text, needle", [
    ("name: x\nduration_s: -1\n", "duration_s"),
    ("name: x\ntrack: {length_m: 'far'}\n", "track.length_m"),
    ("name: x\nfaults: [{at_s: 1, kind: meteor, target: nav}]\n", "faults.0.kind"),
    ("name: x\nexpect: {emergency: maybe}\n", "expect.emergency"),
    ("name: x\nsurprise: 1\n", "surprise"),
    ("- just\n- a list\n", "mapping"),
    ("name: [unclosed\n", "not valid YAML"),
])
def test_bad_scenarios(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "s.yaml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(str(p))
    assert needle in str(exc.value) and "s.yaml" in str(exc.value)


def test_unknown_name() -> None:
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'"):
        load_scenario("nope")
