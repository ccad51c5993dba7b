"""The pack current over each conversion slot of a BQ76940 cycle.

The BQ769x0 converts each input of a group of five cells in its own 50 ms decimation
window, five windows making the 250 ms cycle, all groups in parallel (TI SLUSBK2, cell ADC
section); slot s = (VC input - 1) mod 5. A cell's reading is therefore the mean of its
voltage over its own window, and the IR drop in it is that of the mean current over that
window. ``CurrentHistory`` keeps the recent current samples (the Hall sensor polled at
100 Hz, each stamped with its sample time) and gives the mean over any window, reading the
samples as a piecewise-linear signal.

Times in ns (the runtime's clock), currents in A (+ = discharge).
"""

from __future__ import annotations

import numpy as np

#: one cell's decimation window and the whole cycle (SLUSBK2)
SLOT_NS = 50_000_000
SLOTS = 5
CYCLE_NS = SLOTS * SLOT_NS


def slot_of_input(vc_input: int) -> int:
    """Conversion slot (0..4) of a 1-based VC input."""
    return (int(vc_input) - 1) % SLOTS


class CurrentHistory:
    """A ring of (t_ns, current_a) samples, oldest first, and window means over it."""

    def __init__(self, capacity: int = 96) -> None:
        self.capacity = int(capacity)
        self._t = np.zeros(self.capacity, dtype=np.int64)
        self._i = np.zeros(self.capacity)
        self._n = 0
        self._pos = 0
        self.last_t_ns: int | None = None

    def add(self, t_ns: int, current_a: float) -> None:
        """A new sample; one that is not newer than the last is ignored (a repeat)."""
        if self.last_t_ns is not None and t_ns <= self.last_t_ns:
            return
        self._t[self._pos] = t_ns
        self._i[self._pos] = current_a
        self._pos = (self._pos + 1) % self.capacity
        self._n = min(self._n + 1, self.capacity)
        self.last_t_ns = t_ns

    def _ordered(self) -> tuple[np.ndarray, np.ndarray]:
        if self._n < self.capacity:
            return self._t[: self._n], self._i[: self._n]
        idx = (np.arange(self.capacity) + self._pos) % self.capacity
        return self._t[idx], self._i[idx]

    def covers(self, t0_ns: int) -> bool:
        """Whether the history reaches back to ``t0_ns``."""
        t, _ = self._ordered()
        return t.size > 0 and int(t[0]) <= t0_ns

    def max_jump_a(self, t_end_ns: int) -> float:
        """The largest change between consecutive samples over the cycle ending at
        ``t_end_ns`` (and the sample before it): when, between two samples, a jump
        happened is unknown, so a slot mean near it is uncertain by a share of it."""
        t, i = self._ordered()
        if t.size < 2:
            return 0.0
        sel = np.flatnonzero(t >= t_end_ns - CYCLE_NS)
        lo = max(int(sel[0]) - 1, 0) if sel.size else t.size - 2
        seg = i[lo:]
        return float(np.abs(np.diff(seg)).max()) if seg.size > 1 else 0.0

    def slot_means(self, t_end_ns: int, step_ns: int = 1_000_000) -> tuple[np.ndarray, float]:
        """Mean current over each of the five slots of the cycle ending at ``t_end_ns`` and
        over the whole cycle. Beyond the newest sample the current is held."""
        t, i = self._ordered()
        if t.size == 0:
            return np.zeros(SLOTS), 0.0
        t0 = t_end_ns - CYCLE_NS
        grid = t0 + (np.arange(CYCLE_NS // step_ns) + 0.5) * step_ns
        vals = np.interp(grid.astype(float), t.astype(float), i)
        per = vals.reshape(SLOTS, -1).mean(axis=1)
        return per, float(per.mean())
