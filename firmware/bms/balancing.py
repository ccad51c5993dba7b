"""Passive (bleed-resistor) balancing policy for BQ769x0-monitored packs.

Which cells bleed, per call:

* only while the pack rests or charges (|I| small, or I < 0), unless configured otherwise;
* only cells above the pack minimum by more than ``start_delta`` (a selected cell keeps
  bleeding until it is within ``stop_delta`` of the minimum: hysteresis, no chatter);
* never a cell at or above ``max_temp_c`` (or with an unknown temperature);
* never two adjacent cells of the same balancing group at once (BQ769x0: 5 cells per
  CELLBALx register; adjacent bleeding inside a group is not allowed), at most
  ``max_per_group`` per group, highest excess first.

Groups are index arrays into the pack; ``make_groups`` builds them from ``cells_per_group``
and optional group start indices, because a 108-cell pack on several BQ76940s does not
split into whole groups of 5 and the split is set by the board.

The basis is whatever the caller passes: cell voltages (V, the default thresholds) or SOC
fractions (use ``BalancingConfig.for_soc()``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BalancingConfig:
    """Thresholds in the unit of the values passed to ``select`` (V by default)."""

    start_delta: float = 0.010
    stop_delta: float = 0.004
    max_temp_c: float = 50.0
    max_per_group: int = 2
    #: pack current below this magnitude counts as rest (A, + = discharge)
    rest_current_a: float = 2.0
    balance_while_charging: bool = True
    balance_while_discharging: bool = False

    @classmethod
    def for_soc(
        cls, start_delta: float = 0.02, stop_delta: float = 0.01, **kw: object
    ) -> BalancingConfig:
        """Thresholds as SOC fractions instead of volts."""
        return cls(start_delta=start_delta, stop_delta=stop_delta, **kw)  # type: ignore[arg-type]


def make_groups(
    n_cells: int, cells_per_group: int = 5, group_starts: Sequence[int] | None = None
) -> list[np.ndarray]:
    """Balancing groups as index arrays.

    Without ``group_starts`` the cells are cut into consecutive groups of
    ``cells_per_group`` (the last one may be shorter). With it, group g spans
    ``group_starts[g]`` up to the next start (or the end); every group must hold between
    1 and ``cells_per_group`` cells."""
    if cells_per_group < 1:
        raise ValueError("cells_per_group must be at least 1")
    if group_starts is None:
        starts = list(range(0, n_cells, cells_per_group))
    else:
        starts = [int(s) for s in group_starts]
        if not starts or starts[0] != 0 or np.any(np.diff(starts) <= 0):
            raise ValueError("group_starts must begin at 0 and increase")
        if starts[-1] >= n_cells:
            raise ValueError("a group starts beyond the last cell")
    ends = starts[1:] + [n_cells]
    groups = [np.arange(a, b) for a, b in zip(starts, ends, strict=True)]
    for g in groups:
        if len(g) > cells_per_group:
            raise ValueError(f"group at cell {g[0]} has {len(g)} cells > {cells_per_group}")
    return groups


class BalancingPolicy:
    """Stateful (hysteresis) selection of the cells to bleed."""

    def __init__(
        self,
        n_cells: int,
        config: BalancingConfig | None = None,
        groups: Sequence[np.ndarray] | None = None,
    ) -> None:
        self.n_cells = int(n_cells)
        self.config = config if config is not None else BalancingConfig()
        self.groups = list(groups) if groups is not None else make_groups(self.n_cells)
        seen = np.concatenate(self.groups) if self.groups else np.array([], dtype=int)
        if len(np.unique(seen)) != len(seen) or np.any((seen < 0) | (seen >= self.n_cells)):
            raise ValueError("groups must be disjoint index arrays inside the pack")
        self._mask = np.zeros(self.n_cells, dtype=bool)

    @property
    def mask(self) -> np.ndarray:
        """The last selection."""
        return self._mask.copy()

    def allowed(self, current_a: float) -> bool:
        """Whether the pack state permits balancing at all."""
        cfg = self.config
        if abs(current_a) < cfg.rest_current_a:
            return True
        if current_a < 0.0:
            return cfg.balance_while_charging
        return cfg.balance_while_discharging

    def reset(self) -> None:
        self._mask[:] = False

    def select(
        self,
        values: np.ndarray,
        temperatures_c: np.ndarray | float,
        current_a: float,
        exclude: np.ndarray | None = None,
    ) -> np.ndarray:
        """Boolean mask of the cells to bleed now.

        ``values``: per-cell voltages (V) or SOCs, matching the config thresholds;
        ``temperatures_c``: per-cell temperatures, or one value for the whole pack (NaN
        counts as too hot); ``current_a``: pack current (A, + = discharge); ``exclude``:
        cells under suspicion (a cell-fault detector's), which are neither bled nor the
        level the others are bled down to: a cell dropping because it drains into an
        internal short must not pull its healthy neighbours after it."""
        cfg = self.config
        v = np.asarray(values, dtype=float)
        if v.shape != (self.n_cells,):
            raise ValueError(f"expected {self.n_cells} values, got shape {v.shape}")
        temps = np.broadcast_to(np.asarray(temperatures_c, dtype=float), v.shape)
        mask = np.zeros(self.n_cells, dtype=bool)
        keep = np.ones(self.n_cells, dtype=bool) if exclude is None else ~np.asarray(
            exclude, dtype=bool)
        if not self.allowed(current_a) or not np.all(np.isfinite(v)) or not keep.any():
            self._mask = mask
            return mask.copy()
        excess = v - float(np.min(v[keep]))
        cool = temps < cfg.max_temp_c  # NaN compares False: unknown is not cool
        wanted = ((excess > cfg.start_delta) | (self._mask & (excess > cfg.stop_delta))) & cool
        wanted &= keep
        for g in self.groups:
            pos = np.flatnonzero(wanted[g])  # positions inside the group
            if pos.size == 0:
                continue
            picked: list[int] = []
            for p in pos[np.argsort(-excess[g[pos]], kind="stable")]:
                if len(picked) >= cfg.max_per_group:
                    break
                if any(abs(int(p) - q) == 1 for q in picked):
                    continue  # neighbours inside one group never bleed together
                picked.append(int(p))
            mask[g[picked]] = True
        self._mask = mask
        return mask.copy()
