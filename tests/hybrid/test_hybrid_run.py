"""Hybrid mode end to end without a VM: the five nodes in their own processes on python-can's
UDP multicast bus (the kernel test does the same on SocketCAN ``vcan0``), the world, device
models and peers in the host process."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest

NODES = ("front", "nav", "power", "rear", "vehicle")


def hil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True,
                          text=True, timeout=900)


def private_bus() -> str:
    """A multicast group and port of this test's own, so two runs on a host never mix."""
    rnd = random.SystemRandom()
    return (f"udp_multicast:239.{rnd.randrange(64, 250)}.{rnd.randrange(256)}."
            f"{rnd.randrange(1, 255)}@{rnd.randrange(40000, 60000)}")


@pytest.fixture(scope="module")
def hybrid_run(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path_factory.mktemp("hybrid") / "run"
    r = hil("--scenario", "short_run", "--can", private_bus(), "--out", str(out), "--quiet")
    return r, out


def test_short_run_meets_its_expectations_with_every_node_in_its_own_process(
        hybrid_run: tuple[subprocess.CompletedProcess, Path]) -> None:
    r, out = hybrid_run
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["final_state"] == "stopped" and not s["emergency"]["triggered"]
    assert s["crashed"] == {}
    for name in NODES:
        assert s["nodes"][name]["ticks"] > 0, name
    # every sensor of every node was read through the proxies, without an error
    assert s["sensors"] and all(h["samples"] > 0 for h in s["sensors"].values())
    assert all(h["errors"] == 0 for h in s["sensors"].values())
    # the estimator ran in the nav process on samples that crossed the pipe
    assert s["estimation"]["position_rmse_m"] < 0.1
    assert s["estimation"]["strips_seen"] >= 1


def test_the_host_served_device_calls_and_gatewayed_both_ways(
        hybrid_run: tuple[subprocess.CompletedProcess, Path]) -> None:
    r, out = hybrid_run
    assert r.returncode == 0, r.stdout + r.stderr
    h = json.loads((out / "summary.json").read_text())["hybrid"]
    assert h["can"].startswith("udp_multicast:")
    assert set(h["device_calls"]) == set(NODES)
    assert all(n > 0 for n in h["device_calls"].values())
    # peers (motor controller, base station) to the nodes, and the nodes' frames to the wire
    assert h["gateway_frames_to_real"] > 0 and h["gateway_frames_to_sim"] > 0
    assert h["gateway_errors"] == 0


def test_faults_on_simulated_can_controllers_are_refused_in_hybrid_mode(tmp_path: Path) -> None:
    r = hil("--scenario", "can_bus_off", "--can", private_bus(), "--out", str(tmp_path / "x"))
    assert r.returncode == 2
    assert "can_bus_off" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("spec", ["nonsense", "pcan:PCAN_USBBUS1", "udp_multicast:239.1.2.3@0"])
def test_a_bad_can_spec_is_one_clear_line(spec: str, tmp_path: Path) -> None:
    r = hil("--scenario", "short_run", "--can", spec, "--out", str(tmp_path / "x"))
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.startswith("hil-run: error:") and "Traceback" not in r.stderr


def test_can_with_realtime_is_refused(tmp_path: Path) -> None:
    r = hil("--scenario", "short_run", "--can", private_bus(), "--realtime")
    assert r.returncode == 2 and "--realtime" in r.stderr


def test_hybrid_mode_takes_the_board_files_of_boards_dir(tmp_path: Path) -> None:
    import shutil

    from boards.loader import BOARD_DIR

    boards = tmp_path / "boards"
    shutil.copytree(BOARD_DIR, boards, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    front = boards / "sama5d27_front.toml"
    front.write_text(front.read_text().replace("osrs_p = 4", "osrs_p = 3"))
    r = hil("--scenario", "short_run", "--can", private_bus(), "--boards", str(boards),
            "--out", str(tmp_path / "run"), "--quiet")
    assert r.returncode == 2, r.stdout + r.stderr
    assert "params.osrs_p" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "run").exists()
