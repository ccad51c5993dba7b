"""The message dictionary: round trip, unique IDs, priorities, senders, bus load."""

from __future__ import annotations

import json
from collections import Counter

import can
import pytest

from bus.dictionary import MessageDictionary, RxCounters
from sim_backend.can_timing import worst_case_bits

D = MessageDictionary()
NODES = {"nav", "front", "rear", "vehicle", "power"}


def _mid_values(msg) -> dict:
    vals = {}
    for s in msg.signals:
        lo = s.minimum if s.minimum is not None else 0
        hi = s.maximum if s.maximum is not None else 0
        v = lo + (hi - lo) * 0.37
        vals[s.name] = round((v - s.offset) / s.scale) * s.scale + s.offset
    return vals


@pytest.mark.parametrize("name", sorted(D.by_name))
def test_every_message_round_trips(name: str) -> None:
    m = D.message(name)
    for vals in (_mid_values(m), {s.name: (s.minimum or 0) for s in m.signals},
                 {s.name: (s.maximum or 0) for s in m.signals}):
        frame = D.encode(name, vals)
        counters = RxCounters()
        got = D.decode(frame, counters)
        assert got is not None, counters.dropped
        assert got[0] == name
        for k, v in vals.items():
            assert got[1][k] == pytest.approx(v, abs=m.get_signal_by_name(k).scale / 2)


def test_encode_saturates_to_range() -> None:
    # the codec stays strict; the dictionary clamps and counts (tests/bus/test_saturation.py)
    sat: Counter[str] = Counter()
    frame = D.encode("NAV_POSE", {"position_m": -5.0, "velocity_mps": 0, "accel_mps2": 0,
                                  "valid": 1, "diverged": 0, "counter": 0}, sat)
    got = D.decode(frame)
    assert got is not None and got[1]["position_m"] == 0
    assert sat == Counter({"NAV_POSE.position_m": 1})


def test_ids_unique_and_classic_standard() -> None:
    ids = [m.frame_id for m in D.db.messages]
    assert len(ids) == len(set(ids))
    for m in D.db.messages:
        assert not m.is_extended_frame and not m.is_fd and m.length <= 8
        assert m.frame_id <= 0x7FF


def test_emergency_ids_below_all_others_one_per_sender() -> None:
    emcy = [m for m in D.db.messages if m.name.startswith("EMCY_")]
    others = [m for m in D.db.messages if not m.name.startswith("EMCY_")]
    assert max(m.frame_id for m in emcy) < min(m.frame_id for m in others)
    senders = [tuple(m.senders) for m in emcy]
    assert all(len(s) == 1 for s in senders)
    assert len({s[0] for s in senders}) == len(emcy)  # two senders never share an ID
    assert NODES <= {s[0] for s in senders}


def test_priority_bands() -> None:
    def band(name):
        return D.message(name).frame_id
    assert band("EMCY_POWER") < band("VC_BRAKE_CMD") < band("HB_NAV") < band("NAV_POSE") \
        < band("FRONT_BRAKE_GAP") < band("BMS_PACK")


def test_every_message_has_a_sender_cycle_and_units() -> None:
    for m in D.db.messages:
        assert len(m.senders) == 1
        if m.name not in ("BASE_CMD", "REAR_STRIP"):
            assert m.cycle_time and m.cycle_time > 0, m.name
        for s in m.signals:
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)


def test_heartbeat_per_node_at_10hz() -> None:
    for n in ("NAV", "FRONT", "REAR", "VEHICLE", "POWER", "MC"):
        m = D.message(f"HB_{n}")
        assert m.cycle_time == 100
        assert {s.name for s in m.signals} == {"counter", "state", "health"}


def test_worst_case_bus_load_under_40_percent(capsys) -> None:
    bits_per_s = 0.0
    for m in D.db.messages:
        period_ms = m.cycle_time or 100  # event frames counted at 10 Hz (their max repeat)
        bits_per_s += worst_case_bits(m.length) * 1000.0 / period_ms
    load = 100.0 * bits_per_s / D.bitrate
    with capsys.disabled():
        print(f"\nworst-case bus load at {D.bitrate} bit/s: {load:.1f} % "
              + json.dumps({"bits_per_s": round(bits_per_s)}))
    assert D.bitrate == 500_000
    assert load < 40.0


@pytest.mark.parametrize("frame, reason", [
    (can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False), "unknown_id"),
    (can.Message(arbitration_id=0x060, data=b"\x00" * 7, is_extended_id=False), "wrong_dlc"),
    (can.Message(arbitration_id=0x060, data=b"\x00" * 8, is_extended_id=True), "unknown_id"),
    (can.Message(arbitration_id=0x060, is_remote_frame=True, is_extended_id=False),
     "error_or_remote"),
    (can.Message(arbitration_id=0x050, data=bytes([0xFF] * 8), is_extended_id=False),
     "out_of_range"),
])
def test_bad_frames_are_counted_by_reason(frame: can.Message, reason: str) -> None:
    c = RxCounters()
    assert D.decode(frame, c) is None
    assert c.dropped[reason] == 1 and c.accepted == 0
