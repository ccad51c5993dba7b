"""LinuxSpiDevice over a fake ``spidev`` module."""

from __future__ import annotations

import errno
import sys
import types

import pytest

from hal.errors import BusTimeoutError, DeviceNotFoundError
from hal.linux.spi import SPIDEV_BUFSIZ, LinuxSpiDevice, SpiTransferError, parse_spidev_path
from hal.regmap import SpiRegisterTransport


class FakeSpiDev:
    instances: list[FakeSpiDev] = []

    def __init__(self) -> None:
        self.opened: tuple[int, int] | None = None
        self.settings: list[tuple[str, int]] = []
        self.sent: list[list[int]] = []
        self.fail: int | None = None
        self.present = {(1, 0), (1, 1)}
        FakeSpiDev.instances.append(self)

    def open(self, bus: int, cs: int) -> None:
        if (bus, cs) not in self.present:
            raise FileNotFoundError(errno.ENOENT, "No such file or directory")
        self.opened = (bus, cs)

    def __setattr__(self, name: str, value) -> None:
        if name in ("mode", "max_speed_hz", "bits_per_word"):
            self.settings.append((name, value))
        object.__setattr__(self, name, value)

    def xfer2(self, values: list[int]) -> list[int]:
        if self.fail is not None:
            raise OSError(self.fail, errno.errorcode[self.fail])
        self.sent.append(list(values))
        return [(v ^ 0xFF) for v in values]  # a device that answers the complement

    def close(self) -> None:
        self.opened = None


@pytest.fixture
def fake_spidev(monkeypatch):
    FakeSpiDev.instances = []
    mod = types.ModuleType("spidev")
    mod.SpiDev = FakeSpiDev
    monkeypatch.setitem(sys.modules, "spidev", mod)
    return mod


def test_path_parsing() -> None:
    assert parse_spidev_path("/dev/spidev1.0") == (1, 0)
    assert parse_spidev_path("/dev/spidev32766.3") == (32766, 3)
    with pytest.raises(ValueError):
        parse_spidev_path("/dev/i2c-1")


def test_open_configure_and_full_duplex_transfer(fake_spidev) -> None:
    dev = LinuxSpiDevice("spi1.0", "/dev/spidev1.0", mode=2, max_speed_hz=500_000)
    fake = FakeSpiDev.instances[-1]
    assert fake.opened == (1, 0)
    assert fake.settings == [("mode", 2), ("max_speed_hz", 500_000), ("bits_per_word", 8)]
    assert dev.transfer(b"\x00\x0f") == b"\xff\xf0"
    assert fake.sent == [[0x00, 0x0F]]
    # a driver changing mode / clock goes straight to the ioctls
    dev.mode = 0
    dev.speed_hz = 800_000
    assert fake.settings[-2:] == [("mode", 0), ("max_speed_hz", 800_000)]
    assert dev.mode == 0 and dev.speed_hz == 800_000
    # and the register transport sees an ordinary SpiDevice
    assert SpiRegisterTransport(dev).read(0x50, 2) == b"\xff\xff"
    assert fake.sent[-1] == [0xD0, 0x00, 0x00]


def test_errors(fake_spidev) -> None:
    with pytest.raises(DeviceNotFoundError, match="spidev2.0"):
        LinuxSpiDevice("spi2.0", "/dev/spidev2.0")
    dev = LinuxSpiDevice("spi1.1", "/dev/spidev1.1")
    fake = FakeSpiDev.instances[-1]
    with pytest.raises(ValueError, match="transfer buffer"):
        dev.transfer(bytes(SPIDEV_BUFSIZ + 1))
    fake.fail = errno.ETIMEDOUT
    with pytest.raises(BusTimeoutError):
        dev.transfer(b"\x01")
    fake.fail = errno.EINVAL
    with pytest.raises(SpiTransferError):
        dev.transfer(b"\x01")
    fake.fail = errno.ENODEV
    with pytest.raises(DeviceNotFoundError):
        dev.transfer(b"\x01")
    with pytest.raises(ValueError):
        dev.mode = 4
    dev.close()
    with pytest.raises(DeviceNotFoundError, match="closed"):
        dev.transfer(b"\x01")


def test_missing_spidev_module_is_a_clear_error(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "spidev", None)  # import spidev -> ImportError
    with pytest.raises(DeviceNotFoundError, match="spidev.*not installed"):
        LinuxSpiDevice("spi1.0", "/dev/spidev1.0")
