"""What every ``hil-run`` command shares at its edge: the exit statuses and an argument
parser whose errors are one line and exit status 2 (never a usage dump or a traceback)."""

from __future__ import annotations

import argparse
from typing import Any

EXIT_OK, EXIT_EXPECTATION, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
EXIT_SIGINT, EXIT_SIGTERM = 130, 143


class OneLineParser(argparse.ArgumentParser):
    """``argparse`` with a bad flag reported as ``<name>: error: <message>``, exit 2;
    ``<name>`` is ``error_prog`` when given, else ``prog``."""

    def __init__(self, *args: Any, error_prog: str | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.error_prog = error_prog

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_INPUT, f"{self.error_prog or self.prog}: error: {message}\n")
