"""The scenario's faults as scheduled actions on the simulated pod or on a node."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from harness.scenario import Scenario, bounded
from harness.types import InputError

#: the node-level faults: what the injector sets on a node, and to what
NODE_FAULTS = {"heartbeat_loss": ("heartbeat_enabled", False), "node_hang": ("hung", True)}
#: the node flags a fault may set (a hybrid node process accepts only these)
NODE_SETTABLE = frozenset(attr for attr, _v in NODE_FAULTS.values())


class FaultInjector:
    """Turns the scenario's fault list into scheduled actions: a node-level fault calls
    ``set_node(node, flag, value)`` when its time comes (in process: the node's runtime
    flag; hybrid: sent with the node's next tick); every other fault acts on the simulated
    pod (``sim.prepare_fault``). ``records`` holds one dict per fault for the summary."""

    def __init__(self, sim: Any, scenario: Scenario, node_names: list[str],
                 set_node: Callable[[str, str, bool], None]) -> None:
        self.sim = sim
        self.scenario = scenario
        self.node_names = list(node_names)
        self.set_node = set_node
        self.records: list[dict[str, Any]] = []

    def schedule_all(self) -> None:
        """Schedule every fault; a bad target or parameter is an ``InputError`` (before
        the first tick)."""
        for f in self.scenario.faults:
            params = f.params_dict
            action = self._action(f.kind, f.target, params)
            rec = {"kind": f.kind, "target": f.target, "injected_t_s": f.at_s,
                   "detected_t_s": None, "brake_cmd_t_s": None}
            self.records.append(rec)
            self.sim.schedule(int(round(f.at_s * 1e9)), f.kind, f.target, params, action)

    def _action(self, kind: str, target: str, params: dict[str, Any]) -> Callable[[], Any]:
        if kind in NODE_FAULTS:
            if target not in self.node_names:
                raise InputError(f"fault target {target!r}: no such node; nodes: "
                                 + ", ".join(sorted(self.node_names)))
            flag, value = NODE_FAULTS[kind]
            return lambda: self.set_node(target, flag, value)
        try:
            return self.sim.prepare_fault(kind, target, params)
        except ValueError as exc:
            raise InputError(bounded(f"fault {kind} on {target}: {exc}")) from None
