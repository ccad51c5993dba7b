"""Per-task and per-node cost statistics (cost measured by an injected cost meter)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class TaskStats:
    runs: int = 0
    cost_ns_total: int = 0
    cost_ns_max: int = 0
    over_budget: int = 0

    def add(self, cost_ns: int, budget_ns: int) -> None:
        self.runs += 1
        self.cost_ns_total += cost_ns
        if cost_ns > self.cost_ns_max:
            self.cost_ns_max = cost_ns
        if budget_ns and cost_ns > budget_ns:
            self.over_budget += 1


@dataclass
class NodeStats:
    ticks: int = 0
    overruns: int = 0
    tick_cost_ns: list[int] = field(default_factory=list)
    tasks: dict[str, TaskStats] = field(default_factory=dict)

    def percentile_us(self, q: float) -> float:
        if not self.tick_cost_ns:
            return 0.0
        return float(np.percentile(np.asarray(self.tick_cost_ns), q)) / 1000.0

    def load_pct(self, elapsed_ns: int) -> float:
        if elapsed_ns <= 0:
            return 0.0
        return 100.0 * sum(self.tick_cost_ns) / elapsed_ns
