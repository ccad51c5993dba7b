"""Deployment files: one systemd unit per board with the settings the runtime relies on,
``systemd-analyze verify`` where available, the CAN bring-up script, the installer."""

from __future__ import annotations

import configparser
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from boards.loader import BOARD_DIR
from boards.main import BLACKBOX_ROOT, exit_status
from boards.schema import load_board_file
from bus.dictionary import MessageDictionary

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
BOARDS = sorted(p.stem for p in BOARD_DIR.glob("*.toml"))


def read_unit(path: Path) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None,
                                   comment_prefixes=("#", ";"), empty_lines_in_values=False)
    cp.optionxform = str  # systemd keys are case-sensitive
    cp.read_string(path.read_text())
    return cp


def test_every_board_has_a_unit_and_nothing_else() -> None:
    units = sorted(p.name for p in DEPLOY.glob("pod-*.service"))
    assert units == [f"pod-{b}.service" for b in BOARDS]


@pytest.mark.parametrize("board", BOARDS)
def test_unit_settings(board: str) -> None:
    u = read_unit(DEPLOY / f"pod-{board}.service")
    s = u["Service"]
    assert s["Type"] == "notify"
    assert s["WatchdogSec"] == "2"
    assert s["Restart"] == "on-failure" and s["RestartSec"] == "1"
    bitrate = MessageDictionary().bitrate
    assert bitrate == 500_000
    bf = load_board_file(BOARD_DIR / f"{board}.toml")
    assert bf.can[0].bitrate == bitrate and bf.can[0].channel == "can0"
    assert s["ExecStartPre"] == f"+/opt/pod/deploy/can-up.sh can0 {bitrate} 100"
    assert s["ExecStart"].startswith(
        f"/opt/pod/.venv/bin/pod-board --board /opt/pod/boards/{board}.toml")
    # the black box in a directory systemd creates for the pod user (ProtectSystem=strict
    # leaves only the state directories writable)
    argv = s["ExecStart"].split()
    bb = argv[argv.index("--blackbox") + 1]
    assert bb == f"{BLACKBOX_ROOT}/{board}" == f"/var/lib/pod/blackbox/{board}"
    assert s["StateDirectory"].split() == [f"pod/{board}", f"pod/blackbox/{board}"]
    assert argv[argv.index("--out") + 1] == f"/var/lib/pod/{board}"
    # systemctl stop (SIGTERM) is a clean stop, a crash (1) is not
    ok = s["SuccessExitStatus"].split()
    assert str(exit_status(False, "SIGTERM")) in ok and str(exit_status(True, "SIGTERM")) not in ok
    # hardening must leave the device nodes reachable
    for key in ("PrivateDevices", "DeviceAllow", "DevicePolicy", "ProtectClock",
                "PrivateNetwork"):
        assert key not in s, key
    assert "AF_CAN" in s["RestrictAddressFamilies"].split()
    assert "CAP_NET_ADMIN" in s["AmbientCapabilities"]
    assert u["Install"]["WantedBy"] == "multi-user.target"


def _stubbed_units(tmp_path: Path) -> list[Path]:
    root = tmp_path / "root"
    for exe in ("opt/pod/.venv/bin/pod-board", "opt/pod/deploy/can-up.sh"):
        p = root / exe
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("#!/bin/sh\nexit 0\n")
        p.chmod(0o755)
    out = []
    for b in BOARDS:
        text = (DEPLOY / f"pod-{b}.service").read_text().replace("/opt/pod", f"{root}/opt/pod")
        dst = tmp_path / f"pod-{b}.service"
        dst.write_text(text)
        out.append(dst)
    return out


@pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                    reason="systemd-analyze not installed on this machine")
def test_systemd_analyze_verify(tmp_path: Path) -> None:
    units = _stubbed_units(tmp_path)
    r = subprocess.run(["systemd-analyze", "verify", *map(str, units)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    # the executables the units name must exist in the (stub) tree, or verify complains
    assert "not executable" not in r.stderr


def _fake_ip(tmp_path: Path, kind: str) -> tuple[Path, Path]:
    log = tmp_path / "ip.log"
    ip = tmp_path / "ip"
    ip.write_text(
        "#!/bin/sh\n"
        f'echo "$*" >> "{log}"\n'
        'case "$*" in\n'
        '  *"show dev nosuch"*) exit 1 ;;\n'
        f'  "-details link show"*) echo "    {kind} state UP" ;;\n'
        "esac\n"
        "exit 0\n")
    ip.chmod(0o755)
    return ip, log


def test_can_up_script(tmp_path: Path) -> None:
    ip, log = _fake_ip(tmp_path, "can")
    env = dict(os.environ, IP=str(ip))
    r = subprocess.run(["sh", str(DEPLOY / "can-up.sh"), "can0", "500000"], env=env,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    cmds = [c for c in log.read_text().splitlines() if "show" not in c]
    assert cmds == ["link set can0 down",
                    "link set can0 type can bitrate 500000 restart-ms 100",
                    "link set can0 txqueuelen 64",
                    "link set can0 up"]
    (tmp_path / "v").mkdir()
    ip, log = _fake_ip(tmp_path / "v", "vcan")
    r = subprocess.run(["sh", str(DEPLOY / "can-up.sh"), "vcan0"], env=dict(env, IP=str(ip)),
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and "vcan" in r.stdout
    assert not any("bitrate" in c for c in log.read_text().splitlines())
    r = subprocess.run(["sh", str(DEPLOY / "can-up.sh"), "nosuch"], env=env,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 1 and "no such interface" in r.stderr


def test_install_script_dry_run() -> None:
    sh = DEPLOY / "install.sh"
    assert os.access(sh, os.X_OK) and os.access(DEPLOY / "can-up.sh", os.X_OK)
    assert subprocess.run(["bash", "-n", str(sh)], timeout=30).returncode == 0
    r = subprocess.run(["bash", str(sh), "--dry-run", "--board", "sama5d27_front"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    steps = r.stdout
    assert "python3-venv" in steps and "iproute2" in steps
    assert "-m venv /opt/pod/.venv" in steps
    assert "pip install /opt/pod/src[board]" in steps
    assert "/etc/systemd/system/pod-sama5d27_front.service" in steps
    assert "systemctl enable pod-sama5d27_front.service" in steps
    r = subprocess.run(["bash", str(sh), "--dry-run", "--board", "nope"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "nope" in r.stderr
