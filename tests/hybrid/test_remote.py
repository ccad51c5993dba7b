"""hal.remote: drivers on proxies of handles that live in another process (hybrid mode).

The link here is a loopback that pickles every request and reply, as the multiprocessing
pipe does, and serves them with the same ``serve_request`` the host runs."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import pytest

from boards.hybrid_build import _export_handle, _proxy
from drivers.registry import driver_classes
from hal.errors import NackError
from hal.i2c import I2cMsg
from hal.remote import RemoteCallError, RemoteI2cBus, RemoteLink, rebuild_error, serve_request
from sim_backend.buses import SimI2cBus
from tests.drivers.test_contract import _pairs, make_pair, poll_until_sample, tolerance


class LoopbackConnection:
    """Both ends of the pipe in one process: each request is served as it is sent."""

    def __init__(self, handles: list[tuple[str, Any]]) -> None:
        self.handles = handles
        self._reply: Any = None
        self.requests = 0

    def send(self, obj: Any) -> None:
        self.requests += 1
        req = pickle.loads(pickle.dumps(obj))
        self._reply = pickle.dumps(serve_request(self.handles, req))

    def recv(self) -> Any:
        return pickle.loads(self._reply)


def _remote_driver(compatible: str, handle: Any, spec: dict[str, Any]) -> tuple[Any, Any]:
    handles: list[tuple[str, Any]] = []
    ids: dict[int, int] = {}

    def register(kind: str, obj: Any) -> int:
        if id(obj) not in ids:
            ids[id(obj)] = len(handles)
            handles.append((kind, obj))
        return ids[id(obj)]

    exported = pickle.loads(pickle.dumps(_export_handle(spec["interface"], handle, register)))
    conn = LoopbackConnection(handles)
    proxied = _proxy(exported, RemoteLink(conn), {})
    drv = driver_classes()[compatible](f"remote-{compatible}", proxied,
                                       dict(spec.get("driver_params", {})))
    return drv, conn


@pytest.mark.parametrize("compatible", _pairs())
def test_every_driver_reads_its_model_through_the_remote_proxies(compatible: str) -> None:
    """The same driver code on a proxy of the simulated handle reads the same values."""
    world, clock, model, local, spec = make_pair(compatible)
    handle = local.handle if hasattr(local, "handle") else None
    if handle is None:
        pytest.fail(f"{compatible}: driver keeps no .handle")
    remote, conn = _remote_driver(compatible, handle, spec)
    clock.sleep_until(spec.get("settle_ns", 50_000_000))
    remote.probe()
    assert remote.health.present
    period = int(spec.get("poll_period_ns", 10_000_000))
    for quantity, (lo, hi) in spec["quantities"].items():
        value = float(np.interp(0.37, [0, 1], [lo, hi]))
        model.set_physical(quantity, value)
        poll_until_sample(clock, remote, period)
        got = poll_until_sample(clock, remote, period).quantity_value(quantity)
        assert abs(got - value) <= tolerance(spec, remote, quantity), (compatible, quantity, got)
    assert remote.health.errors == 0
    assert conn.requests > 0  # every access went through the link


def test_a_nack_crosses_the_pipe_as_the_same_typed_error() -> None:
    bus = SimI2cBus("i2c-test")  # nobody at any address: NACK
    link = RemoteLink(LoopbackConnection([("i2c", bus)]))
    with pytest.raises(NackError, match="no ACK at 0x48"):
        RemoteI2cBus(link, 0, "i2c-test").transfer([I2cMsg.write(0x48, b"\x00")])


def test_methods_outside_the_allowed_set_are_refused_on_the_host() -> None:
    bus = SimI2cBus("i2c-test")
    reply = serve_request([("i2c", bus)], ("io", 0, "attach", (0x10, object())))
    assert reply[0] == "err" and "not allowed" in reply[2]
    assert 0x10 not in bus.targets
    assert serve_request([("i2c", bus)], ("io", 7, "transfer", ([],)))[0] == "err"
    link = RemoteLink(LoopbackConnection([("i2c", bus)]))
    with pytest.raises(RemoteCallError, match="not allowed"):
        link.call(0, "attach", (0x10, None))


def test_a_non_hal_failure_on_the_host_is_raised_loudly_not_as_a_device_error() -> None:
    exc = rebuild_error("UnexpectedAccess", "read of undefined register 0x3F")
    assert isinstance(exc, RemoteCallError) and "0x3F" in str(exc)
    assert isinstance(rebuild_error("NackError", "x"), NackError)
