"""Layer rules, checked on the source (import-linter checks the same from `make test`)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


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


def test_drivers_import_only_hal_stdlib_numpy() -> None:
    for f in _files("drivers"):
        for mod in _imports(f):
            assert _top(mod) not in {"firmware", "sim_backend", "boards", "can", "smbus2",
                                     "serial", "spidev", "gpiod"}, f"{f}: imports {mod}"
            assert not mod.startswith("hal.linux"), f"{f}: imports {mod}"


def test_firmware_reaches_no_backend_outside_its_cli() -> None:
    for f in _files("firmware"):
        if "cli" in f.relative_to(ROOT / "firmware").parts:
            continue
        for mod in _imports(f):
            assert _top(mod) not in {"sim_backend", "boards"}, f"{f}: imports {mod}"
            assert not mod.startswith("hal.linux"), f"{f}: imports {mod}"


def test_sim_backend_never_imports_firmware() -> None:
    for f in _files("sim_backend"):
        for mod in _imports(f):
            assert _top(mod) not in {"firmware", "boards"}, f"{f}: imports {mod}"


def test_hal_imports_no_upper_layer() -> None:
    for f in _files("hal"):
        for mod in _imports(f):
            assert _top(mod) not in {"firmware", "sim_backend", "boards", "drivers"}, (
                f"{f}: imports {mod}")


def test_no_wall_clock_sleep_or_threads_in_drivers_and_firmware() -> None:
    banned = {"threading", "time", "datetime", "asyncio", "multiprocessing"}
    for pkg in ("drivers", "firmware"):
        for f in _files(pkg):
            if pkg == "firmware" and "cli" in f.relative_to(ROOT / "firmware").parts:
                continue
            for mod in _imports(f):
                assert _top(mod) not in banned, f"{f}: imports {mod}"
