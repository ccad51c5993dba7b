"""LinuxCanBus over python-can's ``virtual`` interface and over fakes: every DBC frame,
filters, FD, monotonic timestamps, error frames, bus-off and the restart policy."""

from __future__ import annotations

import errno
import itertools
import json
import logging
from collections.abc import Iterator

import can
import pytest

from bus.dictionary import MessageDictionary, load_database
from firmware.runtime.node import Node, NodeContext
from hal.errors import BusOffError, DeviceNotFoundError
from hal.linux.can import (
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_ACTIVE,
    CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_RESTARTED,
    CanBusOffError,
    CanRestartPolicy,
    CanSpec,
    LinuxCanBus,
    link_info,
    open_can_bus,
)

_chan = itertools.count()


@pytest.fixture
def pair() -> Iterator[tuple[LinuxCanBus, LinuxCanBus]]:
    ch = f"linux-test-{next(_chan)}"
    a = LinuxCanBus.open(ch, interface="virtual")
    b = LinuxCanBus.open(ch, interface="virtual")
    yield a, b
    a.shutdown()
    b.shutdown()


def _values(m) -> dict:
    return {s.name: s.initial if s.initial is not None else
            (s.minimum if s.minimum is not None else 0) for s in m.signals}


def test_every_dbc_frame_crosses_in_both_directions(pair) -> None:
    a, b = pair
    db = load_database()
    assert len(db.messages) > 10
    for tx, rx in ((a, b), (b, a)):
        for m in db.messages:
            data = m.encode(_values(m), scaling=True, strict=True)
            tx.send(can.Message(arbitration_id=m.frame_id, is_extended_id=m.is_extended_frame,
                                data=data, dlc=m.length))
            got = rx.recv(timeout=1.0)
            assert got is not None, m.name
            assert got.arbitration_id == m.frame_id and bytes(got.data) == data
            assert db.decode_message(got.arbitration_id, got.data) == m.decode(data)
        assert rx.recv(timeout=0.0) is None  # nothing more, and recv(0) never blocks
    assert a.counters.tx_frames == b.counters.rx_frames == len(db.messages)


def test_receive_filters_from_a_list_of_ids(pair) -> None:
    a, b = pair
    d = MessageDictionary()
    wanted = sorted(d.by_name[n].frame_id for n in ("HB_FRONT", "HB_REAR"))
    b.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in wanted])
    for m in d.db.messages:
        a.send(can.Message(arbitration_id=m.frame_id, data=bytes(m.length), dlc=m.length,
                           is_extended_id=False))
    got = []
    while (msg := b.recv(timeout=0.0)) is not None:
        got.append(msg.arbitration_id)
    assert sorted(got) == wanted


def test_fd_frames_only_on_an_fd_bus() -> None:
    ch = f"linux-fd-{next(_chan)}"
    a = LinuxCanBus.open(ch, interface="virtual", fd=True)
    b = LinuxCanBus.open(ch, interface="virtual", fd=True)
    classic = LinuxCanBus.open(ch, interface="virtual")
    try:
        a.send(can.Message(arbitration_id=0x123, is_fd=True, bitrate_switch=True,
                           data=bytes(range(64)), is_extended_id=False))
        got = b.recv(timeout=1.0)
        assert got is not None and got.is_fd and len(got.data) == 64
        with pytest.raises(can.CanOperationError, match="FD frame on a classic"):
            classic.send(can.Message(arbitration_id=0x1, is_fd=True, data=bytes(12)))
    finally:
        for bus in (a, b, classic):
            bus.shutdown()


class FakeInner(can.BusABC):
    """A python-can bus whose send/recv do what the test says."""

    def __init__(self) -> None:
        self.rx: list[can.Message] = []
        self.send_error: int | None = None
        self.recv_error: int | None = None
        self.sent: list[can.Message] = []
        self.channel_info = "fake"
        super().__init__(channel="fake")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.send_error is not None:
            raise can.CanOperationError("Failed to transmit", self.send_error)
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        if self.recv_error is not None:
            code, self.recv_error = self.recv_error, None
            raise can.CanOperationError("Error receiving", code)
        return (self.rx.pop(0) if self.rx else None), False


class FakeTime:
    def __init__(self) -> None:
        self.t = 1_000_000_000

    def __call__(self) -> int:
        return self.t


class FakeRunner:
    def __init__(self, rc: dict[str, int] | None = None) -> None:
        self.calls: list[list[str]] = []
        self.rc = rc or {}

    def __call__(self, argv) -> tuple[int, str]:
        self.calls.append(list(argv))
        return self.rc.get(argv[-1], 0), ""


def make_bus(runner: FakeRunner, now: FakeTime, max_attempts: int = 3, **kw):
    inner = FakeInner()
    policy = CanRestartPolicy("can0", runner=runner, max_attempts=max_attempts,
                              grace_ns=100_000_000, min_interval_ns=1_000_000_000, now_ns=now)
    return LinuxCanBus(inner, channel="can0", restart_policy=policy, **kw), inner, policy


def test_enetdown_is_bus_off_and_restarts_are_bounded() -> None:
    now, runner = FakeTime(), FakeRunner()
    bus, inner, policy = make_bus(runner, now)
    msg = can.Message(arbitration_id=0x100, data=b"\x01", is_extended_id=False)
    inner.send_error = errno.ENETDOWN
    with pytest.raises(BusOffError) as ei:
        bus.send(msg)
    assert isinstance(ei.value, can.CanError)  # node code catching python-can errors sees it
    assert bus.bus_off and bus.state == can.BusState.ERROR and policy.episodes == 1
    # inside the grace time: no restart yet
    with pytest.raises(CanBusOffError):
        bus.send(msg)
    assert runner.calls == []
    # the interface stays down: one attempt per interval, at most max_attempts
    for _ in range(20):
        now.t += 600_000_000
        with pytest.raises(CanBusOffError):
            bus.send(msg)
    restarts = [c for c in runner.calls if c[-1] == "restart"]
    assert len(restarts) == 3 == policy.attempts_total
    assert restarts[0] == ["ip", "link", "set", "can0", "type", "can", "restart"]
    assert policy.gave_up == 1 and policy.restarts_ok == 3
    # the link comes back: the next send ends the episode
    inner.send_error = None
    bus.send(msg)
    assert not bus.bus_off and not policy.in_episode and bus.state == can.BusState.ACTIVE
    assert bus.counters.bus_off_events == 1 and inner.sent == [msg]


def test_restart_falls_back_to_down_up() -> None:
    now, runner = FakeTime(), FakeRunner(rc={"restart": 2})  # restart-ms set: EINVAL
    bus, inner, policy = make_bus(runner, now)
    inner.send_error = errno.ENETDOWN
    with pytest.raises(CanBusOffError):
        bus.send(can.Message(arbitration_id=1, data=b""))
    now.t += 200_000_000
    with pytest.raises(CanBusOffError):
        bus.send(can.Message(arbitration_id=1, data=b""))
    assert [c[-1] for c in runner.calls] == ["restart", "down", "up"]
    assert policy.restarts_ok == 1


def test_bus_off_error_frame_then_restarted() -> None:
    now, runner = FakeTime(), FakeRunner()
    bus, inner, policy = make_bus(runner, now)
    inner.rx = [
        can.Message(is_error_frame=True, arbitration_id=CAN_ERR_CRTL,
                    data=bytes([0, CAN_ERR_CRTL_TX_PASSIVE, 0, 0, 0, 0, 0, 0])),
        can.Message(is_error_frame=True, arbitration_id=CAN_ERR_BUSOFF, data=bytes(8)),
    ]
    m1 = bus.recv(timeout=0.0)
    assert m1 is not None and m1.is_error_frame and bus.controller_state == "passive"
    assert bus.state == can.BusState.PASSIVE
    assert bus.recv(timeout=0.0).is_error_frame and bus.bus_off
    assert bus.counters.error_frames == 2 and policy.in_episode
    inner.rx = [can.Message(is_error_frame=True, arbitration_id=CAN_ERR_RESTARTED | CAN_ERR_CRTL,
                            data=bytes([0, CAN_ERR_CRTL_ACTIVE, 0, 0, 0, 0, 0, 0]))]
    bus.recv(timeout=0.0)
    assert not bus.bus_off and bus.controller_state == "active" and not policy.in_episode
    assert bus.counters.restarted_events == 1


def test_controller_bus_off_is_not_ended_by_a_queued_send() -> None:
    now, runner = FakeTime(), FakeRunner()
    bus, inner, policy = make_bus(runner, now)
    inner.rx = [can.Message(is_error_frame=True, arbitration_id=CAN_ERR_BUSOFF, data=bytes(8))]
    bus.recv(timeout=0.0)
    bus.send(can.Message(arbitration_id=1, data=b""))  # the kernel queue still takes it
    assert bus.bus_off and bus.bus_off_cause == "controller"
    now.t += 200_000_000
    bus.send(can.Message(arbitration_id=1, data=b""))  # restart runs first, then this send
    assert runner.calls[-1][-1] == "restart"
    assert not bus.bus_off  # a send after a successful restart confirms the bus


def test_enobufs_becomes_bus_off_after_a_run() -> None:
    now, runner = FakeTime(), FakeRunner()
    bus, inner, _ = make_bus(runner, now, enobufs_bus_off_after=5)
    inner.send_error = errno.ENOBUFS
    for i in range(5):
        with pytest.raises(BusOffError, match="ENOBUFS"):
            bus.send(can.Message(arbitration_id=1, data=b""))
        assert bus.bus_off == (i == 4)
    assert bus.counters.tx_buffer_full == 5


def test_receive_side_enetdown() -> None:
    now, runner = FakeTime(), FakeRunner()
    bus, inner, _ = make_bus(runner, now)
    inner.recv_error = errno.ENETDOWN
    with pytest.raises(CanBusOffError):
        bus.recv(timeout=0.0)
    assert bus.bus_off
    inner.rx = [can.Message(arbitration_id=0x10, data=b"\x00")]
    assert bus.recv(timeout=0.0).arbitration_id == 0x10 and not bus.bus_off


def test_a_node_survives_bus_off() -> None:
    now, runner = FakeTime(), FakeRunner()
    bus, inner, _ = make_bus(runner, now)
    d = MessageDictionary()
    node = Node(NodeContext(name="front", clock=None, can_bus=bus, dictionary=d,  # type: ignore[arg-type]
                            log=logging.getLogger("test")))
    inner.send_error = errno.ENETDOWN
    node.send("HB_FRONT", {"counter": 1, "state": 0, "health": 0})
    node.flush_tx()
    assert node.tx_errors == 1
    inner.recv_error = errno.ENETDOWN
    node.drain_rx(0)
    assert node.rx.dropped["bus_error"] == 1


def test_timestamps_move_to_the_monotonic_clock() -> None:
    inner = FakeInner()
    bus = LinuxCanBus(inner, channel="x", mono_ns=lambda: 5_000_000_000,
                      real_ns=lambda: 1_700_000_000_000_000_000)
    inner.rx = [can.Message(timestamp=1_700_000_000.0 - 0.25, arbitration_id=1, data=b"")]
    got = bus.recv(timeout=0.0)
    assert got.timestamp == pytest.approx(4.75, abs=1e-6)
    raw = LinuxCanBus(FakeInner(), channel="y", timestamps="raw")
    raw.inner.rx = [can.Message(timestamp=123.5, arbitration_id=1, data=b"")]
    assert raw.recv(timeout=0.0).timestamp == 123.5
    bus.shutdown()
    raw.shutdown()


def test_specs_and_missing_interfaces() -> None:
    assert CanSpec.parse("socketcan:vcan0") == CanSpec("socketcan", "vcan0")
    for bad in ("vcan0", "socketcan:", "pcan:x"):
        with pytest.raises(ValueError):
            CanSpec.parse(bad)
    bus = open_can_bus(f"virtual:spec-{next(_chan)}")
    assert isinstance(bus, LinuxCanBus) and bus.restart_policy is None
    bus.shutdown()
    with pytest.raises(DeviceNotFoundError, match="nosuchcan7"):
        LinuxCanBus.open("nosuchcan7")


def test_link_info_parses_ip_json() -> None:
    out = json.dumps([{"ifname": "can0", "flags": ["NOARP", "UP", "LOWER_UP", "ECHO"],
                       "linkinfo": {"info_kind": "can", "info_data": {
                           "state": "ERROR-ACTIVE", "restart_ms": 100,
                           "bittiming": {"bitrate": 500000, "sample_point": "0.875"}}}}])
    info = link_info("can0", runner=lambda argv: (0, out))
    assert info == {"up": True, "kind": "can", "state": "ERROR-ACTIVE", "bitrate": 500000,
                    "restart_ms": 100}
    assert link_info("can0", runner=lambda argv: (1, "Device does not exist")) is None
