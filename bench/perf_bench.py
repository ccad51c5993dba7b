"""Performance benchmark of the simulated pod: how fast the lockstep simulation runs.

Run from the repository root (``make bench-perf``)::

    python -m bench.perf_bench [--repeats 3] [--duration S] [--profile-duration 40]
                               [--sweep-seeds 4] [--sweep-duration 20] [--no-sweep]
                               [--no-memory] [--out bench-results/perf.json]

It writes ``bench-results/perf.json`` and prints the figures. It never fails on a slow
machine: the target is recorded as ``pass``, not asserted (timing targets live here, never in
timed unit tests). Sections of the JSON:

* ``machine``: CPU count, load average at the start and at the end, Python, and
  ``python_loop_ns``: the best of five timings of a fixed pure-Python loop (float math,
  attribute and dict access, calls), so figures from two machines can be compared. The
  machine may be shared: every wall-clock figure is only as quiet as the load says, and the
  CPU-time figures are the steadier ones.
* ``nominal``: the built-in ``nominal`` scenario (80 s simulated unless ``--duration``)
  through ``SimRun``, ``--repeats`` times. ``realtime_factor`` is the summary's own figure
  (simulated seconds per wall second of the scheduler loop); best, median and every run are
  kept, with ``realtime_factor_cpu`` (simulated seconds per CPU second of the same loop,
  the process's CPU clock), CAN frames per wall second of the loop and the per-node tick
  cost p50/p99 in microseconds (summary ``nodes``, the median run).
* ``target``: ``target_realtime_factor`` 30 and ``pass`` (best wall factor >= target).
* ``profile``: cProfile over the scheduler loop of one run of the scenario
  (``--profile-duration`` simulated s, 0 = no profile; the pod's build and the summary are
  left out): the top 25 functions by self time (ncalls, tottime, cumtime, share %), the self
  time summed per source file, and three breakdowns by caller: the physics parts the world
  steps (callees of ``World.advance_to``), the node tasks (callees of ``Scheduler._tick``)
  and the drivers (callees of ``Driver.poll``). cProfile adds a cost per call, so code made
  of many small calls looks heavier than it is: read the shares, not the seconds.
* ``memory``: peak RSS (``VmHWM``) of a fresh interpreter that runs the scenario once, and
  of one that only imports the code (the baseline the run adds to).
* ``sweep``: ``harness.sweep.run_sweep`` over ``--sweep-seeds`` seeds of the scenario
  cut to ``--sweep-duration`` s, with 1 and 2 worker processes: wall time, runs per wall
  second and simulated seconds per wall second.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import platform
import pstats
import statistics
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import harness.run as cli_run
from firmware.runtime.scheduler import Scheduler
from harness.run import SimRun
from harness.scenario import load_scenario

OUT_DIR = Path("bench-results")
SCENARIO = "nominal"
TARGET_REALTIME_FACTOR = 30.0
TOP_FUNCTIONS = 25
TOP_FILES = 20
TOP_PARTS = 15
REPO_ROOT = Path(__file__).resolve().parent.parent


def _loadavg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _python_loop_ns() -> float:
    """ns per iteration of a fixed pure-Python loop (best of five): a yardstick of the
    interpreter's speed on this machine, for comparing figures across machines."""

    class _Box:
        def __init__(self) -> None:
            self.x = 0.0

        def bump(self, v: float) -> None:
            self.x = self.x * 0.5 + v

    n = 200_000
    best = float("inf")
    for _ in range(5):
        box, d = _Box(), {"k": 1.0}
        t0 = time.perf_counter_ns()
        for i in range(n):
            box.bump(d["k"] * i)
        best = min(best, (time.perf_counter_ns() - t0) / n)
    return round(best, 1)


def machine_info() -> dict[str, Any]:
    return {"cpu_count": os.cpu_count(), "loadavg_1_5_15_start": _loadavg(),
            "python": platform.python_version(), "platform": platform.platform(),
            "python_loop_ns": _python_loop_ns()}


# ----------------------------------------------------------------------------- nominal runs

class _MeteredScheduler(Scheduler):
    """The CLI's scheduler, plus the process CPU time of ``run_until`` (the loop whose wall
    time the summary's realtime factor uses)."""

    last_loop_cpu_s = 0.0
    #: when set, it profiles the loop alone (not the build of the pod nor the summary)
    profiler: cProfile.Profile | None = None

    def run_until(self, t_end_ns: int) -> None:
        prof = _MeteredScheduler.profiler
        c0 = time.process_time()
        if prof is not None:
            prof.enable()
        try:
            super().run_until(t_end_ns)
        finally:
            if prof is not None:
                prof.disable()
            _MeteredScheduler.last_loop_cpu_s = time.process_time() - c0


@contextmanager
def _metered_loop() -> Iterator[None]:
    saved = cli_run.Scheduler
    cli_run.Scheduler = _MeteredScheduler  # type: ignore[misc]
    try:
        yield
    finally:
        cli_run.Scheduler = saved  # type: ignore[misc]


def _scenario(duration_s: float | None) -> Any:
    sc = load_scenario(SCENARIO)
    if duration_s is not None:
        sc = sc.model_copy(update={"duration_s": float(duration_s)})
    return sc


def one_run(duration_s: float | None = None) -> dict[str, Any]:
    """One SimRun of the scenario: the summary's figures plus the loop's CPU time."""
    sc = _scenario(duration_s)
    with _metered_loop():
        result = SimRun(sc).run()
    loop_cpu_s = _MeteredScheduler.last_loop_cpu_s
    s = result.summary
    wall_s = float(s["wall_s"])
    frames = int(s["can"]["frames"])
    return {
        "sim_s": sc.duration_s,
        "wall_s": wall_s,
        "realtime_factor": s["realtime_factor"],
        "loop_cpu_s": round(loop_cpu_s, 3),
        "realtime_factor_cpu": round(sc.duration_s / loop_cpu_s, 2) if loop_cpu_s > 0 else None,
        "can_frames": frames,
        "can_frames_per_wall_s": round(frames / wall_s, 1) if wall_s > 0 else None,
        "nodes": {name: {"tick_cost_us_p50": t["tick_cost_us_p50"],
                         "tick_cost_us_p99": t["tick_cost_us_p99"], "ticks": t["ticks"]}
                  for name, t in s["nodes"].items()},
        "failed_expectations": list(result.failed_expectations),
    }


def nominal_section(repeats: int, duration_s: float | None) -> dict[str, Any]:
    runs = [one_run(duration_s) for _ in range(repeats)]
    factors = [r["realtime_factor"] for r in runs]
    median_run = sorted(runs, key=lambda r: r["realtime_factor"])[len(runs) // 2]
    return {
        "scenario": SCENARIO,
        "sim_s": runs[0]["sim_s"],
        "repeats": repeats,
        "realtime_factor_best": max(factors),
        "realtime_factor_median": statistics.median(factors),
        "realtime_factor_cpu_best": max(r["realtime_factor_cpu"] or 0.0 for r in runs),
        "realtime_factor_cpu_median": statistics.median(
            r["realtime_factor_cpu"] or 0.0 for r in runs),
        "can_frames": median_run["can_frames"],
        "can_frames_per_wall_s": median_run["can_frames_per_wall_s"],
        "nodes_tick_cost_us": median_run["nodes"],
        "runs": [{k: v for k, v in r.items() if k != "nodes"} for r in runs],
    }


# ----------------------------------------------------------------------------- profile

def _where(key: tuple[str, int, str]) -> str:
    filename, line, func = key
    p = Path(filename)
    try:
        filename = str(p.resolve().relative_to(REPO_ROOT))
    except ValueError:
        if "site-packages" in p.parts:
            filename = "/".join(p.parts[p.parts.index("site-packages") + 1:])
    return f"{filename}:{line}({func})" if line else f"{filename}({func})"


def _callees(rows: dict[Any, Any], caller_name: str, caller_file: str,
             total: float) -> list[dict[str, Any]]:
    """Time spent in each function called from ``caller_name`` (in ``caller_file``),
    summed over every such caller (cumulative time along that edge)."""
    edges: Counter[str] = Counter()
    calls: Counter[str] = Counter()
    for key, (_cc, _nc, _tt, _ct, callers) in rows.items():
        for ckey, edge in callers.items():
            if ckey[2] == caller_name and ckey[0].endswith(caller_file):
                where = _where(key)
                edges[where] += edge[3]
                calls[where] += edge[1]
    return [{"function": f, "ncalls": calls[f], "cumtime_s": round(t, 4),
             "share_pct": round(100.0 * t / total, 2)} for f, t in edges.most_common(TOP_PARTS)]


def profile_section(duration_s: float) -> dict[str, Any]:
    prof = cProfile.Profile()
    _MeteredScheduler.profiler = prof
    try:
        run = one_run(duration_s)
    finally:
        _MeteredScheduler.profiler = None
    stats = pstats.Stats(prof)
    rows = stats.stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in rows.values())
    top = sorted(rows.items(), key=lambda kv: kv[1][2], reverse=True)[:TOP_FUNCTIONS]
    per_file: Counter[str] = Counter()
    for key, v in rows.items():
        per_file[_where(key).split(":")[0].split("(")[0]] += v[2]
    return {
        "sim_s": duration_s,
        "profiled_wall_s": run["wall_s"],
        "total_self_s": round(total, 3),
        "top_by_self_time": [
            {"function": _where(key), "ncalls": v[1], "tottime_s": round(v[2], 4),
             "cumtime_s": round(v[3], 4), "share_pct": round(100.0 * v[2] / total, 2)}
            for key, v in top],
        "self_time_by_file": [
            {"file": f, "tottime_s": round(t, 4), "share_pct": round(100.0 * t / total, 2)}
            for f, t in per_file.most_common(TOP_FILES)],
        "physics_parts": _callees(rows, "advance_to", "sim_backend/world.py", total),
        "node_tasks": _callees(rows, "_tick", "firmware/runtime/scheduler.py", total),
        "drivers": _callees(rows, "poll", "drivers/base.py", total),
    }


# ----------------------------------------------------------------------------- memory

# Peak RSS from /proc/self/status VmHWM (KiB): the high-water mark of this process's own
# memory. ``ru_maxrss`` would not do: after fork + exec it keeps the parent's peak (the
# forked copy of this benchmark, which has already run the scenario several times).
_RSS_CHILD = """
import resource, sys
if sys.argv[1] == "run":
    from bench.perf_bench import one_run
    one_run(None if sys.argv[2] == "-" else float(sys.argv[2]))
else:
    import bench.perf_bench  # noqa: F401  (imports the whole stack, runs nothing)
try:
    with open("/proc/self/status") as f:
        print(next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM:")))
except (OSError, StopIteration):
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def _child_peak_rss_kib(mode: str, duration_s: float | None) -> int:
    arg = "-" if duration_s is None else repr(float(duration_s))
    out = subprocess.run([sys.executable, "-c", _RSS_CHILD, mode, arg], cwd=REPO_ROOT,
                         check=True, capture_output=True, text=True).stdout
    return int(out.strip().splitlines()[-1])  # KiB


def memory_section(duration_s: float | None) -> dict[str, Any]:
    run_kib = _child_peak_rss_kib("run", duration_s)
    idle_kib = _child_peak_rss_kib("import", duration_s)
    return {"peak_rss_mib_nominal_run": round(run_kib / 1024, 1),
            "peak_rss_mib_imports_only": round(idle_kib / 1024, 1),
            "sim_s": _scenario(duration_s).duration_s,
            "method": "VmHWM of a fresh interpreter (python -c), /proc/self/status"}


# ----------------------------------------------------------------------------- sweep

def sweep_section(n_seeds: int, duration_s: float) -> dict[str, Any]:
    from harness.sweep import run_sweep  # the CLI's sweep; imported only when measured

    seeds = list(range(n_seeds))
    out: dict[str, Any] = {"scenario": SCENARIO, "seeds": seeds, "duration_s": duration_s}
    for workers in (1, 2):
        agg = run_sweep(SCENARIO, seeds, workers=workers, duration_s=duration_s)
        wall = agg["wall_s"]
        out[f"workers_{workers}"] = {
            "wall_s": wall, "runs_per_wall_s": agg["runs_per_wall_s"],
            "sim_s_per_wall_s": round(n_seeds * duration_s / wall, 2) if wall else None,
            "workers_used": agg.get("workers", workers)}
    w1, w2 = out["workers_1"]["runs_per_wall_s"], out["workers_2"]["runs_per_wall_s"]
    out["speedup_2_vs_1"] = round(w2 / w1, 2) if w1 else None
    return out


# ----------------------------------------------------------------------------- main

def print_report(res: dict[str, Any]) -> None:
    m, n, t = res["machine"], res["nominal"], res["target"]
    print(f"machine: {m['cpu_count']} CPUs, load {m['loadavg_1_5_15_start']} at start, "
          f"{m.get('loadavg_1_5_15_end')} at end; python loop {m['python_loop_ns']} ns/iter")
    print(f"nominal ({n['sim_s']:.0f} s simulated, {n['repeats']} runs): realtime factor "
          f"best x{n['realtime_factor_best']}  median x{n['realtime_factor_median']}  "
          f"CPU-time best x{n['realtime_factor_cpu_best']} median "
          f"x{n['realtime_factor_cpu_median']}")
    print(f"target x{t['target_realtime_factor']:.0f}: {'PASS' if t['pass'] else 'MISS'}")
    print(f"CAN: {n['can_frames']} frames, {n['can_frames_per_wall_s']:.0f} frames per wall s")
    print("tick cost per node (us):  p50     p99")
    for name, c in n["nodes_tick_cost_us"].items():
        print(f"  {name:10s}          {c['tick_cost_us_p50']:7.1f} {c['tick_cost_us_p99']:7.1f}")
    if "memory" in res:
        mem = res["memory"]
        print(f"peak RSS: {mem['peak_rss_mib_nominal_run']} MiB for a nominal run "
              f"({mem['peak_rss_mib_imports_only']} MiB after imports only)")
    if "sweep" in res:
        sw = res["sweep"]
        print(f"sweep {len(sw['seeds'])} x {sw['duration_s']} s: "
              f"1 worker {sw['workers_1']['runs_per_wall_s']} runs/s, "
              f"2 workers {sw['workers_2']['runs_per_wall_s']} runs/s "
              f"(x{sw['speedup_2_vs_1']})")
    if "profile" in res:
        p = res["profile"]
        print(f"profile ({p['sim_s']:g} s simulated, loop under cProfile), top by self time:")
        for row in p["top_by_self_time"]:
            print(f"  {row['share_pct']:5.1f} %  {row['ncalls']:>8}  {row['function']}")
        print("self time by file:")
        for row in p["self_time_by_file"][:12]:
            print(f"  {row['share_pct']:5.1f} %  {row['file']}")
        for title, key in (("physics parts (World.advance_to)", "physics_parts"),
                           ("node tasks (Scheduler._tick)", "node_tasks"),
                           ("drivers (Driver.poll)", "drivers")):
            print(f"{title}, cumulative:")
            for row in p[key][:8]:
                print(f"  {row['share_pct']:5.1f} %  {row['ncalls']:>8}  {row['function']}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="nominal runs timed (best, median)")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds of each nominal run (default: the scenario's 80)")
    ap.add_argument("--profile-duration", type=float, default=40.0,
                    help="simulated seconds of the cProfile run (0: no profile)")
    ap.add_argument("--sweep-seeds", type=int, default=4)
    ap.add_argument("--sweep-duration", type=float, default=20.0)
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--no-memory", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT_DIR / "perf.json")
    args = ap.parse_args(argv)
    if (args.repeats < 1 or args.sweep_seeds < 1 or args.profile_duration < 0
            or not args.sweep_duration > 0 or (args.duration is not None
                                               and not args.duration > 0)):
        print("perf_bench: --repeats and --sweep-seeds must be >= 1, --profile-duration >= 0, "
              "--duration and --sweep-duration > 0", file=sys.stderr)
        return 2
    res: dict[str, Any] = {"machine": machine_info()}
    res["nominal"] = nominal_section(args.repeats, args.duration)
    best = res["nominal"]["realtime_factor_best"]
    res["target"] = {"target_realtime_factor": TARGET_REALTIME_FACTOR,
                     "realtime_factor": best, "pass": bool(best >= TARGET_REALTIME_FACTOR),
                     "realtime_factor_cpu": res["nominal"]["realtime_factor_cpu_best"]}
    if not args.no_memory:
        res["memory"] = memory_section(args.duration)
    if not args.no_sweep:
        res["sweep"] = sweep_section(args.sweep_seeds, args.sweep_duration)
    if args.profile_duration > 0:
        res["profile"] = profile_section(args.profile_duration)
    res["machine"]["loadavg_1_5_15_end"] = _loadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print_report(res)
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
