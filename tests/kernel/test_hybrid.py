"""Hybrid mode on real SocketCAN: ``hil-run --scenario short_run --can socketcan:vcan0``.

The host process keeps the simulated world, device models and peers; each of the five
nodes runs in its own process with its CAN on vcan0, so every node-to-node frame goes
through the kernel. The run must exit 0 with the scenario's expectations met (the pod
launches, reaches its speed, brakes and stops short of the track end, no emergency, no node
crash, every listed frame seen on the bus).

The scenario is ``harness/scenarios/short_run.yaml`` (17 s simulated) unless
``POD_KERNEL_HYBRID_SCENARIO`` names another; ``POD_KERNEL_TEST_OUT`` (set by
``kernel_test/guest.sh``) keeps the run directory on the host.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent


def test_hybrid_short_run_on_vcan0(vcan0: str, tmp_path: Path) -> None:
    scenario = os.environ.get("POD_KERNEL_HYBRID_SCENARIO", "short_run")
    out = tmp_path / "hybrid"
    hil_run = Path(sys.executable).with_name("hil-run")
    t0 = time.monotonic()
    p = subprocess.run([str(hil_run), "--scenario", scenario, "--can", f"socketcan:{vcan0}",
                        "--out", str(out), "--quiet"],
                       capture_output=True, text=True, cwd=ROOT, timeout=3000, check=False)
    wall_s = time.monotonic() - t0
    keep = os.environ.get("POD_KERNEL_TEST_OUT")
    if keep and out.exists():
        shutil.copytree(out, Path(keep) / "hybrid", dirs_exist_ok=True)
    assert p.returncode == 0, f"hil-run exit {p.returncode}\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}"
    assert "Traceback" not in p.stderr, p.stderr[-4000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["hybrid"]["can"] == f"socketcan:{vcan0}"
    assert summary["final_state"] == "stopped" and not summary["crashed"]
    assert not summary["emergency"]["triggered"]
    assert summary["hybrid"]["gateway_errors"] == 0
    assert summary["hybrid"]["gateway_frames_to_sim"] > 0
    print(f"hybrid {scenario} on {vcan0}: {summary['duration_s']} s simulated in "
          f"{wall_s:.0f} s wall (run {summary['wall_s']} s, realtime factor "
          f"{summary['realtime_factor']}), stop at {summary['stop_position_m']} m, "
          f"{summary['hybrid']['gateway_frames_to_sim']} node frames via the kernel")
