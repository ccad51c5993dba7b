"""summary.json of one run (``RunSummary``, a pydantic model: summary.json is its
``dump()``) and the scenario expectations checked against it.

Every block of the file has its model here; a key that only some runs have (``final_state``
without a vehicle node, ``estimation`` without a pose, ``hybrid`` outside the hybrid mode)
is left out of the dump rather than written as null, as summary.json always did.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, ClassVar, Protocol

from pydantic import BaseModel, ConfigDict, Field, model_serializer

from harness.scenario import Scenario

#: the pod counts as standing still at or below this speed (truth, m/s)
STANDSTILL_MPS = 0.05


class TelemetryFigures(Protocol):
    """What the summary takes from a run's telemetry (``harness.telemetry.Telemetry``, the
    hybrid run's ``HybridTelemetry``)."""

    rows: list[tuple[float, ...]]

    def estimation(self) -> dict[str, Any]: ...

    def soc(self) -> dict[str, float]: ...


class _Block(BaseModel):
    """A block of summary.json: strict keys; ``OMIT_NONE`` fields are absent when None."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)
    OMIT_NONE: ClassVar[frozenset[str]] = frozenset()

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        out = handler(self)
        for key in self.OMIT_NONE:
            if out.get(key, 0) is None:
                del out[key]
        return out


class CanSummary(_Block):
    frames: int
    bus_load_pct_max: float | None = None
    errors: int | None = None
    bitrate: int | None = None
    #: per node, frames its receive path dropped by reason (only nodes that dropped any)
    rx_dropped: dict[str, dict[str, int]] | None = None
    OMIT_NONE = frozenset({"bus_load_pct_max", "errors", "bitrate", "rx_dropped"})


class NodeSummary(_Block):
    """One node's tick timing and what its encoder had to saturate."""

    ticks: int
    overruns: int
    tick_cost_us_p50: float
    tick_cost_us_p99: float
    #: values ``send`` saturated to the signal's DBC range, per "MESSAGE.signal"
    tx_saturations: dict[str, int] = Field(default_factory=dict)
    #: frames ``send`` dropped for a NaN or non-number, per "MESSAGE.signal"
    tx_invalid: dict[str, int] = Field(default_factory=dict)


class SensorSummary(BaseModel):
    """A device's health counters (``drivers.base.Health.as_summary``)."""

    model_config = ConfigDict(extra="allow")
    samples: int
    errors: int
    stale: int
    resets: int


class FaultRecord(_Block):
    """An injected fault, when its time came, and when the firmware noticed and braked."""

    kind: str
    target: str
    injected_t_s: float
    detected_t_s: float | None = None
    brake_cmd_t_s: float | None = None
    emergency_t_s: float | None = None
    evidence_t_s: float | None = None
    detected_by: str | None = None
    detected_reason: str | None = None
    injected: bool | None = None
    OMIT_NONE = frozenset({"detected_by", "detected_reason", "injected"})


class EmergencySummary(_Block):
    triggered: bool
    reason: str | None
    t_s: float | None
    sender: str | None


class PaperEstimation(_Block):
    position_rmse_m: float
    velocity_rmse_mps: float
    acceleration_rmse_mps2: float


class EstimationSummary(_Block):
    """Our estimator against truth (and the paper's), plus the nav node's strip counts."""

    position_rmse_m: float
    velocity_rmse_mps: float
    acceleration_rmse_mps2: float
    max_position_error_m: float
    paper_method: PaperEstimation | None = None
    strips_seen: int | None = None
    strips_missed: int | None = None
    OMIT_NONE = frozenset({"paper_method", "strips_seen", "strips_missed"})


class SocSummary(_Block):
    """The power node's HV SOC against the plant's truth, sampled every second (%):
    per-cell RMSE and largest error of its estimates; the largest amount by which the pack SOC
    it reports (the weakest cell's lower bound) exceeded the true weakest cell (negative:
    it always read low), and that figure's RMS; the same overestimate for the central
    estimate of the weakest cell."""

    rmse_pct: float
    max_error_pct: float
    max_overestimate_pct: float | None = None
    reported_weakest_rmse_pct: float | None = None
    weakest_central_max_overestimate_pct: float | None = None
    OMIT_NONE = frozenset({"max_overestimate_pct", "reported_weakest_rmse_pct",
                           "weakest_central_max_overestimate_pct"})


class BmsFault(_Block):
    t_s: float
    reason: str
    detail: int


class BmsSummary(_Block):
    balancing_cells_max: int | None = None
    min_cell_v: float | None = None
    max_cell_v: float | None = None
    max_temp_c: float | None = None
    faults: list[BmsFault] = Field(default_factory=list)
    OMIT_NONE = frozenset({"balancing_cells_max", "min_cell_v", "max_cell_v", "max_temp_c"})


class Expectation(_Block):
    """One scenario expectation: what was expected, what the run gave, whether it held."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True,
                              serialize_by_alias=True)
    key: str
    expected: Any
    got: Any
    passed: bool = Field(alias="pass")
    detail: str


class HybridSummary(_Block):
    can: str
    gateway_frames_to_sim: int
    gateway_frames_to_real: int
    gateway_errors: int
    device_calls: dict[str, int]


class RunSummary(_Block):
    """summary.json: ``RunSummary.model_validate(json.load(f))`` reads one back."""

    scenario: str
    seed: int
    duration_s: float | None = None
    wall_s: float | None = None
    realtime_factor: float | None = None
    can: CanSummary
    nodes: dict[str, NodeSummary] | None = None
    sensors: dict[str, SensorSummary] | None = None
    faults: list[FaultRecord] = Field(default_factory=list)
    crashed: dict[str, str] | None = None
    #: each node's own ``summary()`` (its detail: transitions, health events, ...)
    node_detail: dict[str, dict[str, Any]] | None = None
    final_state: str | None = None
    emergency: EmergencySummary | None = None
    stop_position_m: float | None = None
    track_end_margin_m: float | None = None
    hv_contactor_closed: bool | None = None
    final_speed_mps: float | None = None
    max_speed_mps: float | None = None
    estimation: EstimationSummary | None = None
    soc: SocSummary | None = None
    bms: BmsSummary | None = None
    completed: bool = False
    stopped_by: str | None = None
    stopped_at_s: float | None = None
    #: a tool failure's one line (the summary of a run that ended in an internal error)
    error: str | None = None
    provenance: dict[str, Any] | None = None
    can_sha256: str | None = None
    expectations: list[Expectation] | None = None
    hybrid: HybridSummary | None = None
    #: the simulated world's imperfection terms as applied (term -> magnitude in the term's
    #: unit; all 0 with ``imperfections: off``; docs/imperfections.md)
    imperfections: dict[str, float] | None = None
    #: absent from summary.json when None; every other key is always written
    OMIT_NONE = frozenset({
        "duration_s", "wall_s", "nodes", "sensors", "crashed", "node_detail", "final_state",
        "emergency", "stop_position_m", "track_end_margin_m", "hv_contactor_closed",
        "final_speed_mps", "estimation", "soc", "bms", "stopped_at_s", "error",
        "provenance", "can_sha256", "expectations", "hybrid", "imperfections"})

    def dump(self) -> dict[str, Any]:
        """summary.json's content as plain data (``model_dump(mode="json")``)."""
        return self.model_dump(mode="json", fallback=str)


def node_report(node: Any) -> dict[str, Any]:
    """Everything the summary needs from one node, as plain data: the runtime's public
    counters and what the node published on its declared topics (``vehicle.state``,
    ``nav.pose``, ``power.soc``). In-process runs call it on each node; the hybrid mode
    calls it in each node's own process and sends it back."""
    st = node.stats
    rep: dict[str, Any] = {
        "name": node.name,
        "timing": {"ticks": st.ticks, "overruns": st.overruns,
                   "tick_cost_us_p50": round(st.percentile_us(50), 2),
                   "tick_cost_us_p99": round(st.percentile_us(99), 2),
                   "tx_saturations": dict(sorted(node.tx_saturations.items())),
                   "tx_invalid": dict(sorted(node.tx_invalid.items()))},
        "sensors": node.sensor_health(),
        "rx_dropped": dict(node.rx.dropped),
        "tx_errors": node.tx_errors,
        "crashed": node.crashed,
        "detail": node.summary(),
        "fault_events": [(int(t), str(r), int(d)) for t, r, d in node.fault_events],
    }
    topics = node.topics
    veh = topics.get("vehicle.state")
    if veh is not None:
        e = veh.emergency
        rep["vehicle"] = {
            "final_state": veh.state_name,
            "emergency": None if e is None else {
                "reason": e.reason, "t_trigger_ns": e.t_trigger_ns, "sender": e.sender,
                "t_brake_cmd_ns": e.t_brake_cmd_ns}}
    est = topics.get("nav.pose")
    if est is not None:
        rep["nav"] = {"strips_seen": est.strips_seen, "strips_missed": est.strips_missed}
    if "power.soc" in topics:
        rep["bms"] = {k: v for k, v in rep["detail"].items()
                      if k in ("balancing_cells_max", "min_cell_v", "max_cell_v", "max_temp_c")}
    return rep


def build_summary(sc: Scenario, reports: list[dict[str, Any]], sim: Any, wall_s: float,
                  fault_records: list[dict[str, Any]],
                  telemetry: TelemetryFigures | None = None) -> RunSummary:
    """``reports`` from ``node_report``; ``sim`` the simulated pod (CAN statistics, truth);
    ``telemetry`` the pose rows and the estimation and SOC figures."""
    net = sim.can
    sensors: dict[str, Any] = {}
    for r in reports:
        sensors.update(r["sensors"])
    by_name = {r["name"]: r for r in reports}
    faults = _fault_latencies(fault_records, reports)
    world = sim.world
    s = RunSummary(
        scenario=sc.name, seed=sc.seed, duration_s=sc.duration_s, wall_s=round(wall_s, 3),
        realtime_factor=round(sc.duration_s / wall_s, 2) if wall_s > 0 else None,
        can=CanSummary(
            frames=net.stats.frames, bus_load_pct_max=round(net.stats.load_pct_max(), 3),
            errors=net.stats.errors + net.stats.dropped + sum(r["tx_errors"] for r in reports),
            bitrate=net.bitrate,
            rx_dropped={r["name"]: r["rx_dropped"] for r in reports if r["rx_dropped"]}),
        nodes={r["name"]: r["timing"] for r in reports},
        sensors=dict(sorted(sensors.items())),
        faults=faults,
        crashed={r["name"]: r["crashed"] for r in reports if r["crashed"]},
        node_detail={r["name"]: r["detail"] for r in reports if r["detail"]} or None,
        stop_position_m=round(world.pod.position_m, 3),
        track_end_margin_m=round(world.track.length_m - world.pod.position_m, 3),
        hv_contactor_closed=bool(world.elec.hv_contactor_closed),
        final_speed_mps=round(world.pod.velocity_mps, 4),
        max_speed_mps=round(max((r[2] for r in telemetry.rows), default=0.0), 3)
        if telemetry is not None else None,
    )
    imperfections = getattr(world, "imperfections", None)
    if imperfections is not None:
        s.imperfections = imperfections.describe()
    veh = by_name.get("vehicle", {}).get("vehicle")
    if veh is not None:
        s.final_state = veh["final_state"]
        e = veh["emergency"]
        s.emergency = EmergencySummary(
            triggered=e is not None, reason=e["reason"] if e else None,
            t_s=round(e["t_trigger_ns"] * 1e-9, 6) if e else None,
            sender=e["sender"] if e else None)
    if telemetry is not None:
        est = telemetry.estimation()
        nav = by_name.get("nav", {}).get("nav")
        if est and nav is not None:
            est.update(nav)
        if est:
            s.estimation = EstimationSummary.model_validate(est)
        if telemetry.soc():
            s.soc = SocSummary.model_validate(telemetry.soc())
    power = by_name.get("power")
    if power is not None and "bms" in power:
        s.bms = BmsSummary(**power["bms"], faults=[
            BmsFault(t_s=round(t * 1e-9, 4), reason=r, detail=d)
            for t, r, d in power["fault_events"]])
    return s


def mark_run_end(summary: RunSummary, t_stop_ns: int, stopped_by: str | None,
                 wall_s: float) -> None:
    """How the run ended: ``completed``, ``stopped_by``, the simulated time it reached, and
    for each fault whether its time came (a run stopped early never injects the rest)."""
    summary.completed = stopped_by is None
    summary.stopped_by = stopped_by
    summary.stopped_at_s = round(t_stop_ns * 1e-9, 6)
    if stopped_by is not None:
        summary.duration_s = summary.stopped_at_s
        summary.realtime_factor = (round(summary.stopped_at_s / wall_s, 2)
                                   if wall_s > 0 else None)
    for rec in summary.faults:
        rec.injected = rec.injected_t_s * 1e9 <= t_stop_ns


#: health codes of ``drivers.base.Health.code`` as words for the fault record
HEALTH_WORDS = {1: "stale", 2: "suspect", 3: "missing"}
#: fault kinds whose target is a device (``<node>.<device>``): the node's health watch saw it
DEVICE_FAULTS = ("sensor_nack", "sensor_stuck", "sensor_dead", "bq_crc_storm",
                 "encoder_frame_errors")
#: fault kinds the power node's state-of-health report names (``hv:<cell>`` targets)
SOH_FAULTS = ("cell_aged", "tab_loosening")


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
    elif kind in SOH_FAULTS and target.startswith("hv:"):
        soh = by_name.get("power", {}).get("detail", {}).get("soh", {})
        for f in soh.get("flags", []):
            if str(f["cell"]) == target.removeprefix("hv:"):
                out.append((f["first_t_s"], "power", f"SOH {f['kind']} cell {f['cell']}"))
    return sorted(out)


def _fault_latencies(records: list[dict[str, Any]], reports: list[dict[str, Any]]
                     ) -> list[FaultRecord]:
    """Each injected fault (the injector's records) with its detection and brake times.
    Detection: the first sign of the fault at or after its injection: a fault any node
    declared (``emergency_t_s``), or the evidence of a fault ridden through (the target
    device's health, missed strips, missed frames: ``evidence_t_s``), whichever came first.
    Brake command: the vehicle's emergency brake command at or after the injection. All
    simulated-clock times, CAN arbitration and frame time included."""
    events = sorted((t, r["name"], why) for r in reports for (t, why, _d) in r["fault_events"])
    by_name = {r["name"]: r for r in reports}
    veh = by_name.get("vehicle", {}).get("vehicle")
    rec = veh["emergency"] if veh is not None else None
    out = []
    for f in records:
        t_inj = int(round(f["injected_t_s"] * 1e9))
        hit = next(((t, who, r) for t, who, r in events if t >= t_inj), None)
        seen = next((e for e in _evidence(f["kind"], f["target"], by_name)
                     if e[0] >= f["injected_t_s"] - 1e-9), None)
        fr = FaultRecord(kind=f["kind"], target=f["target"], injected_t_s=f["injected_t_s"],
                         emergency_t_s=round(hit[0] * 1e-9, 6) if hit is not None else None,
                         evidence_t_s=seen[0] if seen is not None else None)
        first = None
        if hit is not None:
            first = (round(hit[0] * 1e-9, 6), hit[1], hit[2])
        if seen is not None and (first is None or seen[0] < first[0]):
            first = seen
        if first is not None:
            fr.detected_t_s, fr.detected_by, fr.detected_reason = first
        t_brake = rec["t_brake_cmd_ns"] if rec is not None else None
        if t_brake is not None and t_brake >= t_inj:
            fr.brake_cmd_t_s = round(t_brake * 1e-9, 6)
        out.append(fr)
    return out


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def evaluate_expectations(sc: Scenario, summary: RunSummary, frame_ids: set[int],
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
        crashed = summary.crashed or {}
        add("no_node_crash", True, sorted(crashed), not crashed,
            f"no_node_crash: crashed nodes {crashed}")
    if e.no_stale_samples:
        stale = {k: v.stale for k, v in (summary.sensors or {}).items() if v.stale}
        add("no_stale_samples", True, stale, not stale, f"no_stale_samples: stale samples {stale}")
    if e.min_can_frames is not None:
        n = summary.can.frames
        add("min_can_frames", e.min_can_frames, n, n >= e.min_can_frames,
            f"min_can_frames: {n} < {e.min_can_frames}")
    if e.frames_seen:
        missing = [name for name in e.frames_seen
                   if dictionary.message(name).frame_id not in frame_ids]
        add("frames_seen", list(e.frames_seen), [n for n in e.frames_seen if n not in missing],
            not missing, f"frames_seen: never on the bus: {missing}")
    if e.max_bus_load_pct is not None:
        load = summary.can.bus_load_pct_max
        add("max_bus_load_pct", e.max_bus_load_pct, load,
            _finite(load) and load <= e.max_bus_load_pct,
            f"max_bus_load_pct: {load} > {e.max_bus_load_pct}")
    em = summary.emergency
    if e.emergency is not None:
        triggered = em is not None and em.triggered
        add("emergency", e.emergency, triggered, triggered == e.emergency,
            f"emergency: expected {e.emergency}, got {triggered}")
    if e.reason is not None:
        got = em.reason if em is not None else None
        add("reason", e.reason, got, got == e.reason, f"reason: expected {e.reason}, got {got}")
    if e.final_state is not None:
        got = summary.final_state
        add("final_state", e.final_state, got, got == e.final_state,
            f"final_state: expected {e.final_state}, got {got}")
    if e.min_track_end_margin_m is not None:
        got = summary.track_end_margin_m
        add("min_track_end_margin_m", e.min_track_end_margin_m, got,
            _finite(got) and got >= e.min_track_end_margin_m,
            f"min_track_end_margin_m: stopped {got} m before the end < "
            f"{e.min_track_end_margin_m}")
    if e.contactors_open is not None:
        closed = summary.hv_contactor_closed
        is_open = not (True if closed is None else closed)
        add("contactors_open", e.contactors_open, is_open, is_open == e.contactors_open,
            f"contactors_open: expected {e.contactors_open}, got {is_open}")
    if e.standstill is not None:
        speed = summary.final_speed_mps
        still = _finite(speed) and abs(speed) <= STANDSTILL_MPS
        add("standstill", e.standstill, speed, still == e.standstill,
            f"standstill: expected {e.standstill}, pod at {speed} m/s at the end")
    soc = summary.soc
    for key, limit, field in (("soc_max_error_pct", e.soc_max_error_pct, "max_error_pct"),
                              ("soc_max_rmse_pct", e.soc_max_rmse_pct, "rmse_pct"),
                              ("soc_max_overestimate_pct", e.soc_max_overestimate_pct,
                               "max_overestimate_pct")):
        if limit is None:
            continue
        got = getattr(soc, field) if soc is not None else None
        add(key, limit, got, _finite(got) and got <= limit,
            f"{key}: SOC {field} {got} > {limit}" if got is not None
            else f"{key}: the run has no SOC figures")
    if e.soh_flags is not None:
        soh = (summary.node_detail or {}).get("power", {}).get("soh", {})
        got_flags = sorted(f"{f['cell']}:{f['kind']}" for f in soh.get("flags", []))
        want = sorted(e.soh_flags)
        add("soh_flags", want, got_flags, got_flags == want,
            f"soh_flags: the SOH report flags {got_flags or 'no cell'}, expected "
            f"{want or 'none'}")
    for key, limit, field in (("max_detection_latency_s", e.max_detection_latency_s,
                               "detected_t_s"),
                              ("max_brake_latency_s", e.max_brake_latency_s, "brake_cmd_t_s")):
        if limit is None:
            continue
        for f in summary.faults:
            name = f"{key}[{f.kind}@{f.target}]"
            t = getattr(f, field)
            if t is None:
                why = ("never injected: the run ended first" if f.injected is False
                       else f"never reached {field}")
                add(name, limit, None, False, f"{key}: {f.kind} on {f.target} {why}")
                continue
            lat = round(t - f.injected_t_s, 6)
            add(name, limit, lat, _finite(lat) and lat <= limit,
                f"{key}: {f.kind} took {lat:.4f} s > {limit}")
    return out


def failed_lines(results: list[dict[str, Any]]) -> list[str]:
    """The failed expectations as the one-line texts printed after ``EXPECTATION FAILED:``."""
    return [r["detail"] for r in results if not r["pass"]]


def check_expectations(sc: Scenario, summary: RunSummary, frame_ids: set[int],
                       dictionary: Any) -> list[str]:
    """Each failed expectation as one line; ``frame_ids`` are the IDs seen on the bus."""
    return failed_lines(evaluate_expectations(sc, summary, frame_ids, dictionary))


def print_summary(s: RunSummary, out: Path) -> None:
    print(f"scenario {s.scenario}  seed {s.seed}  simulated {s.duration_s:.1f} s  "
          f"wall {s.wall_s:.2f} s  realtime x{s.realtime_factor}")
    c = s.can
    print(f"CAN  frames {c.frames}  bus load max {c.bus_load_pct_max:.1f} %  "
          f"errors {c.errors}  ({(c.bitrate or 0) // 1000} kbit/s)")
    nodes = s.nodes or {}
    print(f"{'node':8s} {'ticks':>7s} {'overruns':>8s} {'p50 us':>8s} {'p99 us':>8s}")
    for name, n in nodes.items():
        print(f"{name:8s} {n.ticks:7d} {n.overruns:8d} {n.tick_cost_us_p50:8.1f} "
              f"{n.tick_cost_us_p99:8.1f}")
    for name, n in nodes.items():
        if any(n.tx_saturations.values()):
            sat = ", ".join(f"{k} x{v}" for k, v in n.tx_saturations.items() if v)
            print(f"{name}: values saturated to their DBC range: {sat}")
        if any(n.tx_invalid.values()):
            bad = ", ".join(f"{k} x{v}" for k, v in n.tx_invalid.items() if v)
            print(f"{name}: frames dropped for a value that is not a number: {bad}")
    if s.sensors:
        print(f"{'sensor':24s} {'samples':>8s} {'errors':>7s} {'stale':>6s} {'resets':>6s}")
        for name, h in s.sensors.items():
            print(f"{name:24s} {h.samples:8d} {h.errors:7d} {h.stale:6d} {h.resets:6d}")
    plain = s.dump()
    for key in ("final_state", "emergency", "estimation", "soc", "bms"):
        if key in plain:
            print(f"{key}: {json.dumps(plain[key])}")
    print(f"run directory: {out}")
