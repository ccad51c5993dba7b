"""One run of the pod: build through the board loader, schedule, inject, summarise."""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can

from boards.loader import build_sim
from boards.schema import BoardFileError
from firmware.runtime.scheduler import Scheduler
from firmware.scenario import Scenario, ScenarioError, builtin_names, load_scenario

WALL_FIELDS = ("wall_s", "realtime_factor")
WALL_NODE_FIELDS = ("tick_cost_us_p50", "tick_cost_us_p99", "load_pct")


class InputError(Exception):
    """Bad user input: reported as one line with exit status 2."""


def run_from_args(args: argparse.Namespace) -> int:
    if args.list_scenarios:
        for n in builtin_names():
            sc = load_scenario(n)
            print(f"{n:28s} {sc.description.strip().splitlines()[0] if sc.description else ''}")
        return 0
    if args.backend == "linux":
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
    try:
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
                 failed: list[str]) -> None:
        self.summary = summary
        self.can_log = can_log
        self.failed_expectations = failed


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

    def world_config(self) -> dict[str, Any]:
        """The scenario as plain data for the simulated world."""
        sc = self.scenario
        return {"track": sc.track.model_dump(), "pod": sc.pod.model_dump(),
                "profile": sc.profile.model_dump()}

    def run(self) -> RunResult:
        sc = self.scenario
        asm = build_sim(sc.seed, world_config=self.world_config(),
                        pacer=self._pacer() if self.realtime else None)
        self.asm = asm
        for node in asm.nodes:
            node.setup()
        sched = Scheduler(asm.clock, asm.nodes, cost_ns=time.perf_counter_ns)
        injector = FaultInjector(asm, sc)
        injector.schedule_all()
        t_end = int(round(sc.duration_s * 1e9))
        wall0 = time.perf_counter()
        sched.run_until(t_end)
        asm.clock.sleep_until(t_end)
        wall = time.perf_counter() - wall0
        summary = build_summary(sc, asm, wall, injector)
        failed = check_expectations(sc, summary, asm)
        for node in asm.nodes:
            if node.bus is not None:
                node.bus.shutdown()
        return RunResult(summary, list(asm.sim.can.log), failed)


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

    def _model(self, target: str) -> Any:
        m = self.asm.sim.models.get(target)
        if m is None:
            raise InputError(f"fault target {target!r}: no such device; devices: "
                             + ", ".join(sorted(self.asm.sim.models)))
        return m

    def _node(self, target: str) -> Any:
        n = self.nodes.get(target)
        if n is None:
            raise InputError(f"fault target {target!r}: no such node")
        return n

    def _action(self, kind: str, target: str, params: dict[str, Any]):
        if kind == "sensor_nack":
            m = self._model(target)
            return lambda: m.inject("nack", on=True)
        if kind == "sensor_dead":
            m = self._model(target)
            return lambda: m.inject("dead", on=True)
        if kind == "sensor_stuck":
            m = self._model(target)
            return lambda: m.inject("stuck")
        if kind == "heartbeat_loss":
            n = self._node(target)

            def stop_heartbeat() -> None:
                n.tasks = [t for t in n.tasks if t.name != "heartbeat"]
                self.asm.extras.setdefault("heartbeat_stopped", []).append(target)
            return stop_heartbeat
        if kind == "node_hang":
            n = self._node(target)
            return lambda: setattr(n, "hung", True)
        if kind == "can_frame_loss":
            net = self.asm.sim.can
            p = float(params.get("probability", 0.05))
            return lambda: setattr(net, "frame_loss_p", p)
        if kind == "can_bus_off":
            n = self._node(target)
            return lambda: setattr(n.bus, "bus_off", True)
        raise InputError(f"fault kind {kind!r} is not supported by this build yet")


def _percentile_fields(node: Any) -> dict[str, Any]:
    st = node.stats
    return {"ticks": st.ticks, "overruns": st.overruns,
            "tick_cost_us_p50": round(st.percentile_us(50), 2),
            "tick_cost_us_p99": round(st.percentile_us(99), 2)}


def build_summary(sc: Scenario, asm: Any, wall_s: float, injector: FaultInjector) -> dict[str, Any]:
    net = asm.sim.can
    nodes = {n.name: _percentile_fields(n) for n in asm.nodes}
    sensors: dict[str, Any] = {}
    for n in asm.nodes:
        sensors.update(n.sensor_health())
    rx_drops = {n.name: dict(n.rx.dropped) for n in asm.nodes if n.rx.dropped}
    summary: dict[str, Any] = {
        "scenario": sc.name,
        "seed": sc.seed,
        "duration_s": sc.duration_s,
        "wall_s": round(wall_s, 3),
        "realtime_factor": round(sc.duration_s / wall_s, 2) if wall_s > 0 else None,
        "can": {
            "frames": net.stats.frames,
            "bus_load_pct_max": round(net.stats.load_pct_max(), 3),
            "errors": net.stats.errors + net.stats.dropped + sum(n.tx_errors for n in asm.nodes),
            "bitrate": net.bitrate,
            "rx_dropped": rx_drops,
        },
        "nodes": nodes,
        "sensors": dict(sorted(sensors.items())),
        "faults": injector.records,
        "crashed": {n.name: n.crashed for n in asm.nodes if n.crashed},
    }
    for n in asm.nodes:
        extra = n.summary()
        if extra:
            summary.setdefault("node_detail", {})[n.name] = extra
    return summary


def check_expectations(sc: Scenario, summary: dict[str, Any], asm: Any) -> list[str]:
    e = sc.expect
    failed = []
    if e.no_node_crash and summary["crashed"]:
        failed.append(f"no_node_crash: crashed nodes {summary['crashed']}")
    if e.no_stale_samples:
        stale = {k: v["stale"] for k, v in summary["sensors"].items() if v["stale"]}
        if stale:
            failed.append(f"no_stale_samples: stale samples {stale}")
    if e.min_can_frames is not None and summary["can"]["frames"] < e.min_can_frames:
        failed.append(f"min_can_frames: {summary['can']['frames']} < {e.min_can_frames}")
    if e.frames_seen:
        ids = {m.arbitration_id for m in asm.sim.can.log}
        d = asm.nodes[0].dict
        missing = [name for name in e.frames_seen if d.message(name).frame_id not in ids]
        if missing:
            failed.append(f"frames_seen: never on the bus: {missing}")
    if e.max_bus_load_pct is not None and summary["can"]["bus_load_pct_max"] > e.max_bus_load_pct:
        failed.append(f"max_bus_load_pct: {summary['can']['bus_load_pct_max']} > "
                      f"{e.max_bus_load_pct}")
    em = summary.get("emergency", {}).get("triggered", False)
    if e.emergency is not None and bool(em) != e.emergency:
        failed.append(f"emergency: expected {e.emergency}, got {bool(em)}")
    if e.reason is not None and summary.get("emergency", {}).get("reason") != e.reason:
        failed.append(f"reason: expected {e.reason}, got "
                      f"{summary.get('emergency', {}).get('reason')}")
    if e.final_state is not None and summary.get("final_state") != e.final_state:
        failed.append(f"final_state: expected {e.final_state}, got {summary.get('final_state')}")
    for key, limit, field in (("max_detection_latency_s", e.max_detection_latency_s,
                               "detected_t_s"),
                              ("max_brake_latency_s", e.max_brake_latency_s, "brake_cmd_t_s")):
        if limit is None:
            continue
        for f in summary["faults"]:
            t = f.get(field)
            if t is None:
                failed.append(f"{key}: {f['kind']} on {f['target']} never reached {field}")
            elif t - f["injected_t_s"] > limit:
                failed.append(f"{key}: {f['kind']} took {t - f['injected_t_s']:.4f} s > {limit}")
    return failed


def write_run_dir(out: Path, result: RunResult) -> None:
    """Write into ``<out>.partial`` and rename at the end: never a half-written run dir."""
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    with can.BLFWriter(str(tmp / "can.blf")) as w:
        for m in result.can_log:
            w.on_message_received(m)
    (tmp / "summary.json").write_text(json.dumps(result.summary, indent=2, sort_keys=True) + "\n")
    if out.exists():
        out.rmdir()
    os.replace(tmp, out)


def print_summary(s: dict[str, Any], out: Path) -> None:
    print(f"scenario {s['scenario']}  seed {s['seed']}  simulated {s['duration_s']:.1f} s  "
          f"wall {s['wall_s']:.2f} s  realtime x{s['realtime_factor']}")
    c = s["can"]
    print(f"CAN  frames {c['frames']}  bus load max {c['bus_load_pct_max']:.1f} %  "
          f"errors {c['errors']}  ({c['bitrate'] // 1000} kbit/s)")
    print(f"{'node':8s} {'ticks':>7s} {'overruns':>8s} {'p50 us':>8s} {'p99 us':>8s}")
    for name, n in s["nodes"].items():
        print(f"{name:8s} {n['ticks']:7d} {n['overruns']:8d} {n['tick_cost_us_p50']:8.1f} "
              f"{n['tick_cost_us_p99']:8.1f}")
    if s.get("sensors"):
        print(f"{'sensor':24s} {'samples':>8s} {'errors':>7s} {'stale':>6s} {'resets':>6s}")
        for name, h in s["sensors"].items():
            print(f"{name:24s} {h['samples']:8d} {h['errors']:7d} {h['stale']:6d} {h['resets']:6d}")
    for key in ("final_state", "emergency", "estimation", "soc", "bms"):
        if key in s:
            print(f"{key}: {json.dumps(s[key])}")
    print(f"run directory: {out}")
