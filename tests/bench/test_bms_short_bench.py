"""``make bench-bms``'s internal-short campaign on tiny sizes: a hard short is found at its
first conversion, the first-conversion deadline is the slot arithmetic, the profiles hold
their phases, and the ``icc`` block has every key the JSON promises (the figures themselves
are the detector's business; only one that cannot fail on a working detector is checked)."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from bench import bms_bench
from bench import bms_short_bench as sb
from bench.bms_chain import STEP_NS, PackChain

TINY = sb.Sizes(seeds=1, cold_seeds=1, curve_seeds=1, healthy_runs=2, healthy_run_s=20.0,
                misalign_healthy_s=5.0, noise_mv=(1.0,), misalign_ms=(0.0, 20.0),
                observe_s=2.0, seed0=3)  # warm scenario 3: a rest 113 s in, a short warm-up


@pytest.mark.parametrize("kind, seed", [("cold", 1), ("warm", 3)])
def test_a_0p05_ohm_short_is_flagged_on_its_cell_by_the_first_conversion(kind: str,
                                                                        seed: int) -> None:
    res = sb.run_fault_case(kind, seed, sb.CELL_ADC_NOISE_V, 0.0, (0.05,), observe_s=1.0)
    r = res["by_r"]["0.05"]
    assert r["wrong_cell"] is None and r["method"] == "step"
    assert r["latency_s"] is not None
    assert r["latency_s"] <= res["first_conversion_deadline_s"] + 1e-6
    assert res["phase"] in sb.PHASES and res["flags_before_injection"] == 0


def test_the_first_conversion_deadline_is_the_first_whole_slot_window_after_the_short() -> None:
    chain = PackChain(3)
    n_cyc = 25
    for cell in (0, 5, 13, 100):
        m = cell // 12
        phase, slot = int(chain.phase_steps[m]), int(chain.slot_of_cell[cell])
        for k_inj in (0, 7, 123, 1000):
            d = sb.first_conversion_deadline_s(chain, cell, k_inj)
            k_conv = k_inj + round(d * 1e9 / STEP_NS)
            assert (k_conv - 1 - phase) % n_cyc == n_cyc - 1  # a conversion of that chip
            first = k_conv - (n_cyc - 1) + 5 * slot  # the cell's window in that cycle
            assert k_inj + 1 <= first < k_inj + 1 + n_cyc


def test_profiles_hold_the_four_phases_and_the_nominal_launch_ends_in_a_hard_cut() -> None:
    prof = bms_bench.pod_profile(np.random.default_rng(0), 200.0, sb.DT_S, lead_rest_s=5.0)
    labels = sb.phase_labels(prof)
    assert set(labels) == set(sb.PHASES)
    k = prof.run_starts[0]
    assert labels[k] == "drive" and labels[k - 1] == "rest"
    nom = sb.nominal_profile(np.random.default_rng(0), 200.0, sb.DT_S, lead_rest_s=5.0)
    i = nom.current_a
    peak = int(np.argmax(i))
    assert i[peak] == pytest.approx(87.0) and i[peak + 1] == pytest.approx(1.0)
    assert set(sb.phase_labels(nom)) == set(sb.PHASES)


def test_the_campaign_writes_every_key_and_the_table_prints(capsys) -> None:  # type: ignore[no-untyped-def]
    with ProcessPoolExecutor(max_workers=2) as pool:
        icc = sb.icc_section(TINY, pool, log=None)
    for key in ("detection_rate", "detection_rate_0p5s", "detection_rate_1s", "latency_s_p50",
                "latency_s_p95", "first_conversion_rate_0p05", "by_resistance", "cold_start",
                "false_alarms", "false_alarm_hours", "worst_z_healthy", "noise_curve",
                "misalignment_curve", "nominal_hours", "wrong_cell_flags_in_fault_runs"):
        assert key in icc, key
    assert set(icc["by_resistance"]) == {f"{r:g}" for r in sb.RESISTANCES_OHM}
    for d in (*icc["by_resistance"].values(), *icc["cold_start"]["by_resistance"].values()):
        assert {"detection_rate_0p5s", "detection_rate_1s", "latency_s_p50", "latency_s_p95",
                "n", "wrong_cell_first"} <= set(d)
        assert d["n"] == 1
    assert icc["false_alarm_hours"] == pytest.approx(2 * 20.0 / 3600.0)
    assert set(icc["noise_curve"]) == {"0.382", "1"} and icc["noise_curve"]["0.382"][
        "model_datasheet"]
    assert set(icc["misalignment_curve"]) == {"0", "20"}
    for pt in icc["misalignment_curve"].values():
        assert {"1", "0.5", "false_alarms", "healthy_hours"} <= set(pt)
    # the 0 ms point is the main campaign's own run of the same scenario
    assert icc["misalignment_curve"]["0"]["1"]["detection_rate_1s"] == icc["by_resistance"][
        "1"]["detection_rate_1s"]
    soc = {"rmse_pct": 0.5, "pack_rmse_pct": 0.4, "worst_cell_rmse_pct": 0.6,
           "max_error_pct": 1.0, "converge_s_from_20pct": 100.0, "convergence": {},
           "step_cost_us_all_cells": 10.0}
    bms_bench.print_table({"soc": soc, "icc": icc})
    out = capsys.readouterr().out
    assert "ICC false alarms / healthy hours" in out and ("PASS" in out or "MISS" in out)


def test_a_stopped_run_resumes_from_its_cache_and_a_changed_source_runs_again(
        tmp_path: Path) -> None:
    cache = tmp_path / "bms.runs.jsonl"
    jobs = [sb.Job(("a", i), abs, (-i,), 1.0) for i in range(3)]
    jobs.append(sb.Job(("soc",), abs, (-9,), 2.0, cacheable=False))
    with ThreadPoolExecutor(max_workers=2) as pool:
        stats: dict[str, int] = {}
        sb.run_jobs(pool, jobs[:2], log=None, cache=cache, digest="d", stats=stats)
        assert stats == {"from_cache": 0, "run": 2}
        with cache.open("a") as fh:
            fh.write('{"id": "cut sho')  # the line a stop cut
        res = sb.run_jobs(pool, jobs, log=None, cache=cache, digest="d", stats=stats)
        assert stats == {"from_cache": 2, "run": 2}
        assert res == {("a", 0): 0, ("a", 1): 1, ("a", 2): 2, ("soc",): 9}
        sb.run_jobs(pool, jobs, log=None, cache=cache, digest="other", stats=stats)
        assert stats == {"from_cache": 0, "run": 4}
