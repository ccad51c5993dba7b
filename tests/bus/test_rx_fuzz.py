"""Hardened receive path: random frames against every node never crash it; every frame is
either accepted or counted as dropped (hypothesis, 10,000+ frames per node)."""

from __future__ import annotations

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from boards.loader import build_sim

IDS = st.one_of(st.integers(0, 0x7FF), st.sampled_from(
    [0x010, 0x011, 0x012, 0x013, 0x014, 0x015, 0x020, 0x021, 0x022, 0x023, 0x024, 0x030, 0x031,
     0x040, 0x041, 0x042, 0x043, 0x044, 0x045, 0x050, 0x060, 0x061, 0x062, 0x063, 0x100, 0x101,
     0x110, 0x111, 0x112, 0x113, 0x114, 0x200, 0x201, 0x202, 0x203, 0x204, 0x205]))
FRAMES = st.builds(
    lambda i, ext, data, rtr: can.Message(arbitration_id=i if not ext else i | 0x1000000,
                                          is_extended_id=ext, data=b"" if rtr else data,
                                          is_remote_frame=rtr),
    IDS, st.booleans(), st.binary(min_size=0, max_size=8), st.booleans())

_ASM = build_sim(seed=5)
for _n in _ASM.nodes:
    _n.setup()
NODES = {n.name: n for n in _ASM.nodes}


class ListBus:
    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def recv(self, timeout=None):
        return self.frames.pop(0) if self.frames else None

    def send(self, msg, timeout=None):
        pass


@pytest.mark.parametrize("node_name", sorted(NODES))
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.data_too_large])
@given(batch=st.lists(FRAMES, min_size=100, max_size=100))
def test_random_frames_never_crash_a_node(node_name: str, batch: list[can.Message]) -> None:
    node = NODES[node_name]
    bus = ListBus()
    node.bus = bus
    before = node.rx.frames
    bus.frames = list(batch)
    t = _ASM.clock.now_ns()
    node.drain_rx(t)
    for task in node.tasks:
        task.fn(t)  # node logic must survive whatever state the frames left behind
    assert node.rx.frames - before == len(batch)
    assert node.rx.accepted + node.rx.filtered + node.rx.dropped_total == node.rx.frames
