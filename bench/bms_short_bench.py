"""Internal-short campaign of the BMS benchmark: the firmware's ``MonitorShortDetector`` (one
per BQ76940) on the simulated HV pack read the way the pod reads it
(``bench.bms_chain.PackChain``: 108 cells, nine monitors with their 50 ms conversion slots at
a random phase each, the model's cell-ADC noise, the 100 Hz Hall sensor).

``plan(sizes)`` lists the jobs, ``run_jobs`` runs them on a process pool, ``summarise`` turns
the results into the ``icc`` block of ``bench-results/bms.json`` (``bench/bms_bench.py`` does
the three, with its SOC section on the same pool). Every seed is fixed: the JSON is
reproducible whatever the number of workers.

What is measured:

* ``by_resistance``: a short of 0.05, 0.2, 0.5, 0.8, 1 or 2 ohm on a random cell of a warm
  pack. The seeds take the four phases of a pod run in turn (``drive``: the launch with its
  0.5 s ramp; ``coast``; ``brake``: regenerative braking; ``rest``: standstill, the ramp out
  of regen included); the instant is drawn uniformly over that phase of the second or third
  pod run (one or two full runs and the lead rest as warm-up). All six resistances branch
  from the same warm state (the same cell, instant and noise draws). Latency: injection to
  the conversion that flags that cell; a flag of another cell of its monitor first is
  ``wrong_cell_first`` (the monitor latches on it: a miss).
* ``first_conversion_rate_0p05``: 0.05 ohm flagged by the first conversion whose 50 ms slot
  window for that cell lies wholly after the injection (deadline from the chip's phase and
  the cell's slot).
* ``cold_start``: the same, the short within the first 20 s after boot (the detector knows
  nothing yet; the lead rest is 2-20 s, so the launch may have begun).
* ``false_alarms``: flags in healthy runs of one hour each, each from a cold boot, the bench
  profile (``pod_profile``) and a nominal-like one (87 A launch rising with speed, hard cut
  to idle) in turn; ``worst_z_healthy``: the most negative step statistic seen in them (the
  detector flags below -6.5 with a step over 1 mV). An hour of the bench profile would empty
  the pack: once the lowest cell is under ``HEALTHY_SOC_FLOOR`` the pod stays parked.
* ``noise_curve`` / ``misalignment_curve``: 1 and 0.5 ohm against the cell-ADC noise and
  against a constant error of the conversion time the firmware assumes for the current
  (what a late ALERT timestamp does), on the first seeds of the main campaign (the same
  scenarios at every point); the misalignment points also count false alarms in a short
  healthy run of each profile.

In the fault runs only the detector of the faulted cell's monitor runs (the other monitors
still convert, so the random stream is the same): a short changes nothing the other monitors
see, and their flags would be false alarms, which the healthy runs count.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.bms_bench import Profile, pod_profile
from bench.bms_chain import CELL_ADC_NOISE_V, STEP_NS, ChainConfig, PackChain
from firmware.bms.short_detector import ShortDetectorConfig
from firmware.bms.slot_current import CYCLE_NS, SLOT_NS

DT_S = STEP_NS * 1e-9
PHASES = ("drive", "coast", "brake", "rest")
RESISTANCES_OHM = (0.05, 0.2, 0.5, 0.8, 1.0, 2.0)
#: shorts of this or less make the headline figures
SMALL_OHM = 1.0
CURVE_OHM = (1.0, 0.5)
NOISE_MV = (0.3, 0.5, 1.0, 1.5, 2.0)
MISALIGN_MS = (0.0, 5.0, 10.0, 20.0, 50.0)
COLD_WINDOW_S = 20.0
#: how long after the injection a flag is waited for
OBSERVE_S = 5.0
PROFILE_KINDS = ("bench", "nominal")
#: a healthy hour of the bench profile takes ~16-22 Ah of the cells' 25 Ah: once the lowest
#: cell is under this SOC the pod is parked (rest, 0 A) from its next run on, as it would be
#: at the low-SOC cut-off, instead of driving an empty pack
HEALTHY_SOC_FLOOR = 0.10
_TOL_S = 1e-6
# seed families (each job's generators are seeded from these and its own number)
_TAG = {"warm": 101, "cold": 102, "healthy": 103, "misalign_healthy": 104}
_CHAIN_BASE = {"warm": 10_000, "cold": 20_000, "healthy": 50_000, "misalign_healthy": 60_000}


@dataclass(frozen=True)
class Sizes:
    """How much of each campaign runs."""

    #: warm fault scenarios (the phases in turn), each with every resistance
    seeds: int
    cold_seeds: int
    #: scenarios per noise and misalignment point: the first ``curve_seeds`` of the main ones
    curve_seeds: int
    #: healthy runs from a cold boot, the two profiles in turn, and their length
    healthy_runs: int
    healthy_run_s: float
    #: healthy run per profile at each misalignment point
    misalign_healthy_s: float
    noise_mv: tuple[float, ...] = NOISE_MV
    misalign_ms: tuple[float, ...] = MISALIGN_MS
    observe_s: float = OBSERVE_S
    #: the first warm scenario's number (the bench starts at 0; tests pick a short warm-up)
    seed0: int = 0


FULL = Sizes(seeds=120, cold_seeds=60, curve_seeds=24, healthy_runs=20, healthy_run_s=3600.0,
             misalign_healthy_s=300.0)
#: the smoke run: every phase once, from scenario 3 on (their warm-ups are short)
QUICK = Sizes(seeds=4, cold_seeds=4, curve_seeds=1, healthy_runs=2, healthy_run_s=120.0,
              misalign_healthy_s=30.0, seed0=3)


# ---------------------------------------------------------------------------- profiles


def phase_labels(prof: Profile) -> np.ndarray:
    """The pod's phase at each sample of a ``pod_profile`` or ``nominal_profile``, read from
    the kinematics the profile wrote: accelerating is ``drive``, the -0.3 m/s^2 of a coast
    ``coast``, any other deceleration ``brake``, standstill ``rest``."""
    a = prof.accel_mps2
    out = np.full(a.shape, "rest", dtype=object)
    out[a > 0.0] = "drive"
    coast = np.isclose(a, -0.3)
    out[coast] = "coast"
    out[(a < 0.0) & ~coast] = "brake"
    return out


def nominal_profile(rng: np.random.Generator, duration_s: float, dt_s: float,
                    lead_rest_s: float = 10.0, long_rest_prob: float = 0.15) -> Profile:
    """Runs like the ``nominal`` scenario's: an idle draw of 1 A; a launch at 4 m/s^2 to
    25 m/s whose DC current rises with speed (the power is thrust times speed) to 87 A, then
    a hard cut to idle (the motor controller stops thrust at once); a 10-25 s coast, 4-8 s
    on the eddy brakes at idle current, a 20-60 s rest (now and then 2-5 min)."""
    idle, peak, v_top, a_launch = 1.0, 87.0, 25.0, 4.0
    n = int(round(duration_s / dt_s))
    cur = np.full(n, idle)
    acc = np.zeros(n)
    vel = np.zeros(n)
    starts: list[int] = []
    k = int(round(lead_rest_s / dt_s))

    def put(k0: int, i_a: np.ndarray, a: np.ndarray | float, v: np.ndarray) -> int:
        m = min(len(v), n - k0)
        if m > 0:
            cur[k0:k0 + m] = i_a[:m]
            acc[k0:k0 + m] = a if np.isscalar(a) else a[:m]  # type: ignore[index]
            vel[k0:k0 + m] = v[:m]
        return k0 + len(v)

    while k < n:
        starts.append(k)
        t = np.arange(1, int(round(v_top / a_launch / dt_s)) + 1) * dt_s
        v = a_launch * t
        k = put(k, idle + (peak - idle) * v / v_top, a_launch, v)  # the next sample is cut
        t = np.arange(1, int(round(rng.uniform(10.0, 25.0) / dt_s)) + 1) * dt_s
        v = np.maximum(v_top - 0.3 * t, 0.0)
        k = put(k, np.full(t.size, idle), -0.3, v)
        v0 = float(v[-1])
        t_brk = rng.uniform(4.0, 8.0)
        t = np.arange(1, int(round(t_brk / dt_s)) + 1) * dt_s
        v = np.maximum(v0 - v0 / t_brk * t, 0.0)
        k = put(k, np.full(t.size, idle), np.where(v > 0.0, -v0 / t_brk, 0.0), v)
        rest = rng.uniform(20.0, 60.0)
        if rng.random() < long_rest_prob:
            rest += rng.uniform(120.0, 300.0)
        k += int(round(rest / dt_s))
    return Profile(dt_s=dt_s, current_a=cur, accel_mps2=acc, velocity_mps=vel,
                   rpm=np.zeros(n), run_starts=[s for s in starts if s < n])


def healthy_profile(kind: str, rng: np.random.Generator, duration_s: float) -> Profile:
    lead = rng.uniform(2.0, 20.0)
    if kind == "bench":
        return pod_profile(rng, duration_s, DT_S, lead_rest_s=lead)
    if kind == "nominal":
        return nominal_profile(rng, duration_s, DT_S, lead_rest_s=lead)
    raise ValueError(f"unknown profile {kind!r}")


# ---------------------------------------------------------------------------- fault runs


@dataclass(frozen=True)
class Scenario:
    """Where and when a short goes in (everything drawn from ``kind`` and ``seed``)."""

    kind: str  # "warm" or "cold"
    seed: int
    chain_seed: int
    cell: int
    k_inj: int  # the short is in from this 10 ms step on (t = k_inj * 10 ms)
    phase: str
    warmup_runs: int
    soc0: float
    profile: Profile


def fault_scenario(kind: str, seed: int, observe_s: float = OBSERVE_S) -> Scenario:
    """``warm``: the phase ``PHASES[seed % 4]`` of the second or third pod run; ``cold``:
    within the first ``COLD_WINDOW_S`` after boot."""
    if kind not in ("warm", "cold"):
        raise ValueError(f"unknown scenario kind {kind!r}")
    prng = np.random.default_rng([_TAG[kind], seed, 1])
    pick = np.random.default_rng([_TAG[kind], seed, 2])
    lead = prng.uniform(2.0, 20.0)
    if kind == "cold":
        prof = pod_profile(prng, COLD_WINDOW_S + observe_s + 1.0, DT_S, lead_rest_s=lead)
        k_inj = int(pick.uniform(0.0, COLD_WINDOW_S) / DT_S)
        runs = 0
    else:
        prof = pod_profile(prng, 1500.0, DT_S, lead_rest_s=lead)
        want = PHASES[seed % len(PHASES)]
        runs = 1 + (seed // len(PHASES)) % 2
        labels = phase_labels(prof)
        bounds = [*prof.run_starts, len(prof.current_a)]
        cand = np.zeros(0, dtype=int)
        j = runs
        while cand.size == 0 and j + 1 < len(bounds):
            seg = labels[bounds[j]:bounds[j + 1]]
            cand = bounds[j] + np.flatnonzero(seg == want)
            j += 1
        if cand.size == 0:  # pragma: no cover - 1500 s always holds three runs
            raise RuntimeError(f"no {want} phase in seed {seed}'s profile")
        k_inj = int(cand[pick.integers(cand.size)])
    labels = phase_labels(prof)
    n_cells = ChainConfig().n_cells
    return Scenario(kind=kind, seed=seed, chain_seed=_CHAIN_BASE[kind] + seed,
                    cell=int(pick.integers(n_cells)), k_inj=k_inj, phase=str(labels[k_inj]),
                    warmup_runs=runs, soc0=float(pick.uniform(0.4, 0.9)), profile=prof)


def first_conversion_deadline_s(chain: PackChain, cell: int, k_inj: int) -> float:
    """Time from an injection at step ``k_inj`` to the end of the first conversion cycle of
    ``cell``'s chip whose slot window for that cell starts at or after the injection."""
    n_cyc = CYCLE_NS // STEP_NS
    per = SLOT_NS // STEP_NS
    m = int(chain.mon_of_cell[cell])
    phase = int(chain.phase_steps[m])
    first = per * int(chain.slot_of_cell[cell])  # the slot's first step in the cycle
    k1 = k_inj + 1  # the first step (1-based, as PackChain.k) that sees the short
    k_start = k1 + (first - (k1 - 1 - phase)) % n_cyc
    k_conv = k_start + (n_cyc - 1 - first)
    return (k_conv - k_inj) * DT_S


def run_fault_case(kind: str, seed: int, noise_v: float, misalign_ms: float,
                   resistances: Sequence[float], observe_s: float = OBSERVE_S
                   ) -> dict[str, Any]:
    """One scenario: warm up to the injection once, then each resistance from a copy of that
    state, observed ``observe_s``."""
    t0 = time.process_time()
    sc = fault_scenario(kind, seed, observe_s)
    chain_cfg = ChainConfig(noise_v=noise_v, misalign_ms=misalign_ms, soc0=sc.soc0)
    mon = sc.cell // chain_cfg.per_monitor
    chain = PackChain(sc.chain_seed, chain_cfg, monitors=[mon])
    cur = sc.profile.current_a
    for k in range(sc.k_inj):
        chain.step(float(cur[k]))
    before = len(chain.flags)
    deadline = first_conversion_deadline_s(chain, sc.cell, sc.k_inj)
    t_inj = sc.k_inj * DT_S
    end = min(len(cur), sc.k_inj + int(round(observe_s / DT_S)))
    out: dict[str, Any] = {}
    for r_ohm in resistances:
        br = copy.deepcopy(chain)
        br.pack.inject_internal_short(sc.cell, float(r_ohm))
        latency = method = other = None
        for k in range(sc.k_inj, end):
            br.step(float(cur[k]))
            if len(br.flags) > before:
                f = br.flags[before]
                if f.cell == sc.cell:
                    latency, method = f.t_s - t_inj, f.method
                else:
                    other = f.cell  # its monitor latches on the wrong cell
                break
        out[f"{r_ohm:g}"] = {"latency_s": latency, "method": method, "wrong_cell": other}
    return {
        "kind": kind, "seed": seed, "noise_v": noise_v, "misalign_ms": misalign_ms,
        "cell": sc.cell, "phase": sc.phase, "t_inj_s": t_inj,
        "current_a": float(cur[sc.k_inj]), "warmup_runs": sc.warmup_runs, "soc0": sc.soc0,
        "first_conversion_deadline_s": deadline,
        "flags_before_injection": before, "warmup_s": t_inj,
        "by_r": out, "cpu_s": time.process_time() - t0,
    }


# ---------------------------------------------------------------------------- healthy runs


def run_healthy(family: str, kind: str, seed: int, duration_s: float, noise_v: float,
                misalign_ms: float) -> dict[str, Any]:
    """A healthy pack from a cold boot through ``duration_s`` of one profile: every flag is
    a false alarm. The pod is parked at ``HEALTHY_SOC_FLOOR``."""
    t0 = time.process_time()
    rng = np.random.default_rng([_TAG[family], seed])
    prof = healthy_profile(kind, rng, duration_s)
    soc0 = float(rng.uniform(0.85, 0.95))
    chain = PackChain(_CHAIN_BASE[family] + seed,
                      ChainConfig(noise_v=noise_v, misalign_ms=misalign_ms, soc0=soc0))
    soc_start = float(np.mean(chain.pack.true_soc()))
    cur = prof.current_a.copy()
    starts = set(prof.run_starts)
    low = False
    parked_k: int | None = None
    min_soc_at: list[float] = []  # the lowest cell's SOC at each flag
    n_flags = 0
    for k in range(len(cur)):
        if k % 100 == 0 and not low:
            low = float(chain.pack.true_soc().min()) < HEALTHY_SOC_FLOOR
        if low and parked_k is None and k in starts:
            parked_k = k
            cur[k:] = 0.0
        chain.step(float(cur[k]))
        if len(chain.flags) > n_flags:  # several monitors can flag in one step
            min_soc_at += [float(chain.pack.true_soc().min())] * (len(chain.flags) - n_flags)
            n_flags = len(chain.flags)
    labels = phase_labels(prof)
    if parked_k is not None:
        labels[parked_k:] = "rest"
    flags = []
    for f, soc_f in zip(chain.flags, min_soc_at, strict=True):
        k = min(len(labels) - 1, max(0, int(round(f.t_s / DT_S)) - 1))
        flags.append({**dataclasses.asdict(f), "phase": str(labels[k]),
                      "current_a": float(cur[k]), "min_cell_soc": soc_f})
    return {
        "family": family, "kind": kind, "seed": seed, "hours": len(cur) * DT_S / 3600.0,
        "flags": flags, "z_min": chain.z_min, "soc_start": soc_start,
        "soc_end": float(np.mean(chain.pack.true_soc())),
        "min_cell_soc_end": float(chain.pack.true_soc().min()),
        "parked_at_s": None if parked_k is None else parked_k * DT_S,
        "cpu_s": time.process_time() - t0,
    }


def computation_digest(extra: Sequence[Path] = ()) -> str:
    """What a kept result depends on: the source of every function and constant of this
    module that computes one, the detector, the slot currents, the chain, the battery model
    and the load profile (``extra``: more files). A change to the figures or the report
    leaves it alone."""
    import hashlib
    import inspect

    import firmware.bms.short_detector as det_mod
    import firmware.bms.slot_current as slot_mod
    import sim_backend.battery as battery
    from bench import bms_bench, bms_chain

    h = hashlib.sha256()
    for obj in (phase_labels, nominal_profile, healthy_profile, Scenario, fault_scenario,
                first_conversion_deadline_s, run_fault_case, run_healthy,
                bms_bench.Profile, bms_bench.pod_profile):
        h.update(inspect.getsource(obj).encode())
    h.update(repr((DT_S, PHASES, COLD_WINDOW_S, HEALTHY_SOC_FLOOR, sorted(_TAG.items()),
                   sorted(_CHAIN_BASE.items()))).encode())
    files = [Path(m.__file__) for m in (det_mod, slot_mod, bms_chain)]
    files += sorted(Path(battery.__file__).parent.glob("*.py")) + list(extra)
    for f in files:
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


# ---------------------------------------------------------------------------- jobs


@dataclass(frozen=True)
class Job:
    key: tuple[Any, ...]
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    cost: float  # rough CPU seconds (the longest are started first)
    #: a finished result may be kept in the run's cache file and taken from it again
    cacheable: bool = True


def _healthy_kind(i: int) -> str:
    return PROFILE_KINDS[i % len(PROFILE_KINDS)]


def _warm_seeds(sizes: Sizes, n: int) -> range:
    return range(sizes.seed0, sizes.seed0 + n)


def plan(sizes: Sizes) -> list[Job]:
    """Every job of the campaign; a scenario shared by several points is run once."""
    noise0 = float(CELL_ADC_NOISE_V)
    jobs: dict[tuple[Any, ...], Job] = {}

    def fault(kind: str, seed: int, noise_v: float, mis: float, rs: tuple[float, ...]) -> None:
        key = ("fault", kind, seed, noise_v, mis)
        if key in jobs:
            return
        cost = 1.5 if kind == "cold" else 4.5
        jobs[key] = Job(key, run_fault_case, (kind, seed, noise_v, mis, rs, sizes.observe_s),
                        cost)

    for s in _warm_seeds(sizes, sizes.seeds):
        fault("warm", s, noise0, 0.0, RESISTANCES_OHM)
    for s in range(sizes.cold_seeds):
        fault("cold", s, noise0, 0.0, RESISTANCES_OHM)
    for s in _warm_seeds(sizes, sizes.curve_seeds):
        for mv in sizes.noise_mv:
            fault("warm", s, mv * 1e-3, 0.0, CURVE_OHM)
        for ms in sizes.misalign_ms:
            fault("warm", s, noise0, float(ms), CURVE_OHM)
    for i in range(sizes.healthy_runs):
        key = ("healthy", "healthy", _healthy_kind(i), i, noise0, 0.0)
        jobs[key] = Job(key, run_healthy, ("healthy", _healthy_kind(i), i,
                                           sizes.healthy_run_s, noise0, 0.0),
                        0.09 * sizes.healthy_run_s)
    for ms in sizes.misalign_ms:
        for j, kind in enumerate(PROFILE_KINDS):
            key = ("healthy", "misalign_healthy", kind, j, noise0, float(ms))
            jobs[key] = Job(key, run_healthy, ("misalign_healthy", kind, j,
                                               sizes.misalign_healthy_s, noise0, float(ms)),
                            0.09 * sizes.misalign_healthy_s)
    return list(jobs.values())


def _job_id(job: Job, digest: str) -> str:
    return json.dumps([job.fn.__name__, list(job.args), digest], default=float)


def _plain(result: Any) -> Any:
    """The result as its JSON reading (a fresh result and a cached one are the same)."""
    return json.loads(json.dumps(result, default=float))


def run_jobs(pool: Executor, jobs: Sequence[Job], log: Any = sys.stderr,
             cache: Path | None = None, digest: str = "",
             stats: dict[str, int] | None = None) -> dict[tuple[Any, ...], Any]:
    """Submit the jobs longest first; results by key. One line per finished job on ``log``.

    With ``cache``, every finished cacheable job is appended to that file (one JSON line,
    identified by its function, arguments and ``digest``: the sources' digests), and a job
    found there is not run again: a run that was stopped resumes where it was (the jobs are
    deterministic, so the figures are the same). ``stats`` gets how many came from the
    cache and how many ran."""
    t0 = time.perf_counter()
    kept: dict[str, Any] = {}
    if cache is not None and cache.exists():
        text = cache.read_text()
        if text and not text.endswith("\n"):
            with cache.open("a") as fh:
                fh.write("\n")  # after the line a stop cut, not on it
        for line in text.splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:  # a line cut by the stop
                continue
            kept[rec["id"]] = rec["result"]
    out: dict[tuple[Any, ...], Any] = {}
    futs: dict[Future[Any], Job] = {}
    for job in sorted(jobs, key=lambda j: -j.cost):
        jid = _job_id(job, digest)
        if job.cacheable and jid in kept:
            out[job.key] = kept[jid]
            continue
        futs[pool.submit(job.fn, *job.args)] = job
    if stats is not None:
        stats.update(from_cache=len(out), run=len(futs))
    if log is not None and out:
        print(f"  {len(out)} jobs taken from {cache}", file=log, flush=True)
    for done, fut in enumerate(as_completed(futs), 1):
        job = futs[fut]
        res = out[job.key] = _plain(fut.result())
        if cache is not None and job.cacheable:
            with cache.open("a") as fh:
                fh.write(json.dumps({"id": _job_id(job, digest), "result": res}) + "\n")
        if log is not None:
            print(f"  [{done}/{len(futs)}] {' '.join(map(str, job.key))}  "
                  f"{time.perf_counter() - t0:.0f} s", file=log, flush=True)
    return out


# ---------------------------------------------------------------------------- figures


def _pct(lat: np.ndarray, q: float) -> float | None:
    """Percentile of latencies with misses as +inf: None when it falls on a miss."""
    if lat.size == 0:
        return None
    v = float(np.percentile(lat, q, method="inverted_cdf"))
    return v if np.isfinite(v) else None


def _latencies(rows: Sequence[tuple[dict[str, Any], dict[str, Any]]]) -> np.ndarray:
    return np.array([np.inf if r["latency_s"] is None else r["latency_s"] for _, r in rows])


def _rates(rows: Sequence[tuple[dict[str, Any], dict[str, Any]]]) -> dict[str, Any]:
    """Figures over (case, result-of-one-resistance) pairs."""
    lat = _latencies(rows)
    n = len(rows)
    if n == 0:
        return {"n": 0}
    methods: dict[str, int] = {}
    for _, r in rows:
        if r["method"] is not None:
            methods[r["method"]] = methods.get(r["method"], 0) + 1
    return {
        "n": n,
        "detection_rate_0p5s": float(np.mean(lat <= 0.5 + _TOL_S)),
        "detection_rate_1s": float(np.mean(lat <= 1.0 + _TOL_S)),
        "detected_within_observation": float(np.mean(np.isfinite(lat))),
        "latency_s_p50": _pct(lat, 50),
        "latency_s_p95": _pct(lat, 95),
        "wrong_cell_first": sum(r["wrong_cell"] is not None for _, r in rows),
        "methods": methods,
    }


def _first_conv_rate(rows: Sequence[tuple[dict[str, Any], dict[str, Any]]]) -> float | None:
    if not rows:
        return None
    ok = [r["latency_s"] is not None
          and r["latency_s"] <= c["first_conversion_deadline_s"] + _TOL_S for c, r in rows]
    return float(np.mean(ok))


def _block(cases: Sequence[dict[str, Any]], resistances: Sequence[float]) -> dict[str, Any]:
    """``by_resistance`` (each with ``by_phase``) and the headline rates over <= 1 ohm."""
    by_r: dict[str, Any] = {}
    small: list[tuple[dict[str, Any], dict[str, Any]]] = []
    for r_ohm in resistances:
        rk = f"{r_ohm:g}"
        rows = [(c, c["by_r"][rk]) for c in cases if rk in c["by_r"]]
        d = _rates(rows)
        d["first_conversion_rate"] = _first_conv_rate(rows)
        d["by_phase"] = {}
        for ph in PHASES:
            pr = [x for x in rows if x[0]["phase"] == ph]
            if pr:
                e = _rates(pr)
                d["by_phase"][ph] = {k: e[k] for k in (
                    "n", "detection_rate_0p5s", "detection_rate_1s", "latency_s_p50",
                    "latency_s_p95", "wrong_cell_first")}
                d["by_phase"][ph]["first_conversion_rate"] = _first_conv_rate(pr)
        by_r[rk] = d
        if r_ohm <= SMALL_OHM:
            small.extend(rows)
    head = _rates(small)
    by_phase = {}
    for ph in PHASES:
        pr = [x for x in small if x[0]["phase"] == ph]
        if pr:
            e = _rates(pr)
            by_phase[ph] = {k: e[k] for k in ("n", "detection_rate_0p5s", "detection_rate_1s")}
    r005 = [(c, c["by_r"]["0.05"]) for c in cases if "0.05" in c["by_r"]]
    return {
        "detection_rate": head.get("detection_rate_1s"),
        "detection_rate_0p5s": head.get("detection_rate_0p5s"),
        "detection_rate_1s": head.get("detection_rate_1s"),
        "latency_s_p50": head.get("latency_s_p50"),
        "latency_s_p95": head.get("latency_s_p95"),
        "wrong_cell_first": head.get("wrong_cell_first"),
        "n_small": head.get("n"),
        "first_conversion_rate_0p05": _first_conv_rate(r005),
        "by_phase_small": by_phase,
        "by_resistance": by_r,
    }


def _misses(cases: Sequence[dict[str, Any]], limit: int = 60) -> list[dict[str, Any]]:
    """Shorts <= 1 ohm not flagged within 0.5 s: where and what happened."""
    out = []
    for c in cases:
        for rk, r in c["by_r"].items():
            if float(rk) <= SMALL_OHM and (r["latency_s"] is None or r["latency_s"] > 0.5):
                out.append({"r_ohm": float(rk), "seed": c["seed"], "phase": c["phase"],
                            "cell": c["cell"], "t_inj_s": round(c["t_inj_s"], 2),
                            "current_a": round(c["current_a"], 1), "latency_s": r["latency_s"],
                            "wrong_cell": r["wrong_cell"]})
    out.sort(key=lambda d: (d["seed"], d["r_ohm"]))
    return out[:limit]


def _curve_point(cases: Sequence[dict[str, Any]]) -> dict[str, Any]:
    pt: dict[str, Any] = {}
    pooled: list[tuple[dict[str, Any], dict[str, Any]]] = []
    for r_ohm in CURVE_OHM:
        rk = f"{r_ohm:g}"
        rows = [(c, c["by_r"][rk]) for c in cases]
        pooled.extend(rows)
        e = _rates(rows)
        pt[rk] = {k: e.get(k) for k in ("n", "detection_rate_1s", "detection_rate_0p5s",
                                        "latency_s_p50", "wrong_cell_first")}
        pt[rk]["by_phase"] = {ph: _rates([x for x in rows if x[0]["phase"] == ph]).get(
            "detection_rate_1s") for ph in PHASES if any(x[0]["phase"] == ph for x in rows)}
    e = _rates(pooled)
    pt["pooled"] = {k: e.get(k) for k in ("n", "detection_rate_1s", "detection_rate_0p5s")}
    return pt


def _healthy_summary(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return {
        "false_alarms": sum(len(r["flags"]) for r in runs),
        "hours": sum(r["hours"] for r in runs),
        "worst_z": min((r["z_min"] for r in runs), default=None),
    }


def summarise(sizes: Sizes, res: dict[tuple[Any, ...], Any]) -> dict[str, Any]:
    """The ``icc`` block from ``run_jobs``'s results."""
    noise0 = float(CELL_ADC_NOISE_V)

    def fault(kind: str, seed: int, noise_v: float, mis: float) -> dict[str, Any]:
        return res[("fault", kind, seed, noise_v, mis)]

    warm = [fault("warm", s, noise0, 0.0) for s in _warm_seeds(sizes, sizes.seeds)]
    cold = [fault("cold", s, noise0, 0.0) for s in range(sizes.cold_seeds)]
    main = _block(warm, RESISTANCES_OHM)
    cold_b = _block(cold, RESISTANCES_OHM)
    cold_b["injection_window_s"] = [0.0, COLD_WINDOW_S]
    cold_b["seeds"] = sizes.cold_seeds

    healthy = [v for k, v in res.items() if k[0] == "healthy" and k[1] == "healthy"]
    healthy.sort(key=lambda r: r["seed"])
    fa = _healthy_summary(healthy)
    events = [{**f, "profile": r["kind"], "run": r["seed"]} for r in healthy for f in r["flags"]]

    noise_curve: dict[str, Any] = {}
    points = sorted({*sizes.noise_mv, round(noise0 * 1e3, 3)})
    for mv in points:
        nv = noise0 if mv == round(noise0 * 1e3, 3) else mv * 1e-3
        seeds = _warm_seeds(sizes, sizes.curve_seeds)
        if all(("fault", "warm", s, nv, 0.0) in res for s in seeds):
            pt = _curve_point([fault("warm", s, nv, 0.0) for s in seeds])
            pt["noise_v"] = nv
            pt["model_datasheet"] = nv == noise0
            noise_curve[f"{mv:g}"] = pt
    mis_curve: dict[str, Any] = {}
    for ms in sizes.misalign_ms:
        pt = _curve_point([fault("warm", s, noise0, float(ms))
                           for s in _warm_seeds(sizes, sizes.curve_seeds)])
        hr = [v for k, v in res.items()
              if k[0] == "healthy" and k[1] == "misalign_healthy" and k[5] == float(ms)]
        h = _healthy_summary(hr)
        pt["false_alarms"] = h["false_alarms"]
        pt["healthy_hours"] = h["hours"]
        pt["worst_z_healthy"] = h["worst_z"]
        mis_curve[f"{ms:g}"] = pt

    warm_flags = sum(c["flags_before_injection"] for c in warm + cold)
    warm_hours = sum(c["warmup_s"] for c in warm + cold) / 3600.0
    cpu = {"fault_runs": sum(v["cpu_s"] for k, v in res.items() if k[0] == "fault"),
           "healthy_runs": sum(v["cpu_s"] for k, v in res.items() if k[0] == "healthy")}
    return {
        "detector": "firmware.bms.short_detector.MonitorShortDetector, one per BQ76940, "
                    "default ShortDetectorConfig",
        **{k: main[k] for k in ("detection_rate", "detection_rate_0p5s", "detection_rate_1s",
                                "latency_s_p50", "latency_s_p95",
                                "first_conversion_rate_0p05")},
        "by_phase_small": main["by_phase_small"],
        "by_resistance": main["by_resistance"],
        "cold_start": cold_b,
        "false_alarms": fa["false_alarms"],
        "false_alarm_hours": fa["hours"],
        "nominal_hours": fa["hours"],
        "false_alarms_by_profile": {kind: _healthy_summary(
            [r for r in healthy if r["kind"] == kind]) for kind in PROFILE_KINDS},
        "false_alarm_events": events[:50],
        "worst_z_healthy": fa["worst_z"],
        "healthy_runs": [{k: r.get(k) for k in ("kind", "seed", "hours", "z_min", "soc_start",
                                                 "soc_end", "min_cell_soc_end", "parked_at_s")}
                         | {"flags": len(r["flags"])} for r in healthy],
        "healthy_soc_floor": HEALTHY_SOC_FLOOR,
        "wrong_cell_flags_in_fault_runs": main["wrong_cell_first"],
        "warmup_false_alarms": warm_flags,
        "warmup_monitor_hours": warm_hours,
        "noise_curve": noise_curve,
        "misalignment_curve": mis_curve,
        "misses_0p5s": _misses(warm),
        "seeds": sizes.seeds,
        "n_small": main["n_small"],
        "setup": {
            "resistances_ohm": list(RESISTANCES_OHM),
            "phases": list(PHASES),
            "observe_s": sizes.observe_s,
            "cold_window_s": COLD_WINDOW_S,
            "curve_seeds": sizes.curve_seeds,
            "curve_ohm": list(CURVE_OHM),
            "healthy_runs": sizes.healthy_runs,
            "healthy_run_s": sizes.healthy_run_s,
            "misalign_healthy_s_per_profile": sizes.misalign_healthy_s,
            "chain": dataclasses.asdict(ChainConfig()),
            "detector": dataclasses.asdict(ShortDetectorConfig()),
        },
        "cpu_s": cpu,
    }


def icc_section(sizes: Sizes, pool: Executor, log: Any = sys.stderr) -> dict[str, Any]:
    """The whole campaign on ``pool``."""
    return summarise(sizes, run_jobs(pool, plan(sizes), log))
