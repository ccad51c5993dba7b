"""The README's scenario example is a valid scenario file (docs that do not rot)."""

from __future__ import annotations

import re
from pathlib import Path

from harness.scenario import load_scenario

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_scenario_example_loads(tmp_path: Path) -> None:
    blocks = re.findall(r"```yaml\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no yaml example"
    f = tmp_path / "example.yaml"
    f.write_text(blocks[0])
    sc = load_scenario(str(f))
    assert sc.name == "my_run" and len(sc.faults) == 2
    assert sc.expect.emergency is True
