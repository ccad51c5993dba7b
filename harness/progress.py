"""A one-line progress bar for long sim runs, on stderr, only in a terminal.

Host-side only (the CLI may read the wall clock; the firmware never does). The bar is
redrawn at most every ``min_interval_s`` of wall time, so its cost per tick is one integer
compare; it shows simulated time, the share done and the realtime factor (simulated
seconds per wall second). Off a terminal (a pipe, CI logs, tests) or for a short run it is
disabled and writes nothing.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

#: runs shorter than this (simulated s) get no bar: they are over before it would help
MIN_DURATION_S = 5.0
BAR_WIDTH = 30


class ProgressBar:
    """``update(t_ns)`` from the scheduler's tick hook, ``close()`` at the end."""

    def __init__(self, total_s: float, stream: TextIO | None = None, *,
                 enabled: bool | None = None, min_duration_s: float = MIN_DURATION_S,
                 min_interval_s: float = 0.25,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        """``enabled=None`` decides from the stream (a TTY) and the run length
        (``total_s`` > ``min_duration_s``); True or False forces it."""
        self.total_s = float(total_s)
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty()) and self.total_s > min_duration_s
        self.enabled = enabled
        self.min_interval_s = float(min_interval_s)
        self._wall = wall_clock
        self._wall0 = wall_clock()
        self._next_wall = self._wall0
        # check the wall clock only every 50 ms of simulated time
        self._check_every_ns = 50_000_000
        self._next_check_ns = 0
        self._last_t_ns = 0
        self._drawn = False
        self.redraws = 0

    def update(self, t_ns: int) -> None:
        """Note the simulated time; redraw if enough wall time went by."""
        if not self.enabled or t_ns < self._next_check_ns:
            return
        self._next_check_ns = t_ns + self._check_every_ns
        self._last_t_ns = t_ns
        now = self._wall()
        if now < self._next_wall:
            return
        self._next_wall = now + self.min_interval_s
        self._draw(t_ns, now)

    def _draw(self, t_ns: int, now: float) -> None:
        t_s = t_ns * 1e-9
        frac = min(max(t_s / self.total_s, 0.0), 1.0) if self.total_s > 0 else 1.0
        filled = int(round(frac * BAR_WIDTH))
        wall = now - self._wall0
        rtf = f"x{t_s / wall:.2f} realtime" if wall > 0 else "x- realtime"
        line = (f"\r[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {t_s:7.1f}/{self.total_s:.1f} s"
                f" {frac * 100:5.1f} %  {rtf}")
        self.stream.write(line + "\x1b[K")  # erase what a longer previous line left
        self.stream.flush()
        self._drawn = True
        self.redraws += 1

    def close(self, t_ns: int | None = None) -> None:
        """Draw the final state and end the line (nothing when disabled)."""
        if not self.enabled:
            return
        self._draw(self._last_t_ns if t_ns is None else t_ns, self._wall())
        self.stream.write("\n")
        self.stream.flush()
