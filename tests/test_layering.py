"""Layer rules, checked on the source (import-linter checks the same from `make test`).

This copy walks every import statement with ``ast`` (function-level ones included), so a
rule holds even where import-linter's graph would not see an import.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: package -> top-level packages it must never import (the pyproject contracts, restated)
FORBIDDEN: dict[str, set[str]] = {
    "chips": {"hal", "bus", "drivers", "firmware", "sim_backend", "boards", "harness"},
    "hal": {"bus", "drivers", "firmware", "sim_backend", "boards", "harness"},
    "bus": {"drivers", "firmware", "sim_backend", "boards", "harness"},
    "drivers": {"bus", "firmware", "sim_backend", "boards", "harness", "can", "smbus2",
                "serial", "spidev", "gpiod"},
    "firmware": {"sim_backend", "boards", "harness"},
    "sim_backend": {"firmware", "boards", "harness", "drivers"},
    "boards": {"harness", "matplotlib"},
}


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
    return out


def _files(pkg: str) -> list[Path]:
    return sorted((ROOT / pkg).rglob("*.py"))


def _top(name: str) -> str:
    return name.split(".")[0]


@pytest.mark.parametrize("pkg", sorted(FORBIDDEN))
def test_package_imports_no_forbidden_layer(pkg: str) -> None:
    files = _files(pkg)
    assert files, f"no package {pkg}"
    for f in files:
        for mod in _imports(f):
            assert _top(mod) not in FORBIDDEN[pkg], f"{f}: imports {mod}"


@pytest.mark.parametrize("pkg", ["drivers", "firmware", "bus"])
def test_no_linux_backend_below_the_boards(pkg: str) -> None:
    for f in _files(pkg):
        for mod in _imports(f):
            assert not mod.startswith("hal.linux"), f"{f}: imports {mod}"


def test_no_wall_clock_sleep_or_threads_in_drivers_and_firmware() -> None:
    banned = {"threading", "time", "datetime", "asyncio", "multiprocessing"}
    for pkg in ("drivers", "firmware", "bus"):
        for f in _files(pkg):
            for mod in _imports(f):
                assert _top(mod) not in banned, f"{f}: imports {mod}"


def test_import_contracts_have_no_exceptions() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    contracts = cfg["contracts"]
    assert len(contracts) >= len(FORBIDDEN)
    for c in contracts:
        assert "ignore_imports" not in c and "ignored_imports" not in c, c["name"]
    declared = {p for c in contracts for p in c["source_modules"]}
    assert set(FORBIDDEN) <= declared


def test_the_layering_check_fails_on_a_forbidden_import(tmp_path: Path) -> None:
    bad = tmp_path / "x.py"
    bad.write_text("def f():\n    from harness.run import SimRun\n")
    assert "harness.run" in _imports(bad)
