"""Where a run came from: the ``provenance`` block of summary.json and the JUnit file.

Everything a reviewer needs to reproduce a run or to tell two apart: the commit and whether
the tree had local changes, the package version, the command line, the UTC start, the host,
Python and the versions of the libraries the results depend on. Each probe is bounded
(``git`` gets a few seconds) and falls back to ``None``: a run never fails for its
provenance.
"""

from __future__ import annotations

import platform
import shlex
import socket
import subprocess
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

#: distributions whose version is recorded (the ones that shape results and files)
LIBRARIES = ("numpy", "python-can", "cantools", "pydantic", "PyYAML", "filterpy", "matplotlib",
             "smbus2", "pyserial", "msgpack")
_GIT_TIMEOUT_S = 5.0
_ROOT = Path(__file__).resolve().parents[1]


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    if not (_ROOT / ".git").exists():
        return None  # an installed copy, not a checkout
    try:
        out = subprocess.run(["git", "-C", str(_ROOT), *args], capture_output=True, text=True,
                             timeout=_GIT_TIMEOUT_S, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_state() -> tuple[str | None, bool | None]:
    """(commit, dirty): dirty means tracked files differ from the commit."""
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return None, None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return commit, (None if status is None else bool(status))


def utc_iso(epoch_s: float) -> str:
    return datetime.fromtimestamp(epoch_s, UTC).isoformat(timespec="seconds").replace(
        "+00:00", "Z")


def collect(argv: list[str], started_epoch: float, scenario_file: str | None = None,
            scenario_sha256: str | None = None) -> dict[str, Any]:
    commit, dirty = git_state()
    return {
        "git_commit": commit,
        "git_dirty": dirty,
        "package_version": _version("pod-runtime"),
        "command_line": shlex.join(["hil-run", *argv]),
        "started_utc": utc_iso(started_epoch),
        "host": {"name": socket.gethostname(), "machine": platform.machine(),
                 "platform": platform.platform()},
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "libraries": {name: _version(name) for name in LIBRARIES},
        "scenario_file": scenario_file,
        "scenario_sha256": scenario_sha256,
    }
