"""boards/linux_build: each board file becomes hal handles, drivers and nodes (with fake
openers standing in for the Linux devices)."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import pytest

from boards import linux_build
from boards.loader import build_linux, load_boards
from boards.schema import BoardFileError, DeviceCfg, SerialPortCfg
from hal.errors import DeviceNotFoundError
from hal.i2c import I2cDevice
from hal.linux.build import LinuxHandles, Openers
from hal.linux.can import LinuxCanBus
from hal.linux.clock import MonotonicClock

_chan = itertools.count()


class Fake:
    def __init__(self, kind: str, *args, **kw) -> None:
        self.kind, self.args, self.kw = kind, args, kw
        self.closed = False
        self.name = args[0] if args else kind

    def close(self) -> None:
        self.closed = True


class FakeSpi(Fake):
    def __init__(self, name, path, mode=0, max_speed_hz=1_000_000) -> None:
        super().__init__("spi", name, path)
        self.path, self.mode, self.speed_hz = path, mode, max_speed_hz

    def transfer(self, tx: bytes) -> bytes:
        return bytes(len(tx))


class FakeAdc(Fake):
    def __init__(self, name, iio, ch, bits, fs) -> None:
        super().__init__("adc", name, iio, ch)
        self.iio, self.channel, self.bits = iio, ch, bits
        self.volts_per_count = fs / (2**bits - 1)

    def read_raw(self) -> int:
        return 0


class FakeGroup(Fake):
    def __init__(self, chip, offsets, directions, names, consumer) -> None:
        super().__init__("gpio", chip)
        self.chip, self.offsets, self.directions = chip, list(offsets), list(directions)
        self.consumer = consumer
        self.lines = [SimpleNamespace(name=n, offset=o, direction=d, get=lambda: False,
                                      set=lambda v: None, read_edge_events=lambda: [])
                      for n, o, d in zip(names or [f"l{o}" for o in offsets], offsets,
                                         directions, strict=True)]


class FakeI2c(Fake):
    def __init__(self, name, path) -> None:
        super().__init__("i2c", name, path)
        self.path = path
        self.layouts: dict[int, str] = {}

    def set_layout(self, addr: int, layout: str) -> None:
        self.layouts[addr] = layout

    def transfer(self, msgs):
        return []


class FakeSerial(Fake):
    def __init__(self, name, path, baud) -> None:
        super().__init__("serial", name, path)
        self.path, self.baudrate = path, baud

    def read_available(self) -> bytes:
        return b""

    def write(self, data: bytes) -> None:
        pass


def fake_openers(missing: set[str] = frozenset(), record: list | None = None) -> Openers:
    prefix = f"build-{next(_chan)}-"

    def wrap(cls, path_index: int):
        def make(*args, **kw):
            path = args[path_index]
            if path in missing:
                raise DeviceNotFoundError(f"{args[0]}: {path}: missing")
            h = cls(*args, **kw)
            if record is not None:
                record.append(h)
            return h
        return make

    def can_open(channel, interface="socketcan", fd=False):
        bus = LinuxCanBus.open(prefix + channel, interface="virtual", fd=fd)
        if record is not None:
            record.append(bus)
        return bus

    return Openers(i2c=wrap(FakeI2c, 1), spi=wrap(FakeSpi, 1), serial=wrap(FakeSerial, 1),
                   adc=wrap(FakeAdc, 1), gpio=wrap(FakeGroup, 0), can=can_open)


def build(name: str, **kw):
    board = load_boards([name], "linux")[0]
    return linux_build.build_board(board, handles=LinuxHandles(openers=fake_openers(**kw),
                                                               consumer=f"pod-{name}"))


def shutdown(asm) -> None:
    asm.extras["handles"].close_all()


def test_rear_board_handles() -> None:
    asm = build("sama5d27_rear")
    try:
        (node,) = asm.nodes
        assert node.name == "rear" and isinstance(asm.clock, MonotonicClock)
        assert node.clock is asm.clock and isinstance(node.bus, LinuxCanBus)
        d = node.devices
        bno, bmp, hsc = (d[n].handle for n in ("bno055", "bmp280", "hsc"))
        assert isinstance(bno, I2cDevice) and (bno.addr, bmp.addr, hsc.addr) == (0x29, 0x77, 0x28)
        assert bno.bus is bmp.bus and bno.bus.path == "/dev/i2c-0"  # one bus per adapter
        assert hsc.bus.path == "/dev/i2c-1"
        enc = d["encoder"].handle
        assert (enc.path, enc.mode, enc.speed_hz) == ("/dev/spidev1.0", 2, 500_000)
        sptw = d["sptw"].handle
        assert (sptw.iio, sptw.channel, sptw.bits) == ("/sys/bus/iio/devices/iio:device0", 1, 12)
        assert sptw.volts_per_count == pytest.approx(3.3 / 4095)
        strips = d["strips"].handle
        assert [ln.offset for ln in strips] == [5, 6]
        assert [ln.direction for ln in strips] == ["in_edges", "in_edges"]
        assert [ln.name for ln in strips] == ["strip_a", "strip_b"]
        assert [ln.direction for ln in d["tachometer"].handle] == ["in_edges"]
    finally:
        shutdown(asm)


def test_vehicle_and_power_gpio_directions() -> None:
    asm = build("bbb_vehicle")
    try:
        lines = asm.nodes[0].devices["brake_valves"].handle
        assert [ln.direction for ln in lines] == ["out", "out", "in_edges", "out"]
        group = asm.extras["handles"].opened[0]
        assert group.chip == "/dev/gpiochip1" and group.consumer == "pod-bbb_vehicle"
    finally:
        shutdown(asm)
    asm = build("sama5d27_power")
    try:
        d = asm.nodes[0].devices
        assert [ln.direction for ln in d["hv_contactor"].handle] == ["out", "in"]
        paths = {dev.handle.bus.path for dev in d.values() if isinstance(dev.handle, I2cDevice)}
        assert len(paths) == 11
        assert d["current"].handle.channel == 0
    finally:
        shutdown(asm)


def test_front_board_serial_ports_and_bno055_uart_transport() -> None:
    asm = build("sama5d27_front")
    try:
        d = asm.nodes[0].devices
        assert [d[f"ild{i}"].handle.path for i in range(1, 5)] == [
            f"/dev/ttyS{i}" for i in range(1, 5)]
        assert all(d[f"ild{i}"].handle.baudrate == 115200 for i in range(1, 5))
    finally:
        shutdown(asm)
    board = load_boards(["bbb_nav"], "linux")[0]
    board.serial.append(SerialPortCfg(name="imu_uart", device="/dev/ttyS2", baudrate=115200))
    board.devices[0] = DeviceCfg(name="bno055", compatible="bosch,bno055", node="nav",
                                 bus="imu_uart", transport="bno055_uart", poll_hz=100)
    asm = linux_build.build_board(board, handles=LinuxHandles(openers=fake_openers()))
    try:
        h = asm.nodes[0].devices["bno055"].handle
        assert type(h).__name__ == "Bno055UartTransport" and h.port.path == "/dev/ttyS2"
    finally:
        shutdown(asm)


def test_missing_hardware_is_one_error_listing_everything_and_closes_the_rest() -> None:
    record: list = []
    with pytest.raises(DeviceNotFoundError) as ei:
        build("sama5d27_rear", missing={"/dev/i2c-0", "/dev/spidev1.0"}, record=record)
    msg = str(ei.value)
    assert msg.startswith("sama5d27_rear: missing hardware: ")
    assert "/dev/i2c-0: missing [bno055, bmp280]" in msg
    assert "/dev/spidev1.0: missing [encoder]" in msg and "\n" not in msg
    assert record and all(getattr(h, "closed", False) or getattr(h, "_is_shutdown", False)
                          for h in record)


def test_gpio_direction_table_limits() -> None:
    dev = DeviceCfg(name="c", compatible="generic,contactor", node="power", lines=[1, 2, 3],
                    poll_hz=50)
    with pytest.raises(BoardFileError, match="at most 2"):
        linux_build.gpio_directions(dev, object)
    dev = DeviceCfg(name="x", compatible="vendor,unknown", node="power", lines=[4, 5], poll_hz=50)
    assert linux_build.gpio_directions(dev, object) == ["in_edges", "in_edges"]

    class Declares:
        GPIO_DIRECTIONS = ("out", "in")

    assert linux_build.gpio_directions(dev, Declares) == ["out", "in"]


def test_loader_build_linux_uses_this_builder(monkeypatch) -> None:
    monkeypatch.setattr(linux_build, "default_openers", fake_openers)
    asm = build_linux("bbb_nav")
    try:
        assert [n.name for n in asm.nodes] == ["nav"] and asm.boards[0].board == "bbb_nav"
        assert asm.extras["can_buses"]["nav"] is asm.nodes[0].bus
    finally:
        shutdown(asm)


def test_i2c_chips_declare_their_smbus_layout() -> None:
    """LM75A and TMP007 registers are 16-bit words behind a pointer, the others
    auto-incrementing bytes: what an SMBus-only adapter needs to know (hal/linux/i2c.py)."""
    asm = build("sama5d27_power")
    try:
        d = asm.nodes[0].devices
        assert d["lm75a"].handle.bus.layouts == {0x48: "word"}
        assert d["bq1"].handle.bus.layouts == {0x08: "byte"}
    finally:
        shutdown(asm)
    asm = build("sama5d27_front")
    try:
        d = asm.nodes[0].devices
        layouts = {n: dev.handle.bus.layouts[dev.handle.addr] for n, dev in d.items()
                   if isinstance(dev.handle, I2cDevice)}
        assert layouts == {"tmp007": "word", "bmp280": "byte"}
    finally:
        shutdown(asm)


def test_linux_handles_pass_the_layout_to_a_real_bus() -> None:
    from hal.linux.i2c import LinuxI2cBus

    class Smb:
        funcs = 0x0C000000

        def close(self) -> None:
            pass

    h = LinuxHandles(openers=Openers(i2c=lambda name, path: LinuxI2cBus(
        name, path, smbus_factory=lambda p: Smb())))
    dev = h.i2c_device("aux", "/dev/i2c-0", 0x48, smbus_layout="word")
    h.i2c_device("aux", "/dev/i2c-0", 0x76)  # no hint: the bus default ("byte")
    assert dev.bus.layouts == {0x48: "word"} and dev.bus.smbus
    with pytest.raises(ValueError, match="layout"):
        h.i2c_device("aux", "/dev/i2c-0", 0x40, smbus_layout="nibble")
    h.close_all()
