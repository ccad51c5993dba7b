"""The black box of ``hil-run --backend linux`` on real SocketCAN (``boards/blackbox.py``).

* a front board on a vcan runs as its own process; a peer socket sends it frames (one an
  ``EMCY_VEHICLE``) and receives its frames; the link goes down under it (bus-off, the
  restart policy brings it back); SIGTERM stops it (exit 143). The black box reads back with
  python-can: every frame the peer sent, as received (``R``), with the kernel's receive time
  on the loop's monotonic clock; every frame the peer received, as sent (``T``), in order;
  and the events: start, the emergency frame, bus-off, restart, recovery, stop;
* a black box on a full file system (a tiny tmpfs, real ``ENOSPC``) is logged once and
  counted, and the node runs its full time.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can

from boards.blackbox import can_files, read_events, read_frames
from bus.dictionary import MessageDictionary
from hal.linux.can import LinuxCanBus, link_info

ROOT = Path(__file__).resolve().parent.parent.parent
HIL_RUN = Path(sys.executable).with_name("hil-run")
#: a process start under TCG (imports of numpy, cantools, can) takes tens of seconds
START_TIMEOUT_S = 300.0


def _board(tmp_path: Path, channel: str) -> Path:
    board = tmp_path / "vcan_front.toml"
    board.write_text(f'board = "vcan_front"\nnodes = ["front"]\n\n[[can]]\nchannel = "{channel}"\n')
    return board


def _wait_for(pred, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def _started(bb: Path) -> bool:
    ev = bb / "events.jsonl"
    return ev.exists() and '"start"' in ev.read_text()


def _key(m: can.Message) -> tuple[int, bytes]:
    return m.arbitration_id, bytes(m.data)


def unreceived(sent: list[can.Message], received: list[can.Message]) -> list[can.Message]:
    """The frames of ``sent`` the peer never got, when ``received`` is ``sent`` in order
    with some left out; a received frame out of that order fails here."""
    lost: list[can.Message] = []
    i = 0
    for m in sent:
        if i < len(received) and _key(received[i]) == _key(m):
            i += 1
        else:
            lost.append(m)
    assert i == len(received), f"received frame {i} was never sent: {_key(received[i])}"
    return lost


class Listener:
    """The peer's receive side in a thread: every frame the node puts on the wire (a
    downed link is one ``CanBusOffError`` here, then frames again)."""

    def __init__(self, bus: LinuxCanBus) -> None:
        self.bus = bus
        self.frames: list[can.Message] = []
        self.errors = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.bus.recv(timeout=0.1)
            except can.CanError:
                self.errors += 1
                time.sleep(0.05)
                continue
            if m is not None and not m.is_error_frame:
                self.frames.append(m)

    def stop(self) -> None:
        time.sleep(0.5)  # the last frames
        self._stop.set()
        self._thread.join(10)


def test_hil_run_on_vcan_keeps_a_black_box(kenv, tmp_path: Path) -> None:
    chan = kenv.ensure_vcan("vcanbb0")
    bb, out = tmp_path / "bb", tmp_path / "run"
    d = MessageDictionary()
    peer = LinuxCanBus.open(chan, interface="socketcan", restart=False)
    listener = Listener(peer)
    p = subprocess.Popen([str(HIL_RUN), "--backend", "linux", "--board", str(_board(tmp_path,
                          chan)), "--blackbox", str(bb), "--out", str(out), "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    sent: list[tuple[float, can.Message]] = []
    try:
        _wait_for(lambda: _started(bb) or p.poll() is not None, START_TIMEOUT_S, "start event")
        hb = d.by_name["HB_FRONT"].frame_id
        _wait_for(lambda: any(m.arbitration_id == hb for m in listener.frames) or
                  p.poll() is not None, START_TIMEOUT_S, "the node's first heartbeat")
        assert p.poll() is None, p.communicate()
        for i in range(20):
            m = can.Message(arbitration_id=0x7A0, data=bytes([i, 0x5A, 0xC3]),
                            is_extended_id=False)
            peer.send(m)
            sent.append((time.monotonic(), m))
            time.sleep(0.01)
        emcy = d.encode("EMCY_VEHICLE", {"reason": d.code("EMCY_VEHICLE", "reason",
                                                          "operator_stop"),
                                         "detail": 5, "counter": 1})
        peer.send(emcy)
        sent.append((time.monotonic(), emcy))
        time.sleep(1.0)
        # the link goes: the node's socket gets ENETDOWN (bus-off); its restart policy
        # (the real ``ip``: vcan refuses "type can restart", down + up works) brings it back
        kenv.sh("ip", "link", "set", chan, "down")
        _wait_for(lambda: link_info(chan)["up"] or p.poll() is not None, 120, "link back up")
        # the first send after the restart ends the bus-off; under TCG on a loaded host the
        # loop may take seconds to get there, so wait for the event, not a fixed time
        _wait_for(lambda: any(e["event"] == "can_recovered" for e in read_events(bb))
                  or p.poll() is not None, 120, "the bus recovered")
        time.sleep(1.0)
        assert p.poll() is None, p.communicate()
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate(timeout=60)
        kenv.sh("ip", "link", "set", chan, "up")
        listener.stop()
        peer.shutdown()
    assert p.returncode == 143, f"exit {p.returncode}\n{stdout[-3000:]}\n{stderr[-3000:]}"
    assert "Traceback" not in stderr, stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_by"] == "SIGTERM" and not summary["crashed"]
    assert summary["can"]["front"]["bus_off_events"] >= 1

    frames: list[can.Message] = []
    for f in can_files(bb):  # python-can reads every file as it is
        with can.LogReader(f) as reader:
            frames.extend(reader)
    assert [_key(m) for m in frames] == [_key(m) for m in read_frames(bb)]
    assert summary["blackbox"]["frames"] == len(frames)
    assert summary["blackbox"]["errors"] == {"can": 0, "events": 0, "internal": 0}
    # received: every frame the peer sent, in order, stamped with the kernel's receive time
    # moved to the loop's CLOCK_MONOTONIC (the peer's send time here, give or take)
    rx = [m for m in frames if m.is_rx]
    assert [_key(m) for m in rx] == [_key(m) for _, m in sent]
    lags = [m.timestamp - t for (t, _), m in zip(sent, rx, strict=True)]
    assert all(-0.5 < lag < 0.5 for lag in lags), lags
    # sent: every frame the peer received, in order (the bus-off sends failed and are not
    # there); a sent frame is one the kernel accepted, and one accepted as the link went
    # down may be dropped with the device's queue: at most one such, just before the bus-off
    ev = read_events(bb)
    tx = [m for m in frames if not m.is_rx]
    lost = unreceived(tx, listener.frames)
    off_t = [e["t"] for e in ev if e["event"] == "can_bus_off"]
    assert len(lost) <= 1, [(m.timestamp, _key(m)) for m in lost]
    assert all(off_t and off_t[0] - 1.0 <= m.timestamp <= off_t[0] for m in lost), (
        [m.timestamp for m in lost], off_t)
    assert len(tx) == summary["can"]["front"]["tx_frames"] > 100
    assert {m.channel for m in frames} == {chan}

    kinds = [e["event"] for e in ev]
    assert kinds[0] == "start" and ev[0]["channel"] == chan and ev[0]["boot_id"]
    emcy_ev = [e for e in ev if e["event"] == "emergency_frame"]
    assert [(e["dir"], e["message"], e["reason"], e["detail"]) for e in emcy_ev] == [
        ("rx", "EMCY_VEHICLE", "operator_stop", 5)]
    off = [e for e in ev if e["event"] == "can_bus_off"]
    assert off and off[0]["cause"] == "link", kinds
    restarts = [e for e in ev if e["event"] == "can_restart"]
    assert any(e["ok"] for e in restarts), restarts
    back = [e for e in ev if e["event"] == "can_recovered"]
    assert back and back[0]["t"] > off[0]["t"]
    assert ev[-1]["event"] == "stop" and ev[-1]["reason"] == "SIGTERM"
    assert ev[-1]["exit_status"] == 143
    # one timebase: the events sit among the frames
    assert frames[0].timestamp >= ev[0]["t"] and frames[-1].timestamp <= ev[-1]["t"]
    print(f"black box on {chan}: {len(rx)} received, {len(tx)} sent frames, "
          f"{len(ev)} events ({', '.join(sorted(set(kinds)))}); receive-time offsets "
          f"{min(lags) * 1e3:.1f}..{max(lags) * 1e3:.1f} ms")


def _fill(mount: Path, leave_bytes: int) -> None:
    """Fill a tmpfs but ``leave_bytes``."""
    st = os.statvfs(mount)
    free = st.f_bavail * st.f_frsize
    (mount / "ballast").write_bytes(b"\0" * max(0, free - leave_bytes))


def test_full_file_system_never_stops_the_node(kenv, tmp_path: Path) -> None:
    chan = kenv.ensure_vcan("vcanbb1")
    mount = tmp_path / "small"
    mount.mkdir()
    kenv.sh("mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount))
    out = tmp_path / "run"
    summary: dict[str, Any] = {}
    try:
        _fill(mount, 8 * 1024)  # two pages: the event log's, and a second of frames
        p = subprocess.run([str(HIL_RUN), "--backend", "linux", "--board",
                            str(_board(tmp_path, chan)), "--blackbox", str(mount / "bb"),
                            "--duration", "8", "--out", str(out), "--quiet"],
                           capture_output=True, text=True, cwd=ROOT, timeout=900)
        assert p.returncode == 0, f"exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
        assert "Traceback" not in p.stderr, p.stderr[-3000:]
        summary = json.loads((out / "summary.json").read_text())
        frames = read_frames(mount / "bb")
    finally:
        kenv.sh("umount", str(mount), check=False)
    front, b = summary["nodes"]["front"], summary["blackbox"]
    assert not summary["crashed"] and summary["stopped_by"] == "duration"
    # the node ran its 8 s (at 100 Hz, less what TCG's overruns skipped)
    assert summary["duration_s"] >= 7.9 and front["ticks"] >= 100, front
    assert b["errors"]["can"] >= 1 and "No space left" in b["last_error"], b
    assert b["frames_dropped"] > 0 and b["frames"] > 0 and len(frames) > 0
    lines = [ln for ln in p.stderr.splitlines() if "black box" in ln]
    assert len(lines) == 1, p.stderr  # logged once, counted after that
    print(f"full tmpfs: {b['frames']} frames kept, {b['frames_dropped']} dropped, "
          f"{sum(b['errors'].values())} write failures counted, node ticks {front['ticks']}")
