"""``hil-run --can INTERFACE:CHANNEL``: the hybrid run.

The host keeps the simulated world, device models and peers and drives the lockstep time;
each of the five nodes runs in its own process (multiprocessing, spawn) with its CAN on a
real python-can bus. Per tick the host advances the world, forwards the peers' frames to the
real bus, then tells each due node "tick at t" in the fixed node order and serves that
node's device calls until it answers "done"; the frames the node sent are then gatewayed
onto the simulated wire. The nodes' own CAN traffic never passes through the host: it goes
node to node through the kernel (SocketCAN) or python-can's multicast bus.

Not deterministic byte for byte (the real bus delivers frames when the kernel does), but the
physics, the device models and the firmware are the same code as ``--backend sim``. Faults
on the simulated CAN controllers (``can_bus_off``, ``can_babbler``, ``can_frame_loss``) are
refused: the nodes' controllers here are real.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware.runtime.topic_types import TOPICS
from firmware.runtime.topics import TopicFeed, Topics
from hal.errors import HalError
from harness.faults import NODE_SETTABLE, FaultInjector
from harness.scenario import Scenario
from harness.summary import (
    HybridSummary,
    build_summary,
    evaluate_expectations,
    failed_lines,
    mark_run_end,
    node_report,
)
from harness.telemetry import POSE_PERIOD_NS, estimation_errors, pose_columns
from harness.types import InputError, RunResult

log = logging.getLogger("hil-run.hybrid")

#: faults that act on a simulated CAN controller, which hybrid mode does not have
SIM_CAN_FAULTS = frozenset({"can_bus_off", "can_babbler", "can_frame_loss"})


class HybridError(Exception):
    """A node process failed to start or the real bus could not be opened."""


# --------------------------------------------------------------------------- node side


def node_process_main(spec: Any, conn: Any, can_spec: str, log_level: int) -> None:
    """Entry point of one node's process: build, then answer the host until "finish"."""
    import logging as _logging

    from boards.hybrid_build import build_hybrid_node
    from firmware.runtime.scheduler import Scheduler
    from hal.remote import RemoteLink

    _logging.basicConfig(level=log_level, format=f"%(levelname)s {spec.node}: %(message)s")
    try:
        node, clock = build_hybrid_node(spec, RemoteLink(conn), can_spec)
    except Exception as exc:  # noqa: BLE001 - reported to the host as one line
        conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    node.topics.check = True
    # what the host's telemetry reads: the declared topics, as they changed in each tick
    feed = TopicFeed(node.topics, TOPICS)
    sched = None
    try:
        while True:
            msg = conn.recv()
            if msg[0] == "setup":
                clock.sleep_until(msg[1])
                node.setup()
                sched = Scheduler(clock, [node], cost_ns=time.perf_counter_ns)
                conn.send(("ready", node.tick_hz))
            elif msg[0] == "tick":
                for attr, value in msg[2]:
                    if attr in NODE_SETTABLE:
                        setattr(node, attr, value)
                assert sched is not None
                sched.run_until(msg[1] + 1)  # exactly the tick due at msg[1]
                conn.send(("done", feed.take()))
            elif msg[0] == "finish":
                conn.send(("report", node_report(node)))
                return
    except (EOFError, BrokenPipeError):
        return  # the host went away: nothing left to report to
    finally:
        if node.bus is not None:
            node.bus.shutdown()


# --------------------------------------------------------------------------- host side


@dataclass
class NodeProcess:
    name: str
    proc: Any
    conn: Any
    period_ns: int = 0
    next_ns: int = 0
    crashed: str | None = None
    pending: list[tuple[str, Any]] | None = None
    io_calls: int = 0


class HybridRun:
    """One scenario with the nodes in their own processes on a real CAN bus."""

    def __init__(self, scenario: Scenario, can_spec: str, node_params: dict[str, Any],
                 world_config: dict[str, Any], reply_timeout_s: float = 300.0,
                 should_stop: Any = None, board_dir: Path | None = None) -> None:
        #: polled after every lockstep tick (SIGINT/SIGTERM): true ends the run there
        self.should_stop = should_stop
        self.t_stop_ns: int | None = None
        self.scenario = scenario
        self.can_spec = can_spec
        self.node_params = node_params
        self.world_config = world_config
        self.reply_timeout_s = reply_timeout_s
        #: the board files (``hil-run --boards DIR``); None: the packaged ones
        self.board_dir = board_dir

    def run(self) -> Any:
        from boards.hybrid_build import build_hybrid_host

        sc = self.scenario
        refused = sorted({f.kind for f in sc.faults} & SIM_CAN_FAULTS)
        if refused:
            raise InputError(f"faults {', '.join(refused)} act on simulated CAN controllers; "
                             f"with --can {self.can_spec} the nodes' controllers are real")
        try:
            host = build_hybrid_host(sc.seed, self.world_config, self.node_params,
                                     board_dir=self.board_dir)
            gateway = host.open_gateway(self.can_spec)
        except (OSError, ValueError, HalError) as exc:
            raise InputError(f"--can {self.can_spec}: {exc}") from None
        procs: list[NodeProcess] = []
        try:
            ctx = mp.get_context("spawn")
            level = logging.getLogger().getEffectiveLevel()
            for spec in host.specs:
                parent, child = ctx.Pipe()
                p = ctx.Process(target=node_process_main, name=f"pod-{spec.node}",
                                args=(spec, child, self.can_spec, level), daemon=True)
                p.start()
                child.close()
                procs.append(NodeProcess(spec.node, p, parent))
            by_name = {n.name: n for n in procs}

            def set_node(name: str, flag: str, value: bool) -> None:
                """Delivered with the node's next tick (``NODE_SETTABLE``)."""
                np_ = by_name[name]
                np_.pending = [*(np_.pending or []), (flag, value)]

            injector = FaultInjector(host.pod, sc, list(by_name), set_node)
            injector.schedule_all()
            for n in procs:
                reply = self._exchange(host, n, ("setup", 0))
                if reply is None or reply[0] != "ready":
                    why = n.crashed or (reply[1] if reply else "no reply")
                    raise HybridError(f"node {n.name} did not start: {why}")
                n.period_ns = 1_000_000_000 // int(reply[1])
            telemetry = HybridTelemetry(host.pod, [n.name for n in procs])
            t_end = int(round(sc.duration_s * 1e9))
            wall0 = time.perf_counter()
            self._lockstep(host, gateway, procs, telemetry, t_end)
            wall = time.perf_counter() - wall0
            reports = [self._finish(host, n) for n in procs]
        except HybridError as exc:
            raise InputError(str(exc)) from None
        finally:
            for n in procs:
                if n.proc.is_alive():
                    n.proc.join(timeout=5)
                if n.proc.is_alive():
                    n.proc.terminate()
            gateway.shutdown()
        summary = build_summary(sc, reports, host.pod, wall, injector.records, telemetry)
        summary.hybrid = HybridSummary(can=self.can_spec,
                                       gateway_frames_to_sim=gateway.to_sim,
                                       gateway_frames_to_real=gateway.to_real,
                                       gateway_errors=gateway.real_errors,
                                       device_calls={n.name: n.io_calls for n in procs})
        stopped_by = getattr(self.should_stop, "by", None) if self.t_stop_ns is not None \
            else None
        mark_run_end(summary, t_end if self.t_stop_ns is None else self.t_stop_ns, stopped_by,
                     wall)
        results = evaluate_expectations(sc, summary,
                                        {m.arbitration_id for m in host.pod.can.log},
                                        host.dictionary)
        return RunResult(summary, list(host.pod.can.log), failed_lines(results), None,
                         expect=sc.expect.model_dump(exclude_none=True), expectations=results,
                         scenario=sc)

    def _lockstep(self, host: Any, gateway: Any, procs: list[NodeProcess],
                  telemetry: HybridTelemetry, t_end: int) -> None:
        clock = host.pod.clock
        while True:
            live = [n for n in procs if n.crashed is None]
            t = min((n.next_ns for n in live), default=t_end)
            if t >= t_end:
                break
            clock.sleep_until(t)
            gateway.pump_sim_to_real()
            for n in live:
                if n.next_ns != t:
                    continue
                cmds, n.pending = n.pending or [], None
                reply = self._exchange(host, n, ("tick", t, cmds))
                n.next_ns = t + n.period_ns
                if reply is not None and reply[0] == "done":
                    TopicFeed.apply(telemetry.mirrors[n.name].topics, reply[1])
                gateway.pump_real_to_sim()
            telemetry.sample(t)
            if self.should_stop is not None and self.should_stop():
                self.t_stop_ns = t
                return
        clock.sleep_until(t_end)

    def _exchange(self, host: Any, n: NodeProcess, msg: tuple[Any, ...]) -> tuple[Any, ...] | None:
        """Send ``msg``; serve the node's device calls until its answer. A node that dies
        or stops answering is marked crashed (the others go on, as on the pod)."""
        from hal.remote import serve_request

        try:
            n.conn.send(msg)
            while True:
                if not n.conn.poll(self.reply_timeout_s):
                    n.crashed = f"no answer within {self.reply_timeout_s:.0f} s"
                    return None
                req = n.conn.recv()
                if req[0] != "io":
                    if req[0] == "failed":
                        n.crashed = req[1]
                    return req
                n.io_calls += 1
                n.conn.send(serve_request(host.handles, req))
        except (EOFError, BrokenPipeError, ConnectionResetError, OSError):
            n.crashed = f"process exited (code {n.proc.exitcode})"
            log.warning("node %s: %s", n.name, n.crashed)
            return None

    def _finish(self, host: Any, n: NodeProcess) -> dict[str, Any]:
        reply = self._exchange(host, n, ("finish",)) if n.crashed is None else None
        if reply is not None and reply[0] == "report":
            return reply[1]
        return {"name": n.name, "timing": {"ticks": 0, "overruns": 0, "tick_cost_us_p50": 0.0,
                                           "tick_cost_us_p99": 0.0},
                "sensors": {}, "rx_dropped": {}, "tx_errors": 0,
                "crashed": n.crashed or "no report", "detail": {}, "fault_events": []}


@dataclass
class NodeMirror:
    """The host's copy of one node process's declared topics (what ``pose_columns`` and
    the other telemetry readers take: a name and ``topics``)."""

    name: str
    topics: Topics


class HybridTelemetry:
    """Truth against the nav node's estimates every 10 ms, the hybrid run's telemetry: the
    estimates and the vehicle state are read from the mirrors of the node processes'
    topics (``TopicFeed``: shipped with each tick answer), as ``Telemetry`` reads them from
    the nodes in process."""

    def __init__(self, pod: Any, node_names: list[str]) -> None:
        self.pod = pod
        self.mirrors = {name: NodeMirror(name, Topics(check=True)) for name in node_names}
        self.rows: list[tuple[float, ...]] = []
        self._next = 0

    def sample(self, t_ns: int) -> None:
        if t_ns < self._next:
            return
        self._next = t_ns + POSE_PERIOD_NS
        p = self.pod.world.pod
        self.rows.append((t_ns * 1e-9, p.position_m, p.velocity_mps, p.accel_mps2,
                          *pose_columns(self.mirrors.get("nav"), self.mirrors.get("vehicle"))))

    def estimation(self) -> dict[str, Any]:
        return estimation_errors(self.rows)

    def soc(self) -> dict[str, float]:
        return {}  # SOC truth against the estimate: the in-process telemetry's (cells.npz)
