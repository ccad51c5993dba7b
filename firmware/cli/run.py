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
                 failed: list[str], telemetry: Telemetry | None = None) -> None:
        self.summary = summary
        self.can_log = can_log
        self.failed_expectations = failed
        self.telemetry = telemetry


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
        t_end = int(round(sc.duration_s * 1e9))
        wall0 = time.perf_counter()
        sched.run_until(t_end)
        asm.clock.sleep_until(t_end)
        wall = time.perf_counter() - wall0
        summary = build_summary(sc, asm, wall, injector, self.telemetry)
        failed = check_expectations(sc, summary, asm)
        for node in asm.nodes:
            if node.bus is not None:
                node.bus.shutdown()
        return RunResult(summary, list(asm.sim.can.log), failed, self.telemetry)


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


class Telemetry:
    """Truth against estimates, sampled every 10 ms of simulated time (the CLI sees both)."""

    FIELDS = ("t_s", "x_true_m", "v_true_mps", "a_true_mps2", "x_est_m", "v_est_mps",
              "a_est_mps2", "x_paper_m", "v_paper_mps", "a_paper_mps2", "state")

    def __init__(self, asm: Any) -> None:
        self.asm = asm
        self.nodes = {n.name: n for n in asm.nodes}
        self.rows: list[tuple[float, ...]] = []
        self._next = 0
        self._next_soc = 0
        self.soc_sq_sum = 0.0
        self.soc_n = 0
        self.soc_max_err = 0.0

    def _sample_soc(self, t_ns: int) -> None:
        if t_ns < self._next_soc:
            return
        self._next_soc = t_ns + 1_000_000_000
        power = self.nodes.get("power")
        pack = self.asm.sim.world.parts.get("pack_hv")
        if power is None or pack is None or not getattr(power, "soc_initialised", False):
            return
        import numpy as np

        err = (np.asarray(power.soc_filter.soc) - pack.pack.true_soc()) * 100.0
        self.soc_sq_sum += float(np.sum(err * err))
        self.soc_n += err.size
        self.soc_max_err = max(self.soc_max_err, float(np.max(np.abs(err))))

    def soc(self) -> dict[str, float]:
        if not self.soc_n:
            return {}
        return {"rmse_pct": round((self.soc_sq_sum / self.soc_n) ** 0.5, 4),
                "max_error_pct": round(self.soc_max_err, 4)}

    def sample(self, t_ns: int) -> None:
        self._sample_soc(t_ns)
        if t_ns < self._next:
            return
        self._next = t_ns + 10_000_000
        pod = self.asm.sim.world.pod
        nav = self.nodes.get("nav")
        est = getattr(nav, "estimate", None)
        pap = getattr(nav, "paper_estimate", None)
        veh = self.nodes.get("vehicle")
        state = int(veh.sm.state) if veh is not None and hasattr(veh, "sm") else -1
        nan = float("nan")
        self.rows.append((
            t_ns * 1e-9, pod.position_m, pod.velocity_mps, pod.accel_mps2,
            est.position_m if est else nan, est.velocity_mps if est else nan,
            est.accel_mps2 if est else nan, pap.position_m if pap else nan,
            pap.velocity_mps if pap else nan, pap.accel_mps2 if pap else nan, state))

    def estimation(self) -> dict[str, Any]:
        import numpy as np

        if not self.rows:
            return {}
        a = np.asarray(self.rows, dtype=float)
        ok = ~np.isnan(a[:, 4])
        if not ok.any():
            return {}
        dx, dv, da = (a[ok, 4] - a[ok, 1]), (a[ok, 5] - a[ok, 2]), (a[ok, 6] - a[ok, 3])

        def rms(x):
            return round(float(np.sqrt(np.mean(x * x))), 4)

        pok = ~np.isnan(a[:, 7])
        out = {"position_rmse_m": rms(dx), "velocity_rmse_mps": rms(dv),
               "acceleration_rmse_mps2": rms(da),
               "max_position_error_m": round(float(np.max(np.abs(dx))), 4)}
        if pok.any():
            out["paper_method"] = {
                "position_rmse_m": rms(a[pok, 7] - a[pok, 1]),
                "velocity_rmse_mps": rms(a[pok, 8] - a[pok, 2]),
                "acceleration_rmse_mps2": rms(a[pok, 9] - a[pok, 3])}
        return out


def _percentile_fields(node: Any) -> dict[str, Any]:
    st = node.stats
    return {"ticks": st.ticks, "overruns": st.overruns,
            "tick_cost_us_p50": round(st.percentile_us(50), 2),
            "tick_cost_us_p99": round(st.percentile_us(99), 2)}


def build_summary(sc: Scenario, asm: Any, wall_s: float, injector: FaultInjector,
                  telemetry: Telemetry | None = None) -> dict[str, Any]:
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
    nodes_by_name = {n.name: n for n in asm.nodes}
    veh = nodes_by_name.get("vehicle")
    if veh is not None and hasattr(veh, "sm"):
        summary["final_state"] = veh.sm.name
        r = veh.ebp.record
        summary["emergency"] = {
            "triggered": r is not None, "reason": r.reason if r else None,
            "t_s": round(r.t_trigger_ns * 1e-9, 6) if r else None,
            "sender": r.sender if r else None}
    world = asm.sim.world
    summary["stop_position_m"] = round(world.pod.position_m, 3)
    summary["track_end_margin_m"] = round(world.track.length_m - world.pod.position_m, 3)
    summary["hv_contactor_closed"] = bool(world.elec.hv_contactor_closed)
    summary["max_speed_mps"] = round(max((r[2] for r in telemetry.rows), default=0.0), 3) \
        if telemetry is not None else None
    _fill_fault_latencies(summary["faults"], asm)
    if telemetry is not None:
        est = telemetry.estimation()
        nav = nodes_by_name.get("nav")
        if est and nav is not None and getattr(nav, "estimate", None) is not None:
            est["strips_seen"] = nav.estimate.strips_seen
            est["strips_missed"] = nav.estimate.strips_missed
        if est:
            summary["estimation"] = est
    if telemetry is not None and telemetry.soc():
        summary["soc"] = telemetry.soc()
    power = nodes_by_name.get("power")
    if power is not None and hasattr(power, "soc_filter"):
        summary["bms"] = {k: v for k, v in power.summary().items()
                          if k in ("faults", "balancing_cells_max", "min_cell_v", "max_cell_v",
                                   "max_temp_c")}
        summary["bms"]["faults"] = [
            {"t_s": round(t * 1e-9, 4), "reason": r, "detail": d}
            for t, r, d in power.fault_events]
    return summary


def _fill_fault_latencies(records: list[dict[str, Any]], asm: Any) -> None:
    """Detection: the first fault any node declared at or after the injection. Brake
    command: the vehicle's emergency brake command at or after the detection. Both are
    simulated-clock times, CAN arbitration and frame time included."""
    events = sorted((t, n.name, r) for n in asm.nodes for (t, r, _d) in n.fault_events)
    veh = next((n for n in asm.nodes if n.name == "vehicle"), None)
    rec = veh.ebp.record if veh is not None and hasattr(veh, "ebp") else None
    for f in records:
        t_inj = int(round(f["injected_t_s"] * 1e9))
        hit = next(((t, who, r) for t, who, r in events if t >= t_inj), None)
        if hit is not None:
            f["detected_t_s"] = round(hit[0] * 1e-9, 6)
            f["detected_by"] = hit[1]
            f["detected_reason"] = hit[2]
        if rec is not None and rec.t_brake_cmd_ns is not None and rec.t_brake_cmd_ns >= t_inj:
            f["brake_cmd_t_s"] = round(rec.t_brake_cmd_ns * 1e-9, 6)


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
    if e.min_track_end_margin_m is not None and \
            summary["track_end_margin_m"] < e.min_track_end_margin_m:
        failed.append(f"min_track_end_margin_m: stopped {summary['track_end_margin_m']} m "
                      f"before the end < {e.min_track_end_margin_m}")
    if e.contactors_open is not None:
        is_open = not summary.get("hv_contactor_closed", True)
        if is_open != e.contactors_open:
            failed.append(f"contactors_open: expected {e.contactors_open}, got {is_open}")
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
    if result.telemetry is not None:
        with (tmp / "telemetry.csv").open("w") as fh:  # truth against estimates, every 10 ms
            fh.write(",".join(Telemetry.FIELDS) + "\n")
            for row in result.telemetry.rows:
                fh.write(",".join(f"{v:.6g}" for v in row) + "\n")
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
