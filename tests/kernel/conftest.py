"""Tests that need a real Linux kernel: SocketCAN on vcan, i2c-dev on i2c-stub.

They run inside the VM that ``make kernel-test`` boots (``kernel_test/run.sh``), which loads
vcan, can-raw, i2c-dev and i2c-stub (``kernel_test/guest.sh``) and sets
``POD_KERNEL_TEST=1``. Anywhere else (``make test``) every test here is skipped: the host
kernel has no vcan or i2c-stub, and loading modules there is not a test's business.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from types import SimpleNamespace

import pytest

IN_VM = os.environ.get("POD_KERNEL_TEST") == "1"

#: the chips ``kernel_test/guest.sh`` puts on i2c-stub (module parameter ``chip_addr``):
#: BNO055 at 0x29 (COM3 high, as on the rear board) so the HSC keeps its 0x28
STUB_CHIPS = {"bmp280": 0x76, "lm75a": 0x48, "tmp007": 0x40, "bno055": 0x29,
              "bq769x0": 0x08, "hsc": 0x28}
STUB_ADAPTER_NAME = "SMBus stub driver"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if IN_VM:
        return
    here = Path(__file__).parent
    skip = pytest.mark.skip(reason="needs the kernel VM: run `make kernel-test`")
    for item in items:
        if here in Path(str(item.fspath)).parents:
            item.add_marker(skip)


def sh(*argv: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run a command (``ip``, ``modprobe``) in the VM; a failure shows its output."""
    p = subprocess.run(list(argv), capture_output=True, text=True, check=False)
    if check and p.returncode != 0:
        raise AssertionError(f"{' '.join(argv)}: exit {p.returncode}: {p.stdout}{p.stderr}")
    return p


def ensure_vcan(name: str, mtu: int | None = None) -> str:
    """A vcan interface, up (created if missing; ``mtu=72`` makes it CAN FD capable)."""
    if not Path(f"/sys/class/net/{name}").exists():
        sh("ip", "link", "add", "dev", name, "type", "vcan")
    if mtu is not None:
        sh("ip", "link", "set", name, "down")
        sh("ip", "link", "set", name, "mtu", str(mtu))
    sh("ip", "link", "set", name, "up")
    return name


@pytest.fixture
def vcan0() -> str:
    return ensure_vcan("vcan0")


@pytest.fixture(scope="session")
def kenv() -> SimpleNamespace:
    """The helpers above, for the test modules (test modules here do not import each
    other: pytest runs with ``--import-mode=importlib``)."""
    return SimpleNamespace(sh=sh, ensure_vcan=ensure_vcan, stub_chips=dict(STUB_CHIPS))


def stub_adapter_path() -> str:
    """``/dev/i2c-N`` of the i2c-stub adapter (the VM also has the i801 SMBus)."""
    for d in sorted(Path("/sys/class/i2c-dev").glob("i2c-*")):
        if (d / "name").read_text().strip() == STUB_ADAPTER_NAME:
            return f"/dev/{d.name}"
    raise AssertionError("no i2c-stub adapter: kernel_test/guest.sh loads i2c-stub")


@pytest.fixture(scope="session")
def stub_path() -> str:
    params = Path("/sys/module/i2c_stub/parameters/chip_addr").read_text().strip()
    loaded = {int(a) for a in params.split(",") if a and int(a)}
    assert loaded == set(STUB_CHIPS.values()), (
        f"i2c-stub chip_addr is {params}, the tests expect {sorted(STUB_CHIPS.values())}")
    return stub_adapter_path()
