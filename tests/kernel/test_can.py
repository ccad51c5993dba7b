"""SocketCAN in a real kernel: hal/linux/can.py (python-can socketcan) on vcan.

* every DBC frame goes out and comes back through the kernel, encoded and decoded by the
  message dictionary to the same signals;
* the DBC has no CAN FD frame (every message is 8 bytes or less and none is marked
  ``VFrameFormat`` FD), so FD is checked as a transport only: the same payloads as FD
  frames (bit-rate switch set) and a 64-byte frame on an FD-capable vcan (MTU 72), and a
  classic bus refuses an FD frame with a typed error;
* kernel receive filters built from a node's DBC subscriptions (``CAN_RAW_FILTER``) keep
  every other frame out of the socket;
* two nodes in separate processes exchange their DBC heartbeats and supervise each other
  with the firmware's ``HeartbeatMonitor`` (``hb_node.py``);
* ``ip link set <if> down`` is bus-off for the backend: a typed ``CanBusOffError`` (a hal
  ``BusOffError`` and a ``can.CanOperationError``), state ``ERROR``, counters, and the
  restart policy brings the link back (``ip link ... type can restart`` is refused by vcan,
  so it falls back to down + up), in a unit check and under a running node.
"""

from __future__ import annotations

import json
import select
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can
import pytest

from bus.dictionary import MessageDictionary, RxCounters
from hal.errors import BusOffError
from hal.linux.can import CanBusOffError, LinuxCanBus, link_info

HERE = Path(__file__).parent
ROOT = HERE.parent.parent


def signal_values(msg: Any) -> dict[str, float | int]:
    """An in-range, exactly representable value for every signal of ``msg``: a choice if it
    has choices, else a raw value 3/7 of the way through its range (never the ends)."""
    out: dict[str, float | int] = {}
    for sig in msg.signals:
        if sig.choices:
            out[sig.name] = int(sorted(sig.choices)[-1])
            continue
        lo = sig.minimum if sig.minimum is not None else sig.offset
        hi = sig.maximum if sig.maximum is not None else sig.offset + sig.scale * (
            (1 << min(sig.length, 16)) - 1)
        raw = round((lo + (hi - lo) * 3 / 7 - sig.offset) / sig.scale)
        value = raw * sig.scale + sig.offset
        out[sig.name] = int(value) if float(value).is_integer() and sig.scale == int(
            sig.scale) else value
    return out


def recv_exact(bus: can.BusABC, timeout_s: float = 5.0) -> can.Message:
    msg = bus.recv(timeout=timeout_s)
    assert msg is not None, "frame did not come back through the kernel"
    return msg


@pytest.fixture
def pair(vcan0: str):
    tx = LinuxCanBus.open(vcan0, interface="socketcan", restart=False)
    rx = LinuxCanBus.open(vcan0, interface="socketcan", restart=False)
    yield tx, rx
    tx.shutdown()
    rx.shutdown()


def test_every_dbc_frame_round_trips_through_socketcan(pair) -> None:
    tx, rx = pair
    d = MessageDictionary()
    counters = RxCounters()
    assert len(d.db.messages) >= 30
    assert not any(m.is_fd for m in d.db.messages), "the DBC now has FD frames: test them"
    for m in d.db.messages:
        values = signal_values(m)
        frame = d.encode(m.name, values)
        tx.send(frame)
        got = recv_exact(rx)
        assert (got.arbitration_id, got.is_extended_id, got.dlc, bytes(got.data)) == (
            frame.arbitration_id, frame.is_extended_id, frame.dlc, bytes(frame.data)), m.name
        assert not got.is_fd and not got.is_error_frame
        decoded = d.decode(got, counters)
        assert decoded is not None, f"{m.name}: dropped {dict(counters.dropped)}"
        name, back = decoded
        assert name == m.name
        for sig in m.signals:
            assert back[sig.name] == pytest.approx(values[sig.name], abs=abs(sig.scale) / 2), (
                f"{m.name}.{sig.name}")
    assert counters.accepted == len(d.db.messages) and not counters.dropped
    assert tx.counters.tx_frames == rx.counters.rx_frames == len(d.db.messages)


def test_fd_frames_on_an_fd_vcan_and_refused_on_classic(pair, kenv) -> None:
    chan = kenv.ensure_vcan("vcanfd0", mtu=72)
    d = MessageDictionary()
    tx = LinuxCanBus.open(chan, interface="socketcan", fd=True, restart=False)
    rx = LinuxCanBus.open(chan, interface="socketcan", fd=True, restart=False)
    try:
        payloads = [bytes(d.encode(m.name, signal_values(m)).data) for m in d.db.messages]
        payloads.append(bytes(range(64)))
        for i, data in enumerate(payloads):
            tx.send(can.Message(arbitration_id=0x100 + i, data=data, is_fd=True,
                                bitrate_switch=True, is_extended_id=False))
            got = recv_exact(rx)
            assert got.is_fd and got.bitrate_switch and bytes(got.data) == data
        assert rx.counters.rx_frames == len(payloads)
    finally:
        tx.shutdown()
        rx.shutdown()
    classic, _ = pair
    with pytest.raises(can.CanOperationError, match="FD frame on a classic"):
        classic.send(can.Message(arbitration_id=0x10, data=bytes(12), is_fd=True))


def _raw_ids(sock: socket.socket, wait_s: float = 1.0) -> list[int]:
    """Every CAN ID the kernel hands this socket until it has been quiet for ``wait_s``."""
    ids = []
    while select.select([sock], [], [], wait_s)[0]:
        frame = sock.recv(72)
        can_id, = struct.unpack_from("=I", frame)
        ids.append(can_id & socket.CAN_SFF_MASK)
    return ids


def test_kernel_filters_built_from_dbc_subscriptions(pair) -> None:
    """A node's subscriptions become CAN_RAW_FILTER entries: the kernel hands the socket
    only those IDs, so an unsubscribed frame is never received (not even to be dropped)."""
    from firmware.runtime.node import Node, NodeContext
    from hal.linux.clock import MonotonicClock

    tx, rx = pair
    d = MessageDictionary()
    node = Node(NodeContext(name="power", clock=MonotonicClock(), can_bus=rx, dictionary=d))
    wanted = ["VC_CONTACTOR_CMD", "VC_STATE", "BASE_CMD", "EMCY_VEHICLE"]
    for name in wanted:
        node.subscribe(name, lambda sig, t: None)
    node.apply_receive_filters()
    assert rx.inner._is_filtered  # python-can set the filters in the kernel
    for m in d.db.messages:
        tx.send(d.encode(m.name, signal_values(m)))
    got = _raw_ids(rx.inner.socket)  # straight from the socket, no software filter
    assert sorted(got) == sorted(d.by_name[n].frame_id for n in wanted)
    # the node's own drain sees the same: nothing to count as filtered in software
    for m in d.db.messages:
        tx.send(d.encode(m.name, signal_values(m)))
    time.sleep(0.2)
    node.drain_rx(0)
    assert node.rx.accepted == len(wanted) and node.rx.filtered == 0


def _hb_node(name: str, peer: str, channel: str, seconds: float, *extra: str
             ) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(HERE / "hb_node.py"), "--name", name, "--peer", peer,
         "--channel", channel, "--seconds", str(seconds), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _result(p: subprocess.Popen[str], timeout_s: float) -> dict[str, Any]:
    out, err = p.communicate(timeout=timeout_s)
    assert p.returncode == 0, f"node exited {p.returncode}: {err}"
    assert "Traceback" not in err, err
    return json.loads(out.strip().splitlines()[-1])


def _assert_heard_in_order(r: dict[str, Any]) -> None:
    c = r["counters"]
    assert r["heard"] >= 10, r
    assert all((b - a) & 0xFF == 1 for a, b in zip(c, c[1:], strict=False)), c
    assert r["counter_jumps"] == 0


#: heartbeat timeout in these tests. The vehicle node's default is 200 ms; under TCG a
#: Python node's 100 Hz loop overruns and a heartbeat can arrive 200-300 ms after the last
#: one without any frame being lost (the counters show none), so the tests check the
#: function with 1 s and print the worst gap measured. Timing targets belong in benchmarks.
HB_TIMEOUT_MS = "1000"
#: the loss test's own timeout: nav stops 20 s before the vehicle, so a longer timeout costs
#: nothing there, and a host loaded by a second VM was seen to stall a node for over 1 s
LOSS_TIMEOUT_MS = "3000"


def test_two_node_processes_exchange_heartbeats(kenv) -> None:
    """nav and vehicle, each its own process, 10 Hz heartbeats through the kernel, each
    supervising the other with the firmware's HeartbeatMonitor. nav stops 20 s early: vehicle
    declares it lost once the timeout has passed, and only then."""
    chan = kenv.ensure_vcan("vcanhb0")
    # both processes start (imports) before either expects its peer: generous boot grace
    nav = _hb_node("nav", "vehicle", chan, 20, "--boot-grace-ms", "30000",
                   "--timeout-ms", LOSS_TIMEOUT_MS)
    veh = _hb_node("vehicle", "nav", chan, 40, "--boot-grace-ms", "30000",
                   "--timeout-ms", LOSS_TIMEOUT_MS)
    r_nav = _result(nav, 240)
    r_veh = _result(veh, 240)
    for r in (r_nav, r_veh):
        _assert_heard_in_order(r)
        assert r["tx_errors"] == 0 and not r["rx_dropped"], r
        assert r["bus"]["tx_frames"] == r["tx_frames"]
        assert r["rx_filtered"] == 0  # the kernel filter kept everything else out
    # nav never lost vehicle; vehicle outlived nav by about 20 s and declared it lost once, then
    assert r_nav["events"] == [], r_nav["events"]
    assert [e for _, e in r_veh["events"]] == ["lost nav"], r_veh["events"]
    assert r_veh["lost_now"]
    print(f"heartbeats: nav heard {r_nav['heard']} (worst gap {r_nav['max_gap_ms']} ms, "
          f"{r_nav['overruns']} loop overruns), vehicle heard {r_veh['heard']} (worst gap "
          f"{r_veh['max_gap_ms']} ms, {r_veh['overruns']} overruns), no counter jumps")


def test_downed_interface_is_bus_off_then_restarted(kenv) -> None:
    chan, sh = kenv.ensure_vcan("vcanoff0"), kenv.sh
    runs: list[list[str]] = []

    def runner(argv: list[str]) -> tuple[int, str]:
        runs.append(argv)
        p = subprocess.run(argv, capture_output=True, text=True, check=False)
        return p.returncode, (p.stdout + p.stderr).strip()

    bus = LinuxCanBus.open(chan, interface="socketcan", runner=runner)
    peer = LinuxCanBus.open(chan, interface="socketcan", restart=False)
    assert bus.restart_policy is not None
    bus.restart_policy.grace_ns = 0
    bus.restart_policy.min_interval_ns = 0
    frame = can.Message(arbitration_id=0x40, data=b"\x01\x00\x00\x00", is_extended_id=False)
    try:
        sh("ip", "link", "set", chan, "down")
        assert link_info(chan)["up"] is False
        # receive first: the kernel reports ENETDOWN to a socket bound to a downed link
        with pytest.raises(CanBusOffError) as ei:
            bus.recv(timeout=1.0)
        assert isinstance(ei.value, BusOffError) and isinstance(ei.value, can.CanOperationError)
        assert bus.bus_off and bus.state == can.BusState.ERROR
        assert bus.bus_off_cause == "link" and bus.counters.bus_off_events == 1
        # the next send runs the restart policy: vcan refuses "type can restart", so the
        # policy takes the link down and up, and the send goes out
        bus.send(frame)
        assert runs[0][-3:] == ["type", "can", "restart"]
        assert [a[-1] for a in runs[1:]] == ["down", "up"]
        pol = bus.restart_policy.as_summary()
        assert pol["restarts_ok"] == 1 and pol["episodes"] == 1
        assert not bus.bus_off and bus.state == can.BusState.ACTIVE
        assert link_info(chan)["up"] is True
        # the peer's socket saw the link go down too: one ENETDOWN, then the frame
        with pytest.raises(CanBusOffError):
            peer.recv(timeout=5.0)
        assert peer.bus_off
        got = peer.recv(timeout=5.0)
        assert got is not None and got.arbitration_id == 0x40
        assert not peer.bus_off  # a received frame ends its episode
        # down again, and this time a send notices first: ENETDOWN on transmit
        bus.restart_policy.grace_ns = 10**12  # no restart now
        sh("ip", "link", "set", chan, "down")
        with pytest.raises(CanBusOffError):
            bus.send(frame)
        assert bus.bus_off and bus.counters.bus_off_events == 2
        assert bus.counters.tx_errors >= 1
    finally:
        sh("ip", "link", "set", chan, "up")
        bus.shutdown()
        peer.shutdown()


def test_running_node_rides_through_a_downed_link(kenv) -> None:
    """Two heartbeat nodes; once both hear each other the link goes down under them. Neither
    process dies: nav's restart policy brings the link back (vcan refuses "type can
    restart": down + up), both count bus-off, the vehicle loses nav's heartbeat and hears
    it again."""
    chan = kenv.ensure_vcan("vcanhb1")
    # the policy waits 2.5 s before restarting: an outage well past the timeout
    nav = _hb_node("nav", "vehicle", chan, 40, "--restart", "--restart-grace-ms", "2500",
                   "--boot-grace-ms", "40000", "--timeout-ms", HB_TIMEOUT_MS)
    veh = _hb_node("vehicle", "nav", chan, 40, "--boot-grace-ms", "40000",
                   "--timeout-ms", HB_TIMEOUT_MS)
    for p in (nav, veh):
        assert p.stdout is not None
        ready, _, _ = select.select([p.stdout], [], [], 120)
        assert ready and p.stdout.readline().startswith("heard"), "nodes never heard each other"
    kenv.sh("ip", "link", "set", chan, "down")
    r_nav = _result(nav, 300)
    r_veh = _result(veh, 300)
    for r in (r_nav, r_veh):
        assert r["bus"]["bus_off_events"] >= 1, r
        assert r["tx_errors"] >= 1, r
    assert r_nav["bus"]["restart"]["restarts_ok"] >= 1, r_nav
    events = [e for _, e in r_veh["events"]]
    assert "lost nav" in events, events
    assert "heard again" in events[events.index("lost nav"):], events
    assert link_info(chan)["up"] is True
