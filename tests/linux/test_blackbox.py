"""The black box of ``hil-run --backend linux`` (``boards/blackbox.py``): frames both
ways and fault events on disk, the size bound, the one-second flush (also across a kill -9),
and a black box that cannot write never stopping the node.

Runs on the Linux backends against fakes: python-can's ``virtual`` bus (or a fake inner bus
for bus-off) under ``LinuxCanBus``, ``MonotonicClock`` on a fake time source where the test
drives the loop (``Scheduler``), the real clock where ``hil-run`` runs."""

from __future__ import annotations

import errno
import itertools
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from boards import blackbox as bbmod
from boards import linux_build
from boards import main as cli_linux
from boards.blackbox import BlackBox, TapBus, can_files, read_events, read_frames
from bus.dictionary import MessageDictionary
from drivers.base import Driver
from firmware.nodes.front import FrontModule
from firmware.runtime.heartbeat import HeartbeatMonitor
from firmware.runtime.node import Node, NodeContext, Task
from firmware.runtime.scheduler import Scheduler
from hal.errors import HalError
from hal.linux.build import Openers
from hal.linux.can import CanRestartPolicy, LinuxCanBus
from hal.linux.clock import MonotonicClock
from hal.linux.fsync import BackgroundFsync, InlineFsync
from hal.linux.watchdog import SystemdNotifier
from harness.cli import main
from tests.linux.test_can import FakeInner  # the python-can bus the CAN tests script

ROOT = Path(__file__).resolve().parents[2]
_chan = itertools.count()
BOARD_TOML = 'board = "test_front"\nnodes = ["front"]\n\n[[can]]\nchannel = "can0"\n'


@pytest.fixture(autouse=True)
def blackbox_root(tmp_path: Path, monkeypatch) -> Path:
    """Never the machine's /var/lib/pod, even when the tests run as root."""
    root = tmp_path / "blackbox-root"
    monkeypatch.setattr(cli_linux, "BLACKBOX_ROOT", root)
    return root


@pytest.fixture
def virtual_board(tmp_path: Path, monkeypatch):
    """A front board without devices whose can0 is a python-can virtual channel, and a
    peer on that channel."""
    channel = f"bb-{os.getpid()}-{next(_chan)}"

    def can_open(ch, interface="socketcan", fd=False):
        return LinuxCanBus.open(channel, interface="virtual", fd=fd)

    monkeypatch.setattr(linux_build, "default_openers", lambda: Openers(can=can_open))
    board = tmp_path / "test_front.toml"
    board.write_text(BOARD_TOML)
    peer = can.Bus(interface="virtual", channel=channel)
    yield board, peer
    peer.shutdown()


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(timeout=0.0)) is not None:
        out.append(m)
    return out


def key(m: can.Message) -> tuple[int, bytes]:
    return m.arbitration_id, bytes(m.data)


def wait_for(pred, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def dir_bytes(d: Path) -> int:
    return sum(p.stat().st_size for p in d.iterdir())


# ------------------------------------------------------------------ hil-run --backend linux


def test_frames_both_ways_and_events_read_back(virtual_board, tmp_path) -> None:
    board, peer = virtual_board
    bb = tmp_path / "bb"
    d = MessageDictionary()
    sent: list[can.Message] = []

    def peer_traffic() -> None:
        # once the run has written its start event the node's bus exists: from then on
        # every frame reaches it
        wait_for(lambda: (bb / "events.jsonl").exists()
                 and '"start"' in (bb / "events.jsonl").read_text())
        for i in range(20):
            m = can.Message(arbitration_id=0x7A0, data=bytes([i, 0xA5]), is_extended_id=False)
            peer.send(m)
            sent.append(m)
            time.sleep(0.005)
        emcy = d.encode("EMCY_VEHICLE", {"reason": d.code("EMCY_VEHICLE", "reason",
                                                          "operator_stop"),
                                         "detail": 7, "counter": 1})
        peer.send(emcy)
        sent.append(emcy)

    th = threading.Thread(target=peer_traffic, daemon=True)
    th.start()
    t_before = time.monotonic()
    out = tmp_path / "run"
    rc = main(["--backend", "linux", "--board", str(board), "--duration", "1.0",
               "--out", str(out), "--quiet", "--blackbox", str(bb)])
    th.join(5)
    assert rc == 0 and len(sent) == 21
    s = json.loads((out / "summary.json").read_text())
    # python-can's own reader takes the file as it is
    with can.LogReader(bb / "can.log") as reader:
        frames = list(reader)
    assert [p.name for p in can_files(bb)] == ["can.log"]
    rx = [m for m in frames if m.is_rx]
    tx = [m for m in frames if not m.is_rx]
    assert [key(m) for m in rx] == [key(m) for m in sent]  # every received frame, in order
    on_wire = drain(peer)
    assert [key(m) for m in tx] == [key(m) for m in on_wire] and len(tx) == s["nodes"][
        "front"]["tx_frames"]
    assert {"HB_FRONT", "FRONT_BRAKE_GAP", "FRONT_ENV"} <= {d.by_id[m.arbitration_id].name
                                                           for m in tx}
    # one timebase: the loop's monotonic clock, in order
    ts = [m.timestamp for m in frames]
    assert ts == sorted(ts) and t_before <= ts[0] and ts[-1] <= time.monotonic()
    assert s["blackbox"]["frames"] == len(frames) and s["blackbox"]["errors"]["can"] == 0
    ev = read_events(bb)
    assert ev[0]["event"] == "start" and ev[0]["board"] == "test_front"
    assert ev[0]["nodes"] == ["front"] and ev[0]["previous_stop"] is None
    assert ev[-1]["event"] == "stop" and ev[-1]["reason"] == "duration"
    assert ev[-1]["exit_status"] == 0
    emcy = [e for e in ev if e["event"] == "emergency_frame"]
    assert emcy == [{"t": emcy[0]["t"], "event": "emergency_frame", "node": "front",
                     "dir": "rx", "message": "EMCY_VEHICLE", "reason": "operator_stop",
                     "detail": 7, "repeats": 0}]
    assert ev[0]["t"] <= emcy[0]["t"] <= ev[-1]["t"]


def test_crash_and_sigterm_are_in_the_event_log(virtual_board, tmp_path, monkeypatch) -> None:
    board, _ = virtual_board
    bb = tmp_path / "bb"

    calls = itertools.count()
    send_env = FrontModule._send_env

    def boom(self, t_ns):
        if next(calls) >= 3:  # a few frames first: the crashed run has a CAN log to keep
            raise RuntimeError("sensor table corrupt")
        send_env(self, t_ns)

    with monkeypatch.context() as m:
        m.setattr(FrontModule, "_send_env", boom)
        assert main(["--backend", "linux", "--board", str(board), "--duration", "5",
                     "--quiet", "--blackbox", str(bb)]) == 1
    ev = read_events(bb)
    crash = [e for e in ev if e["event"] == "node_crash"]
    assert crash and crash[0]["node"] == "front" and "sensor table corrupt" in crash[0]["error"]
    trace = [e for e in ev if e["event"] == "log" and e["level"] == "ERROR"]
    assert trace and "RuntimeError: sensor table corrupt" in trace[0]["exc"]
    assert ev[-1]["event"] == "stop" and ev[-1]["reason"] == "crash"
    assert ev[-1]["exit_status"] == 1 and "front" in ev[-1]["crashed"]

    # a restart: the next run says how the last one ended, and SIGTERM is 143
    def ignore(*_a) -> None:
        pass

    previous = signal.signal(signal.SIGTERM, ignore)
    try:
        def term() -> None:
            wait_for(lambda: signal.getsignal(signal.SIGTERM) is not ignore)
            time.sleep(0.2)
            os.kill(os.getpid(), signal.SIGTERM)

        th = threading.Thread(target=term, daemon=True)
        th.start()
        rc = main(["--backend", "linux", "--board", str(board), "--quiet", "--blackbox",
                   str(bb)])
        th.join(5)
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert rc == 143
    ev2 = read_events(bb)[len(ev):]
    assert ev2[0]["event"] == "start" and ev2[0]["previous_stop"]["reason"] == "crash"
    assert ev2[-1]["event"] == "stop" and ev2[-1]["reason"] == "SIGTERM"
    assert ev2[-1]["exit_status"] == 143
    # the crashed run's frames were moved aside, not overwritten
    assert [p.name for p in can_files(bb)] == ["can-000001.log", "can.log"]
    with can.LogReader(bb / "can-000001.log") as r:
        assert any(not m.is_rx for m in r)


def test_cli_size_bound_rotates_and_holds(virtual_board, tmp_path) -> None:
    board, _ = virtual_board
    bb = tmp_path / "bb"
    out = tmp_path / "run"
    # 0.01 MiB: under 1 KiB per CAN file; the front node's 120 frames/s fill a dozen
    assert main(["--backend", "linux", "--board", str(board), "--duration", "2", "--quiet",
                 "--blackbox", str(bb), "--blackbox-max-mb", "0.01", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())["blackbox"]
    bound = int(0.01 * 1024 * 1024)
    assert s["max_bytes"] == bound and s["rotations"] >= 2
    assert dir_bytes(bb) <= bound
    files = can_files(bb)
    assert len(files) >= 2 and files[-1].name == "can.log"
    for p in files:  # every file on its own reads back with python-can
        with can.LogReader(p) as r:
            assert list(r)
    frames = read_frames(bb)
    assert 0 < len(frames) < s["frames"]  # the oldest went; what is left is the newest
    assert [m.timestamp for m in frames] == sorted(m.timestamp for m in frames)


def test_unwritable_dir_is_survived_and_counted(virtual_board, tmp_path, caplog) -> None:
    board, _ = virtual_board
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the directory should be\n")
    out = tmp_path / "run"
    with caplog.at_level(logging.WARNING):
        rc = main(["--backend", "linux", "--board", str(board), "--duration", "0.5",
                   "--quiet", "--out", str(out), "--blackbox", str(blocker / "bb")])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert 40 <= s["nodes"]["front"]["ticks"] <= 52  # the node ran its full time
    assert s["nodes"]["front"]["tx_frames"] > 0 and s["crashed"] == {}
    # the encoder's counters as in the sim summary (a board run names what it saturated)
    assert isinstance(s["nodes"]["front"]["tx_saturations"], dict)
    assert s["nodes"]["front"]["tx_invalid"] == {}
    b = s["blackbox"]
    assert b["errors"]["can"] >= 1 and b["errors"]["events"] >= 1
    assert b["frames"] == 0 and b["frames_dropped"] == s["nodes"]["front"]["tx_frames"]
    assert "not-a-dir" in b["last_error"] or "Not a directory" in b["last_error"]
    lines = [r for r in caplog.records if r.name == "hil-run.blackbox"]
    assert len(lines) == 1 and lines[0].levelno == logging.ERROR  # logged once
    assert "the node runs on" in lines[0].getMessage()
    assert blocker.read_text().startswith("a file")


# ------------------------------------------------------------ the loop on a fake time source


class FakeTime:
    def __init__(self) -> None:
        self.t = 10_000_000_000

    def __call__(self) -> int:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += max(1, round(s * 1e9))


class Rig:
    """A node on a virtual ``LinuxCanBus``, the scheduler on ``MonotonicClock`` over fake
    time, the black box hooked in as ``hil-run`` does it."""

    def __init__(self, tmp_path: Path, node_cls: type[Node] = FrontModule, name: str = "front",
                 max_bytes: int = 64 << 20, bus: can.BusABC | None = None,
                 devices: dict | None = None, notifier: SystemdNotifier | None = None,
                 fake_time: FakeTime | None = None, **bb_kw) -> None:
        self.time = fake_time or FakeTime()
        self.clock = MonotonicClock(now_ns=self.time, sleep=self.time.sleep)
        ch = f"rig-{os.getpid()}-{next(_chan)}"
        self.bus = bus or LinuxCanBus.open(ch, interface="virtual", mono_ns=self.time)
        self.peer = can.Bus(interface="virtual", channel=ch) if bus is None else None
        self.dir = tmp_path / "bb"
        bb_kw.setdefault("syncer", BackgroundFsync())  # as hil-run passes it on a board
        self.bb = BlackBox(self.dir, max_bytes, self.clock.now_ns, channel="can0", **bb_kw)
        self.bb.open()
        self.node = node_cls(NodeContext(name=name, clock=self.clock, can_bus=self.bus,
                                         dictionary=MessageDictionary(),
                                         devices=devices or {}))
        self.bb.tap([self.node])
        self.node.setup()
        self.sched = Scheduler(self.clock, [self.node])
        if notifier is not None:
            notifier.ready(t_ns=self.clock.now_ns())
            self.sched.on_tick.append(notifier.on_tick)
        self.bb.watch([self.node], {name: self.bus}, notifier)
        self.sched.on_tick.append(self.bb.on_tick)

    def run_for(self, seconds: float) -> None:
        self.sched.run_until(self.time.t + int(seconds * 1e9))

    def events(self, kind: str | None = None) -> list[dict]:
        ev = read_events(self.dir)
        return [e for e in ev if kind is None or e["event"] == kind]

    def close(self) -> None:
        self.bb.close(reason="test")
        self.bus.shutdown()
        if self.peer is not None:
            self.peer.shutdown()


def test_size_bound_holds_over_many_rotations(tmp_path) -> None:
    bound = 48 * 1024
    rig = Rig(tmp_path, max_bytes=bound)
    try:
        peak = 0
        for _ in range(12):  # a minute of loop time, about 7 000 frames
            rig.run_for(5.0)
            peak = max(peak, dir_bytes(rig.dir))
            assert peak <= bound
        # the events rotate within their share too
        for i in range(600):
            logging.getLogger("pod.front").warning("device tmp007 missing: NACK %d", i)
            rig.time.t += 60_000_000  # 20 a second pass the rate limit
            rig.run_for(0.01)
        peak = max(peak, dir_bytes(rig.dir))
        assert peak <= bound
        sent = drain(rig.peer)
    finally:
        rig.close()
    assert dir_bytes(rig.dir) <= bound
    assert rig.bb.rotations >= 10 and rig.bb.errors == {"can": 0, "events": 0, "internal": 0}
    assert (rig.dir / "events.jsonl.3").exists() and not (rig.dir / "events.jsonl.4").exists()
    frames = read_frames(rig.dir)
    assert len(sent) == rig.bb.frames and len(frames) < len(sent) / 5
    # what is kept is the newest frames, none missing between
    assert [key(m) for m in frames] == [key(m) for m in sent[-len(frames):]]
    warnings = [e for e in read_events(rig.dir) if e["event"] == "log"]
    assert warnings[-1]["message"] == "device tmp007 missing: NACK 599"


class HbOnly(Node):
    """A node that sends only its 10 Hz heartbeat: at so few frames a second nothing but
    the black box's own flush gets them to the kernel within a second (a busier bus fills
    the write buffer sooner)."""

    tick_hz = 100
    heartbeat_message = "HB_NAV"


def _newest_on_disk(d: Path) -> float:
    frames = read_frames(d)
    return frames[-1].timestamp if frames else float("-inf")


def test_on_disk_within_a_second_of_loop_time_and_fsynced(tmp_path, monkeypatch) -> None:
    synced: list[tuple[int, str]] = []
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        synced.append((rig.time.t, os.path.basename(os.readlink(f"/proc/self/fd/{fd}"))))
        real_fsync(fd)

    monkeypatch.setattr(bbmod.os, "fsync", fsync)
    rig = Rig(tmp_path, node_cls=HbOnly, name="nav")
    try:
        t0 = rig.time.t
        for _ in range(40):  # 10 s, looking at the files between steps, as a reader would
            rig.run_for(0.25)
            assert rig.bb._syncer.wait_idle(5.0)
            now = rig.time.t / 1e9
            assert now - _newest_on_disk(rig.dir) <= 1.0
        # an fsync of both files in every second of loop time, from the helper thread
        for k in range(10):
            lo, hi = t0 + k * 1_000_000_000, t0 + (k + 1) * 1_000_000_000
            names = {n for t, n in synced if lo <= t < hi}
            assert {"can.log", "events.jsonl"} <= names, (k, synced)
        assert rig.bb._syncer.skipped == 0
    finally:
        rig.close()


KILL_SCRIPT = """
import sys
from boards import linux_build
from harness.cli import main
from firmware.nodes.front import FrontModule
from hal.linux.build import Openers
from hal.linux.can import LinuxCanBus

channel = sys.argv[1]
linux_build.default_openers = lambda: Openers(
    can=lambda ch, interface="socketcan", fd=False: LinuxCanBus.open(channel,
                                                                      interface="virtual"))
# only the heartbeat and the 10 Hz environment frame: a slow bus (see HbOnly)
FrontModule._send_gaps = lambda self, t_ns: None
sys.exit(main(sys.argv[2:]))
"""


def test_kill_9_loses_at_most_the_last_second(tmp_path, monkeypatch) -> None:
    board = tmp_path / "test_front.toml"
    board.write_text(BOARD_TOML)
    bb = tmp_path / "bb"
    argv = [sys.executable, "-c", KILL_SCRIPT, f"kill-{os.getpid()}", "--backend", "linux",
            "--board", str(board), "--quiet", "--blackbox", str(bb)]
    p = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        wait_for(lambda: (bb / "events.jsonl").exists()
                 and '"start"' in (bb / "events.jsonl").read_text())
        time.sleep(0.6)
        lags = []
        for _ in range(6):  # the file while the loop runs (CLOCK_MONOTONIC is system-wide)
            time.sleep(0.25)
            lags.append(time.monotonic() - _newest_on_disk(bb))
        assert p.poll() is None, p.communicate()
        p.send_signal(signal.SIGKILL)  # no stop, no final flush
        p.wait(30)
        t_kill = time.monotonic()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(30)
    assert max(lags) <= 1.0, lags
    assert t_kill - _newest_on_disk(bb) <= 1.5
    ev = read_events(bb)
    assert ev[0]["event"] == "start" and all(e["event"] != "stop" for e in ev)
    # the next start (here in-process) says the last run never stopped, keeps its frames
    before = read_frames(bb)
    monkeypatch.setattr(linux_build, "default_openers", lambda: Openers(
        can=lambda ch, interface="socketcan", fd=False: LinuxCanBus.open(
            f"restart-{os.getpid()}", interface="virtual")))
    assert main(argv[4:] + ["--duration", "0.2"]) == 0
    ev2 = read_events(bb)[len(ev):]
    assert ev2[0]["event"] == "start" and ev2[0]["previous_stop"] is None
    assert ev2[-1]["event"] == "stop"
    with can.LogReader(can_files(bb)[0]) as reader:  # the killed run's file, moved aside
        assert [key(m) for m in reader] == [key(m) for m in before]


# ------------------------------------------------------------------------ faults and failures


class FlakySensor(Driver):
    compatible = ("test,flaky",)
    fail = False

    def _probe(self) -> None:
        pass

    def _configure(self) -> None:
        pass

    def _step(self, t_ns: int) -> float:
        if self.fail:
            raise HalError("NACK at 0x28")
        return 1.0


class Supervisor(Node):
    """nav-like: a device, a health watch, a heartbeat monitor of the vehicle."""

    tick_hz = 100
    heartbeat_message = "HB_NAV"
    explode = False

    def setup(self) -> None:
        self.hb = HeartbeatMonitor(("vehicle",), timeout_ns=200_000_000,
                                   boot_grace_ns=10**12, start_ns=self.clock.now_ns())
        self.subscribe("HB_VEHICLE", lambda sig, t: self.hb.beat(
            "vehicle", int(sig["counter"]), int(sig["state"]), int(sig["health"]), t))
        self.subscribe("EMCY_VEHICLE", lambda sig, t: None)
        super().setup()  # probes the devices and starts the health watch

    def rate_table(self) -> list[Task]:
        return [self.device_task("imu", 100), Task("supervise", 10, 100, self._supervise)]

    def _supervise(self, t_ns: int) -> None:
        if self.explode:
            raise ZeroDivisionError("estimator gain")
        for _peer in self.hb.check(t_ns):
            self.raise_emergency("heartbeat_lost", 3, t_ns)


def test_fault_events_reach_the_event_log(tmp_path) -> None:
    ft = FakeTime()
    inner = FakeInner()
    runs: list[list[str]] = []

    def runner(argv):
        runs.append(list(argv))
        return 0, "link restarted"

    policy = CanRestartPolicy("can0", runner=runner, grace_ns=100_000_000,
                              min_interval_ns=200_000_000, now_ns=ft)
    bus = LinuxCanBus(inner, channel="can0", restart_policy=policy, timestamps="raw")
    imu = FlakySensor("imu", None)
    notifier = SystemdNotifier(env={"NOTIFY_SOCKET": str(tmp_path / "no-systemd-here"),
                                    "WATCHDOG_USEC": "1000000"})
    rig = Rig(tmp_path, node_cls=Supervisor, name="nav", bus=bus, devices={"imu": imu},
              notifier=notifier, fake_time=ft)  # one time for the clock, bus and policy
    d = rig.node.dict
    hb = itertools.count(1)

    def vehicle_beats(seconds: float) -> None:
        for _ in range(int(seconds * 10)):
            inner.rx.append(d.encode("HB_VEHICLE", {"counter": next(hb) & 0xFF, "state": 1,
                                                    "health": 0}))
            rig.run_for(0.1)

    try:
        vehicle_beats(1.0)
        assert rig.events("heartbeat_lost") == []
        rig.run_for(0.5)  # the vehicle falls silent: lost, and the node's emergency
        vehicle_beats(0.5)  # heard again
        imu.fail = True  # I2C NACKs: errors counted, health stale, then missing
        rig.run_for(1.5)
        imu.fail = False
        inner.rx.append(d.encode("EMCY_VEHICLE", {"reason": 11, "detail": 0, "counter": 1}))
        inner.send_error = errno.ENETDOWN  # the link goes: bus-off, restart attempts
        rig.run_for(0.5)
        inner.send_error = None  # back: the next send ends the episode
        rig.run_for(0.3)
        rig.time.t += 3_000_000_000  # the loop stood still for 3 s
        rig.run_for(0.2)
        rig.node.explode = True
        rig.run_for(0.2)
    finally:
        rig.close()
    ev = rig.events()
    kinds = [e["event"] for e in ev]
    lost = rig.events("heartbeat_lost")
    assert lost[0] == {"t": lost[0]["t"], "event": "heartbeat_lost", "node": "nav",
                       "peer": "vehicle"}
    # heard again, then lost for good once the beats stop
    back = rig.events("heartbeat_back")
    assert len(lost) == 2 and len(back) == 1 and lost[0]["t"] < back[0]["t"] < lost[1]["t"]
    raised = rig.events("emergency_raised")
    assert [(e["node"], e["reason"], e["detail"]) for e in raised] == [
        ("nav", "heartbeat_lost", 3)]
    frames = {(e["dir"], e["message"], e["reason"]) for e in rig.events("emergency_frame")}
    assert {("tx", "EMCY_NAV", "heartbeat_lost"), ("rx", "EMCY_VEHICLE", "operator_stop")
            } <= frames
    # the EMCY_NAV repeats (10 Hz while active) are one event a second, counted
    tx_emcy = [e for e in rig.events("emergency_frame") if e["dir"] == "tx"]
    assert len(tx_emcy) >= 2 and tx_emcy[1]["repeats"] >= 5
    health = [(e["device"], e["state"]) for e in rig.events("device_health")]
    assert health[:2] == [("imu", "stale"), ("imu", "missing")]
    assert rig.events("device_health")[0]["error"] == "HalError: NACK at 0x28"
    errs = rig.events("sensor_error")
    assert errs and errs[0]["device"] == "imu" and errs[0]["error"] == "HalError: NACK at 0x28"
    assert all(b["t"] - a["t"] >= 1.0 for a, b in zip(errs, errs[1:], strict=False))
    off = rig.events("can_bus_off")
    assert off and off[0]["cause"] == "link" and off[0]["channel"] == "can0"
    restart = rig.events("can_restart")
    assert restart and restart[0]["ok"] is True and runs
    assert rig.events("can_recovered")[0]["t"] > off[0]["t"]
    stall = rig.events("loop_stall")
    assert stall and stall[0]["gap_ms"] >= 3000 and stall[0]["limit_ms"] == 500.0
    assert rig.events("watchdog_notify_error")[0]["errors"] >= 1
    crash = rig.events("node_crash")
    assert crash and "ZeroDivisionError: estimator gain" in crash[0]["error"]
    assert any(e["event"] == "log" and "ZeroDivisionError" in e.get("exc", "") for e in ev)
    assert kinds[-1] == "stop"
    # the frames of all this are in the CAN log: the bus-off sends are not (never sent)
    frames_on_disk = read_frames(rig.dir)
    assert len([m for m in frames_on_disk if not m.is_rx]) == len(inner.sent)
    assert any(m.is_rx and m.arbitration_id == d.by_name["EMCY_VEHICLE"].frame_id
               for m in frames_on_disk)


def test_full_disk_is_survived_counted_and_recovered(tmp_path, caplog) -> None:
    rig = Rig(tmp_path, retry_interval_ns=5_000_000_000)
    try:
        rig.run_for(1.0)
        written = rig.bb.frames
        assert written > 50
        # the disk fills up: every write of both files now fails with ENOSPC
        rig.bb._can.writer.file.close()
        rig.bb._can.writer.file = open("/dev/full", "w")  # noqa: SIM115 - closed by the box
        rig.bb._events.stream.close()
        rig.bb._events.stream = open("/dev/full", "w")  # noqa: SIM115
        with caplog.at_level(logging.WARNING, logger="hil-run.blackbox"):
            rig.run_for(3.0)
            logging.getLogger("pod.front").warning("a warning nobody can store")
            ticks = rig.node.stats.ticks
            assert rig.node.crashed is None and ticks >= 390  # the node ran on
            failures = [r for r in caplog.records if r.levelno >= logging.ERROR]
            assert len(failures) == 1  # logged once, however often it failed
            assert "No space left" in failures[0].getMessage()
            assert rig.bb.errors["can"] >= 1 and rig.bb.errors["events"] >= 1
            assert rig.bb.frames_dropped > 200 and rig.bb.events_dropped >= 1
            # the retry (every 5 s here) reopens once there is room again
            rig.run_for(3.0)
        assert rig.bb._can is not None and rig.bb._events is not None
        assert any("works again" in r.getMessage() for r in caplog.records)
        before = rig.bb.frames
        rig.run_for(1.0)
        assert rig.bb.frames > before
    finally:
        rig.close()
    recovered = rig.events("blackbox_recovered")
    assert {e["sink"] for e in recovered} == {"can", "events"}
    # the frames from before the failure are kept, and the ones after it
    frames = read_frames(rig.dir)
    assert len(frames) > written and frames[-1].timestamp > recovered[0]["t"]


def test_tap_passes_everything_through(tmp_path) -> None:
    ch = f"tap-{os.getpid()}"
    inner = LinuxCanBus.open(ch, interface="virtual")
    bb = BlackBox(tmp_path / "bb", 1 << 20, time.monotonic_ns, syncer=InlineFsync())
    bb.open()
    try:
        tap = TapBus(inner, bb, "front")
        tap.set_filters([{"can_id": 0x10, "can_mask": 0x7FF, "extended": False}])
        assert inner.filters == [{"can_id": 0x10, "can_mask": 0x7FF, "extended": False}]
        assert tap.counters is inner.counters and tap.inner is inner
    finally:
        bb.close(reason="test")
        inner.shutdown()
