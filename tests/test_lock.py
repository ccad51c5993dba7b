"""A fresh clone installs what CI tested: requirements.lock pins every distribution, make
installs through it, and the environment running the suite matches it."""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _lock() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, version = line.partition("==")
        assert sep and version and not re.search(r"[<>~!;@ ]", line), f"not an exact pin: {line}"
        pins[_norm(name)] = version
    return pins


def _requirement_name(req: str) -> str:
    return _norm(re.split(r"[<>=!~;\[ ]", req, maxsplit=1)[0])


def test_every_dependency_is_pinned() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    wanted = list(project["project"]["dependencies"])
    wanted += project["project"]["optional-dependencies"]["dev"]
    wanted += project["project"]["optional-dependencies"]["bench"]  # make lock and bench-bms
    wanted += project["build-system"]["requires"]
    pins = _lock()
    missing = [r for r in wanted if _requirement_name(r) not in pins]
    assert not missing, f"not in requirements.lock (run make lock): {missing}"
    assert "pip" in pins  # make installs the locked pip first


def test_the_suite_runs_on_the_locked_versions() -> None:
    """What CI tested is what the lock says: a drift here means the lock is stale."""
    drift = {}
    for name, version in _lock().items():
        try:
            got = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue  # e.g. a build-only tool (wheel) in a venv made without it
        if got != version:
            drift[name] = (version, got)
    assert not drift, f"installed versions differ from requirements.lock: {drift}"


def test_make_installs_through_the_lock() -> None:
    mk = (ROOT / "Makefile").read_text()
    assert "LOCK := requirements.lock" in mk
    assert "PIP_CONSTRAINT=$(CURDIR)/$(LOCK)" in mk
    install = [ln for ln in mk.splitlines() if "install" in ln and ".[dev" in ln]
    assert install and all("$(PIP)" in ln or ".lock-venv" in ln for ln in install)
    assert re.search(r"^\$\(STAMP\): .*\$\(LOCK\)", mk, re.M), "a new lock must reinstall"
    assert re.search(r"^lock:", mk, re.M)
