"""The precompiled codec (bus.codec) gives cantools' strict encode and decode exactly:
same bytes, same values and types, same errors, over every message of the pod DBC."""

from __future__ import annotations

import math
import random

import cantools
import pytest
from cantools.database.can import Message

from bus.codec import MessageCodec
from bus.dictionary import MessageDictionary, load_database

DB = load_database()
MESSAGES = list(DB.messages)


def _raise_or_bytes(fn, *args):  # type: ignore[no-untyped-def]
    try:
        return "ok", fn(*args)
    except Exception as exc:  # noqa: BLE001 - the comparison is of the error itself
        return "error", (type(exc), str(exc))


def _in_range_value(sig, rnd: random.Random):  # type: ignore[no-untyped-def]
    lo = sig.minimum if sig.minimum is not None else sig.conversion.raw_to_scaled(0, False)
    hi = sig.maximum if sig.maximum is not None else lo + sig.conversion.scale * (
        (1 << sig.length) - 1)
    pick = rnd.random()
    if pick < 0.1:
        return lo
    if pick < 0.2:
        return hi
    if pick < 0.5:  # exactly representable: integer raw steps
        n = int(round((hi - lo) / sig.conversion.scale))
        v = lo + rnd.randint(0, max(n, 0)) * sig.conversion.scale
        return int(v) if float(v).is_integer() and rnd.random() < 0.5 else v
    if pick < 0.6 and float(lo).is_integer() and float(hi).is_integer():
        return rnd.randint(int(lo), int(hi))
    return rnd.uniform(lo, hi)


def test_every_pod_message_takes_the_fast_path() -> None:
    for m in MESSAGES:
        assert MessageCodec(m).fast, m.name


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_encode_matches_cantools_strict_on_random_in_range_values(message: Message) -> None:
    codec = MessageCodec(message)
    rnd = random.Random(message.frame_id)
    for _ in range(600):
        values = {s.name: _in_range_value(s, rnd) for s in message.signals}
        want = _raise_or_bytes(lambda v: message.encode(v, scaling=True, strict=True), values)
        got = _raise_or_bytes(codec.encode, values)
        assert got == want, (message.name, values)
        assert want[0] == "ok", (message.name, values)


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_out_of_range_and_bad_input_raise_as_cantools(message: Message) -> None:
    codec = MessageCodec(message)
    rnd = random.Random(1000 + message.frame_id)
    base = {s.name: _in_range_value(s, rnd) for s in message.signals}
    cases = []
    for s in message.signals:
        span = abs(s.conversion.scale)
        for bad in ([s.maximum + 10 * span, s.maximum + 1e3 * span] if s.maximum is not None
                    else []) + ([s.minimum - 10 * span] if s.minimum is not None else []) + [
                        math.nan, math.inf, -math.inf, "no_such_choice", True, None]:
            cases.append({**base, s.name: bad})
        missing = dict(base)
        del missing[s.name]
        cases.append(missing)
        cases.append({**missing, "not_a_signal": 0})
    cases.append({**base, "extra": 1})
    for values in cases:
        want = _raise_or_bytes(lambda v: message.encode(v, scaling=True, strict=True), values)
        got = _raise_or_bytes(codec.encode, values)
        assert got == want, (message.name, values)
    # out of range is still refused (the check the fast path must keep)
    s = message.signals[0]
    if s.maximum is not None:
        with pytest.raises(cantools.database.errors.EncodeError):
            codec.encode({**base, s.name: s.maximum + 10 * abs(s.conversion.scale)})


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_try_encode_is_the_fast_path_or_none(message: Message) -> None:
    # what the saturating dictionary tries first: cantools' bytes for every in-range value
    # (every pod message is on the fast path), None where cantools would be asked (and
    # would raise on an out-of-range or bad value)
    codec = MessageCodec(message)
    rnd = random.Random(3000 + message.frame_id)
    for _ in range(200):
        values = {s.name: _in_range_value(s, rnd) for s in message.signals}
        assert codec.try_encode(values) == message.encode(values, scaling=True, strict=True)
    s = message.signals[0]
    base = {x.name: _in_range_value(x, rnd) for x in message.signals}
    for bad in (s.maximum + 10 * abs(s.conversion.scale), math.nan, "no_such_choice", None):
        assert codec.try_encode({**base, s.name: bad}) is None, bad
    assert codec.try_encode({**base, "extra": 1}) is None


def _typed(d: dict) -> list[tuple[str, type, str]]:
    return [(k, type(v), repr(v)) for k, v in d.items()]


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: m.name)
def test_decode_matches_cantools_on_random_payloads(message: Message) -> None:
    codec = MessageCodec(message)
    rnd = random.Random(2000 + message.frame_id)
    payloads = [bytes([0] * message.length), bytes([0xFF] * message.length)]
    payloads += [rnd.randbytes(message.length) for _ in range(800)]
    for data in payloads:
        want = dict(message.decode(data, decode_choices=False, scaling=True))
        assert _typed(codec.decode(data)) == _typed(want), (message.name, data.hex())
    # a wrong length is cantools' decision (it trims an excess, refuses a short payload)
    for data in (rnd.randbytes(message.length + 1), rnd.randbytes(message.length - 1)):
        want = _raise_or_bytes(
            lambda d: dict(message.decode(d, decode_choices=False, scaling=True)), data)
        assert _raise_or_bytes(codec.decode, data) == want


def test_round_trip_through_the_dictionary_matches_cantools() -> None:
    d = MessageDictionary(DB)
    rnd = random.Random(5)
    for m in MESSAGES:
        values = {s.name: _in_range_value(s, rnd) for s in m.signals}
        msg = d.encode(m.name, values)
        assert bytes(msg.data) == m.encode(values, scaling=True, strict=True)
        name, got = d.decode(msg)
        assert name == m.name
        assert _typed(got) == _typed(dict(m.decode(bytes(msg.data), decode_choices=False)))


BIG_ENDIAN_DBC = """VERSION ""
BU_: A
BO_ 1 M: 2 A
 SG_ s : 7|12@0+ (0.5,0) [0|2000] "" A
"""


def test_layouts_outside_the_fast_path_go_through_cantools() -> None:
    db = cantools.database.load_string(BIG_ENDIAN_DBC, database_format="dbc")
    m = db.get_message_by_name("M")
    codec = MessageCodec(m)
    assert not codec.fast
    assert codec.encode({"s": 100.5}) == m.encode({"s": 100.5}, strict=True)
    assert codec.decode(b"\x12\x30") == m.decode(b"\x12\x30", decode_choices=False)
    with pytest.raises(cantools.database.errors.EncodeError):
        codec.encode({"s": 5000})
