"""One run of the pod: build through the board loader, schedule, inject, summarise."""

from __future__ import annotations

import argparse
import math
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can

from boards.loader import build_sim
from boards.schema import BoardFileError
from firmware.cli.progress import ProgressBar
from firmware.cli.rundir import write_run_dir
from firmware.cli.summary import (
    build_summary,
    check_expectations,
    node_report,
    print_summary,
)
from firmware.cli.telemetry import Telemetry
from firmware.runtime.scheduler import Scheduler
from firmware.scenario import Scenario, ScenarioError, builtin_names, load_scenario


class InputError(Exception):
    """Bad user input: reported as one line with exit status 2."""


def run_from_args(args: argparse.Namespace) -> int:
    if args.list_scenarios:
        for n in builtin_names():
            sc = load_scenario(n)
            print(f"{n:28s} {sc.description.strip().splitlines()[0] if sc.description else ''}")
        return 0
    if args.backend == "linux":
        if getattr(args, "can", None):
            raise InputError("--can is the sim backend's hybrid mode; a board's CAN port is "
                             "in its board file")
        if not args.board:
            raise InputError("--backend linux needs --board FILE")
        from firmware.cli.linux import run_linux

        return run_linux(args)
    if args.board:
        raise InputError("--board is for --backend linux; the sim backend runs all five boards")
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise InputError(str(exc)) from None
    if args.seed is not None:
        if not 0 <= args.seed <= 2**32 - 1:
            raise InputError(f"--seed {args.seed}: must be in 0..4294967295")
        scenario = scenario.model_copy(update={"seed": args.seed})
    if args.duration is not None:
        if not (args.duration > 0 and math.isfinite(args.duration) and args.duration <= 7200):
            raise InputError(f"--duration {args.duration}: must be in (0, 7200] seconds")
        scenario = scenario.model_copy(update={"duration_s": args.duration})
    out = Path(args.out) if args.out else Path("runs") / (
        datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ") + f"-{scenario.name}")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    if out.exists() and any(out.iterdir()):
        raise InputError(f"--out {out}: directory exists and is not empty")
    can_spec = getattr(args, "can", None)
    if can_spec and args.realtime:
        raise InputError("--realtime is for the all-in-one sim run, not with --can")
    try:
        if can_spec:
            from firmware.cli.hybrid import HybridRun

            plan = SimRun(scenario)
            result = HybridRun(scenario, can_spec, plan.node_params(), plan.world_config()).run()
        else:
            result = SimRun(scenario, realtime=args.realtime).run()
    except BoardFileError as exc:
        raise InputError(str(exc)) from None
    write_run_dir(out, result)
    if not args.quiet:
        print_summary(result.summary, out)
    failed = result.failed_expectations
    for line in failed:
        print(f"EXPECTATION FAILED: {line}")
    return 1 if failed else 0


class RunResult:
    def __init__(self, summary: dict[str, Any], can_log: list[can.Message],
                 failed: list[str], telemetry: Telemetry | None = None,
                 expect: dict[str, Any] | None = None) -> None:
        self.summary = summary
        self.can_log = can_log
        self.failed_expectations = failed
        self.telemetry = telemetry
        #: the scenario's expectations that were checked (for the report)
        self.expect = expect or {}


class SimRun:
    """The whole pod on the sim backend for one scenario."""

    def __init__(self, scenario: Scenario, realtime: bool = False) -> None:
        self.scenario = scenario
        self.realtime = realtime

    def _pacer(self):
        start = time.monotonic()

        def pace(t_ns: int) -> None:
            ahead = t_ns * 1e-9 - (time.monotonic() - start)
            if ahead > 0:
                time.sleep(ahead)

        return pace

    def node_params(self) -> dict[str, dict[str, Any]]:
        """What the nodes are told by the operator's run plan (as on the real pod, where the
        plan is loaded before a run): profile, track geometry, pod constants."""
        sc = self.scenario
        pr = sc.profile
        plan = {"accel_mps2": pr.accel_mps2, "top_speed_mps": pr.top_speed_mps,
                "brake_decel_mps2": pr.brake_decel_mps2}
        return {
            "vehicle": {**plan, "mass_kg": sc.pod.mass_kg,
                        "stop_target_m": sc.track.length_m - pr.stop_margin_m},
            "nav": {**plan, "wheel_radius_m": sc.pod.wheel_radius_m,
                    "strip_spacing_m": sc.track.strip_spacing_m,
                    "track_length_m": sc.track.length_m},
        }

    def world_config(self) -> dict[str, Any]:
        """The scenario as plain data for the simulated world."""
        sc = self.scenario
        return {"track": sc.track.model_dump(), "pod": sc.pod.model_dump(),
                "profile": sc.profile.model_dump(), "mass_kg": sc.pod.mass_kg,
                "launch_at_s": sc.profile.launch_at_s}

    def run(self) -> RunResult:
        sc = self.scenario
        asm = build_sim(sc.seed, world_config=self.world_config(),
                        node_params=self.node_params(),
                        pacer=self._pacer() if self.realtime else None)
        self.asm = asm
        for node in asm.nodes:
            node.setup()
        sched = Scheduler(asm.clock, asm.nodes, cost_ns=time.perf_counter_ns)
        injector = FaultInjector(asm, sc)
        injector.schedule_all()
        self.telemetry = Telemetry(asm)
        sched.on_tick.append(self.telemetry.sample)
        progress = ProgressBar(sc.duration_s)  # stderr, only in a terminal and on long runs
        if progress.enabled:
            sched.on_tick.append(progress.update)
        t_end = int(round(sc.duration_s * 1e9))
        wall0 = time.perf_counter()
        sched.run_until(t_end)
        asm.clock.sleep_until(t_end)
        wall = time.perf_counter() - wall0
        progress.close(t_end)
        summary = build_summary(sc, [node_report(n) for n in asm.nodes], asm.sim, wall,
                                injector.records, self.telemetry)
        failed = check_expectations(sc, summary, {m.arbitration_id for m in asm.sim.can.log},
                                    asm.nodes[0].dict)
        for node in asm.nodes:
            if node.bus is not None:
                node.bus.shutdown()
        return RunResult(summary, list(asm.sim.can.log), failed, self.telemetry,
                         expect=sc.expect.model_dump(exclude_none=True))


class FaultInjector:
    """Turns the scenario's fault list into scheduled actions on the sim pod or nodes."""

    def __init__(self, asm: Any, scenario: Scenario) -> None:
        self.asm = asm
        self.scenario = scenario
        self.records: list[dict[str, Any]] = []
        self.nodes = {n.name: n for n in asm.nodes}

    def schedule_all(self) -> None:
        for f in self.scenario.faults:
            action = self._action(f.kind, f.target, f.params)
            rec = {"kind": f.kind, "target": f.target, "injected_t_s": f.at_s,
                   "detected_t_s": None, "brake_cmd_t_s": None}
            self.records.append(rec)
            self.asm.sim.schedule(int(round(f.at_s * 1e9)), f.kind, f.target, f.params, action)

    def _node(self, target: str) -> Any:
        n = self.nodes.get(target)
        if n is None:
            raise InputError(f"fault target {target!r}: no such node; nodes: "
                             + ", ".join(sorted(self.nodes)))
        return n

    def _action(self, kind: str, target: str, params: dict[str, Any]):
        if kind == "heartbeat_loss":
            n = self._node(target)

            return lambda: setattr(n, "heartbeat_enabled", False)
        if kind == "node_hang":
            n = self._node(target)
            return lambda: setattr(n, "hung", True)
        try:
            return self.asm.sim.prepare_fault(kind, target, params)
        except ValueError as exc:
            raise InputError(f"fault {kind} on {target}: {exc}") from None


