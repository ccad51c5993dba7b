"""BMS benchmark: DEKF state of charge and ICC cell-fault detection on the simulated pack.

Run from the repository root::

    python -m bench.bms_bench [--quick] [--workers N] [--healthy-hours H]

It writes ``bench-results/bms.json`` and prints a table with PASS/MISS against the targets
(it never fails). Truth comes from ``sim_backend.battery.BatteryPack`` (108 LFP cells); the
firmware algorithms see only what a BQ76940-class monitor and a Hall current sensor would
report: cell voltages with a per-channel static offset, white noise and 0.382 mV
quantisation, and a pack current with noise and a small bias.

Sections of the JSON:

* ``soc``: 108-cell DEKF on a repeated pod profile (150-300 A accelerations of ~10 s,
  coast, regenerative braking, station rests, occasional long rests). RMSE over all cells
  and the whole run from a stored SOC with 1 % error; convergence from a 20 % low start
  (prior sigma 20 %) with the true SOC in the top knee (~97 %, where the LFP OCV is
  observable) and the BMS booting at rest before the runs, plus two harder variants
  reported as they come (92 %: the shallow 90-95 % segment; 97 % but starting under load);
  step cost of one all-cells update.
* ``icc``: the internal-short detector (``firmware.bms.short_detector``, one per BQ76940)
  on the pack read the way the pod reads it (``bench.bms_chain``); the campaign is
  ``bench/bms_short_bench.py``: shorts of 0.05-2 ohm on a random cell in each phase of a pod
  run (drive, coast, brake, rest) after a warm-up and at cold starts, latency to the first
  flag of that cell; false alarms over 20 one-hour healthy runs (bench and nominal-like
  profiles, each from a cold boot); detection against the cell-ADC noise and against a
  misaligned current. ``icc.detection_rate`` keeps its meaning: shorts of 1 ohm or less
  flagged within 1 s.
* ``meta``: wall time (``wall_s``, also ``bench_wall_s``), workers, CPU seconds.

All jobs (the SOC section, the PyBaMM check when installed, every ICC run) share one process
pool (``--workers``, default every CPU); every seed is fixed.

The benchmark is the only place that may import both the simulation and the firmware.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib
import json
import math
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware.bms.soc_dekf import DekfConfig, SocDekf
from sim_backend.battery import BatteryPack

# ---------------------------------------------------------------------------- measurement


@dataclass(frozen=True)
class SensorModel:
    """What the firmware sees of the truth."""

    lsb_v: float = 0.382e-3  # BQ76940 cell ADC, ~365-396 uV/LSB (LibreSolar; TI E2E 838739)
    noise_v: float = 2.0e-3  # white, per sample
    offset_std_v: float = 1.0e-3  # static per-channel error
    current_noise_a: float = 0.5  # Hall sensor, per instantaneous sample
    current_bias_a: float = 0.1
    cc_noise_a: float = 0.05  # interval-mean (coulomb-counter) current noise


class Sensors:
    """Seeded measurement chain for one pack."""

    def __init__(self, n_cells: int, rng: np.random.Generator, model: SensorModel) -> None:
        self.m = model
        self.rng = rng
        self.offset_v = model.offset_std_v * rng.standard_normal(n_cells)
        self.n = n_cells

    def voltages(self, true_v: np.ndarray) -> np.ndarray:
        v = true_v + self.offset_v + self.m.noise_v * self.rng.standard_normal(self.n)
        return np.round(v / self.m.lsb_v) * self.m.lsb_v

    def current(self, true_a: float) -> float:
        return true_a + self.m.current_bias_a + self.m.current_noise_a * self.rng.standard_normal()

    def mean_current(self, true_mean_a: float) -> float:
        return true_mean_a + self.m.current_bias_a + self.m.cc_noise_a * self.rng.standard_normal()


# ---------------------------------------------------------------------------- load profile


@dataclass
class Profile:
    """Pack current and pod kinematics sampled every ``dt_s``."""

    dt_s: float
    current_a: np.ndarray
    accel_mps2: np.ndarray
    velocity_mps: np.ndarray
    rpm: np.ndarray
    #: start index of each dynamic phase (for fault injection)
    run_starts: list[int] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return len(self.current_a) * self.dt_s


WHEEL_RADIUS_M = 0.1


def pod_profile(
    rng: np.random.Generator,
    duration_s: float,
    dt_s: float,
    lead_rest_s: float = 30.0,
    long_rest_prob: float = 0.15,
) -> Profile:
    """Repeated pod runs: accelerate at 150-300 A for ~10 s, coast, regenerative braking
    to standstill, rest in the station; now and then a long rest. Current ramps over 0.5 s
    (a motor controller does not step). + = discharge."""
    cur: list[float] = []
    acc: list[float] = []
    vel: list[float] = []
    starts: list[int] = []
    v = 0.0

    def hold(i_target: float, a_mps2: float, dur_s: float, ramp_s: float = 0.5) -> None:
        nonlocal v
        n = max(1, int(round(dur_s / dt_s)))
        i0 = cur[-1] if cur else 0.0
        nr = max(1, int(round(ramp_s / dt_s)))
        for k in range(n):
            cur.append(i0 + (i_target - i0) * min(1.0, (k + 1) / nr))
            v = max(0.0, v + a_mps2 * dt_s)
            acc.append(a_mps2 if v > 0.0 or a_mps2 > 0.0 else 0.0)
            vel.append(v)

    hold(0.0, 0.0, lead_rest_s)
    while len(cur) * dt_s < duration_s:
        starts.append(len(cur))
        i_acc = rng.uniform(150.0, 300.0)
        t_acc = rng.uniform(8.0, 12.0)
        a_acc = 0.03 * i_acc  # ~4.5-9 m/s^2 for a 250 kg pod
        hold(i_acc, a_acc, t_acc)
        hold(rng.uniform(2.0, 10.0), -0.3, rng.uniform(5.0, 15.0))
        t_brk = rng.uniform(6.0, 10.0)
        hold(-rng.uniform(60.0, 120.0), -v / t_brk, t_brk)
        v = 0.0
        hold(0.0, 0.0, rng.uniform(20.0, 60.0))
        if rng.random() < long_rest_prob:
            hold(0.0, 0.0, rng.uniform(120.0, 300.0))
    n = int(round(duration_s / dt_s))
    vel_a = np.array(vel[:n])
    return Profile(
        dt_s=dt_s,
        current_a=np.array(cur[:n]),
        accel_mps2=np.array(acc[:n]),
        velocity_mps=vel_a,
        rpm=vel_a / (2.0 * math.pi * WHEEL_RADIUS_M) * 60.0,
        run_starts=[s for s in starts if s < n],
    )


# ---------------------------------------------------------------------------- SOC


SIM_DT_S = 0.05
BQ_PERIOD_S = 0.25  # the cell monitor delivers a full set of voltages every 250 ms


def run_soc(
    seed: int,
    duration_s: float,
    true_soc0: float,
    init_error: float | None,
    init_std: float,
    cfg: DekfConfig | None = None,
    sensors: SensorModel | None = None,
    lead_rest_s: float = 30.0,
) -> dict[str, np.ndarray]:
    """One SOC run on the 108-cell pack. ``init_error=None``: the estimator starts from a
    stored SOC with a 1 % (1 sigma) error per cell; else from truth + ``init_error``."""
    rng = np.random.default_rng([seed, 101])
    pack = BatteryPack.hv(np.random.default_rng([seed, 1]), initial_soc=true_soc0)
    sens = Sensors(pack.n_cells, np.random.default_rng([seed, 2]), sensors or SensorModel())
    prof = pod_profile(np.random.default_rng([seed, 3]), duration_s, SIM_DT_S, lead_rest_s)
    if init_error is None:
        soc0 = pack.true_soc() + 0.01 * rng.standard_normal(pack.n_cells)
    else:
        soc0 = pack.true_soc() + init_error
    est = SocDekf(pack.n_cells, cfg or DekfConfig(), initial_soc=soc0)
    est.reset_soc(soc0, init_std)
    every = int(round(BQ_PERIOD_S / SIM_DT_S))
    t_list, err_list, true_list = [], [], []
    acc = 0.0
    for k, i_a in enumerate(prof.current_a):
        pack.step(SIM_DT_S, float(i_a))
        acc += float(i_a)
        if (k + 1) % every:
            continue
        v = sens.voltages(pack.cell_voltages_v())
        i_mean = sens.mean_current(acc / every)
        est.step(v, sens.current(float(i_a)), BQ_PERIOD_S, mean_current_a=i_mean)
        acc = 0.0
        truth = pack.true_soc()
        t_list.append((k + 1) * SIM_DT_S)
        err_list.append(est.soc - truth)
        true_list.append(truth)
    return {"t_s": np.array(t_list), "err": np.array(err_list), "true": np.array(true_list)}


def soc_step_cost_us(n_cells: int = 108, steps: int = 3000, stat: str = "median") -> float:
    """Cost of one all-cells DEKF step (perf_counter_ns over blocks of 100 steps): the
    median block, or the fastest one (``stat="min"``, least disturbed by other load)."""
    rng = np.random.default_rng(7)
    est = SocDekf(n_cells, DekfConfig(), initial_soc=0.8)
    v = 3.3 + 0.002 * rng.standard_normal((steps, n_cells))
    cur = 150.0 * np.sin(np.arange(steps) * 0.05)
    for k in range(200):  # warm-up
        est.step(v[k], float(cur[k]), BQ_PERIOD_S)
    blocks = []
    block = 100
    for b in range(steps // block):
        t0 = time.perf_counter_ns()
        for k in range(b * block, (b + 1) * block):
            est.step(v[k], float(cur[k]), BQ_PERIOD_S)
        blocks.append((time.perf_counter_ns() - t0) / block / 1e3)
    return float(np.min(blocks) if stat == "min" else np.median(blocks))


def converge_time_s(t_s: np.ndarray, err: np.ndarray, tol: float = 0.02) -> np.ndarray:
    """Per cell: the first time after which |error| stays below ``tol`` to the end."""
    bad = np.abs(err) >= tol
    out = np.zeros(err.shape[1])
    for j in range(err.shape[1]):
        idx = np.nonzero(bad[:, j])[0]
        out[j] = 0.0 if idx.size == 0 else (np.inf if idx[-1] == len(t_s) - 1 else t_s[idx[-1] + 1])
    return out


# ---------------------------------------------------------------------------- ICC
# The internal-short campaign lives in bench/bms_short_bench.py (it imports this module's
# load profile, so it is imported late, in main).


def _pybamm_job(quick: bool) -> dict[str, object]:
    """The PyBaMM SOC check of ``bench.bms_pybamm`` (its section function), or why not: a
    check that cannot run is reported, it does not take the hours of the ICC runs with it."""
    try:
        from bench import bms_pybamm

        fn = getattr(bms_pybamm, "pybamm_section", None) or bms_pybamm.pybamm_check
        return dict(fn(quick))
    except ImportError as exc:  # PyBaMM is the optional ``bench`` extra
        return {"pybamm_skipped": f"{type(exc).__name__}: {exc}"}
    except Exception as exc:  # reported in the JSON instead
        return {"pybamm_error": f"{type(exc).__name__}: {exc}"}


def _soc_job(quick: bool) -> dict[str, object]:
    """``soc_section`` on a worker; a failure is reported in the JSON and the table."""
    try:
        return soc_section(quick)
    except Exception as exc:  # reported in the JSON instead
        return {"error": f"{type(exc).__name__}: {exc}"}


# ---------------------------------------------------------------------------- report


TARGETS = {
    "soc_rmse_pct": 1.0,
    "soc_converge_s": 300.0,
    "soc_step_cost_us": 1000.0,
    # shorts <= 1 ohm (0.05 .. 1 ohm, every phase), that cell flagged, at the model's noise
    "icc_detection_rate": 0.95,  # within 1 s
    "icc_detection_rate_0p5s": 0.95,  # within 0.5 s
    # 1 and 0.5 ohm within 1 s with 1 mV of cell-ADC noise
    "icc_detection_rate_1s_at_1mV": 0.95,
    # 0.05 ohm flagged by the first conversion whose slot window follows the short
    "icc_first_conversion_rate_0p05": 0.95,
    "icc_false_alarms": 0,
    "icc_nominal_hours": 20.0,  # healthy hours the false-alarm count must cover
}


def _mark(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def _fmt(v: object, spec: str = ".3g") -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def soc_section(quick: bool) -> dict[str, object]:
    """SOC accuracy, convergence and step cost."""
    rmse_run = run_soc(
        seed=0,
        duration_s=1200.0 if quick else 2400.0,
        true_soc0=0.95,
        init_error=None,
        init_std=0.02,
    )
    err = rmse_run["err"]
    per_cell = np.sqrt(np.mean(err**2, axis=0))
    out: dict[str, object] = {
        "rmse_pct": 100.0 * float(np.sqrt(np.mean(err**2))),
        "pack_rmse_pct": 100.0 * float(np.sqrt(np.mean(err.mean(axis=1) ** 2))),
        "worst_cell_rmse_pct": 100.0 * float(per_cell.max()),
        "max_error_pct": 100.0 * float(np.abs(err).max()),
        "rmse_run": {
            "duration_s": float(rmse_run["t_s"][-1]),
            "true_soc_start_end": [
                float(rmse_run["true"][0].mean()),
                float(rmse_run["true"][-1].mean()),
            ],
            "init": "stored SOC with 1 % (1 sigma) error per cell, prior sigma 2 %",
        },
    }
    conv_cases = {
        "knee_97pct_boot_at_rest": dict(true_soc0=0.97, lead_rest_s=30.0),
        "shallow_92pct_boot_at_rest": dict(true_soc0=0.92, lead_rest_s=30.0),
        "knee_97pct_start_under_load": dict(true_soc0=0.97, lead_rest_s=0.0),
    }
    conv: dict[str, object] = {}
    for name, kw in conv_cases.items():
        r = run_soc(
            seed=1, duration_s=600.0 if quick else 900.0, init_error=-0.2, init_std=0.2, **kw
        )  # type: ignore[arg-type]
        ct = converge_time_s(r["t_s"], r["err"])
        fin = np.isfinite(ct)
        conv[name] = {
            "converge_s_max": float(ct.max()) if fin.all() else None,
            "converge_s_p50": float(np.median(ct)) if np.isfinite(np.median(ct)) else None,
            "cells_converged_within_300s": float(np.mean(ct <= 300.0)),
            "rmse_after_300s_pct": 100.0 * float(np.sqrt(np.mean(r["err"][r["t_s"] > 300.0] ** 2))),
        }
    head = conv["knee_97pct_boot_at_rest"]
    out["converge_s_from_20pct"] = head["converge_s_max"]  # type: ignore[index]
    out["convergence"] = conv
    out["convergence_note"] = (
        "estimator starts 20 % SOC low (prior sigma 20 %) on all 108 cells; headline case: "
        "true SOC ~97 % (top knee of the LFP curve, where OCV is observable), the BMS boots "
        "with the pod at rest for 30 s, then the dynamic profile runs. Converged = |error| "
        "< 2 % from then to the end of the 900 s run; the headline is the slowest cell."
    )
    out["step_cost_us_all_cells"] = soc_step_cost_us()
    out["step_cost_us_all_cells_min_block"] = soc_step_cost_us(stat="min")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer seeds and hours (smoke run)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--healthy-hours", type=int, default=None,
                    help="one-hour healthy runs for the false-alarm count (default 20; "
                         "--quick: two short runs)")
    ap.add_argument("--out", default="bench-results/bms.json")
    ap.add_argument("--fresh", action="store_true",
                    help="ignore the finished ICC runs kept next to --out (a stopped run "
                         "otherwise resumes; the figures are the same)")
    args = ap.parse_args(argv)
    if args.workers < 1 or (args.healthy_hours is not None and args.healthy_hours < 1):
        ap.error("--workers and --healthy-hours must be at least 1")
    t0 = time.perf_counter()
    # the functions the workers run are taken from the importable module, also when this
    # file runs as __main__
    this = importlib.import_module("bench.bms_bench")
    from bench import bms_short_bench as sb

    sources = _source_digests()
    sizes = sb.QUICK if args.quick else sb.FULL
    if args.healthy_hours is not None:
        sizes = dataclasses.replace(sizes, healthy_runs=args.healthy_hours,
                                    healthy_run_s=3600.0)
    jobs = [*sb.plan(sizes),
            # started first: short, and a failure shows at once
            sb.Job(("pybamm",), this._pybamm_job, (args.quick,), 2e9, cacheable=False),
            sb.Job(("soc",), this._soc_job, (args.quick,), 1e9, cacheable=False)]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cache = out.with_name(out.stem + ".runs.jsonl")
    if args.fresh and cache.exists():
        cache.unlink()
    digest = sb.computation_digest()
    print(f"bms bench: {len(jobs)} jobs on {args.workers} workers"
          f"{' (quick)' if args.quick else ''}", file=sys.stderr, flush=True)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        stats: dict[str, int] = {}
        res = sb.run_jobs(pool, jobs, cache=cache, digest=digest, stats=stats)
    soc = dict(res.pop(("soc",)))
    pyb = res.pop(("pybamm",))
    if all(k.startswith("pybamm") for k in pyb):
        soc.update(pyb)
    else:
        soc["pybamm"] = pyb
    icc = sb.summarise(sizes, res)
    wall = time.perf_counter() - t0
    result = {
        "soc": soc,
        "icc": icc,
        "setup": {
            "cells": 108,
            "sim_dt_s": SIM_DT_S,
            "soc_sample_period_s": BQ_PERIOD_S,
            "sensors": SensorModel().__dict__,
            "icc_chain": "bench.bms_chain.PackChain: 10 ms truth steps, nine BQ76940s, 50 ms "
                         "slots at a random phase each, 100 Hz Hall current",
            "icc_fault_observation_s": sizes.observe_s,
            "icc_cell_adc_noise_v": icc["setup"]["chain"]["noise_v"],
        },
        "targets": TARGETS,
        "bench_wall_s": wall,
        "meta": {
            "wall_s": wall,
            "workers": args.workers,
            "cpu_count": os.cpu_count(),
            "quick": args.quick,
            "jobs": len(jobs),
            "cpu_s": icc["cpu_s"],
            "sources_sha256_12": sources,
            "runs_cache": str(cache),
            "runs_digest": digest,
            "jobs_from_cache": stats.get("from_cache", 0),
            "jobs_run": stats.get("run", 0),
        },
    }
    out.write_text(json.dumps(result, indent=2, default=float) + "\n")
    print_table(result)
    print(f"wrote {out}  ({wall:.0f} s wall, {args.workers} workers)")
    return 0


def _source_digests() -> dict[str, str]:
    """Short digests of the files the ICC figures depend on, as read at the start (the
    workers run what was loaded then)."""
    import firmware.bms.short_detector
    import firmware.bms.slot_current
    import sim_backend.battery
    from bench import bms_chain, bms_short_bench

    mods = (firmware.bms.short_detector, firmware.bms.slot_current, bms_chain, bms_short_bench)
    files = [Path(m.__file__).resolve() for m in mods] + [Path(__file__).resolve()]
    files += sorted(Path(sim_backend.battery.__file__).resolve().parent.glob("*.py"))
    root = Path(__file__).resolve().parent.parent
    return {str(f.relative_to(root)): hashlib.sha256(f.read_bytes()).hexdigest()[:12]
            for f in files}


def _ge(v: object, target: float) -> bool:
    return isinstance(v, (int, float)) and v >= target


def _rates_text(d: dict[str, Any]) -> str:
    return f"{_fmt(d.get('detection_rate_0p5s'))} / {_fmt(d.get('detection_rate_1s'))}"


def print_table(res: dict[str, Any]) -> None:
    """The human-readable summary with PASS/MISS against the targets (never an exit code),
    then what each ICC figure is."""
    soc = res["soc"]
    icc = res["icc"]
    rows: list[tuple[str, str, str, str]] = []

    def add(label: str, value: str, target: str = "", ok: bool | None = None) -> None:
        rows.append((label, value, target, "" if ok is None else _mark(ok)))

    if "error" in soc:
        add("SOC section failed", str(soc["error"])[:60])
    else:
        _soc_rows(soc, add)
    _icc_rows(icc, add)
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    print(f"{'metric'.ljust(w0)}  {'value'.rjust(w1)}  {'target':>10}  result")
    for a, b, c, d in rows:
        print(f"{a.ljust(w0)}  {b.rjust(w1)}  {c:>10}  {d}")
    _icc_legend(icc)


def _soc_rows(soc: dict[str, Any], add: Callable[..., None]) -> None:
    add("SOC RMSE, all cells (%)", _fmt(soc["rmse_pct"]), "<= 1", soc["rmse_pct"] <= 1.0)
    add("SOC RMSE, pack mean (%)", _fmt(soc["pack_rmse_pct"]))
    add("SOC RMSE, worst cell (%)", _fmt(soc["worst_cell_rmse_pct"]))
    add("SOC max error (%)", _fmt(soc["max_error_pct"]))
    conv = soc["converge_s_from_20pct"]
    ok_conv = conv is not None and conv <= TARGETS["soc_converge_s"]
    add("SOC 20 % low -> < 2 %, knee, slowest cell (s)", _fmt(conv), "<= 300", ok_conv)
    for name, c in soc["convergence"].items():
        add(f"  {name}: cells < 2 % within 300 s", _fmt(c["cells_converged_within_300s"]))
    cost = soc["step_cost_us_all_cells"]
    add("DEKF step, 108 cells (us)", _fmt(cost, ".0f"), "< 1000", cost < 1000.0)
    if "pybamm_rmse_pct" in soc:
        add("SOC vs PyBaMM cell, RMSE (%)", _fmt(soc["pybamm_rmse_pct"]))
    elif "pybamm_skipped" in soc or "pybamm_error" in soc:
        add("SOC vs PyBaMM cell", "skipped" if "pybamm_skipped" in soc else "failed")


def _icc_rows(icc: dict[str, Any], add: Callable[..., None]) -> None:
    noise_mv = 1e3 * float(icc["setup"]["chain"]["noise_v"])
    t = TARGETS
    v = icc["detection_rate_0p5s"]
    add(f"ICC <= 1 ohm, that cell flagged <= 0.5 s ({noise_mv:.3g} mV)", _fmt(v), ">= 0.95",
        _ge(v, t["icc_detection_rate_0p5s"]))
    v = icc["detection_rate"]
    add("ICC <= 1 ohm, that cell flagged <= 1 s", _fmt(v), ">= 0.95",
        _ge(v, t["icc_detection_rate"]))
    add("  latency p50 / p95 (s)",
        f"{_fmt(icc['latency_s_p50'])} / {_fmt(icc['latency_s_p95'])}")
    for ph, d in icc["by_phase_small"].items():
        add(f"  {ph}: <= 0.5 s / <= 1 s  (n {d['n']})", _rates_text(d))
    v = icc["first_conversion_rate_0p05"]
    add("ICC 0.05 ohm flagged at the first conversion", _fmt(v), ">= 0.95",
        _ge(v, t["icc_first_conversion_rate_0p05"]))
    for r, d in icc["by_resistance"].items():
        add(f"  {r} ohm: <= 0.5 s / <= 1 s  (n {d['n']})", _rates_text(d))
        add("    latency p50 / p95 (s), wrong cell first",
            f"{_fmt(d['latency_s_p50'])} / {_fmt(d['latency_s_p95'])}, {d['wrong_cell_first']}")
        worst = [(ph, e) for ph, e in d["by_phase"].items()
                 if e["detection_rate_0p5s"] < 1.0]
        for ph, e in worst:
            add(f"    {ph}: <= 0.5 s / <= 1 s  (n {e['n']})", _rates_text(e))
    cold = icc["cold_start"]
    add(f"ICC cold start (short < {cold['injection_window_s'][1]:g} s after boot), <= 1 ohm",
        _rates_text(cold))
    for r, d in cold["by_resistance"].items():
        add(f"  {r} ohm: <= 0.5 s / <= 1 s  (n {d['n']})", _rates_text(d))
    add("  0.05 ohm at the first conversion", _fmt(cold["first_conversion_rate_0p05"]))
    fa, hours = icc["false_alarms"], icc["false_alarm_hours"]
    add("ICC false alarms / healthy hours", f"{fa} / {hours:.1f}",
        f"0 / >= {t['icc_nominal_hours']:g}",
        fa == t["icc_false_alarms"] and hours >= t["icc_nominal_hours"] - 1e-9)
    for kind, d in icc["false_alarms_by_profile"].items():
        add(f"  {kind} profile: false alarms / hours, worst z",
            f"{d['false_alarms']} / {d['hours']:.1f}, {_fmt(d['worst_z'])}")
    add("  worst step statistic, healthy (flags below -6.5)", _fmt(icc["worst_z_healthy"]))
    add("  flags in the fault runs' warm-ups / monitor-hours",
        f"{icc['warmup_false_alarms']} / {icc['warmup_monitor_hours']:.2f}")
    at1 = icc["noise_curve"].get("1", {}).get("pooled", {}).get("detection_rate_1s")
    add("ICC 1 and 0.5 ohm <= 1 s at 1 mV noise", _fmt(at1), ">= 0.95",
        _ge(at1, t["icc_detection_rate_1s_at_1mV"]))
    for mv, pt in icc["noise_curve"].items():
        tag = " (model)" if pt.get("model_datasheet") else ""
        add(f"  noise {mv} mV{tag}: 1 ohm | 0.5 ohm, <= 0.5 s / <= 1 s",
            f"{_rates_text(pt['1'])} | {_rates_text(pt['0.5'])}")
    for ms, pt in icc["misalignment_curve"].items():
        add(f"  current {ms} ms late: 1 ohm | 0.5 ohm; false alarms / h",
            f"{_rates_text(pt['1'])} | {_rates_text(pt['0.5'])}; "
            f"{pt['false_alarms']} / {pt['healthy_hours']:.2f}")


def _icc_legend(icc: dict[str, Any]) -> None:
    s = icc["setup"]
    print(
        "\nICC figures (firmware MonitorShortDetector on bench.bms_chain.PackChain):\n"
        f"  rates: share of seeds whose shorted cell is the one flagged within 0.5 s / 1 s "
        f"of the injection; {icc['seeds']} warm seeds, phases in turn, each seed with every "
        "resistance from the same state\n"
        "  drive = launch incl. its ramp, coast, brake = regen incl. its ramp, rest = "
        "standstill; injected in the 2nd or 3rd pod run\n"
        f"  latency p50/p95 over all seeds, a miss counting as beyond the {s['observe_s']:g} s "
        "observation ('-': the percentile is a miss)\n"
        "  wrong cell first: another cell of the monitor flagged before the shorted one (it "
        "latches: a miss)\n"
        "  first conversion: flagged by the end of the first cycle whose slot window for "
        "that cell starts after the short\n"
        f"  false alarms: flags on {s['healthy_runs']} healthy runs of "
        f"{s['healthy_run_s']:g} s, each from a cold boot, bench and nominal-like (87 A, hard "
        "cut) profiles in turn; the pod parks (0 A) from its next run once the lowest cell is "
        f"under {100 * icc.get('healthy_soc_floor', 0.1):g} % SOC\n"
        f"  noise / misalignment curves: the first {s['curve_seeds']} warm scenarios with "
        "1 and 0.5 ohm; 'pooled' = both resistances; misalignment false alarms on "
        f"{s['misalign_healthy_s_per_profile']:g} s of each profile per point"
    )


if __name__ == "__main__":
    raise SystemExit(main())
