"""The table-driven frame length and the one-pass arbitration give what the bit-string
reference and the original two-pass arbitration give."""

from __future__ import annotations

import random

import can
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from sim_backend.can_bus import SimCanBus, SimCanNetwork, _arbitration_key
from sim_backend.can_timing import frame_bits, frame_bits_reference


@given(st.booleans(), st.integers(0, (1 << 29) - 1), st.binary(max_size=8), st.booleans())
def test_frame_bits_table_matches_bit_string(ext: bool, aid: int, data: bytes,
                                             remote: bool) -> None:
    aid = aid if ext else aid & 0x7FF
    assert frame_bits.__wrapped__(aid, ext, data, remote) == frame_bits_reference(
        aid, ext, data, remote)


def test_frame_bits_runs_of_equal_bits() -> None:
    rnd = random.Random(7)
    for _ in range(20_000):
        ext = rnd.random() < 0.3
        aid = rnd.getrandbits(29 if ext else 11)
        n = rnd.randint(0, 8)
        data = bytes(rnd.choice((0x00, 0xFF, 0x0F, 0xF0, rnd.getrandbits(8))) for _ in range(n))
        assert frame_bits.__wrapped__(aid, ext, data) == frame_bits_reference(aid, ext, data)


def _reference_advance(net: SimCanNetwork, t_ns: int) -> None:
    """The original two-pass arbitration, kept as the reference."""
    while True:
        heads = [p for n in net.nodes for p in n.tx_queue]
        if not heads:
            break
        start = max(net.bus_free_ns, min(p.queued_ns for p in heads))
        if start >= t_ns:
            break
        contenders = [p for p in heads if p.queued_ns <= start]
        winner = min(contenders, key=_arbitration_key)
        winner.sender.tx_queue.remove(winner)
        end = start + net._frame_ns(winner.msg)
        net.stats.add_busy(start, end)
        net.bus_free_ns = end
        if net.frame_loss_p > 0.0 and net.rng.random() < net.frame_loss_p:
            net.stats.dropped += 1
            continue
        net.stats.frames += 1
        m = winner.msg
        delivered = can.Message(timestamp=end * 1e-9, arbitration_id=m.arbitration_id,
                                is_extended_id=m.is_extended_id,
                                is_remote_frame=m.is_remote_frame, dlc=m.dlc,
                                data=bytes(m.data), channel=net.name)
        net.log.append(delivered)
        for n in net.nodes:
            if n is not winner.sender and not n.bus_off:
                n.rx_queue.append(delivered)
    net.now_ns = t_ns


def _traffic(reference: bool, loss: float) -> list[tuple[float, int, bytes, str]]:
    rnd = random.Random(11)
    net = SimCanNetwork(500_000, np.random.default_rng(3))
    net.frame_loss_p = loss
    buses = [SimCanBus(net, f"n{i}") for i in range(6)]
    t = 0
    for _ in range(3000):
        for b in buses:
            if rnd.random() < 0.3:
                ext = rnd.random() < 0.2
                b.send(can.Message(arbitration_id=rnd.getrandbits(29 if ext else 11),
                                   is_extended_id=ext, is_remote_frame=rnd.random() < 0.05,
                                   data=rnd.randbytes(rnd.randint(0, 8))))
        t += rnd.choice((50_000, 250_000, 1_000_000))
        if reference:
            _reference_advance(net, t)
        else:
            net.advance_to(t)
    out = [(m.timestamp, m.arbitration_id, bytes(m.data), "") for m in net.log]
    assert net.stats.frames > 1000
    return out + [(float(net.stats.busy_ns), net.stats.dropped, b"", "stats")]


def test_one_pass_arbitration_matches_the_two_pass_reference() -> None:
    assert _traffic(False, 0.0) == _traffic(True, 0.0)
    assert _traffic(False, 0.05) == _traffic(True, 0.05)
