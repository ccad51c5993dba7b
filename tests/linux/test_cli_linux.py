"""``hil-run --backend linux``: missing hardware and bad input (exit 2, one line), and full
runs of a board's node on a virtual CAN bus with the real clock, scheduler and sd_notify
(exit 0 after ``--duration``, 1 after a crash, 143 after SIGTERM)."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from boards import linux_build
from boards import main as cli_linux
from hal.linux.build import Openers
from hal.linux.can import LinuxCanBus
from hal.linux.watchdog import NotifyListener
from harness.cli import main

ROOT = Path(__file__).resolve().parents[2]
_chan = itertools.count()


@pytest.fixture(autouse=True)
def blackbox_root(tmp_path: Path, monkeypatch) -> Path:
    """The default black-box root in the test's directory: a run as root must never write
    the machine's /var/lib/pod."""
    root = tmp_path / "blackbox-root"
    monkeypatch.setattr(cli_linux, "BLACKBOX_ROOT", root)
    return root


def hil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)


@pytest.mark.skipif(Path("/dev/i2c-0").exists(), reason="this machine has /dev/i2c-0")
def test_missing_hardware_one_line_exit_2() -> None:
    r = hil("--backend", "linux", "--board", "boards/sama5d27_front.toml")
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert lines[0].startswith("hil-run: error: sama5d27_front: missing hardware:")
    assert "/dev/i2c-0" in lines[0] and "[bmp280, tmp007]" in lines[0]


def test_bad_board_file_and_duration(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('board = "x"\nnodes = ["warp"]\n')
    r = hil("--backend", "linux", "--board", str(bad))
    assert r.returncode == 2 and "nodes" in r.stderr and "bad.toml" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = hil("--backend", "linux", "--board", "boards/bbb_nav.toml", "--duration", "-1")
    assert r.returncode == 2 and "--duration" in r.stderr
    r = hil("--backend", "linux", "--board", "boards/bbb_nav.toml", "--blackbox-max-mb", "0")
    assert r.returncode == 2 and "--blackbox-max-mb" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.fixture
def virtual_board(tmp_path: Path, monkeypatch):
    """A front board without devices whose can0 is a python-can virtual channel."""
    channel = f"cli-{next(_chan)}-can0"

    def can_open(ch, interface="socketcan", fd=False):
        return LinuxCanBus.open(channel, interface="virtual", fd=fd)

    monkeypatch.setattr(linux_build, "default_openers", lambda: Openers(can=can_open))
    board = tmp_path / "test_front.toml"
    board.write_text('board = "test_front"\nnodes = ["front"]\n\n[[can]]\nchannel = "can0"\n')
    peer = can.Bus(interface="virtual", channel=channel)
    yield board, peer
    peer.shutdown()


@pytest.fixture
def notify(tmp_path: Path, monkeypatch):
    ls = NotifyListener(str(tmp_path / "notify.sock"), watchdog_usec=100_000)
    for k, v in ls.env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    yield ls
    ls.close()


def frames(peer: can.BusABC) -> list[can.Message]:
    out = []
    while (m := peer.recv(timeout=0.0)) is not None:
        out.append(m)
    return out


def test_a_board_runs_for_its_duration(virtual_board, notify, tmp_path, capsys,
                                       blackbox_root) -> None:
    board, peer = virtual_board
    out = tmp_path / "run"
    rc = main(["--backend", "linux", "--board", str(board), "--duration", "0.3",
               "--out", str(out)])
    assert rc == 0, capsys.readouterr()
    s = json.loads((out / "summary.json").read_text())
    assert s["backend"] == "linux" and s["board"] == "test_front"
    assert s["stopped_by"] == "duration" and s["crashed"] == {}
    front = s["nodes"]["front"]
    assert 25 <= front["ticks"] <= 31  # 100 Hz for 0.3 s on the wall clock
    assert {"overruns", "tick_cost_us_p50", "tick_cost_us_p99"} <= set(front)
    assert s["can"]["front"]["tx_frames"] == front["tx_frames"] > 0
    assert s["clock"]["overruns"] >= 0 and s["watchdog"]["pings"] >= 3
    # the black box is on by default, in <root>/<board>
    assert s["blackbox"]["dir"] == str(blackbox_root / "test_front")
    assert s["blackbox"]["frames"] == front["tx_frames"] and s["blackbox"]["errors"]["can"] == 0
    assert (blackbox_root / "test_front" / "can.log").stat().st_size > 0
    # the frames went out on the bus
    from bus.dictionary import MessageDictionary

    d = MessageDictionary()
    names = {d.by_id[m.arbitration_id].name for m in frames(peer)}
    assert {"HB_FRONT", "FRONT_BRAKE_GAP", "FRONT_ENV"} <= names
    # systemd was told READY, got pings from the loop, then STOPPING
    notify.poll()
    assert notify.ready
    assert len(notify.pings()) >= 3
    assert any(m.fields.get("STOPPING") == "1" for m in notify.messages)
    assert "running front" in capsys.readouterr().out
    # a restarted service rewrites its summary in the same directory
    assert main(["--backend", "linux", "--board", str(board), "--duration", "0.05",
                 "--out", str(out), "--quiet", "--blackbox", "none"]) == 0
    assert "blackbox" not in json.loads((out / "summary.json").read_text())


def test_a_crashed_node_ends_the_run_with_status_1(virtual_board, tmp_path, monkeypatch,
                                                   capsys) -> None:
    from firmware.nodes.front import FrontModule

    def boom(self, t_ns):
        raise RuntimeError("sensor table corrupt")

    monkeypatch.setattr(FrontModule, "_send_env", boom)
    board, _ = virtual_board
    out = tmp_path / "crash"
    assert main(["--backend", "linux", "--board", str(board), "--duration", "5",
                 "--out", str(out), "--quiet"]) == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["stopped_by"] == "crash" and "sensor table corrupt" in s["crashed"]["front"]
    assert s["nodes"]["front"]["ticks"] < 10  # stopped at once, not after 5 s
    assert "node front crashed" in capsys.readouterr().out


def test_sigterm_stops_at_a_tick_boundary(virtual_board, tmp_path) -> None:
    def ignore(*_a) -> None:  # a SIGTERM outside the run must never kill pytest
        pass

    previous = signal.signal(signal.SIGTERM, ignore)
    try:
        board, _ = virtual_board
        out = tmp_path / "term"
        def term_once_running() -> None:
            # only after the run has put its own handler in (a fixed delay raced it on a
            # loaded machine: the signal hit ``ignore`` and the run never stopped)
            deadline = time.monotonic() + 120.0
            while signal.getsignal(signal.SIGTERM) is ignore and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.3)  # some ticks first
            os.kill(os.getpid(), signal.SIGTERM)

        timer = threading.Thread(target=term_once_running, daemon=True)
        timer.start()
        rc = main(["--backend", "linux", "--board", str(board), "--out", str(out), "--quiet"])
        timer.join()
        assert rc == 143  # 128 + SIGTERM; the units count it a success (SuccessExitStatus)
        s = json.loads((out / "summary.json").read_text())
        assert s["stopped_by"] == "SIGTERM" and s["nodes"]["front"]["ticks"] >= 10
        assert signal.getsignal(signal.SIGTERM) is ignore  # the run restored the handler
    finally:
        signal.signal(signal.SIGTERM, previous)
