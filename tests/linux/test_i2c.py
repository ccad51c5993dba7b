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
    """An SMBus-only adapter like the kernel's i2c-stub: no I2C_RDWR, byte / byte-data /
    word-data / I2C-block commands on a 256-byte register file per chip."""

    funcs = 0x00010000 | 0x00060000 | 0x00180000 | 0x00600000 | 0x0C000000

    def __init__(self, chips=(0x28,)) -> None:
        self.regs = {a: bytearray(range(256)) for a in chips}
        self.pointer = dict.fromkeys(chips, 0)
        self.log: list[tuple] = []

    def _chip(self, addr: int) -> bytearray:
        if addr not in self.regs:
            raise OSError(errno.ENXIO, "no ack")
        return self.regs[addr]

    def i2c_rdwr(self, *msgs) -> None:
        raise OSError(errno.EOPNOTSUPP, "Operation not supported")

    def read_i2c_block_data(self, addr, reg, n):
        self.log.append(("rblk", reg, n))
        assert n <= 32
        return list(self._chip(addr)[reg:reg + n])

    def write_i2c_block_data(self, addr, reg, data):
        self.log.append(("wblk", reg, len(data)))
        self._chip(addr)[reg:reg + len(data)] = bytes(data)

    def read_byte_data(self, addr, reg):
        return self._chip(addr)[reg]

    def write_byte_data(self, addr, reg, value):
        self._chip(addr)[reg] = value

    def write_byte(self, addr, value):
        self._chip(addr)
        self.pointer[addr] = value

    def read_byte(self, addr):
        v = self._chip(addr)[self.pointer[addr]]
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
    assert stub.regs[0x28][0x3D] == 0x0C and stub.regs[0x28][0x55:0x55 + 40] == bytes(range(40))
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
