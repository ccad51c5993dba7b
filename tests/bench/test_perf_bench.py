"""``make bench-perf`` end to end on tiny arguments: every section of perf.json is written.

Nothing here is timed (timing targets live in the benchmark itself): the run is cut to a
fraction of a second of simulated time and only the structure of the JSON is checked."""

from __future__ import annotations

import json
from pathlib import Path

from bench import perf_bench


def test_bench_main_writes_every_section(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "perf.json"
    rc = perf_bench.main(["--repeats", "2", "--duration", "0.3", "--profile-duration", "0.2",
                          "--sweep-seeds", "2", "--sweep-duration", "0.2", "--out", str(out)])
    assert rc == 0
    res = json.loads(out.read_text())
    assert set(res) == {"machine", "nominal", "target", "memory", "sweep", "profile"}
    assert res["machine"]["python_loop_ns"] > 0 and res["machine"]["cpu_count"] >= 1

    n = res["nominal"]
    assert n["sim_s"] == 0.3 and n["repeats"] == 2 and len(n["runs"]) == 2
    for key in ("realtime_factor_best", "realtime_factor_median", "realtime_factor_cpu_best",
                "realtime_factor_cpu_median", "can_frames_per_wall_s"):
        assert n[key] > 0, key
    assert n["can_frames"] > 0
    assert set(n["nodes_tick_cost_us"]) == {"nav", "front", "rear", "vehicle", "power"}
    for cost in n["nodes_tick_cost_us"].values():
        assert cost["tick_cost_us_p99"] >= cost["tick_cost_us_p50"] > 0
    for run in n["runs"]:
        assert run["failed_expectations"] is not None and run["loop_cpu_s"] > 0

    t = res["target"]
    assert t["target_realtime_factor"] == 30.0 and isinstance(t["pass"], bool)
    assert t["pass"] == (t["realtime_factor"] >= 30.0)

    m = res["memory"]
    assert m["peak_rss_mib_nominal_run"] >= m["peak_rss_mib_imports_only"] > 0

    sw = res["sweep"]
    assert sw["seeds"] == [0, 1]
    for w in ("workers_1", "workers_2"):
        assert sw[w]["wall_s"] > 0 and sw[w]["runs_per_wall_s"] > 0
    assert sw["speedup_2_vs_1"] > 0

    p = res["profile"]
    assert p["total_self_s"] > 0 and len(p["top_by_self_time"]) > 5
    assert p["self_time_by_file"] and all(r["share_pct"] >= 0 for r in p["self_time_by_file"])
    # the loop alone is profiled: the world's physics, the node tasks and the drivers show
    assert any("motor_controller.py" in r["function"] for r in p["physics_parts"])
    assert any("drain_rx" in r["function"] for r in p["node_tasks"])
    assert p["drivers"]

    printed = capsys.readouterr().out
    assert "target x30" in printed and "peak RSS" in printed and "sweep 2 x" in printed


def test_bad_arguments_are_refused_with_status_2(tmp_path: Path) -> None:
    assert perf_bench.main(["--repeats", "0", "--out", str(tmp_path / "p.json")]) == 2
    assert perf_bench.main(["--duration", "-1", "--out", str(tmp_path / "p.json")]) == 2
    assert not (tmp_path / "p.json").exists()
