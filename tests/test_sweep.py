"""hil-run sweep: seeds in worker processes, aggregate independent of the worker count,
failures and errors counted, bad input refused with one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.run import InputError
from harness.scenario import load_scenario
from harness.sweep import (
    HOST_DEPENDENT_KEYS,
    aggregate,
    run_seeds,
    run_sweep,
    strip_host_dependent,
)

# heartbeat loss on the pad: a real fault, detected and braked for, in 2.5 s of sim time
HB_PAD = """\
name: hb_pad
duration_s: 2.5
seed: 5
profile: {launch_at_s: null}
faults:
  - {at_s: 1.5, kind: heartbeat_loss, target: rear}
expect:
  emergency: %s
  max_detection_latency_s: 0.35
"""


def hil(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def hb_pad(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("sc") / "hb_pad.yaml"
    p.write_text(HB_PAD % "true")
    return p


@pytest.fixture(scope="module")
def sweeps(hb_pad: Path, tmp_path_factory) -> tuple[dict, dict, Path]:
    """Seeds 5, 6, 7 on one worker and on two (written to disk)."""
    out = tmp_path_factory.mktemp("sw") / "two"
    one = run_sweep(str(hb_pad), [5, 6, 7], workers=1)
    two = run_sweep(str(hb_pad), [5, 6, 7], workers=2, out=out)
    return one, two, out


def test_worker_count_does_not_change_the_aggregate(sweeps) -> None:
    one, two, _ = sweeps
    assert one["workers"] == 1 and two["workers"] == 2
    assert json.dumps(strip_host_dependent(one), sort_keys=True) == \
        json.dumps(strip_host_dependent(two), sort_keys=True)
    assert [r["seed"] for r in two["per_seed"]] == [5, 6, 7]


def test_fault_figures_follow_the_per_seed_records(sweeps) -> None:
    agg = sweeps[1]
    assert agg["runs"] == agg["completed"] == 3 and agg["errors"]["count"] == 0
    assert agg["expectations"] == {"passed": 3, "failed": 0, "failures": []}
    det = agg["detection"]
    assert det["runs_with_faults"] == 3 and det["runs_all_detected"] == 3 and det["rate"] == 1.0
    assert det["by_fault"] == {"heartbeat_loss@rear": {"injected": 3, "detected": 3}}
    lat = [r["faults"][0]["detection_latency_s"] for r in agg["per_seed"]]
    assert all(0 < x <= 0.35 for x in lat)
    assert det["latency_s"]["n"] == 3 and det["latency_s"]["max"] == max(lat)
    assert det["latency_s"]["p50"] == pytest.approx(float(np.median(lat)))
    brk = [r["faults"][0]["brake_latency_s"] for r in agg["per_seed"]]
    assert det["brake_latency_s"]["max"] == max(brk) and min(brk) >= min(lat)
    assert agg["emergency_reasons"] == {"heartbeat_lost": 3}
    assert agg["final_states"] == {"fault_latched": 3}
    assert agg["false_alarms"] == {"runs": 0, "rate": 0.0, "seeds": []}


def test_sweep_json_on_disk(sweeps) -> None:
    _, two, out = sweeps
    assert sorted(p.name for p in out.iterdir()) == ["sweep.json", "table.txt"]
    assert not out.with_name(out.name + ".partial").exists()
    disk = json.loads((out / "sweep.json").read_text())
    assert disk == json.loads(json.dumps(two))
    for key in ("runs", "workers", "wall_s", "runs_per_wall_s", "expectations", "errors",
                "detection", "false_alarms", "emergency_reasons", "final_states",
                "estimation", "soc_rmse_pct", "realtime_factor", "per_seed"):
        assert key in disk, key
    assert set(disk["estimation"]) == {"position_rmse_m", "max_position_error_m",
                                       "velocity_rmse_mps"}
    for p in (disk["detection"]["latency_s"], disk["estimation"]["position_rmse_m"],
              disk["soc_rmse_pct"]):
        assert set(p) == {"n", "p50", "p90", "p99", "max"} and p["n"] == 3
        assert p["p50"] <= p["p90"] <= p["p99"] <= p["max"]
    assert disk["runs_per_wall_s"] == pytest.approx(3 / disk["wall_s"], rel=0.01)
    assert set(HOST_DEPENDENT_KEYS) <= set(disk)
    assert "detection latency s" in (out / "table.txt").read_text()


def test_cli_sweep_table_and_exit_0(tmp_path: Path) -> None:
    out = tmp_path / "s"
    r = hil("sweep", "--scenario", "smoke", "--duration", "2", "--seeds", "2", "--workers", "2",
            "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "seeds 1..2 (2 runs" in r.stdout and "passed 2  failed 0  errors 0" in r.stdout
    assert "position RMSE m" in r.stdout and f"sweep directory: {out}" in r.stdout
    agg = json.loads((out / "sweep.json").read_text())
    assert agg["seeds"] == [1, 2] and agg["duration_s"] == 2
    # no fault injected and none expected: any declared fault would be a false alarm
    assert agg["detection"]["rate"] is None and agg["false_alarms"]["runs"] == 0


def test_forced_failing_expectation_is_counted(tmp_path: Path) -> None:
    sc = tmp_path / "hb_wrong.yaml"
    sc.write_text(HB_PAD % "false")  # the fault does brake: "no emergency" must fail
    out = tmp_path / "s"
    r = hil("sweep", "--scenario", str(sc), "--seeds", "2", "--seed-start", "40",
            "--workers", "2", "--out", str(out), "--quiet")
    assert r.returncode == 1, r.stdout + r.stderr
    assert r.stdout == "" and "2 of 2 runs failed" in r.stderr
    agg = json.loads((out / "sweep.json").read_text())
    ex = agg["expectations"]
    assert ex["passed"] == 0 and ex["failed"] == 2
    assert [f["seed"] for f in ex["failures"]] == [40, 41]
    assert all(f["lines"] == ["emergency: expected False, got True"] for f in ex["failures"])
    # an emergency in a run that expects none is a false alarm too
    assert agg["false_alarms"] == {"runs": 2, "rate": 1.0, "seeds": [40, 41]}


@pytest.mark.parametrize("args, needle", [
    (["--bogus"], "unrecognized arguments"),
    (["--can", "socketcan:vcan0"], "unrecognized arguments"),
    (["--seeds", "0"], "--seeds 0"),
    (["--seeds", "abc"], "invalid int"),
    (["--workers", "0"], "--workers 0"),
    (["--workers", "-2"], "--workers -2"),
    (["--duration", "-3"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--seed-start", "-1"], "--seed-start"),
    (["--seed-start", "4294967295", "--seeds", "2"], "--seed-start"),
    (["--scenario", "nope"], "unknown scenario"),
])
def test_bad_input_one_line_exit_2(tmp_path: Path, args: list[str], needle: str) -> None:
    out = tmp_path / "never"
    r = hil("sweep", "--scenario", "smoke", *args, "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_out_not_empty_is_refused(tmp_path: Path) -> None:
    d = tmp_path / "full"
    d.mkdir()
    (d / "keep").write_text("mine")
    r = hil("sweep", "--scenario", "smoke", "--seeds", "1", "--out", str(d))
    assert r.returncode == 2 and "not empty" in r.stderr and "Traceback" not in r.stderr
    assert (d / "keep").read_text() == "mine" and [p.name for p in d.iterdir()] == ["keep"]


def test_scenario_every_run_rejects_is_bad_input(tmp_path: Path) -> None:
    sc = tmp_path / "bad_target.yaml"
    sc.write_text("name: bad_target\nduration_s: 1\n"
                  "faults:\n  - {at_s: 0.5, kind: heartbeat_loss, target: toaster}\n")
    out = tmp_path / "never"
    r = hil("sweep", "--scenario", str(sc), "--seeds", "2", "--out", str(out))
    assert r.returncode == 2 and "no such node" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()
    with pytest.raises(InputError, match="toaster"):
        run_sweep(str(sc), [1], workers=1)


def test_api_refuses_bad_arguments() -> None:
    for seeds, workers, needle in (([], 1, "at least one"), ([1], 0, "--workers"),
                                   ([-1], 1, "seed -1"), ([2**32], 1, "seed"),
                                   ([1], 1.5, "--workers")):
        with pytest.raises(InputError, match=needle):
            run_sweep("smoke", seeds, workers=workers, duration_s=1)
    with pytest.raises(InputError, match="--duration"):
        run_sweep("smoke", [1], workers=1, duration_s=0)


# runners for run_seeds, at module level so spawned workers can import them
def fake_runner(scenario, seed: int) -> dict:
    if seed == 2:
        raise RuntimeError("boom in seed 2")
    if seed == 3:
        os._exit(3)  # the worker process dies mid-run
    return {"seed": seed, "scenario": scenario.name}


def test_raising_or_dying_run_is_recorded_not_fatal() -> None:
    sc = load_scenario("smoke")
    recs = run_seeds(sc, [1, 2, 3, 4], workers=2, runner=fake_runner)
    assert [r["seed"] for r in recs] == [1, 2, 3, 4]
    assert recs[0] == {"seed": 1, "scenario": "smoke"} and recs[3] == {"seed": 4,
                                                                      "scenario": "smoke"}
    assert recs[1]["error_kind"] == "exception" and "RuntimeError: boom in seed 2" in \
        recs[1]["error"]
    assert recs[2] == {"seed": 3, "error_kind": "exception",
                       "error": "worker process died during the run"}


def _record(seed: int, **kw) -> dict:
    base = {"seed": seed, "passed": True, "failed": [], "final_state": "stopped",
            "emergency": False, "emergency_reason": None, "emergency_t_s": None, "faults": [],
            "early_fault_declarations": 0, "early_faults": [], "position_rmse_m": 0.1,
            "max_position_error_m": 0.3, "velocity_rmse_mps": 0.05, "soc_rmse_pct": 1.0,
            "wall_s": 1.0, "realtime_factor": 10.0}
    return {**base, **kw}


def _fault(det: float | None, brk: float | None) -> dict:
    return {"kind": "sensor_dead", "target": "nav.bno055", "injected_t_s": 10.0,
            "detected": det is not None, "detection_latency_s": det, "brake_latency_s": brk,
            "detected_by": None, "detected_reason": None}


def test_aggregate_rules_on_hand_made_records() -> None:
    sc = load_scenario("sensor_dead")  # fault at 12 s, expects no emergency
    recs = [
        _record(1, faults=[_fault(0.02, None)]),
        _record(2, faults=[_fault(None, None)], position_rmse_m=0.5),
        _record(3, faults=[_fault(0.04, 0.05)], emergency=True, emergency_reason="x",
                emergency_t_s=12.05, passed=False, failed=["emergency: expected False"]),
        _record(4, faults=[_fault(0.01, None)], early_fault_declarations=1,
                early_faults=[{"t_s": 3.0, "node": "nav", "reason": "imu_lost"}]),
        {"seed": 5, "error": "RuntimeError: boom", "error_kind": "exception"},
    ]
    agg = aggregate(sc, recs)
    assert agg["runs"] == 5 and agg["completed"] == 4 and agg["errors"]["count"] == 1
    assert agg["expectations"]["passed"] == 3 and agg["expectations"]["failed"] == 1
    det = agg["detection"]
    assert det["runs_all_detected"] == 3 and det["rate"] == 0.75
    assert det["latency_s"]["n"] == 3 and det["latency_s"]["max"] == 0.04
    assert det["latency_s"]["p90"] == pytest.approx(float(np.percentile([0.02, 0.04, 0.01],
                                                                        90)))
    assert det["brake_latency_s"] == {"n": 1, "p50": 0.05, "p90": 0.05, "p99": 0.05,
                                      "max": 0.05}
    # seed 3: emergency where none expected; seed 4: a fault declared before the injection
    assert agg["false_alarms"]["seeds"] == [3, 4]
    assert agg["emergency_reasons"] == {"none": 3, "x": 1}
    assert agg["estimation"]["position_rmse_m"]["max"] == 0.5
    assert agg["estimation"]["position_rmse_m"]["p50"] == 0.1
