"""gpiod v2 line requests over a fake ``gpiod`` module: settings, outputs, non-blocking edge
events with kernel timestamps, per-line demux, errors."""

from __future__ import annotations

import enum
import errno
import sys
import types
from types import SimpleNamespace

import pytest

from hal.errors import DeviceNotFoundError
from hal.gpio import EdgeEvent
from hal.linux.gpio import GpiodLineGroup, GpioError, request_lines


def fake_gpiod() -> types.ModuleType:
    mod = types.ModuleType("gpiod")
    line = types.ModuleType("gpiod.line")
    line.Direction = enum.Enum("Direction", "AS_IS INPUT OUTPUT")
    line.Edge = enum.Enum("Edge", "NONE RISING FALLING BOTH")
    line.Value = enum.Enum("Value", "INACTIVE ACTIVE")
    mod.line = line

    class EdgeEventT:
        Type = enum.Enum("Type", "RISING_EDGE FALLING_EDGE")

    mod.EdgeEvent = EdgeEventT
    mod.LineSettings = lambda **kw: SimpleNamespace(**kw)
    mod.chips = {"/dev/gpiochip0": 64}
    mod.requests = []

    class Request:
        def __init__(self, chip: str, consumer: str, config: dict) -> None:
            self.chip, self.consumer, self.config = chip, consumer, config
            self.values = {o: s.output_value if getattr(s, "output_value", None) is not None
                           else line.Value.INACTIVE for o, s in config.items()}
            self.kernel_events: list[SimpleNamespace] = []
            self.wait_timeouts: list[float] = []
            self.released = False

        def get_value(self, offset: int):
            return self.values[offset]

        def set_value(self, offset: int, value) -> None:
            self.values[offset] = value

        def wait_edge_events(self, timeout=None) -> bool:
            self.wait_timeouts.append(timeout)
            return bool(self.kernel_events)

        def read_edge_events(self, max_events=None):
            if not self.kernel_events:
                raise AssertionError("read_edge_events would block")
            out, self.kernel_events = self.kernel_events[:16], self.kernel_events[16:]
            return out

        def edge(self, offset: int, t_ns: int, rising: bool) -> None:
            self.values[offset] = line.Value.ACTIVE if rising else line.Value.INACTIVE
            self.kernel_events.append(SimpleNamespace(
                line_offset=offset, timestamp_ns=t_ns,
                event_type=EdgeEventT.Type.RISING_EDGE if rising else EdgeEventT.Type.FALLING_EDGE))

        def release(self) -> None:
            self.released = True

    def request_lines_fn(chip: str, consumer: str = "", config: dict | None = None):
        if chip not in mod.chips:
            raise FileNotFoundError(errno.ENOENT, "No such file or directory")
        for o in config or {}:
            if o >= mod.chips[chip]:
                raise ValueError(f"offset {o} out of range")
        r = Request(chip, consumer, dict(config or {}))
        mod.requests.append(r)
        return r

    mod.request_lines = request_lines_fn
    return mod


@pytest.fixture
def gpiod(monkeypatch):
    mod = fake_gpiod()
    monkeypatch.setitem(sys.modules, "gpiod", mod)
    return mod


def test_line_settings_per_direction(gpiod) -> None:
    lines = request_lines("/dev/gpiochip0", [44, 45, 46], ["out", "in_edges", "in"],
                          ["valve", "switch", "aux"], consumer="pod-test")
    req = gpiod.requests[-1]
    assert req.consumer == "pod-test"
    v, e, i = (req.config[o] for o in (44, 45, 46))
    assert v.direction == gpiod.line.Direction.OUTPUT
    assert v.output_value == gpiod.line.Value.INACTIVE  # outputs start de-energised
    assert e.direction == gpiod.line.Direction.INPUT and e.edge_detection == gpiod.line.Edge.BOTH
    assert i.direction == gpiod.line.Direction.INPUT and not hasattr(i, "edge_detection")
    assert [ln.name for ln in lines] == ["valve", "switch", "aux"]


def test_outputs_and_level_reads(gpiod) -> None:
    valve, switch = request_lines("/dev/gpiochip0", [44, 46], ["out", "in_edges"])
    req = gpiod.requests[-1]
    assert valve.get() is False
    valve.set(True)
    assert req.values[44] == gpiod.line.Value.ACTIVE and valve.get() is True
    valve.set(False)
    assert req.values[44] == gpiod.line.Value.INACTIVE
    with pytest.raises(GpioError, match="is an input"):
        switch.set(True)


def test_edge_events_are_non_blocking_timestamped_and_demuxed(gpiod) -> None:
    a, b = request_lines("/dev/gpiochip0", [5, 6], ["in_edges", "in_edges"],
                         ["strip_a", "strip_b"])
    req = gpiod.requests[-1]
    assert a.read_edge_events() == [] and b.read_edge_events() == []
    for k in range(20):  # more than one read_edge_events() batch
        req.edge(5, 1_000_000 + k * 1000, rising=k % 2 == 0)
    req.edge(6, 2_000_000, True)
    req.edge(6, 2_500_000, False)
    got_a = a.read_edge_events()
    assert len(got_a) == 20
    assert got_a[0] == EdgeEvent(t_ns=1_000_000, rising=True)
    assert got_a[1] == EdgeEvent(t_ns=1_001_000, rising=False)
    assert [ev.t_ns for ev in got_a] == sorted(ev.t_ns for ev in got_a)
    # b's events were pumped by a's read and kept for b
    assert b.read_edge_events() == [EdgeEvent(2_000_000, True), EdgeEvent(2_500_000, False)]
    assert a.read_edge_events() == []
    assert req.wait_timeouts and all(t == 0 for t in req.wait_timeouts)  # never blocks
    assert b.get() is False


def test_lines_without_edges_never_touch_the_event_buffer(gpiod) -> None:
    (coil, aux) = request_lines("/dev/gpiochip0", [20, 21], ["out", "in"])
    req = gpiod.requests[-1]
    assert aux.read_edge_events() == [] and req.wait_timeouts == []


def test_errors(gpiod, monkeypatch) -> None:
    with pytest.raises(DeviceNotFoundError, match="gpiochip9"):
        request_lines("/dev/gpiochip9", [1], ["in"])
    with pytest.raises(GpioError, match="cannot request"):
        request_lines("/dev/gpiochip0", [99], ["in"])
    with pytest.raises(ValueError, match="direction"):
        request_lines("/dev/gpiochip0", [1], ["sideways"])
    with pytest.raises(ValueError, match="twice"):
        request_lines("/dev/gpiochip0", [1, 1], ["in", "in"])
    group = GpiodLineGroup("/dev/gpiochip0", [3], ["in"])
    group.close()
    assert gpiod.requests[-1].released
    monkeypatch.setitem(sys.modules, "gpiod", None)
    with pytest.raises(DeviceNotFoundError, match="not installed"):
        request_lines("/dev/gpiochip0", [1], ["in"])
    monkeypatch.setitem(sys.modules, "gpiod", types.ModuleType("gpiod"))  # v1 package
    with pytest.raises(DeviceNotFoundError, match="v1"):
        request_lines("/dev/gpiochip0", [1], ["in"])
