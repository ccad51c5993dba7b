"""summary.json of one run and the scenario expectations checked against it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from firmware.scenario import Scenario

if TYPE_CHECKING:
    from firmware.cli.run import FaultInjector
    from firmware.cli.telemetry import Telemetry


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
