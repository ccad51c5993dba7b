"""The one loop: every node's tasks in a fixed order per tick, on one injected clock.

On a board this runs the board's node(s) against the monotonic clock; in simulation all
five nodes share the lockstep clock. Costs are measured with an injected cost meter (the
CLI passes a performance counter); the firmware itself never reads a wall clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from firmware.runtime.node import Node
from firmware.runtime.stats import TaskStats
from hal.clock import Clock

#: longest per-node table of due tasks kept (in ticks); a longer cycle tests each task
_MAX_CYCLE = 10_000


class RateTableError(ValueError):
    pass


class Scheduler:
    def __init__(self, clock: Clock, nodes: list[Node],
                 cost_ns: Callable[[], int] | None = None) -> None:
        self.clock = clock
        self.nodes = nodes
        self.cost_ns = cost_ns or (lambda: 0)
        self.t0_ns = clock.now_ns()
        self._next: list[int] = []
        self._period: list[int] = []
        self._tick_index: list[int] = []
        self._every: list[list[int]] = []
        #: per node, per task: (every n ticks, function, its stats, budget in ns), built once
        self._plan: list[list[tuple[int, Callable[[int], None], TaskStats, int]]] = []
        self.on_tick: list[Callable[[int], None]] = []
        for node in nodes:
            period = 1_000_000_000 // node.tick_hz
            if period * node.tick_hz != 1_000_000_000:
                raise RateTableError(
                    f"{node.name}: tick {node.tick_hz} Hz is not a whole ns period")
            every = []
            for task in node.tasks:
                ratio = node.tick_hz / task.rate_hz
                if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
                    raise RateTableError(
                        f"{node.name}.{task.name}: {task.rate_hz} Hz does not divide the "
                        f"{node.tick_hz} Hz tick")
                every.append(int(round(ratio)))
                node.stats.tasks.setdefault(task.name, TaskStats())
            self._every.append(every)
            self._plan.append([(n, task.fn, node.stats.tasks[task.name],
                                int(task.budget_us * 1000))
                               for n, task in zip(every, node.tasks, strict=True)])
            self._period.append(period)
            self._next.append(self.t0_ns)
            self._tick_index.append(0)
        #: per node, the tasks due at each tick index modulo the cycle (the least common
        #: multiple of the task periods in ticks): the same tasks, in the same order, as
        #: testing ``k % every`` for every task, without the test for the ones not due
        self._cycle: list[int] = []
        self._due: list[list[list[tuple[Callable[[int], None], TaskStats, int]]]] = []
        for plan in self._plan:
            cycle = 1
            for every, _fn, _st, _b in plan:
                cycle = math.lcm(cycle, every)
            if cycle > _MAX_CYCLE:
                cycle = 0  # too long a table: test every task each tick instead
            self._cycle.append(cycle)
            self._due.append([[(fn, st, b) for every, fn, st, b in plan if k % every == 0]
                              for k in range(cycle)])

    def run_until(self, t_end_ns: int) -> None:
        while True:
            t = min(self._next)
            if t >= t_end_ns:
                break
            self.clock.sleep_until(t)
            for i, node in enumerate(self.nodes):
                if self._next[i] != t:
                    continue
                self._tick(i, node, t)
                self._next[i] = t + self._period[i]
                now = self.clock.now_ns()
                if now > self._next[i]:
                    # deadline missed (real clock only): skip to the next future deadline
                    node.stats.overruns += 1
                    missed = (now - self._next[i]) // self._period[i] + 1
                    self._next[i] += missed * self._period[i]
                    self._tick_index[i] += int(missed)
            for fn in self.on_tick:
                fn(t)

    def _tick(self, i: int, node: Node, t: int) -> None:
        k = self._tick_index[i]
        self._tick_index[i] = k + 1
        if node.hung or node.crashed:
            return  # a hung node does nothing: no heartbeat, no frames
        cycle = self._cycle[i]
        if cycle:
            due = self._due[i][k % cycle]
        else:
            due = [(fn, st, b) for every, fn, st, b in self._plan[i] if not k % every]
        cost_ns = self.cost_ns
        c0 = cost_ns()
        try:
            node.drain_rx(t)
            for fn, st, budget_ns in due:
                s0 = cost_ns()
                fn(t)
                # TaskStats.add, inline: this runs for every task of every tick
                cost = cost_ns() - s0
                st.runs += 1
                st.cost_ns_total += cost
                if cost > st.cost_ns_max:
                    st.cost_ns_max = cost
                if budget_ns and cost > budget_ns:
                    st.over_budget += 1
            node.flush_tx()
        except Exception as exc:  # noqa: BLE001 - a node bug must not take the other nodes down
            node.crashed = f"{type(exc).__name__}: {exc}"
            node.log.exception("%s crashed in tick %d", node.name, k)
        stats = node.stats
        stats.ticks += 1
        stats.tick_cost_ns.append(cost_ns() - c0)
