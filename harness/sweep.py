"""``hil-run sweep``: one scenario over many seeds, in parallel processes, aggregated.

Each seed is one full sim run (``SimRun``) in a worker process; the worker sends back a compact
record (expectations, fault latencies, emergency, final state, estimation errors). Records are
put back in seed order before anything is aggregated, so the aggregate is the same whatever the
number of workers; only the host-dependent fields (``HOST_DEPENDENT_KEYS``) differ.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import logging
import math
import multiprocessing
import os
import shutil
import sys
import time
import traceback
from collections import Counter
from concurrent.futures.process import BrokenProcessPool
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from boards.schema import BoardFileError
from harness.run import SimRun
from harness.scenario import Scenario, ScenarioError, load_scenario
from harness.types import InputError

log = logging.getLogger("hil-run.sweep")

SEED_MAX = 2**32 - 1
MAX_SEEDS = 100_000
PERCENTILES = (50, 90, 99)
#: top-level aggregate fields that depend on the host (wall time, process count); every other
#: field is a function of the scenario and the seeds alone
HOST_DEPENDENT_KEYS = ("wall_s", "workers", "runs_per_wall_s", "realtime_factor")
#: per-seed record fields that depend on the host
HOST_DEPENDENT_RECORD_KEYS = ("wall_s", "realtime_factor")
#: a run's list of early fault declarations is cut to this many in its record
EARLY_FAULTS_KEPT = 5


def strip_host_dependent(aggregate: dict[str, Any]) -> dict[str, Any]:
    """The aggregate without its wall-time and process-count fields (for comparisons)."""
    out = {k: v for k, v in aggregate.items() if k not in HOST_DEPENDENT_KEYS}
    out["per_seed"] = [{k: v for k, v in r.items() if k not in HOST_DEPENDENT_RECORD_KEYS}
                       for r in aggregate.get("per_seed", [])]
    return out


# --- the worker side ------------------------------------------------------------------------

def _init_worker(log_level: int) -> None:
    """Worker processes log like the parent (a sweep is quiet unless ``-v``)."""
    logging.basicConfig(level=log_level, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger().setLevel(log_level)


def _error_text(exc: BaseException) -> str:
    """One line: the exception and the innermost frame it came from."""
    text = "".join(traceback.format_exception_only(type(exc), exc)).strip().replace("\n", " ")
    tb = traceback.extract_tb(exc.__traceback__)
    if tb:
        text += f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})"
    return text


def run_seed(scenario: Scenario, seed: int) -> dict[str, Any]:
    """Run one seed and return its compact record. Never raises for a run that fails: the
    error goes into the record (``error``, ``error_kind`` "input" for bad scenario content,
    else "exception")."""
    sc = scenario.model_copy(update={"seed": seed})
    sim = SimRun(sc)
    try:
        result = sim.run()
    except (InputError, BoardFileError) as exc:
        return {"seed": seed, "error": str(exc), "error_kind": "input"}
    except Exception as exc:  # a crashing run is a result of the sweep, not the sweep's end
        return {"seed": seed, "error": _error_text(exc), "error_kind": "exception"}
    return compact_record(sc, result.summary, result.failed_expectations, sim.asm.nodes)


def compact_record(sc: Scenario, summary: dict[str, Any], failed: list[str],
                   nodes: list[Any]) -> dict[str, Any]:
    """What a sweep keeps of one run: the figures it aggregates and the failing lines."""
    first_injection_ns = min((int(round(f.at_s * 1e9)) for f in sc.faults), default=None)
    events = sorted((t, n.name, reason) for n in nodes for (t, reason, _d) in n.fault_events)
    early = [e for e in events if first_injection_ns is None or e[0] < first_injection_ns]
    em = summary.get("emergency") or {}
    est = summary.get("estimation") or {}
    soc = summary.get("soc") or {}
    faults = []
    for f in summary["faults"]:
        inj = f["injected_t_s"]
        det, brk = f.get("detected_t_s"), f.get("brake_cmd_t_s")
        faults.append({
            "kind": f["kind"], "target": f["target"], "injected_t_s": inj,
            "detected": det is not None,
            "detection_latency_s": round(det - inj, 6) if det is not None else None,
            "brake_latency_s": round(brk - inj, 6) if brk is not None else None,
            "detected_by": f.get("detected_by"), "detected_reason": f.get("detected_reason")})
    return {
        "seed": sc.seed,
        "passed": not failed,
        "failed": list(failed),
        "final_state": summary.get("final_state"),
        "emergency": bool(em.get("triggered", False)),
        "emergency_reason": em.get("reason"),
        "emergency_t_s": em.get("t_s"),
        "faults": faults,
        "early_fault_declarations": len(early),
        "early_faults": [{"t_s": round(t * 1e-9, 6), "node": who, "reason": r}
                         for t, who, r in early[:EARLY_FAULTS_KEPT]],
        "position_rmse_m": est.get("position_rmse_m"),
        "max_position_error_m": est.get("max_position_error_m"),
        "velocity_rmse_mps": est.get("velocity_rmse_mps"),
        "soc_rmse_pct": soc.get("rmse_pct"),
        "wall_s": summary.get("wall_s"),
        "realtime_factor": summary.get("realtime_factor"),
    }


# --- running the seeds ----------------------------------------------------------------------

def _pool(workers: int, log_level: int) -> cf.ProcessPoolExecutor:
    # spawn: a fresh interpreter per worker, nothing inherited from the parent's state
    return cf.ProcessPoolExecutor(max_workers=workers,
                                  mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_init_worker, initargs=(log_level,))


class _WorkerDied(Exception):
    """The pool broke under this seed's future (its worker, or another, died)."""


def _outcome(fut: cf.Future, seed: int) -> dict[str, Any]:
    try:
        return fut.result()
    except BrokenProcessPool:
        raise _WorkerDied from None
    except Exception as exc:  # a runner that raised, or a record that cannot be pickled back
        return {"seed": seed, "error": _error_text(exc), "error_kind": "exception"}


def run_seeds(scenario: Scenario, seeds: list[int], workers: int,
              runner: Any = run_seed) -> list[dict[str, Any]]:
    """Records of ``runner(scenario, seed)`` for each seed, in the order of ``seeds``.

    A worker process that dies (segfault, ``os._exit``) breaks the whole pool; the seeds it
    took down with it are rerun one per fresh single-process pool, so only the seed that
    kills its process again is recorded as an error."""
    log_level = logging.getLogger().getEffectiveLevel()
    records: list[dict[str, Any] | None] = [None] * len(seeds)
    orphans: list[int] = []
    with _pool(workers, log_level) as pool:
        futures = {pool.submit(runner, scenario, s): i for i, s in enumerate(seeds)}
        try:
            for fut in cf.as_completed(futures):
                i = futures[fut]
                try:
                    records[i] = _outcome(fut, seeds[i])
                except _WorkerDied:
                    orphans.append(i)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    for i in sorted(orphans):
        log.warning("seed %d: its worker pool broke; rerunning it alone", seeds[i])
        with _pool(1, log_level) as solo:
            try:
                records[i] = _outcome(solo.submit(runner, scenario, seeds[i]), seeds[i])
            except _WorkerDied:
                records[i] = {"seed": seeds[i], "error_kind": "exception",
                              "error": "worker process died during the run"}
    return [r for r in records if r is not None]


# --- aggregation ----------------------------------------------------------------------------

def percentiles(values: list[float]) -> dict[str, Any]:
    """n, p50/p90/p99 (numpy's linear interpolation) and max; None figures when empty."""
    if not values:
        return {"n": 0, **{f"p{q}": None for q in PERCENTILES}, "max": None}
    a = np.asarray(values, dtype=float)
    out: dict[str, Any] = {"n": int(a.size)}
    for q in PERCENTILES:
        out[f"p{q}"] = round(float(np.percentile(a, q)), 6)
    out["max"] = round(float(a.max()), 6)
    return out


def _expects_no_emergency(sc: Scenario) -> bool:
    # said outright, or nothing is injected and the scenario does not ask for one
    return sc.expect.emergency is False or (sc.expect.emergency is None and not sc.faults)


def is_false_alarm(sc: Scenario, rec: dict[str, Any]) -> bool:
    """An emergency in a run that expects none, a fault declared before the first
    injection, or an emergency before the first injection."""
    if rec["emergency"] and _expects_no_emergency(sc):
        return True
    if rec["early_fault_declarations"]:
        return True
    first = min((f.at_s for f in sc.faults), default=None)
    t = rec.get("emergency_t_s")
    return first is not None and t is not None and t < first


def aggregate(sc: Scenario, records: list[dict[str, Any]]) -> dict[str, Any]:
    """The sweep's figures from the per-seed records (in seed order)."""
    ok = [r for r in records if "error" not in r]
    errors = [{"seed": r["seed"], "kind": r["error_kind"], "error": r["error"]}
              for r in records if "error" in r]
    failing = [{"seed": r["seed"], "lines": r["failed"]} for r in ok if r["failed"]]
    with_faults = [r for r in ok if r["faults"]]
    all_detected = [r for r in with_faults if all(f["detected"] for f in r["faults"])]
    by_fault: dict[str, dict[str, int]] = {}
    det_lat, brk_lat = [], []
    for r in ok:
        for f in r["faults"]:
            key = f"{f['kind']}@{f['target']}"
            c = by_fault.setdefault(key, {"injected": 0, "detected": 0})
            c["injected"] += 1
            c["detected"] += int(f["detected"])
            if f["detection_latency_s"] is not None:
                det_lat.append(f["detection_latency_s"])
            if f["brake_latency_s"] is not None:
                brk_lat.append(f["brake_latency_s"])
    false_alarm_seeds = [r["seed"] for r in ok if is_false_alarm(sc, r)]

    def col(name: str) -> list[float]:
        return [r[name] for r in ok if r.get(name) is not None]

    return {
        "scenario": sc.name,
        "duration_s": sc.duration_s,
        "seeds": [r["seed"] for r in records],
        "runs": len(records),
        "completed": len(ok),
        "expectations": {"passed": sum(1 for r in ok if r["passed"]), "failed": len(failing),
                         "failures": failing},
        "errors": {"count": len(errors), "runs": errors},
        "detection": {
            "runs_with_faults": len(with_faults),
            "runs_all_detected": len(all_detected),
            "rate": round(len(all_detected) / len(with_faults), 6) if with_faults else None,
            "by_fault": dict(sorted(by_fault.items())),
            "latency_s": percentiles(det_lat),
            "brake_latency_s": percentiles(brk_lat),
        },
        "false_alarms": {"runs": len(false_alarm_seeds),
                         "rate": round(len(false_alarm_seeds) / len(ok), 6) if ok else None,
                         "seeds": false_alarm_seeds},
        "emergency_reasons": dict(sorted(Counter(
            r["emergency_reason"] or "none" for r in ok).items())),
        "final_states": dict(sorted(Counter(str(r["final_state"]) for r in ok).items())),
        "estimation": {k: percentiles(col(k)) for k in
                       ("position_rmse_m", "max_position_error_m", "velocity_rmse_mps")},
        "soc_rmse_pct": percentiles(col("soc_rmse_pct")),
        "realtime_factor": percentiles(col("realtime_factor")),
        "per_seed": records,
    }


# --- the public entry point -----------------------------------------------------------------

def _resolve_workers(workers: int, n_seeds: int) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers {workers}: must be a whole number >= 1")
    cpus = os.cpu_count() or 1
    if workers > cpus:
        log.warning("--workers %d capped to %d (the CPU count)", workers, cpus)
    return max(1, min(workers, cpus, n_seeds))


def _check_seeds(seeds: list[int]) -> None:
    if not seeds:
        raise InputError("--seeds: at least one seed")
    if len(seeds) > MAX_SEEDS:
        raise InputError(f"--seeds {len(seeds)}: at most {MAX_SEEDS}")
    bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, int)
           or not 0 <= s <= SEED_MAX]
    if bad:
        raise InputError(f"seed {bad[0]!r}: seeds must be whole numbers in 0..{SEED_MAX}")


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is not a directory")
    if out.exists() and any(out.iterdir()):
        raise InputError(f"--out {out}: directory exists and is not empty")


def default_out(scenario_name: str) -> Path:
    return Path("runs") / (datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
                           + f"-sweep-{scenario_name}")


def load_for_sweep(scenario: str, duration_s: float | None) -> Scenario:
    """The scenario with its duration override, or InputError."""
    try:
        sc = load_scenario(scenario)
    except ScenarioError as exc:
        raise InputError(str(exc)) from None
    if duration_s is not None:
        if isinstance(duration_s, bool) or not isinstance(duration_s, int | float) or not (
                math.isfinite(duration_s) and 0 < duration_s <= 7200):
            raise InputError(f"--duration {duration_s}: must be in (0, 7200] seconds")
        try:
            sc = sc.with_overrides(duration_s=float(duration_s))
        except ScenarioError as exc:
            raise InputError(f"with --duration: {exc}") from None
    return sc


def run_sweep(scenario: str, seeds: list[int], workers: int, duration_s: float | None = None,
              out: Path | None = None) -> dict[str, Any]:
    """Run ``scenario`` (built-in name or YAML path) once per seed on ``workers`` processes and
    return the aggregate; with ``out``, also write ``sweep.json`` and ``table.txt`` there.

    Bad input raises ``InputError`` before anything runs (and when every run fails on the
    scenario's own content, e.g. a fault aimed at a node that does not exist). ``wall_s`` is
    the sweep's wall time in seconds, process start-up included."""
    sc = load_for_sweep(scenario, duration_s)
    seeds = list(seeds)
    _check_seeds(seeds)
    n_workers = _resolve_workers(workers, len(seeds))
    if out is not None:
        _check_out(Path(out))
    wall0 = time.perf_counter()
    records = run_seeds(sc, seeds, n_workers)
    wall_s = time.perf_counter() - wall0
    input_errors = [r for r in records if r.get("error_kind") == "input"]
    if len(input_errors) == len(records):
        raise InputError(input_errors[0]["error"])
    agg = aggregate(sc, records)
    agg["wall_s"] = round(wall_s, 3)
    agg["workers"] = n_workers
    agg["runs_per_wall_s"] = round(len(records) / wall_s, 4) if wall_s > 0 else None
    if out is not None:
        write_sweep_dir(Path(out), agg)
    return agg


def write_sweep_dir(out: Path, agg: dict[str, Any]) -> None:
    """``sweep.json`` and ``table.txt`` into ``<out>.partial``, renamed at the end."""
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    (tmp / "sweep.json").write_text(json.dumps(agg, indent=2, sort_keys=True) + "\n")
    (tmp / "table.txt").write_text("\n".join(format_table(agg)) + "\n")
    if out.exists():
        out.rmdir()
    os.replace(tmp, out)


# --- the table ------------------------------------------------------------------------------

def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.4g}"


def format_table(agg: dict[str, Any]) -> list[str]:
    """The aggregate as lines of text (printed by the CLI and kept as ``table.txt``)."""
    seeds = agg["seeds"]
    span = f"{seeds[0]}..{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) \
        else ",".join(map(str, seeds[:8])) + ("..." if len(seeds) > 8 else "")
    ex, er, det, fa = agg["expectations"], agg["errors"], agg["detection"], agg["false_alarms"]
    lines = [
        f"sweep {agg['scenario']}  seeds {span} ({agg['runs']} runs, "
        f"{agg['duration_s']:g} s simulated each)  workers {agg['workers']}  "
        f"wall {agg['wall_s']:.1f} s  {_fmt(agg['runs_per_wall_s'])} runs/s",
        f"expectations  passed {ex['passed']}  failed {ex['failed']}  errors {er['count']}",
    ]
    if det["runs_with_faults"]:
        lines.append(f"detection     rate {det['rate']:.3f} ({det['runs_all_detected']}/"
                     f"{det['runs_with_faults']} runs with every injected fault detected)")
    lines.append(f"false alarms  {fa['runs']} runs"
                 + (f" (seeds {', '.join(map(str, fa['seeds'][:10]))})" if fa["seeds"] else ""))
    lines.append(f"{'figure':28s} {'n':>5s} {'p50':>9s} {'p90':>9s} {'p99':>9s} {'max':>9s}")
    rows = [("detection latency s", det["latency_s"]),
            ("brake latency s", det["brake_latency_s"]),
            ("position RMSE m", agg["estimation"]["position_rmse_m"]),
            ("max position error m", agg["estimation"]["max_position_error_m"]),
            ("velocity RMSE m/s", agg["estimation"]["velocity_rmse_mps"]),
            ("SOC RMSE %", agg["soc_rmse_pct"]),
            ("realtime factor (host)", agg["realtime_factor"])]
    for name, p in rows:
        if p["n"]:
            lines.append(f"{name:28s} {p['n']:5d} {_fmt(p['p50']):>9s} {_fmt(p['p90']):>9s} "
                         f"{_fmt(p['p99']):>9s} {_fmt(p['max']):>9s}")
    lines.append("emergency reasons  " + "  ".join(
        f"{k}: {v}" for k, v in agg["emergency_reasons"].items()))
    lines.append("final states       " + "  ".join(
        f"{k}: {v}" for k, v in agg["final_states"].items()))
    for f in ex["failures"]:
        for line in f["lines"]:
            lines.append(f"FAILED seed {f['seed']}: {line}")
    for e in er["runs"]:
        lines.append(f"ERROR seed {e['seed']}: {e['error']}")
    return lines


# --- the CLI --------------------------------------------------------------------------------

def sweep_from_args(args: argparse.Namespace) -> int:
    """``hil-run sweep``: 0 when every run met its expectations, 1 otherwise; bad input
    raises InputError (exit 2 in ``main``)."""
    sc = load_for_sweep(args.scenario, args.duration)
    if args.seeds < 1 or args.seeds > MAX_SEEDS:
        raise InputError(f"--seeds {args.seeds}: must be in 1..{MAX_SEEDS}")
    start = sc.seed if args.seed_start is None else args.seed_start
    if not 0 <= start <= SEED_MAX or start + args.seeds - 1 > SEED_MAX:
        raise InputError(f"--seed-start {start}: seeds {start}..{start + args.seeds - 1} "
                         f"must lie in 0..{SEED_MAX}")
    if args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be >= 1")
    cpus = os.cpu_count() or 1
    if args.workers > cpus:
        print(f"hil-run sweep: note: --workers {args.workers} capped to {cpus} (the CPU count)",
              file=sys.stderr)
    out = Path(args.out) if args.out else default_out(sc.name)
    agg = run_sweep(args.scenario, list(range(start, start + args.seeds)), args.workers,
                    duration_s=args.duration, out=out)
    if not args.quiet:
        for line in format_table(agg):
            print(line)
        print(f"sweep directory: {out}")
    bad = agg["expectations"]["failed"] + agg["errors"]["count"]
    if bad and args.quiet:
        print(f"hil-run sweep: {bad} of {agg['runs']} runs failed; see {out / 'sweep.json'}",
              file=sys.stderr)
    return 1 if bad else 0
