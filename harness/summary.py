"""summary.json of one run and the scenario expectations checked against it."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.scenario import Scenario

#: the pod counts as standing still at or below this speed (truth, m/s)
STANDSTILL_MPS = 0.05

if TYPE_CHECKING:
    from harness.telemetry import Telemetry


def estimation_errors(rows: list[tuple[float, ...]]) -> dict[str, Any]:
    """Errors of our estimator (columns 4-6) and the paper's (7-9) against truth (1-3) in
    telemetry rows ``(t_s, x, v, a, x_est, v_est, a_est, x_paper, v_paper, a_paper, ...)``."""
    import numpy as np

    if not rows:
        return {}
    a = np.asarray([r[:10] for r in rows], dtype=float)
    ok = ~np.isnan(a[:, 4])
    if not ok.any():
        return {}
    dx, dv, da = (a[ok, 4] - a[ok, 1]), (a[ok, 5] - a[ok, 2]), (a[ok, 6] - a[ok, 3])

    def rms(x: Any) -> float:
        return round(float(np.sqrt(np.mean(x * x))), 4)

    out: dict[str, Any] = {"position_rmse_m": rms(dx), "velocity_rmse_mps": rms(dv),
                           "acceleration_rmse_mps2": rms(da),
                           "max_position_error_m": round(float(np.max(np.abs(dx))), 4)}
    pok = ~np.isnan(a[:, 7])
    if pok.any():
        out["paper_method"] = {
            "position_rmse_m": rms(a[pok, 7] - a[pok, 1]),
            "velocity_rmse_mps": rms(a[pok, 8] - a[pok, 2]),
            "acceleration_rmse_mps2": rms(a[pok, 9] - a[pok, 3])}
    return out


def node_report(node: Any) -> dict[str, Any]:
    """Everything the summary needs from one node, as plain data. In-process runs call it on
    each node; the hybrid mode calls it in each node's own process and sends it back."""
    st = node.stats
    rep: dict[str, Any] = {
        "name": node.name,
        "timing": {"ticks": st.ticks, "overruns": st.overruns,
                   "tick_cost_us_p50": round(st.percentile_us(50), 2),
                   "tick_cost_us_p99": round(st.percentile_us(99), 2)},
        "sensors": node.sensor_health(),
        "rx_dropped": dict(node.rx.dropped),
        "tx_errors": node.tx_errors,
        "crashed": node.crashed,
        "detail": node.summary(),
        "fault_events": [(int(t), str(r), int(d)) for t, r, d in node.fault_events],
    }
    if hasattr(node, "sm"):
        r = node.ebp.record
        rep["vehicle"] = {
            "final_state": node.sm.name,
            "emergency": None if r is None else {
                "reason": r.reason, "t_trigger_ns": r.t_trigger_ns, "sender": r.sender,
                "t_brake_cmd_ns": r.t_brake_cmd_ns}}
    est = getattr(node, "estimate", None)
    if est is not None:
        rep["nav"] = {"strips_seen": est.strips_seen, "strips_missed": est.strips_missed}
    if hasattr(node, "soc_filter"):
        rep["bms"] = {k: v for k, v in rep["detail"].items()
                      if k in ("balancing_cells_max", "min_cell_v", "max_cell_v", "max_temp_c")}
    return rep


def build_summary(sc: Scenario, reports: list[dict[str, Any]], sim: Any, wall_s: float,
                  fault_records: list[dict[str, Any]],
                  telemetry: Telemetry | None = None) -> dict[str, Any]:
    """``reports`` from ``node_report``; ``sim`` the simulated pod (CAN statistics, truth)."""
    net = sim.can
    sensors: dict[str, Any] = {}
    for r in reports:
        sensors.update(r["sensors"])
    summary: dict[str, Any] = {
        "scenario": sc.name,
        "seed": sc.seed,
        "duration_s": sc.duration_s,
        "wall_s": round(wall_s, 3),
        "realtime_factor": round(sc.duration_s / wall_s, 2) if wall_s > 0 else None,
        "can": {
            "frames": net.stats.frames,
            "bus_load_pct_max": round(net.stats.load_pct_max(), 3),
            "errors": net.stats.errors + net.stats.dropped + sum(r["tx_errors"] for r in reports),
            "bitrate": net.bitrate,
            "rx_dropped": {r["name"]: r["rx_dropped"] for r in reports if r["rx_dropped"]},
        },
        "nodes": {r["name"]: r["timing"] for r in reports},
        "sensors": dict(sorted(sensors.items())),
        "faults": fault_records,
        "crashed": {r["name"]: r["crashed"] for r in reports if r["crashed"]},
    }
    for r in reports:
        if r["detail"]:
            summary.setdefault("node_detail", {})[r["name"]] = r["detail"]
    by_name = {r["name"]: r for r in reports}
    veh = by_name.get("vehicle", {}).get("vehicle")
    if veh is not None:
        summary["final_state"] = veh["final_state"]
        e = veh["emergency"]
        summary["emergency"] = {
            "triggered": e is not None, "reason": e["reason"] if e else None,
            "t_s": round(e["t_trigger_ns"] * 1e-9, 6) if e else None,
            "sender": e["sender"] if e else None}
    world = sim.world
    summary["stop_position_m"] = round(world.pod.position_m, 3)
    summary["track_end_margin_m"] = round(world.track.length_m - world.pod.position_m, 3)
    summary["hv_contactor_closed"] = bool(world.elec.hv_contactor_closed)
    summary["final_speed_mps"] = round(world.pod.velocity_mps, 4)
    summary["max_speed_mps"] = round(max((r[2] for r in telemetry.rows), default=0.0), 3) \
        if telemetry is not None else None
    _fill_fault_latencies(summary["faults"], reports)
    if telemetry is not None:
        est = telemetry.estimation()
        nav = by_name.get("nav", {}).get("nav")
        if est and nav is not None:
            est.update(nav)
        if est:
            summary["estimation"] = est
        if telemetry.soc():
            summary["soc"] = telemetry.soc()
    power = by_name.get("power")
    if power is not None and "bms" in power:
        summary["bms"] = dict(power["bms"])
        summary["bms"]["faults"] = [
            {"t_s": round(t * 1e-9, 4), "reason": r, "detail": d}
            for t, r, d in power["fault_events"]]
    return summary


#: health codes of ``drivers.base.Health.code`` as words for the fault record
HEALTH_WORDS = {1: "stale", 2: "suspect", 3: "missing"}
#: fault kinds whose target is a device (``<node>.<device>``): the node's health watch saw it
DEVICE_FAULTS = ("sensor_nack", "sensor_stuck", "sensor_dead", "bq_crc_storm",
                 "encoder_frame_errors")


def _evidence(kind: str, target: str, by_name: dict[str, dict[str, Any]]
              ) -> list[tuple[float, str, str]]:
    """(t_s, node, what) of what the firmware noticed of a fault that needs no emergency:
    the target device's health-code changes, the estimator's missed strips, the frames the
    receivers found missing from the rolling counters."""
    out: list[tuple[float, str, str]] = []
    if kind in DEVICE_FAULTS and "." in target:
        node, dev = target.split(".", 1)
        for t_s, name, code in by_name.get(node, {}).get("detail", {}).get("health_events", []):
            if name == dev and code:
                out.append((t_s, node, f"{dev} {HEALTH_WORDS.get(code, code)}"))
    elif kind == "strip_missed":
        for t_s, _n in by_name.get("nav", {}).get("detail", {}).get("strip_miss_events", []):
            out.append((t_s, "nav", "strip_missed"))
    elif kind == "can_frame_loss":
        for name, r in by_name.items():
            for t_s, stream, _n in r.get("detail", {}).get("counter_gaps", []):
                out.append((t_s, name, f"{stream} frames missed"))
    return sorted(out)


def _fill_fault_latencies(records: list[dict[str, Any]], reports: list[dict[str, Any]]) -> None:
    """Detection: the first sign of the fault at or after its injection: a fault any node
    declared (``emergency_t_s``), or the evidence of a fault ridden through (the target
    device's health, missed strips, missed frames: ``evidence_t_s``), whichever came first.
    Brake command: the vehicle's emergency brake command at or after the injection. All
    simulated-clock times, CAN arbitration and frame time included."""
    events = sorted((t, r["name"], why) for r in reports for (t, why, _d) in r["fault_events"])
    by_name = {r["name"]: r for r in reports}
    veh = by_name.get("vehicle", {}).get("vehicle")
    rec = veh["emergency"] if veh is not None else None
    for f in records:
        t_inj = int(round(f["injected_t_s"] * 1e9))
        hit = next(((t, who, r) for t, who, r in events if t >= t_inj), None)
        seen = next((e for e in _evidence(f["kind"], f["target"], by_name)
                     if e[0] >= f["injected_t_s"] - 1e-9), None)
        f["emergency_t_s"] = round(hit[0] * 1e-9, 6) if hit is not None else None
        f["evidence_t_s"] = seen[0] if seen is not None else None
        first = None
        if hit is not None:
            first = (round(hit[0] * 1e-9, 6), hit[1], hit[2])
        if seen is not None and (first is None or seen[0] < first[0]):
            first = seen
        if first is not None:
            f["detected_t_s"], f["detected_by"], f["detected_reason"] = first
        t_brake = rec["t_brake_cmd_ns"] if rec is not None else None
        if t_brake is not None and t_brake >= t_inj:
            f["brake_cmd_t_s"] = round(t_brake * 1e-9, 6)


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def evaluate_expectations(sc: Scenario, summary: dict[str, Any], frame_ids: set[int],
                          dictionary: Any) -> list[dict[str, Any]]:
    """Every expectation the scenario sets, as ``{key, expected, got, pass, detail}``
    (summary.json's ``expectations``); ``frame_ids`` are the IDs seen on the bus. A value
    that is missing or not a finite number never passes a numeric check."""
    e = sc.expect
    out: list[dict[str, Any]] = []

    def add(key: str, expected: Any, got: Any, ok: bool, detail: str) -> None:
        out.append({"key": key, "expected": expected, "got": got, "pass": bool(ok),
                    "detail": "" if ok else detail})

    # the two "no_..." checks are off when false (not "must crash")
    if e.no_node_crash:
        crashed = summary.get("crashed", {})
        add("no_node_crash", True, sorted(crashed), not crashed,
            f"no_node_crash: crashed nodes {crashed}")
    if e.no_stale_samples:
        stale = {k: v["stale"] for k, v in summary["sensors"].items() if v["stale"]}
        add("no_stale_samples", True, stale, not stale, f"no_stale_samples: stale samples {stale}")
    if e.min_can_frames is not None:
        n = summary["can"]["frames"]
        add("min_can_frames", e.min_can_frames, n, n >= e.min_can_frames,
            f"min_can_frames: {n} < {e.min_can_frames}")
    if e.frames_seen:
        missing = [name for name in e.frames_seen
                   if dictionary.message(name).frame_id not in frame_ids]
        add("frames_seen", list(e.frames_seen), [n for n in e.frames_seen if n not in missing],
            not missing, f"frames_seen: never on the bus: {missing}")
    if e.max_bus_load_pct is not None:
        load = summary["can"]["bus_load_pct_max"]
        add("max_bus_load_pct", e.max_bus_load_pct, load,
            _finite(load) and load <= e.max_bus_load_pct,
            f"max_bus_load_pct: {load} > {e.max_bus_load_pct}")
    emergency = summary.get("emergency", {})
    if e.emergency is not None:
        em = bool(emergency.get("triggered", False))
        add("emergency", e.emergency, em, em == e.emergency,
            f"emergency: expected {e.emergency}, got {em}")
    if e.reason is not None:
        got = emergency.get("reason")
        add("reason", e.reason, got, got == e.reason, f"reason: expected {e.reason}, got {got}")
    if e.final_state is not None:
        got = summary.get("final_state")
        add("final_state", e.final_state, got, got == e.final_state,
            f"final_state: expected {e.final_state}, got {got}")
    if e.min_track_end_margin_m is not None:
        got = summary.get("track_end_margin_m")
        add("min_track_end_margin_m", e.min_track_end_margin_m, got,
            _finite(got) and got >= e.min_track_end_margin_m,
            f"min_track_end_margin_m: stopped {got} m before the end < "
            f"{e.min_track_end_margin_m}")
    if e.contactors_open is not None:
        is_open = not summary.get("hv_contactor_closed", True)
        add("contactors_open", e.contactors_open, is_open, is_open == e.contactors_open,
            f"contactors_open: expected {e.contactors_open}, got {is_open}")
    if e.standstill is not None:
        speed = summary.get("final_speed_mps")
        still = _finite(speed) and abs(speed) <= STANDSTILL_MPS
        add("standstill", e.standstill, speed, still == e.standstill,
            f"standstill: expected {e.standstill}, pod at {speed} m/s at the end")
    for key, limit, field in (("max_detection_latency_s", e.max_detection_latency_s,
                               "detected_t_s"),
                              ("max_brake_latency_s", e.max_brake_latency_s, "brake_cmd_t_s")):
        if limit is None:
            continue
        for f in summary["faults"]:
            name = f"{key}[{f['kind']}@{f['target']}]"
            t = f.get(field)
            if t is None:
                why = ("never injected: the run ended first" if not f.get("injected", True)
                       else f"never reached {field}")
                add(name, limit, None, False, f"{key}: {f['kind']} on {f['target']} {why}")
                continue
            lat = round(t - f["injected_t_s"], 6)
            add(name, limit, lat, _finite(lat) and lat <= limit,
                f"{key}: {f['kind']} took {lat:.4f} s > {limit}")
    return out


def failed_lines(results: list[dict[str, Any]]) -> list[str]:
    """The failed expectations as the one-line texts printed after ``EXPECTATION FAILED:``."""
    return [r["detail"] for r in results if not r["pass"]]


def check_expectations(sc: Scenario, summary: dict[str, Any], frame_ids: set[int],
                       dictionary: Any) -> list[str]:
    """Each failed expectation as one line; ``frame_ids`` are the IDs seen on the bus."""
    return failed_lines(evaluate_expectations(sc, summary, frame_ids, dictionary))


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
