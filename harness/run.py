"""One run of the pod: build through the board loader, schedule, inject, summarise.

The run directory is opened (``<out>.partial``) before the first tick and streamed into
(``harness.rundir``). SIGINT and SIGTERM stop the run at a tick boundary: everything so
far is written, summary.json says ``completed: false`` and ``stopped_by``, and the exit
status is 130 or 143. Exit statuses: ``harness.cli.EXIT_*``.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import textwrap
import time
import traceback
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from boards.loader import build_sim
from boards.schema import BoardFileError
from firmware.runtime.scheduler import Scheduler
from harness import provenance
from harness.faults import FaultInjector
from harness.progress import ProgressBar
from harness.rundir import RunDir, RunDirError
from harness.scenario import Scenario, ScenarioError, bounded, builtin_names, load_scenario
from harness.summary import (
    Expectation,
    build_summary,
    evaluate_expectations,
    failed_lines,
    mark_run_end,
    node_report,
    print_summary,
)
from harness.telemetry import Telemetry
from harness.types import InputError, InternalError, RunPlan, RunResult

__all__ = ["FaultInjector", "InputError", "InternalError", "RunResult", "SimRun",
           "StopRequest", "run_from_args", "write_junit"]

EXIT_SIGNAL = {"SIGINT": 130, "SIGTERM": 143}


class StopRequest:
    """SIGINT / SIGTERM while a run goes: remembered here, acted on at the next tick
    boundary (the handler itself does nothing else, so no tick is ever cut in half). A
    signal that the parent process set to be ignored (``cmd &`` in a script ignores SIGINT)
    stays ignored, as POSIX shells expect."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.by: str | None = None
        self._previous: dict[int, Any] = {}

    def _on_signal(self, signum: int, _frame: Any) -> None:
        if self.by is None:
            self.by = signal.Signals(signum).name

    def __enter__(self) -> StopRequest:
        for sig in self.SIGNALS:
            try:
                if signal.getsignal(sig) is signal.SIG_IGN:
                    continue
                self._previous[sig] = signal.signal(sig, self._on_signal)
            except ValueError:  # not the main thread: no signal handling
                pass
        return self

    def __exit__(self, *_exc: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def __call__(self) -> bool:
        return self.by is not None


class _StopLoop(BaseException):
    """Raised from the tick hook to leave the scheduler at a tick boundary (a BaseException,
    so the scheduler's per-node ``except Exception`` never takes it for a node crash)."""


def _resolve_scenario(args: argparse.Namespace) -> Scenario:
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise InputError(str(exc)) from None
    if args.seed is not None and not 0 <= args.seed <= 2**32 - 1:
        raise InputError(f"--seed {args.seed}: must be in 0..4294967295")
    if args.duration is not None and not (
            args.duration > 0 and math.isfinite(args.duration) and args.duration <= 7200):
        raise InputError(f"--duration {args.duration}: must be in (0, 7200] seconds")
    if args.seed is not None or args.duration is not None:
        try:
            scenario = scenario.with_overrides(seed=args.seed, duration_s=args.duration)
        except ScenarioError as exc:
            raise InputError(f"with --seed/--duration: {exc}") from None
    return scenario


def _check_junit(path: str | None) -> Path | None:
    if not path:
        return None
    p = Path(path)
    if p.is_dir():
        raise InputError(f"--junit {p}: is a directory")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"--junit {p}: no directory {parent}")
    if not os.access(parent, os.W_OK):
        raise InputError(f"--junit {p}: {parent} is not writable")
    return p


def _check_boards_dir(args: argparse.Namespace) -> Path | None:
    """``--boards DIR``: a directory holding the pod's board files (checked as they load)."""
    value = getattr(args, "boards", None)
    if value is None:
        return None
    d = Path(value)
    if not d.is_dir():
        raise InputError(f"--boards {d}: no such directory")
    return d


def run_from_args(args: argparse.Namespace, argv: list[str] | None = None) -> int:
    if args.list_scenarios:
        for n in builtin_names():
            sc = load_scenario(n)
            first = sc.description.strip().split(". ")[0].rstrip(".") if sc.description else ""
            print(f"{n:24s} {sc.duration_s:4.0f} s  {textwrap.shorten(first, 90)}")
        return 0
    board_dir = _check_boards_dir(args)
    if args.backend == "linux":
        if getattr(args, "can", None):
            raise InputError("--can is the sim backend's hybrid mode; a board's CAN port is "
                             "in its board file")
        if board_dir is not None:
            raise InputError("--boards is for the sim backend; --backend linux runs the one "
                             "board file --board names")
        if not args.board:
            raise InputError("--backend linux needs --board FILE")
        from boards.main import BoardInputError, run_linux

        try:
            return run_linux(args)
        except BoardInputError as exc:
            raise InputError(str(exc)) from None
    if args.board:
        raise InputError("--board is for --backend linux; the sim backend runs all five boards")
    scenario = _resolve_scenario(args)
    junit = _check_junit(getattr(args, "junit", None))
    can_spec = getattr(args, "can", None)
    if can_spec and args.realtime:
        raise InputError("--realtime is for the all-in-one sim run, not with --can")
    out = Path(args.out) if args.out else Path("runs") / (
        datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ") + f"-{scenario.name}")
    try:
        rd = RunDir.create(out)
    except RunDirError as exc:
        raise InputError(str(exc)) from None
    try:
        sha = rd.write_scenario(scenario)
        prov = provenance.collect(list(sys.argv[1:] if argv is None else argv),
                                  rd.started_epoch, "scenario.yaml", sha)
    except OSError as exc:
        rd.discard()
        raise InputError(f"--out {out}: cannot write: {exc.strerror or exc}") from None
    with StopRequest() as stop:
        try:
            if can_spec:
                from harness.hybrid import HybridRun

                plan = RunPlan.from_scenario(scenario)
                result = HybridRun(scenario, can_spec, plan.node_params, plan.world_config,
                                   should_stop=stop, board_dir=board_dir).run()
                rd.open_streams(None)
                rd.add_frames(result.can_log)
            else:
                result = SimRun(scenario, realtime=args.realtime, rundir=rd, stop=stop,
                                board_dir=board_dir).run()
        except (InputError, BoardFileError) as exc:
            rd.discard()  # refused before the first tick: nothing is left on disk
            raise InputError(str(exc)) from None
        except Exception as exc:  # noqa: BLE001 - a tool failure: exit 3, never a bare traceback
            where = rd.write_error(traceback.format_exc())
            line = bounded(f"{type(exc).__name__}: {exc}", 300)
            rd.finish({"scenario": scenario.name, "seed": scenario.seed, "completed": False,
                       "stopped_by": "internal_error", "error": line, "provenance": prov,
                       "can_sha256": rd.can_sha256, "can": {"frames": rd.frames}}, None,
                      best_effort=True)
            if junit is not None:
                write_junit(junit, scenario.name, [], prov, error=line)
            raise InternalError(line, where) from None
    summary = result.run_summary
    summary.provenance = prov
    summary.can_sha256 = rd.can_sha256
    summary.expectations = [Expectation.model_validate(e) for e in result.expectations]
    rd.finish(summary.dump(), result)
    if junit is not None:
        write_junit(junit, scenario.name, result.expectations, prov,
                    error=None if summary.completed else
                    f"stopped by {summary.stopped_by} at {summary.stopped_at_s} s",
                    wall_s=summary.wall_s)
    if not args.quiet:
        print_summary(summary, out)
    for line in result.failed_expectations:
        print(f"EXPECTATION FAILED: {line}")
    if not summary.completed:
        print(f"hil-run: stopped by {summary.stopped_by} at {summary.stopped_at_s} s "
              f"of simulated time; what ran is in {out}", file=sys.stderr)
        return EXIT_SIGNAL.get(summary.stopped_by or "", 3)
    return 1 if result.failed_expectations else 0


def write_junit(path: Path, scenario: str, expectations: list[dict[str, Any]],
                prov: dict[str, Any], error: str | None = None,
                wall_s: float | None = None) -> None:
    """JUnit XML for CI dashboards: one test case per expectation, plus ``run_completed``
    (an error when the run was stopped or the tool failed)."""
    import xml.etree.ElementTree as ET

    failures = sum(1 for e in expectations if not e["pass"])
    suite = ET.Element("testsuite", name=f"hil-run.{scenario}",
                       tests=str(len(expectations) + 1), failures=str(failures),
                       errors=str(int(error is not None)), skipped="0",
                       time=f"{wall_s or 0:.3f}", timestamp=str(prov.get("started_utc")))
    props = ET.SubElement(suite, "properties")
    for key in ("git_commit", "git_dirty", "package_version", "command_line",
                "scenario_sha256"):
        ET.SubElement(props, "property", name=key, value=str(prov.get(key)))
    case = ET.SubElement(suite, "testcase", classname=f"hil-run.{scenario}",
                         name="run_completed", time="0")
    if error is not None:
        ET.SubElement(case, "error", message=error, type="stopped").text = error
    for e in expectations:
        case = ET.SubElement(suite, "testcase", classname=f"hil-run.{scenario}",
                             name=e["key"], time="0")
        if not e["pass"]:
            msg = f"expected {e['expected']!r}, got {e['got']!r}"
            ET.SubElement(case, "failure", message=msg, type="expectation").text = e["detail"]
    root = ET.Element("testsuites")
    root.append(suite)
    ET.indent(root)
    tmp = path.with_name(path.name + ".tmp")
    ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
    tmp.replace(path)


class SimRun:
    """The whole pod on the sim backend for one scenario.

    With ``rundir`` the CAN log and telemetry stream into it as the run goes; without, the
    frames are kept in memory (``RunResult.can_log``: tests, sweeps, benchmarks). ``stop``
    is polled after every tick: when it returns true the run ends at that tick boundary."""

    def __init__(self, scenario: Scenario, realtime: bool = False,
                 rundir: RunDir | None = None, stop: Any = None,
                 board_dir: Path | None = None) -> None:
        self.scenario = scenario
        self.realtime = realtime
        self.rundir = rundir
        self.stop = stop
        #: the board files (``hil-run --boards DIR``); None: the packaged ones
        self.board_dir = board_dir

    def _pacer(self):
        start: list[float] = []

        def pace(t_ns: int) -> None:
            if not start:  # the first tick starts the pacing (not the build before it)
                start.append(time.monotonic() - t_ns * 1e-9)
            ahead = t_ns * 1e-9 - (time.monotonic() - start[0])
            if ahead > 0:
                time.sleep(ahead)

        return pace

    def node_params(self) -> dict[str, dict[str, Any]]:
        """What the nodes are told by the operator's run plan (``RunPlan``)."""
        return RunPlan.from_scenario(self.scenario).node_params

    def world_config(self) -> dict[str, Any]:
        """The scenario as plain data for the simulated world (``RunPlan``)."""
        return RunPlan.from_scenario(self.scenario).world_config

    def run(self) -> RunResult:
        sc = self.scenario
        plan = RunPlan.from_scenario(sc)
        asm = build_sim(sc.seed, world_config=plan.world_config,
                        node_params=plan.node_params,
                        pacer=self._pacer() if self.realtime else None,
                        board_dir=self.board_dir)
        self.asm = asm
        nodes = {n.name: n for n in asm.nodes}
        for node in asm.nodes:
            node.topics.check = True  # every declared topic's type, on every publish
            node.setup()
        sched = Scheduler(asm.clock, asm.nodes, cost_ns=time.perf_counter_ns)

        def set_node(name: str, flag: str, value: bool) -> None:
            setattr(nodes[name], flag, value)  # the runtime's own fault flags (faults.py)

        injector = FaultInjector(asm.sim, sc, list(nodes), set_node)
        injector.schedule_all()  # a bad target: InputError, before the first tick
        self.telemetry = Telemetry(asm)
        sched.on_tick.append(self.telemetry.sample)
        rd = self.rundir
        wire_log = asm.sim.can.log
        if rd is not None:
            rd.open_streams(self.telemetry)
            sched.on_tick.append(lambda t: rd.tick(t, wire_log))
        progress = ProgressBar(sc.duration_s)  # stderr, only in a terminal and on long runs
        if progress.enabled:
            sched.on_tick.append(progress.update)
        last_tick = [0]
        stop = self.stop
        if stop is not None:
            def check_stop(t: int) -> None:
                last_tick[0] = t
                if stop():
                    raise _StopLoop
            sched.on_tick.append(check_stop)
        t_end = int(round(sc.duration_s * 1e9))
        wall0 = time.perf_counter()
        stopped_by = None
        try:
            sched.run_until(t_end)
            asm.clock.sleep_until(t_end)
            t_stop = t_end
        except _StopLoop:
            stopped_by = stop.by if hasattr(stop, "by") else "stop"
            t_stop = last_tick[0]
        except Exception:
            if rd is not None:
                rd.drain(wire_log)  # the frames up to the failure belong in the log
            raise
        wall = time.perf_counter() - wall0
        progress.close(t_stop)
        if rd is not None:
            rd.drain(wire_log)
        summary = build_summary(sc, [node_report(n) for n in asm.nodes], asm.sim, wall,
                                injector.records, self.telemetry)
        mark_run_end(summary, t_stop, stopped_by, wall)
        counts = rd.frame_ids if rd is not None else Counter(m.arbitration_id for m in wire_log)
        results = evaluate_expectations(sc, summary, set(counts), asm.nodes[0].dict)
        for node in asm.nodes:
            if node.bus is not None:
                node.bus.shutdown()
        return RunResult(summary, [] if rd is not None else list(wire_log),
                         failed_lines(results), self.telemetry,
                         expect=sc.expect.model_dump(exclude_none=True),
                         expectations=results, scenario=sc, frame_counts=counts)
