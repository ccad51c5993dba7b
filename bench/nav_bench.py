"""Pose-estimation benchmark: the paper's filter vs ours vs raw sensors (and filterpy for cost).

Run from the repository root::

    python -m bench.nav_bench [--paper-seeds 50] [--run-seeds 5] [--timing-rounds 15]

Writes ``bench-results/nav.json`` and prints the tables.  Sections:

* ``paper_trajectory``: the paper's ~120-step Results trajectory (see
  ``harness.nav.paper_trajectory`` for how its text is turned into numbers), RMSE of the raw
  sensors, of the paper's hierarchical filter and of ours, averaged over ``--paper-seeds`` seeds,
  plus seed 0 and the paper's own figures.  RMSE is the true root-mean-square error.
* ``full_run``: the seeded synthetic 1250 m run (``harness.nav.synthetic_run``) with all sensors,
  without strips, with each sensor dropped in turn and a few fault cases, over ``--run-seeds``
  seeds.
* ``step_cost_us``: per-step cost of ``PaperHierarchicalKF.step``, ``PoseEstimator.step`` and a
  filterpy ``KalmanFilter`` with the same F, Q, H, R as our filter's linear core, measured in one
  run, interleaved block by block, with ``time.perf_counter_ns``.
* ``targets``: PASS/MISS against the targets in the brief (informational, never fails).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from firmware.nav.attitude import AttitudeAverager, quat_angle_rad
from firmware.nav.paper_kf import PaperHierarchicalKF
from firmware.nav.pose_ekf import PoseEstimator
from firmware.nav.types import NavInputs, PoseEstimate
from harness.nav.paper_trajectory import (
    PAPER_FIGURES,
    PaperTrajectoryConfig,
    paper_kf_config,
    paper_trajectory,
    pose_config,
    rmse,
)
from harness.nav.synthetic_run import (
    SyntheticRunConfig,
    generate_run,
    paper_config_for,
    pose_config_for,
)

OUT_DIR = Path("bench-results")
QUANTITIES = (
    ("acceleration", "accel_mps2"),
    ("velocity", "velocity_mps"),
    ("position", "position_m"),
)

SCENARIOS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "drop_strips": {"drop": frozenset({"strips"})},
    "drop_imu1": {"drop": frozenset({"imu1"})},
    "drop_imu2": {"drop": frozenset({"imu2"})},
    "drop_tach": {"drop": frozenset({"tach"})},
    "drop_encoder": {"drop": frozenset({"encoder"})},
    "drop_both_imus": {"drop": frozenset({"imu1", "imu2"})},
    "drop_encoder_and_strips": {"drop": frozenset({"encoder", "strips"})},
    "encoder_gap_2s": {"dropouts": (("encoder", 10.0, 12.0),)},
    "wheel_slip": {"slip": True},
    "wheel_slip_no_encoder": {"slip": True, "drop": frozenset({"encoder"})},
    "strip_faults": {"strip_miss_prob": 0.1, "spurious_strip_rate_hz": 0.2},
}

TARGETS = {
    "paper_accel_rmse_mps2": 1.5,
    "paper_velocity_rmse_mps": 4.0,
    "full_run_position_rmse_m": 0.5,
    "full_run_max_position_error_m": 2.0,
    "step_cost_ratio_filterpy_over_ours": 5.0,
}


# ---------------------------------------------------------------------- helpers
def _run(est: Any, inputs: list[NavInputs]) -> list[PoseEstimate]:
    step = est.step
    return [step(i) for i in inputs]


def _series(outs: list[PoseEstimate], field: str) -> np.ndarray:
    return np.array([getattr(o, field) for o in outs])


def _fmt(v: float) -> str:
    return f"{v:10.3f}" if abs(v) < 1e4 else f"{v:10.3g}"


# ---------------------------------------------------------------------- paper trajectory
def paper_section(n_seeds: int) -> dict[str, Any]:
    """RMSE on the paper trajectory over ``n_seeds`` seeds (and seed 0 alone)."""
    rows: dict[str, list[list[float]]] = {q: [] for q, _ in QUANTITIES}
    for seed in range(n_seeds):
        cfg = PaperTrajectoryConfig(seed=seed)
        tr = paper_trajectory(cfg)
        paper = _run(PaperHierarchicalKF(paper_kf_config(cfg)), tr.inputs)
        ours = _run(PoseEstimator(pose_config(cfg)), tr.inputs)
        raw = {"acceleration": tr.imu, "velocity": tr.raw_velocity, "position": tr.raw_position}
        truth = {"acceleration": tr.a, "velocity": tr.v, "position": tr.x}
        for q, field in QUANTITIES:
            rows[q].append([
                rmse(raw[q], truth[q]),
                rmse(_series(paper, field), truth[q]),
                rmse(_series(ours, field), truth[q]),
            ])
    out: dict[str, Any] = {"n_seeds": n_seeds, "steps": PaperTrajectoryConfig().n_steps}
    seed0: dict[str, Any] = {}
    for q, _ in QUANTITIES:
        arr = np.array(rows[q])
        mean = arr.mean(axis=0)
        out[q] = {
            "raw_rmse": float(mean[0]),
            "paper_method_rmse": float(mean[1]),
            "ours_rmse": float(mean[2]),
            "ours_rmse_std_over_seeds": float(arr[:, 2].std()),
            "paper_figures": PAPER_FIGURES.get(q),
        }
        seed0[q] = {
            "raw_rmse": float(arr[0, 0]),
            "paper_method_rmse": float(arr[0, 1]),
            "ours_rmse": float(arr[0, 2]),
        }
    out["seed0"] = seed0
    out["notes"] = [
        "true RMSE sqrt(mean(e^2)); the paper's printed formula lacks the square",
        "acceleration: IMU sigma 10 (measurement), planned curve = truth + N(0, 5^2) (process)",
        "velocity: tach sigma 35 (measurement), process 10 (the paper's raw 35.97 implies 35 is "
        "the sensor)",
        "position: not specified by the paper; encoder sigma 10 m, process 5 m, no strips",
        "ours uses only the plan, the measurements and the noise figures (never the truth)",
    ]
    return out


def print_paper(sec: dict[str, Any]) -> None:
    print(f"\n== paper trajectory ({sec['steps']} steps, mean over {sec['n_seeds']} seeds; "
          "seed 0 in brackets) ==")
    hdr = (f"{'quantity':13s}|{'paper raw':>11s} |{'paper KF':>10s} |{'our raw':>18s} |"
           f"{'paper-method':>20s} |{'our estimator':>20s}")
    print(hdr)
    print("-" * len(hdr))
    for q, _ in QUANTITIES:
        d = sec[q]
        s0 = sec["seed0"][q]
        fig = d["paper_figures"] or {}
        pr = f"{fig['raw_rmse']:10.2f}" if fig else f"{'-':>10s}"
        pk = f"{fig['kf_rmse']:9.2f}" if fig else f"{'-':>9s}"
        print(f"{q:13s}|{pr} |{pk} |{d['raw_rmse']:8.2f} [{s0['raw_rmse']:7.2f}] |"
              f"{d['paper_method_rmse']:9.2f} [{s0['paper_method_rmse']:8.2f}] |"
              f"{d['ours_rmse']:9.2f} [{s0['ours_rmse']:8.2f}]")


# ---------------------------------------------------------------------- full run
def _run_metrics(run: Any, outs: list[PoseEstimate]) -> dict[str, Any]:
    x = _series(outs, "position_m")
    v = _series(outs, "velocity_mps")
    err = x - run.x
    div = [o for o in outs if o.diverged]
    first = div[0] if div else None
    crossed_final = len(run.strip_cross_t_ns)
    return {
        "pos_rmse_m": rmse(x, run.x),
        "vel_rmse_mps": rmse(v, run.v),
        "max_pos_err_m": float(np.max(np.abs(err))),
        "final_pos_err_m": float(err[-1]),
        "diverged_ticks": len(div),
        "first_divergence_s": None if first is None else first.t_ns * 1e-9,
        "divergence_reasons": sorted({o.diverged_reason for o in div}),
        "strips_seen": outs[-1].strips_seen,
        "strips_missed": outs[-1].strips_missed,
        "strips_crossed": crossed_final,
        "extra_strips": max(0, outs[-1].strips_seen - crossed_final),
    }


def _nees(run: Any, est: PoseEstimator) -> tuple[float, float]:
    """Mean NEES of [x, v] and [x, v, a] over the run (filter stepped here)."""
    n2 = n3 = 0.0
    for k, inp in enumerate(run.inputs):
        est.step(inp)
        e = est.state[:3] - np.array([run.x[k], run.v[k], run.a[k]])
        p = est.covariance[:3, :3]
        n2 += float(e[:2] @ np.linalg.solve(p[:2, :2], e[:2]))
        n3 += float(e @ np.linalg.solve(p, e))
    n = len(run.inputs)
    return n2 / n, n3 / n


def full_run_section(n_seeds: int) -> dict[str, Any]:
    """Every scenario over ``n_seeds`` seeds, ours and the paper filter."""
    out: dict[str, Any] = {"n_seeds": n_seeds, "scenarios": {}}
    for name, kw in SCENARIOS.items():
        per: dict[str, list[dict[str, Any]]] = {"ours": [], "paper_method": []}
        for seed in range(n_seeds):
            run = generate_run(SyntheticRunConfig(seed=seed, **kw))
            per["ours"].append(_run_metrics(run, _run(PoseEstimator(pose_config_for(run.config)),
                                                     run.inputs)))
            per["paper_method"].append(
                _run_metrics(run, _run(PaperHierarchicalKF(paper_config_for(run.config)),
                                       run.inputs)))
        sc: dict[str, Any] = {"config": {k: sorted(v) if isinstance(v, frozenset) else v
                                         for k, v in kw.items()}}
        for est, rows in per.items():
            sc[est] = {
                "pos_rmse_m": float(np.mean([r["pos_rmse_m"] for r in rows])),
                "vel_rmse_mps": float(np.mean([r["vel_rmse_mps"] for r in rows])),
                "max_pos_err_m": float(np.max([r["max_pos_err_m"] for r in rows])),
                "diverged_runs": sum(1 for r in rows if r["diverged_ticks"]),
                "divergence_reasons": sorted({x for r in rows for x in r["divergence_reasons"]}),
                "strips_seen": [r["strips_seen"] for r in rows],
                "strips_missed": [r["strips_missed"] for r in rows],
                "strips_crossed": [r["strips_crossed"] for r in rows],
                "extra_strips": sum(r["extra_strips"] for r in rows),
                "per_seed": rows,
            }
        out["scenarios"][name] = sc
    # attitude and covariance consistency on the nominal run
    att = {"imu1": [], "imu2": [], "average": []}
    nees2, nees3 = [], []
    for seed in range(n_seeds):
        run = generate_run(SyntheticRunConfig(seed=seed))
        avg = AttitudeAverager()
        for k, inp in enumerate(run.inputs):
            q = avg.step(inp.t_ns, inp.imu_quat).quat
            qt = run.quat_true[k]
            att["imu1"].append(quat_angle_rad(inp.imu_quat[0], qt))
            att["imu2"].append(quat_angle_rad(inp.imu_quat[1], qt))
            att["average"].append(quat_angle_rad(q, qt))
        a2, a3 = _nees(run, PoseEstimator(pose_config_for(run.config)))
        nees2.append(a2)
        nees3.append(a3)
    out["attitude_rms_error_deg"] = {
        k: math.degrees(float(np.sqrt(np.mean(np.square(v))))) for k, v in att.items()
    }
    out["ours_mean_nees"] = {"x_v (dof 2)": float(np.mean(nees2)),
                             "x_v_a (dof 3)": float(np.mean(nees3))}
    return out


def print_full(sec: dict[str, Any]) -> None:
    print(f"\n== full synthetic run (1250 m, ~28 s at 100 Hz; {sec['n_seeds']} seeds; RMSE = mean "
          "over seeds, max = worst seed) ==")
    hdr = (f"{'scenario':24s}|{'estimator':>13s} |{'pos RMSE m':>11s} |{'max err m':>10s} |"
           f"{'vel RMSE':>9s} |{'diverged':>9s} | strips seen/missed/crossed (seed 0), extra")
    print(hdr)
    print("-" * len(hdr))
    for name, sc in sec["scenarios"].items():
        for est in ("ours", "paper_method"):
            d = sc[est]
            div = f"{d['diverged_runs']}/{sec['n_seeds']}"
            reasons = ",".join(r[:4] for r in d["divergence_reasons"])
            print(f"{name:24s}|{est:>13s} |{d['pos_rmse_m']:11.3f} |{d['max_pos_err_m']:10.3f} |"
                  f"{d['vel_rmse_mps']:9.3f} |{div:>4s} {reasons:4s} | "
                  f"{d['strips_seen'][0]}/{d['strips_missed'][0]}/{d['strips_crossed'][0]}, "
                  f"{d['extra_strips']}")
    a = sec["attitude_rms_error_deg"]
    print(f"attitude RMS error (deg): imu1 {a['imu1']:.3f}, imu2 {a['imu2']:.3f}, "
          f"quaternion average {a['average']:.3f}")
    n = sec["ours_mean_nees"]
    print(f"our mean NEES on the nominal run: [x, v] {n['x_v (dof 2)']:.2f} (expect 2), "
          f"[x, v, a] {n['x_v_a (dof 3)']:.2f} (expect 3)")


# ---------------------------------------------------------------------- step cost
def _filterpy_equivalent(est: PoseEstimator, dt: float, dim_z: int) -> Any:
    """filterpy KalmanFilter with our linear core: F, Q; H rows z1, z2, encoder (s = t = 0)."""
    from filterpy.kalman import KalmanFilter

    f, q = est.process_matrices(dt)
    kf = KalmanFilter(dim_x=f.shape[0], dim_z=dim_z)
    kf.F = f
    kf.Q = q
    h = np.zeros((3, f.shape[0]))
    h[0, 2] = h[0, 3] = 1.0
    h[1, 2] = h[1, 4] = 1.0
    h[2, 0] = 1.0
    r1, r2 = est.imu_variances
    kf.H = h[:dim_z]
    kf.R = np.diag([r1, r2, est.encoder_variance][:dim_z])
    kf.P = est.covariance
    return kf


def step_cost_section(rounds: int) -> dict[str, Any]:
    """Interleaved per-step timing of the three filters on the nominal run (seed 0)."""
    run = generate_run(SyntheticRunConfig(seed=0))
    inputs = run.inputs
    n = len(inputs)
    pose_cfg = pose_config_for(run.config)
    paper_cfg = paper_config_for(run.config)
    probe = PoseEstimator(pose_cfg)
    dt = 1.0 / run.config.rate_hz
    zs = [np.array([[i.imu_accel_mps2[0]], [i.imu_accel_mps2[1]],
                    [probe.encoder_position_m(i.encoder_counts)]]) for i in inputs]
    block = 200
    load0 = os.getloadavg()[0]
    totals: dict[str, list[float]] = {"paper_method": [], "ours": [], "filterpy": []}
    for _ in range(rounds):
        ours = PoseEstimator(pose_cfg)
        paper = PaperHierarchicalKF(paper_cfg)
        kf = _filterpy_equivalent(probe, dt, 3)
        acc = dict.fromkeys(totals, 0)
        for b in range(0, n, block):
            chunk = inputs[b:b + block]
            zc = zs[b:b + block]
            step = ours.step
            t0 = time.perf_counter_ns()
            for i in chunk:
                step(i)
            t1 = time.perf_counter_ns()
            for z in zc:
                kf.predict()
                kf.update(z)
            t2 = time.perf_counter_ns()
            step = paper.step
            for i in chunk:
                step(i)
            t3 = time.perf_counter_ns()
            acc["ours"] += t1 - t0
            acc["filterpy"] += t2 - t1
            acc["paper_method"] += t3 - t2
        for k in totals:
            totals[k].append(acc[k] / n / 1e3)
    ratios = [f / o for f, o in zip(totals["filterpy"], totals["ours"], strict=True)]
    out: dict[str, Any] = {k: float(np.median(v)) for k, v in totals.items()}
    out["min_us"] = {k: float(np.min(v)) for k, v in totals.items()}
    out["ratio_filterpy_over_ours"] = float(np.median(ratios))
    out["ratio_filterpy_over_paper"] = float(np.median(
        [f / p for f, p in zip(totals["filterpy"], totals["paper_method"], strict=True)]))
    out["load_average_1min_before_after"] = [load0, os.getloadavg()[0]]
    out["python"] = platform.python_version()
    out["method"] = (
        f"nominal full run seed 0 ({n} steps), {rounds} rounds, the three filters interleaved in "
        f"blocks of {block} steps; per-step medians over rounds.  ours and paper_method: the whole "
        "step() (NavInputs in, PoseEstimate out, gating and bookkeeping included).  filterpy: "
        "KalmanFilter(dim_x=7, dim_z=3) predict() + update(z) with our F, Q and the linear H, R "
        "of the measurements our filter fuses on a nominal tick (z1, z2, encoder), z pre-built."
    )
    return out


def print_cost(sec: dict[str, Any]) -> None:
    print("\n== per-step cost (us, median over rounds; min in brackets) ==")
    for k in ("paper_method", "ours", "filterpy"):
        print(f"{k:13s} {sec[k]:8.2f}  [{sec['min_us'][k]:.2f}]")
    print(f"filterpy / ours = {sec['ratio_filterpy_over_ours']:.2f}x   (1-min load average "
          f"{sec['load_average_1min_before_after'][0]:.2f} -> "
          f"{sec['load_average_1min_before_after'][1]:.2f} on {os.cpu_count()} CPUs)")


# ---------------------------------------------------------------------- targets
SIM_DROPS = {
    "nominal": [],
    "no_strips": [("sensor_dead", "rear.strips")],
    "no_imu1": [("sensor_dead", "nav.bno055")],
    "no_imu2": [("sensor_dead", "rear.bno055")],
    "no_tach": [("sensor_dead", "rear.tachometer")],
    "no_encoder": [("sensor_dead", "rear.encoder")],
}


def simulated_pod_section(duration_s: float) -> dict[str, Any]:
    """The full simulated pod (``hil-run``'s nominal scenario, every node, the real drivers
    on the device models, frames over the simulated CAN bus), with each position or
    acceleration sensor dead from power-on in turn."""
    from harness.run import SimRun
    from harness.scenario import FaultCfg, load_scenario

    out: dict[str, Any] = {}
    for name, drops in SIM_DROPS.items():
        sc = load_scenario("nominal").model_copy(update={
            "duration_s": duration_s,
            "faults": [FaultCfg(at_s=0.0, kind=k, target=t) for k, t in drops]})
        res = SimRun(sc).run()
        s = res.summary
        est = s.get("estimation", {})
        out[name] = {
            "ours": {"pos_rmse_m": est.get("position_rmse_m"),
                     "max_pos_err_m": est.get("max_position_error_m"),
                     "vel_rmse_mps": est.get("velocity_rmse_mps"),
                     "accel_rmse_mps2": est.get("acceleration_rmse_mps2")},
            "paper": {"pos_rmse_m": est.get("paper_method", {}).get("position_rmse_m"),
                      "vel_rmse_mps": est.get("paper_method", {}).get("velocity_rmse_mps"),
                      "accel_rmse_mps2": est.get("paper_method", {}).get(
                          "acceleration_rmse_mps2")},
            "strips_seen": est.get("strips_seen"), "strips_missed": est.get("strips_missed"),
            "final_state": s.get("final_state"), "emergency": s.get("emergency", {}).get("reason"),
            "wall_s": s["wall_s"],
        }
    return out


def print_sim(sec: dict[str, Any]) -> None:
    print("\n== simulated pod (hil-run nominal, one sensor dead at a time) ==")
    print(f"{'variant':11s} {'ours pos RMSE':>13s} {'ours max':>9s} {'ours vel':>9s} "
          f"{'paper pos':>10s} {'paper vel':>10s}  strips  final state / emergency")
    for name, d in sec.items():
        o, p = d["ours"], d["paper"]

        def f(v: Any) -> str:
            return "      -" if v is None else f"{v:7.3f}"
        print(f"{name:11s} {f(o['pos_rmse_m']):>13s} {f(o['max_pos_err_m']):>9s} "
              f"{f(o['vel_rmse_mps']):>9s} {f(p['pos_rmse_m']):>10s} {f(p['vel_rmse_mps']):>10s}"
              f"  {d['strips_seen']}/{d['strips_missed']}  {d['final_state']} / {d['emergency']}")


def targets_section(paper: dict[str, Any], full: dict[str, Any], cost: dict[str, Any]) -> dict:
    nominal = full["scenarios"]["nominal"]["ours"]
    if "simulated_pod" in full:  # the real thing wins over the synthetic run
        nominal = full["simulated_pod"]["nominal"]["ours"]
    checks = {
        "paper_accel_rmse_mps2": (paper["acceleration"]["ours_rmse"], "<="),
        "paper_velocity_rmse_mps": (paper["velocity"]["ours_rmse"], "<="),
        "full_run_position_rmse_m": (nominal["pos_rmse_m"], "<="),
        "full_run_max_position_error_m": (nominal["max_pos_err_m"], "<="),
        "step_cost_ratio_filterpy_over_ours": (cost["ratio_filterpy_over_ours"], ">="),
    }
    out = {}
    for key, (value, op) in checks.items():
        target = TARGETS[key]
        ok = value <= target if op == "<=" else value >= target
        out[key] = {"value": value, "target": f"{op} {target}", "result": "PASS" if ok else "MISS"}
    return out


def print_targets(sec: dict[str, Any]) -> None:
    print("\n== targets (informational) ==")
    for k, d in sec.items():
        print(f"{d['result']:4s}  {k:36s} {d['value']:9.3f}  (target {d['target']})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--paper-seeds", type=int, default=50)
    ap.add_argument("--run-seeds", type=int, default=5)
    ap.add_argument("--timing-rounds", type=int, default=15)
    ap.add_argument("--out", type=Path, default=OUT_DIR / "nav.json")
    ap.add_argument("--sim-duration", type=float, default=80.0,
                    help="seconds of the simulated-pod runs (0 skips them)")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    paper = paper_section(args.paper_seeds)
    print_paper(paper)
    full = full_run_section(args.run_seeds)
    print_full(full)
    if args.sim_duration > 0:
        full["simulated_pod"] = simulated_pod_section(args.sim_duration)
        print_sim(full["simulated_pod"])
    cost = step_cost_section(args.timing_rounds)
    print_cost(cost)
    targets = targets_section(paper, full, cost)
    print_targets(targets)
    result = {
        "paper_trajectory": paper,
        "full_run": full,
        "step_cost_us": cost,
        "targets": targets,
        "bench_seconds": time.perf_counter() - t0,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2, default=_json_default) + "\n")
    print(f"\nwrote {args.out} ({result['bench_seconds']:.1f} s)")
    return 0


def _json_default(o: object) -> object:
    if isinstance(o, (np.integer, np.floating)):
        return o.item()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    raise TypeError(type(o).__name__)


if __name__ == "__main__":
    raise SystemExit(main())

