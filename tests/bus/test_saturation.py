"""The saturating encoder (``MessageDictionary.encode``): out-of-range numbers go out as the
DBC limit and are counted, in-range ones take the compiled path untouched, NaN and
non-numbers raise ``SignalValueError``, and ``Node.send`` drops such a frame without
raising. The codec itself stays strict (``tests/perf_equivalence/test_codec_equivalence.py``).
"""

from __future__ import annotations

import logging
import math
import random
from collections import Counter

import can
import cantools
import numpy as np
import pytest
from cantools.database.can import Message, Signal

from bus.codec import MessageCodec
from bus.dictionary import MessageDictionary, SignalValueError
from bus.saturate import Saturator
from firmware.runtime.node import Node, NodeContext

D = MessageDictionary()
MESSAGES = list(D.db.messages)
#: numeric signals (no value table): the ones that saturate
RANGED = [(m, s) for m in MESSAGES for s in m.signals if not s.choices]
#: signals with a value table: their codes never saturate
CODED = [(m, s) for m in MESSAGES for s in m.signals if s.choices]


def _ids(p: tuple[Message, Signal]) -> str:
    return f"{p[0].name}.{p[1].name}"


def _base(m: Message) -> dict[str, int | float]:
    """In-range values for every signal (the minimum, a valid code for coded ones)."""
    return {s.name: (min(s.choices) if s.choices else s.minimum) for s in m.signals}


def _strict(m: Message, values: dict) -> bytes:
    return m.encode(values, scaling=True, strict=True)


def test_every_signal_range_fits_its_bits() -> None:
    # so a saturated value is always encodable: the limit's raw value fits the field
    for m in MESSAGES:
        for s in m.signals:
            lo_raw = s.conversion.numeric_scaled_to_raw(s.minimum)
            hi_raw = s.conversion.numeric_scaled_to_raw(s.maximum)
            top = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
            bottom = -(1 << (s.length - 1)) if s.is_signed else 0
            assert bottom <= lo_raw <= hi_raw <= top, (m.name, s.name)


@pytest.mark.parametrize("ms", RANGED, ids=_ids)
def test_out_of_range_encodes_as_the_limit_and_is_counted(ms: tuple[Message, Signal]) -> None:
    m, s = ms
    base = _base(m)
    lsb = abs(s.scale)
    key = f"{m.name}.{s.name}"
    for v, limit in ((s.maximum + 10 * lsb, s.maximum), (s.maximum + 1e9, s.maximum),
                     (math.inf, s.maximum), (s.minimum - 10 * lsb, s.minimum),
                     (s.minimum - 1e9, s.minimum), (-math.inf, s.minimum),
                     (int(s.maximum) + 1000, s.maximum), (int(s.minimum) - 1000, s.minimum)):
        sat: Counter[str] = Counter()
        got = D.encode(m.name, {**base, s.name: v}, sat)
        assert bytes(got.data) == _strict(m, {**base, s.name: limit}), (key, v)
        assert sat == Counter({key: 1}), (key, v)


@pytest.mark.parametrize("ms", RANGED, ids=_ids)
def test_in_range_and_within_cantools_tolerance_is_not_counted(ms: tuple[Message, Signal]) -> None:
    m, s = ms
    base = _base(m)
    tol = abs(s.scale) * 1e-6  # cantools accepts a value this close outside the range
    rnd = random.Random(hash((m.name, s.name)) & 0xFFFF)
    sat: Counter[str] = Counter()
    for v in [s.minimum, s.maximum, s.maximum + tol / 2, s.minimum - tol / 2] + [
            rnd.uniform(s.minimum, s.maximum) for _ in range(50)]:
        got = D.encode(m.name, {**base, s.name: v}, sat)
        assert bytes(got.data) == _strict(m, {**base, s.name: v}), v
        # the same off the compiled path (a float subclass declines it): still not counted
        got = D.encode(m.name, {**base, s.name: np.float64(v)}, sat)
        assert bytes(got.data) == _strict(m, {**base, s.name: v}), v
    assert not sat


def test_saturation_is_the_hand_clamp_the_nodes_did() -> None:
    # clamp to [min, max] then the DBC's rounding == the nodes' round-then-clamp by hand
    rnd = random.Random(7)
    for m, s in RANGED:
        base = _base(m)
        span = s.maximum - s.minimum
        for _ in range(40):
            v = rnd.uniform(s.minimum - span, s.maximum + span)
            q = round((v - s.offset) / s.scale) * s.scale + s.offset  # quantised by hand
            hand = min(max(q, s.minimum), s.maximum)
            got = D.encode(m.name, {**base, s.name: v})
            assert bytes(got.data) == _strict(m, {**base, s.name: hand}), (m.name, s.name, v)
    # three of the hand clamps the review lists, verbatim
    env = "FRONT_ENV"
    env_base = _base(D.message(env))
    for p in (-5.0, 101325.4, 131071.6, 2e6):
        hand = int(min(max(round(p), 0), 131071))
        assert D.encode(env, {**env_base, "cabin_pressure_pa": p}).data == \
            D.encode(env, {**env_base, "cabin_pressure_pa": hand}).data
    for soc in (-3.0, 55.26, 127.74, 300.0):
        hand = min(max(round(soc * 2) / 2, 0.0), 127.5)
        assert D.encode("BMS_PACK", {**_base(D.message("BMS_PACK")), "soc_pct": soc}).data == \
            D.encode("BMS_PACK", {**_base(D.message("BMS_PACK")), "soc_pct": hand}).data
    quat = _base(D.message("REAR_IMU_QUAT"))
    for q in (-2.5, -0.70710678, 1.99995, 3.0):
        hand = min(max(round(q * 16384) / 16384, -2.0), 1.99993896484375)
        assert D.encode("REAR_IMU_QUAT", {**quat, "qw": q}).data == \
            D.encode("REAR_IMU_QUAT", {**quat, "qw": hand}).data


def test_in_range_frames_take_the_compiled_path_only(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_a: object, **_k: object) -> None:
        raise AssertionError("in-range values must not reach the saturation path")

    monkeypatch.setattr(Saturator, "saturate", refuse)
    monkeypatch.setattr(MessageCodec, "encode", refuse)
    rnd = random.Random(3)
    for m in MESSAGES:
        values = {s.name: (rnd.choice(sorted(s.choices)) if s.choices
                           else rnd.uniform(s.minimum, s.maximum)) for s in m.signals}
        assert bytes(D.encode(m.name, values, Counter()).data) == _strict(m, values)


@pytest.mark.parametrize("ms", RANGED + CODED, ids=_ids)
def test_nan_and_non_numbers_raise_signal_value_error(ms: tuple[Message, Signal]) -> None:
    m, s = ms
    base = _base(m)
    for bad in (math.nan, -math.nan, np.float64("nan"), None, "12", [1], np.int64(1),
                np.bool_(True), object()):
        sat: Counter[str] = Counter()
        with pytest.raises(SignalValueError) as err:
            D.encode(m.name, {**base, s.name: bad}, sat)
        e = err.value
        assert isinstance(e, ValueError)
        assert (e.message, e.signal) == (m.name, s.name) and e.value is bad
        assert f"{m.name}.{s.name}" in str(e) and "\n" not in str(e)
        assert not sat


@pytest.mark.parametrize("ms", CODED, ids=_ids)
def test_choices_keep_working_and_codes_never_saturate(ms: tuple[Message, Signal]) -> None:
    m, s = ms
    base = _base(m)
    for code, label in s.choices.items():
        by_label = D.encode(m.name, {**base, s.name: str(label)})
        assert bytes(by_label.data) == _strict(m, {**base, s.name: int(code)})
    with pytest.raises(SignalValueError, match="not one of its choices"):
        D.encode(m.name, {**base, s.name: "no_such_choice"})
    for code in (s.maximum + 1, s.minimum - 1):  # would be another command if clamped
        with pytest.raises(SignalValueError, match="never saturated"):
            D.encode(m.name, {**base, s.name: code})


def test_a_missing_or_unknown_signal_stays_an_encode_error() -> None:
    base = _base(D.message("NAV_POSE"))
    missing = dict(base)
    del missing["velocity_mps"]
    for values in (missing, {**base, "not_a_signal": 1.0}, {**missing, "position_m": 1e9}):
        with pytest.raises(cantools.database.EncodeError):
            D.encode("NAV_POSE", values, Counter())
    with pytest.raises(KeyError):
        D.encode("NO_SUCH_MESSAGE", base)


def test_the_codec_itself_stays_strict() -> None:
    m = D.message("NAV_POSE")
    with pytest.raises(cantools.database.EncodeError):
        MessageCodec(m).encode({**_base(m), "position_m": -5.0})


# ----------------------------------------------------------------------------- Node.send
class _Clock:
    def now_ns(self) -> int:
        return 0

    def sleep_until(self, t_ns: int) -> None:
        pass


class _Bus:
    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)


def _decoded(msg: can.Message) -> dict[str, float]:
    got = D.decode(msg)
    assert got is not None
    return got[1]


def _node(name: str = "vehicle") -> tuple[Node, _Bus]:
    bus = _Bus()
    ctx = NodeContext(name=name, clock=_Clock(), can_bus=bus, dictionary=D,  # type: ignore[arg-type]
                      log=logging.getLogger(f"test.{name}"))
    return Node(ctx), bus


def test_node_send_saturates_and_counts() -> None:
    node, bus = _node()
    base = _base(D.message("NAV_POSE"))
    node.send("NAV_POSE", {**base, "velocity_mps": 1e4})
    node.send("NAV_POSE", {**base, "velocity_mps": -1e4})
    node.send("NAV_POSE", {**base, "velocity_mps": 12.5})
    node.flush_tx()
    got = [_decoded(m)["velocity_mps"] for m in bus.sent]
    assert got == pytest.approx([327.67, -327.68, 12.5])
    assert node.tx_saturations == Counter({"NAV_POSE.velocity_mps": 2})
    assert node.tx_errors == 0 and node.tx_frames == 3


def test_node_send_with_nan_drops_and_counts_without_raising(
        caplog: pytest.LogCaptureFixture) -> None:
    node, bus = _node()
    base = _base(D.message("NAV_POSE"))
    with caplog.at_level(logging.WARNING):
        for _ in range(3):
            node.send("NAV_POSE", {**base, "velocity_mps": math.nan})
        node.send("NAV_POSE", {**base, "accel_mps2": None})
        node.send("NAV_POSE", base)
    node.flush_tx()
    assert len(bus.sent) == 1 and node.tx_frames == 1
    assert node.tx_errors == 4
    assert node.tx_invalid == Counter({"NAV_POSE.velocity_mps": 3, "NAV_POSE.accel_mps2": 1})
    dropped = [r.getMessage() for r in caplog.records if "dropped" in r.getMessage()]
    assert len(dropped) == 2  # once per message and signal
    assert "NAV_POSE.velocity_mps" in dropped[0] and "nan" in dropped[0]


def test_node_send_missing_signal_is_still_a_bug() -> None:
    node, _ = _node()
    with pytest.raises(cantools.database.EncodeError):
        node.send("NAV_POSE", {"position_m": 1.0})


def test_emergency_detail_saturates_in_the_encoder() -> None:
    node, bus = _node()
    node.raise_emergency("operator_stop", 70_000, 0)
    node.raise_emergency("sensor_failure", -4, 0)
    node.flush_tx()
    details = [_decoded(m)["detail"] for m in bus.sent]
    assert details == [0xFFFF, 0]
    assert node.tx_saturations == Counter({"EMCY_VEHICLE.detail": 2})
