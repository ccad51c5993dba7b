"""The paper's ICC between adjacent cells, kept as a reported statistic.

ICC (after Li & Wang, Measurement 116 (2018) 402-411, and the system paper, arXiv:2012.09412):
every cell is paired with its neighbour and the last cell with the first (a ring), so each
cell sits in two pairs. For a pair (x1, x2) over a moving window of n samples, Fisher's
pooled-mean ICC is

    m = (1/2n) sum(x1 + x2),  R1 = x1 - m,  R2 = x2 - m
    ICC = 2 sum(R1 R2) / (sum(R1^2) + sum(R2^2))                       in [-1, 1]

Kept O(1) per sample with five running sums per pair (S1, S2, Q11, Q22, Q12; with T = S1+S2:
ICC = (2 Q12 - T^2/2n) / (Q11 + Q22 - T^2/2n)), on voltages minus a fixed reference (3.3 V)
to avoid cancellation, with an exact recompute from the window every ``recompute_every``
samples.

Why it decides nothing here: ICC = (Su - Sw) / (Su + Sw), Su the energy of the pair sum
around its mean and Sw that of the pair difference. A short's instant signature (4 mV at
1 ohm) is small against the tens of mV of common-mode excitation a pod run produces, so the
ICC falls only for hard shorts and only once a window has filled (seconds), and at rest
(no excitation) any normal offset drives it negative. The power node feeds it the voltages
with each cell's modelled deviation removed and reports its minimum; internal shorts are
decided by ``firmware.bms.short_detector`` (docs/cell_faults.md).
"""

from __future__ import annotations

import numpy as np


# ----------------------------------------------------------------------------- ICC maths
def _median(x: np.ndarray) -> float:
    """Median of a 1-D array by partial sort (np.median's overhead is ~20x this)."""
    n = x.size
    h = n // 2
    if n % 2:
        return float(np.partition(x, h)[h])
    part = np.partition(x, (h - 1, h))
    return 0.5 * float(part[h - 1] + part[h])


def icc_direct(x1: np.ndarray, x2: np.ndarray) -> float:
    """Fisher's pooled-mean ICC of two equally long series, straight from the definition."""
    a = np.asarray(x1, dtype=float)
    b = np.asarray(x2, dtype=float)
    n = a.size
    m = (a.sum() + b.sum()) / (2.0 * n)
    r1 = a - m
    r2 = b - m
    den = float(np.sum(r1 * r1) + np.sum(r2 * r2))
    return float("nan") if den <= 0.0 else 2.0 * float(np.sum(r1 * r2)) / den


class RingIcc:
    """Moving-window ICC of every ring pair (i, i+1 mod N), O(1) per sample.

    The five sums of pair p are ``s[p], s[p+1], q[p], q[p+1], c[p]`` (the per-cell sums are
    shared by the two pairs a cell belongs to)."""

    def __init__(
        self, n_cells: int, window: int, v_ref_v: float = 3.3, recompute_every: int = 0
    ) -> None:
        if n_cells < 2:
            raise ValueError("ICC needs at least two cells")
        if window < 2:
            raise ValueError("window must hold at least two samples")
        self.n_cells = int(n_cells)
        self.window = int(window)
        self.v_ref_v = float(v_ref_v)
        self.recompute_every = int(recompute_every) if recompute_every > 0 else self.window
        self._next = (np.arange(self.n_cells) + 1) % self.n_cells
        self._buf = np.zeros((self.window, self.n_cells))
        self._s = np.zeros(self.n_cells)
        self._q = np.zeros(self.n_cells)
        self._c = np.zeros(self.n_cells)
        self._pos = 0
        self.count = 0
        self._since_recompute = 0
        self.recomputes = 0

    def reset(self) -> None:
        self._buf[:] = 0.0
        self._s[:] = 0.0
        self._q[:] = 0.0
        self._c[:] = 0.0
        self._pos = 0
        self.count = 0
        self._since_recompute = 0

    @property
    def ready(self) -> bool:
        return self.count >= self.window

    def push(self, x_v: np.ndarray) -> None:
        """Add one sample of every cell (volts)."""
        y = np.asarray(x_v, dtype=float) - self.v_ref_v
        if self.count == self.window:
            old = self._buf[self._pos]
            self._s -= old
            self._q -= old * old
            self._c -= old * old[self._next]
        else:
            self.count += 1
        self._s += y
        self._q += y * y
        self._c += y * y[self._next]
        self._buf[self._pos] = y
        self._pos = (self._pos + 1) % self.window
        self._since_recompute += 1
        if self._since_recompute >= self.recompute_every:
            self.recompute()

    def recompute(self) -> None:
        """Exact sums from the window contents (stops floating-point drift)."""
        w = self._buf[: self.count] if self.count < self.window else self._buf
        self._s = w.sum(axis=0)
        self._q = (w * w).sum(axis=0)
        self._c = (w * w[:, self._next]).sum(axis=0)
        self._since_recompute = 0
        self.recomputes += 1

    def values(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(icc, common-mode variance, differential mean square) of every pair.

        The common-mode variance is that of the pair mean (x1+x2)/2 over the window; the
        differential term is mean((x1-x2)^2) (offset included)."""
        n = float(max(self.count, 1))
        nx = self._next
        t = self._s + self._s[nx]
        qq = self._q + self._q[nx]
        t2 = t * t / (2.0 * n)
        num = 2.0 * self._c - t2
        den = qq - t2
        icc = num / np.where(den > 1e-18, den, np.nan)  # NaN where undefined, no warning
        cm_var = np.maximum((qq + 2.0 * self._c - 2.0 * t2) / (4.0 * n), 0.0)
        diff_ms = np.maximum((qq - 2.0 * self._c) / n, 0.0)
        return icc, cm_var, diff_ms
