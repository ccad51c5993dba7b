"""docs/add_a_sensor.md is followed, step by step, for the device it adds (an ADT7410).

The guide's ``# file:`` blocks are written into a scratch tree and registered beside the
project's own chips, drivers and models (each package's ``__path__`` gains the scratch
directory); then what the guide says should happen is checked: the registries find the new
pair, the model imports no driver code, the generic contract test passes, a driver with a
wrong conversion fails it, the board file with the new device passes ``hil-run check`` and a
bad param fails it naming the field, and the simulated pod mounts the model and probes the
device.
"""

from __future__ import annotations

import ast
import re
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

import chips
import drivers
import sim_backend.models
from boards.loader import BOARD_DIR, build_sim
from drivers.registry import driver_classes
from harness.cli import main
from sim_backend.models.registry import model_classes
from tests.drivers.test_contract import contract_failures

ROOT = Path(__file__).resolve().parent.parent
GUIDE = ROOT / "docs" / "add_a_sensor.md"
COMPATIBLE = "adi,adt7410"
MODULES = ("chips.adt7410", "drivers.adt7410", "sim_backend.models.adt7410")


def guide_blocks() -> list[tuple[str, bool, str]]:
    """(repository path, appended?, text) of every fenced block that starts ``# file:``."""
    out = []
    for m in re.finditer(r"```(?:python|toml)\n# file: (\S+)( \(appended\))?\n(.*?)```",
                         GUIDE.read_text(), re.S):
        out.append((m.group(1), bool(m.group(2)), m.group(3)))
    return out


def _forget() -> None:
    for name in MODULES:
        sys.modules.pop(name, None)
    driver_classes.cache_clear()
    model_classes.cache_clear()


@pytest.fixture
def scratch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The guide's code files in ``tmp_path``, importable as project modules; the board
    files (and overlays) copied with the guide's additions appended under ``boards/``."""
    boards = tmp_path / "boards"
    shutil.copytree(BOARD_DIR, boards, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    for path, appended, text in guide_blocks():
        dst = tmp_path / path
        dst.parent.mkdir(parents=True, exist_ok=True)
        if appended:
            assert dst.exists(), f"the guide appends to {path}, which the repository lacks"
            dst.write_text(dst.read_text().rstrip("\n") + "\n\n" + text)
        else:
            assert not (ROOT / path).exists(), f"the guide's example {path} is a real file"
            dst.write_text(text)
    for pkg, sub in ((chips, "chips"), (drivers, "drivers"),
                     (sim_backend.models, "sim_backend/models")):
        monkeypatch.setattr(pkg, "__path__", [*pkg.__path__, str(tmp_path / sub)])
    _forget()
    yield tmp_path
    _forget()


def test_the_guide_has_the_files_it_describes() -> None:
    paths = [p for p, _, _ in guide_blocks()]
    assert paths == ["chips/adt7410.py", "drivers/adt7410.py", "sim_backend/models/adt7410.py",
                     "boards/sama5d27_front.toml", "boards/sim/sama5d27_front.toml"]


def test_the_new_pair_is_found_and_the_model_is_an_oracle(scratch: Path) -> None:
    assert COMPATIBLE in driver_classes() and COMPATIBLE in model_classes()
    tree = ast.parse((scratch / "sim_backend/models/adt7410.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not {m for m in imported if m and m.split(".")[0] == "drivers"}
    chip = ast.parse((scratch / "chips/adt7410.py").read_text())
    assert not [n for n in chip.body if isinstance(n, ast.FunctionDef)], "chips hold facts only"


def test_the_contract_test_passes_for_the_guide_driver(scratch: Path) -> None:
    assert contract_failures(COMPATIBLE) == []


def test_the_contract_test_catches_a_wrong_conversion_in_the_guide_driver(
        scratch: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import drivers.adt7410 as drv

    monkeypatch.setattr(drv, "TEMP_FLAG_BITS_13", 2)  # the 13-bit word shifted one bit short
    assert contract_failures(COMPATIBLE, first_only=True)


def test_the_board_with_the_new_device_checks_and_a_bad_param_names_its_field(
        scratch: Path, capsys: pytest.CaptureFixture[str]) -> None:
    boards = scratch / "boards"
    assert main(["check", "--boards", str(boards)]) == 0
    front = boards / "sama5d27_front.toml"
    text = front.read_text()
    assert "resolution_bits = 13" in text
    front.write_text(text.replace("resolution_bits = 13", "resolution_bits = 12"))
    capsys.readouterr()
    assert main(["check", "--boards", str(boards)]) == 2
    err = capsys.readouterr().err
    assert "params.resolution_bits" in err and "12" in err, err


def test_the_simulated_pod_mounts_the_model_and_probes_the_device(scratch: Path) -> None:
    asm = build_sim(seed=1, board_dir=scratch / "boards")
    front = next(n for n in asm.nodes if n.name == "front")
    drv = front.devices["adt7410"]
    assert type(drv).__name__ == "Adt7410"
    asm.clock.sleep_until(300_000_000)
    assert drv.try_probe(), drv.health.last_error
    sample = None
    t = asm.clock.now_ns()
    for _ in range(20):
        sample = drv.poll(t) or sample
        t += 100_000_000
        asm.clock.sleep_until(t)
    assert sample is not None and sample.health == 0
    world_c = asm.sim.world.env.cabin_temp_c
    assert abs(sample.temperature_c - world_c) < 0.5
