"""LinuxI2cBus over a fake SMBus with smbus2's real ``i2c_msg``: combined transfers, errno
mapping, bounded retries, the I2C_RDWR message limit."""

from __future__ import annotations

import ctypes
import errno

import pytest

from hal.errors import BusTimeoutError, DeviceNotFoundError, NackError
from hal.i2c import I2cDevice, I2cMsg
from hal.linux.i2c import I2C_RDWR_MAX_MSGS, I2cAdapterError, LinuxI2cBus
from hal.regmap import I2cRegisterTransport


class FakeSMBus:
    """One register-file chip at ``addr``; ``fail`` is a list of errnos raised by the next
    ``i2c_rdwr`` calls (one per call)."""

    def __init__(self, path: str, addr: int = 0x28, regs: bytes = b"") -> None:
        self.path = path
        self.addr = addr
        self.regs = bytearray(regs or bytes(range(256)))
        self.pointer = 0
        self.fail: list[int] = []
        self.calls: list[list[tuple[int, int, int]]] = []
        self.closed = False

    def i2c_rdwr(self, *msgs) -> None:
        self.calls.append([(m.addr, m.flags, m.len) for m in msgs])
        if self.fail:
            code = self.fail.pop(0)
            raise OSError(code, errno.errorcode[code])
        for m in msgs:
            if m.addr != self.addr:
                raise OSError(errno.ENXIO, "no ack")
            if m.flags & 0x0001:  # I2C_M_RD
                data = bytes(self.regs[self.pointer:self.pointer + m.len])
                ctypes.memmove(m.buf, data, len(data))
                self.pointer += m.len
            else:
                raw = bytes(m)
                self.pointer = raw[0]
                for i, b in enumerate(raw[1:]):
                    self.regs[self.pointer + i] = b

    def close(self) -> None:
        self.closed = True


def make(retries: int = 2, **kw) -> tuple[LinuxI2cBus, FakeSMBus]:
    holder: dict[str, FakeSMBus] = {}

    def factory(path: str) -> FakeSMBus:
        holder["bus"] = FakeSMBus(path, **kw)
        return holder["bus"]

    bus = LinuxI2cBus("i2c0", "/dev/i2c-0", retries=retries, smbus_factory=factory)
    return bus, holder["bus"]


def test_combined_write_read_is_one_ioctl() -> None:
    bus, fake = make()
    dev = I2cDevice(bus, 0x28)
    assert dev.write_read(bytes([0x10]), 4) == bytes([0x10, 0x11, 0x12, 0x13])
    assert fake.calls == [[(0x28, 0, 1), (0x28, 1, 4)]]  # write then read, one STOP
    dev.write(bytes([0x3D, 0x0C]))
    assert fake.regs[0x3D] == 0x0C
    assert I2cRegisterTransport(dev).read(0x3D, 1) == b"\x0c"


def test_several_reads_in_one_transfer_come_back_in_order() -> None:
    bus, _ = make()
    out = bus.transfer([I2cMsg.write(0x28, b"\x00"), I2cMsg.read_msg(0x28, 2),
                        I2cMsg.read_msg(0x28, 3)])
    assert out == [b"\x00\x01", b"\x02\x03\x04"]


@pytest.mark.parametrize("code", [errno.ENXIO, errno.EREMOTEIO])
def test_nack_is_not_retried(code: int) -> None:
    bus, fake = make()
    fake.fail = [code]
    with pytest.raises(NackError, match="0x28"):
        I2cDevice(bus, 0x28).read(1)
    assert len(fake.calls) == 1 and bus.retried == 0


def test_absent_address_nacks() -> None:
    bus, _ = make()
    with pytest.raises(NackError, match="0x29.*ENXIO"):
        I2cDevice(bus, 0x29).read(1)


@pytest.mark.parametrize("code, exc", [(errno.EIO, NackError),
                                       (errno.ETIMEDOUT, BusTimeoutError),
                                       (errno.EAGAIN, BusTimeoutError)])
def test_retries_are_bounded_then_typed(code: int, exc: type) -> None:
    bus, fake = make(retries=2)
    fake.fail = [code] * 10
    with pytest.raises(exc):
        I2cDevice(bus, 0x28).read(1)
    assert len(fake.calls) == 3  # first try + 2 retries
    assert bus.retried == 2


def test_transient_error_recovers_within_retries() -> None:
    bus, fake = make(retries=2)
    fake.fail = [errno.EAGAIN, errno.ETIMEDOUT]
    assert I2cDevice(bus, 0x28).write_read(b"\x05", 1) == b"\x05"
    assert bus.retried == 2 and bus.transfers == 1


@pytest.mark.parametrize("code, exc", [(errno.ENODEV, DeviceNotFoundError),
                                       (errno.ENOENT, DeviceNotFoundError),
                                       (errno.EOPNOTSUPP, I2cAdapterError)])
def test_other_errnos(code: int, exc: type) -> None:
    bus, fake = make()
    fake.fail = [code]
    with pytest.raises(exc):
        I2cDevice(bus, 0x28).read(1)


def test_message_limit_and_address_checks() -> None:
    bus, fake = make()
    msgs = [I2cMsg.read_msg(0x28, 1)] * (I2C_RDWR_MAX_MSGS + 1)
    with pytest.raises(ValueError, match="at most 42"):
        bus.transfer(msgs)
    assert fake.calls == []
    assert len(bus.transfer([I2cMsg.read_msg(0x28, 1)] * I2C_RDWR_MAX_MSGS)) == 42
    with pytest.raises(ValueError, match="7-bit"):
        bus.transfer([I2cMsg(addr=0x3FF, read=True, length=1)])
    assert bus.transfer([]) == []


def test_missing_adapter_names_the_path(tmp_path) -> None:
    path = str(tmp_path / "i2c-9")
    with pytest.raises(DeviceNotFoundError, match="i2c-9: no such I2C adapter"):
        LinuxI2cBus("i2c9", path)  # the real smbus2 opener


def test_permission_denied_is_a_clear_error() -> None:
    def deny(path: str):
        raise PermissionError(errno.EACCES, "denied")

    with pytest.raises(DeviceNotFoundError, match="permission denied"):
        LinuxI2cBus("i2c0", "/dev/i2c-0", smbus_factory=deny)


def test_close() -> None:
    bus, fake = make()
    bus.close()
    assert fake.closed
    with pytest.raises(DeviceNotFoundError, match="closed"):
        bus.transfer([I2cMsg.read_msg(0x28, 1)])


class FakeStub:
    """An SMBus-only adapter with the kernel i2c-stub's semantics (drivers/i2c/i2c-stub.c):
    no I2C_RDWR; per chip 256 16-bit words; byte and byte-data commands use a word's low
    byte, word-data commands the whole word (low byte first on the wire), I2C block
    commands the low bytes of consecutive words; receive byte reads the low byte at the
    pointer and advances it. ``funcs`` is i2c-stub's default functionality."""

    funcs = 0x00010000 | 0x00060000 | 0x00180000 | 0x00600000 | 0x0C000000

    def __init__(self, chips=(0x28,)) -> None:
        self.words = {a: list(range(256)) for a in chips}
        self.pointer = dict.fromkeys(chips, 0)
        self.log: list[tuple] = []

    def _chip(self, addr: int) -> list[int]:
        if addr not in self.words:
            raise OSError(errno.ENXIO, "no ack")
        return self.words[addr]

    def low_bytes(self, addr: int, reg: int, n: int) -> bytes:
        return bytes(w & 0xFF for w in self._chip(addr)[reg:reg + n])

    def i2c_rdwr(self, *msgs) -> None:
        raise OSError(errno.EOPNOTSUPP, "Operation not supported")

    def read_i2c_block_data(self, addr, reg, n):
        self.log.append(("rblk", reg, n))
        assert n <= 32
        return list(self.low_bytes(addr, reg, n))

    def write_i2c_block_data(self, addr, reg, data):
        self.log.append(("wblk", reg, len(data)))
        w = self._chip(addr)
        for i, b in enumerate(data):
            w[reg + i] = (w[reg + i] & 0xFF00) | b

    def read_word_data(self, addr, reg):
        self.log.append(("rword", reg))
        return self._chip(addr)[reg]

    def write_word_data(self, addr, reg, value):
        self.log.append(("wword", reg, value))
        self._chip(addr)[reg] = value & 0xFFFF

    def read_byte_data(self, addr, reg):
        self.log.append(("rbyte", reg))
        return self._chip(addr)[reg] & 0xFF

    def write_byte_data(self, addr, reg, value):
        self.log.append(("wbyte", reg, value))
        w = self._chip(addr)
        w[reg] = (w[reg] & 0xFF00) | value

    def write_byte(self, addr, value):
        self._chip(addr)
        self.pointer[addr] = value

    def read_byte(self, addr):
        v = self._chip(addr)[self.pointer[addr]] & 0xFF
        self.pointer[addr] += 1
        return v

    def write_quick(self, addr):
        self._chip(addr)

    def close(self) -> None:
        pass


def test_smbus_only_adapter_register_access() -> None:
    stub = FakeStub()
    bus = LinuxI2cBus("stub", "/dev/i2c-9", smbus_factory=lambda p: stub)
    assert bus.smbus  # picked from I2C_FUNCS: no I2C_FUNC_I2C
    dev = I2cDevice(bus, 0x28)
    t = I2cRegisterTransport(dev)
    assert t.read(0x10, 40) == bytes(range(0x10, 0x38))
    assert stub.log == [("rblk", 0x10, 32), ("rblk", 0x30, 8)]  # pointer advanced per chunk
    t.write(0x3D, b"\x0c")
    t.write(0x55, bytes(range(40)))
    assert stub.low_bytes(0x28, 0x3D, 1) == b"\x0c"
    assert stub.low_bytes(0x28, 0x55, 40) == bytes(range(40))
    dev.write(b"\x07")  # pointer only
    assert dev.read(1) == b"\x07"
    bus.transfer([I2cMsg.write(0x28, b"")])  # quick
    with pytest.raises(NackError):
        I2cDevice(bus, 0x30).write_read(b"\x00", 1)
    with pytest.raises(I2cAdapterError, match="needs plain I2C"):
        dev.read(2)
    with pytest.raises(I2cAdapterError):
        LinuxI2cBus("stub", "/dev/i2c-9", smbus=False,
                    smbus_factory=lambda p: stub).transfer([I2cMsg.read_msg(0x28, 1)])


# ---------------------------------------------------------------- SMBus layouts ("word")


def test_word_layout_uses_word_commands_in_wire_order() -> None:
    stub = FakeStub(chips=(0x48,))
    bus = LinuxI2cBus("stub", "/dev/i2c-9", layouts={0x48: "word"},
                      smbus_factory=lambda p: stub)
    dev = I2cDevice(bus, 0x48)
    stub.words[0x48][0x00] = 0x2019  # wire: 0x19 then 0x20 (low byte first)
    assert dev.write_read(b"\x00", 2) == b"\x19\x20"
    assert stub.log[-1] == ("rword", 0x00)
    assert dev.write_read(b"\x00", 1) == b"\x19"  # a 16-bit register's first byte
    dev.write(b"\x03\x50\x00")  # pointer 3, MSB 0x50, LSB 0x00
    assert stub.log[-1] == ("wword", 0x03, 0x0050) and stub.words[0x48][3] == 0x0050
    dev.write(b"\x01\x18")  # an 8-bit register behind the same pointer scheme
    assert stub.log[-1] == ("wbyte", 0x01, 0x18)
    dev.write(b"\x02")  # pointer only: send byte, as for any layout
    with pytest.raises(I2cAdapterError, match="16-bit registers"):
        dev.write_read(b"\x00", 4)
    with pytest.raises(I2cAdapterError, match="16-bit registers"):
        dev.write(b"\x00\x01\x02\x03")
    with pytest.raises(ValueError, match="layout"):
        bus.set_layout(0x48, "dword")
    assert bus.layouts == {0x48: "word"}


def test_word_layout_needs_the_word_functionality() -> None:
    stub = FakeStub(chips=(0x48,))
    stub.funcs = 0x00010000 | 0x00060000 | 0x00180000  # bytes only
    bus = LinuxI2cBus("stub", "/dev/i2c-9", layouts={0x48: "word"},
                      smbus_factory=lambda p: stub)
    with pytest.raises(I2cAdapterError, match="word-data read"):
        I2cDevice(bus, 0x48).write_read(b"\x00", 2)


def _sim_sample(compatible: str, address: int, quantities: dict[str, float]):
    """The driver's sample from the sim model, and the model (its registers = the image)."""
    from drivers.registry import driver_classes
    from sim_backend.clock import SimClock
    from sim_backend.models.registry import model_classes
    from sim_backend.mounting import mount
    from sim_backend.world import World

    world = World(seed=5)
    clock = SimClock(world)
    spec = model_classes()[compatible].CONTRACT
    model = model_classes()[compatible](world, "dut", {"noise_scale": 0.0,
                                                       **spec.get("model_params", {})})
    handle = mount(model, "i2c", address=address, clock_now=clock.now_ns)
    drv = driver_classes()[compatible]("dut", handle, dict(spec.get("driver_params", {})))
    for q, v in quantities.items():
        model.set_physical(q, v)
    clock.sleep_until(spec.get("settle_ns", 50_000_000))
    drv.probe()
    for _ in range(200):
        s = drv.poll(clock.now_ns())
        clock.sleep_until(clock.now_ns() + spec["poll_period_ns"])
        if s is not None:
            # the next conversion (same inputs, no noise) with its ready flags still set:
            # the driver's status read cleared TMP007's CRT, an image must show it ready
            clock.sleep_until(clock.now_ns() + 2 * 10**9)
            model.refresh()
            return s, model, drv, spec
    raise AssertionError("no sample from the sim model")


def _poll_stub(drv, period_ns: int):
    t = 10**9
    for _ in range(200):
        s = drv.poll(t)
        t += period_ns
        if s is not None:
            return s
    raise AssertionError(f"{drv.name}: no sample from the stub ({drv.health.last_error})")


@pytest.mark.parametrize("compatible,address,quantities,fields", [
    ("nxp,lm75a", 0x48, {"temperature_c": 41.625}, ("temperature_c",)),
    ("ti,tmp007", 0x40, {"object_temperature_c": 63.5, "die_temperature_c": 24.25},
     ("object_temperature_c", "die_temperature_c")),
])
def test_pointer_chip_reads_its_sim_image_through_a_stub(compatible, address, quantities,
                                                         fields) -> None:
    """The sim model's 16-bit registers, stored as i2c-stub stores words, read back through
    LinuxI2cBus in "word" layout by the real driver: the same sample as on the sim bus."""
    from drivers.registry import driver_classes

    want, model, _, spec = _sim_sample(compatible, address, quantities)
    widths = getattr(model, "REG_WIDTH", None)

    def load(stub: FakeStub) -> None:
        for reg, value in model.regs.items():
            if widths is not None and widths[reg] == 1:
                stub.words[address][reg] = value & 0xFF
            else:  # MSB is the first byte on the wire = the word's low byte
                stub.words[address][reg] = ((value >> 8) & 0xFF) | ((value & 0xFF) << 8)

    stub = FakeStub(chips=(address,))
    load(stub)
    bus = LinuxI2cBus("stub", "/dev/i2c-9", layouts={address: "word"},
                      smbus_factory=lambda p: stub)
    drv = driver_classes()[compatible]("stub", I2cDevice(bus, address),
                                       dict(spec.get("driver_params", {})))
    drv.probe()
    got = _poll_stub(drv, spec["poll_period_ns"])
    for f in fields:
        assert getattr(got, f) == getattr(want, f) == pytest.approx(quantities[f], abs=0.125)
    assert {e[0] for e in stub.log} <= {"rword", "wword", "rbyte", "wbyte"}

    if compatible == "nxp,lm75a":
        # without the hint, I2C block reads see the low bytes of two words: Tos reads
        # 0x50 then the next word's low byte (4 here), which the probe rejects
        stub = FakeStub(chips=(address,))
        load(stub)
        bus = LinuxI2cBus("stub", "/dev/i2c-9", smbus_factory=lambda p: stub)
        drv = driver_classes()[compatible]("stub", I2cDevice(bus, address), {})
        assert not drv.try_probe()
        assert "tos unused bits reads 0x04" in str(drv.health.last_error)


def test_byte_layout_single_bytes_use_byte_data_commands() -> None:
    """One register byte each way goes as byte data, the command every SMBus adapter has
    and the one i2c-stub's banks (BNO055 PAGE_ID) follow; longer transfers as I2C block."""
    stub = FakeStub()
    bus = LinuxI2cBus("stub", "/dev/i2c-9", smbus_factory=lambda p: stub)
    t = I2cRegisterTransport(I2cDevice(bus, 0x28))
    t.write(0x07, b"\x01")
    assert t.read(0x07, 1) == b"\x01"
    t.write(0x3D, b"\x0c\x0d")
    assert t.read(0x3D, 2) == b"\x0c\x0d"
    assert stub.log == [("wbyte", 0x07, 0x01), ("rbyte", 0x07), ("wblk", 0x3D, 2),
                        ("rblk", 0x3D, 2)]
    bus.funcs &= ~0x00180000  # no byte-data commands: I2C block for single bytes too
    t.write(0x07, b"\x02")
    assert t.read(0x07, 1) == b"\x02" and stub.log[-2:] == [("wblk", 0x07, 1),
                                                             ("rblk", 0x07, 1)]
