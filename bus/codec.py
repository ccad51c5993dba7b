"""A precompiled per-message codec that gives exactly what cantools gives, faster.

cantools stays the source of truth: the layout (start bit, length, sign), the conversion
(scale, offset) and the DBC range of every signal are read from its ``Message`` once, and
any input the fast path does not handle the ordinary way (a missing or extra signal, a
value that is not a plain int or float, an out-of-range value, a raw value that does not
fit its bits, NaN) is handed to cantools' own strict ``encode``, which raises its usual
``EncodeError``/``OverflowError``. Messages the fast path does not cover (big-endian or
float signals, multiplexing, containers) always go through cantools.

Why it is faster: cantools re-derives the same facts on every call (signal lookup by name,
``set`` comparisons, two bitstruct packs and a merge); here they are tuples built once.
``tests/perf_equivalence/test_codec_equivalence.py`` pins it byte for byte against cantools.
"""

from __future__ import annotations

from typing import Any

from cantools.database.can import Message
from cantools.database.conversion import (
    IdentityConversion,
    LinearConversion,
    LinearIntegerConversion,
    NamedSignalConversion,
)

# conversion kinds, as cantools' factory picks them
_IDENTITY, _LINEAR_INT, _LINEAR = 0, 1, 2


class _Fallback(Exception):
    """The fast path declines: cantools decides (and raises, if the input is bad)."""


def _kind(conv: Any) -> tuple[int, Any, Any] | None:
    """(kind, scale, offset) of a numeric conversion, None for one the fast path skips."""
    if isinstance(conv, NamedSignalConversion):
        conv = conv._conversion  # decode_choices=False and numeric input use the inner one
    if conv.is_float:
        return None
    if type(conv) is IdentityConversion:
        return _IDENTITY, 1, 0
    if type(conv) is LinearIntegerConversion:
        return _LINEAR_INT, conv.scale, conv.offset
    if type(conv) is LinearConversion:
        return _LINEAR, conv.scale, conv.offset
    return None


class MessageCodec:
    """Strict encode (``scaling=True``) and decode (``scaling=True, decode_choices=False``)
    of one cantools message.

    ``encode`` returns the payload bytes; ``decode`` takes a payload of exactly the
    message's length and returns ``{signal: value}`` in the DBC's signal order.
    """

    def __init__(self, message: Message) -> None:
        self.message = message
        self.length = message.length
        self.names = frozenset(s.name for s in message.signals)
        self.fast = not (message.is_container or message.is_multiplexed())
        # encode: (name, kind, scale, offset, choices, lo_limit, hi_limit, shift, mask,
        #          lo_raw, hi_raw)
        enc: list[tuple[Any, ...]] = []
        # decode: (name, kind, scale, offset, shift, mask, sign_bit)
        dec: list[tuple[Any, ...]] = []
        for s in message.signals:
            k = _kind(s.conversion)
            if k is None or s.byte_order != "little_endian":
                self.fast = False
                break
            kind, scale, offset = k
            tol = abs(s.conversion.scale) * 1e-6  # cantools' own tolerance for the range check
            lo = None if s.minimum is None else s.minimum - tol
            hi = None if s.maximum is None else s.maximum + tol
            choices = s.conversion.choices or None
            if s.is_signed:
                lo_raw, hi_raw = -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
                sign = 1 << (s.length - 1)
            else:
                lo_raw, hi_raw = 0, (1 << s.length) - 1
                sign = 0
            mask = (1 << s.length) - 1
            enc.append((s.name, kind, scale, offset, choices, lo, hi, s.start, mask, lo_raw,
                        hi_raw))
            dec.append((s.name, kind, scale, offset, s.start, mask, sign))
        self._enc = tuple(enc)
        self._dec = tuple(dec)
        if self.fast:
            self._encode_fast, self._decode_fast = _compiled(self._enc, self._dec, self.length)

    # --------------------------------------------------------------------------- encode
    def encode(self, signals: dict[str, Any]) -> bytes:
        """cantools ``encode(signals, scaling=True, strict=True)``, same bytes, same errors."""
        if self.fast and type(signals) is dict and len(signals) == len(self._enc):
            try:
                return self._encode_fast(signals)
            except (_Fallback, KeyError, ValueError, OverflowError, TypeError):
                pass
        return self.message.encode(signals, scaling=True, strict=True)

    def try_encode(self, signals: dict[str, Any]) -> bytes | None:
        """The compiled fast path alone: the payload ``encode`` would give, or None where the
        fast path declines (then ``encode`` decides, with cantools' strict errors). What the
        saturating ``MessageDictionary.encode`` tries first."""
        if self.fast and type(signals) is dict and len(signals) == len(self._enc):
            try:
                return self._encode_fast(signals)
            except (_Fallback, KeyError, ValueError, OverflowError, TypeError):
                pass
        return None

    def _encode_loop(self, signals: dict[str, Any]) -> bytes:
        """The table-driven encode the compiled one is generated from (its reference)."""
        word = 0
        for name, kind, scale, offset, choices, lo, hi, shift, mask, lo_raw, hi_raw in self._enc:
            v = signals[name]
            tv = type(v)
            if tv is not int and tv is not float:
                raise _Fallback  # bool, str choices, numpy scalars: cantools' own path
            if kind == _IDENTITY:
                raw = round(v)
            elif kind == _LINEAR:
                raw = round((v - offset) / scale)
            else:  # integer scale and offset: divide only when it is not exact, as cantools
                r = v - offset
                q, rem = divmod(r, scale)
                raw = round(q if rem == 0 else r / scale)
            if not (choices is not None and raw in choices):
                if (lo is not None and v < lo) or (hi is not None and v > hi):
                    raise _Fallback  # out of range: cantools raises the EncodeError
            if raw < lo_raw or raw > hi_raw:
                raise _Fallback  # does not fit its bits: bitstruct raises in cantools
            word |= (raw & mask) << shift  # a negative raw becomes its two's complement
        return word.to_bytes(self.length, "little")

    # --------------------------------------------------------------------------- decode
    def decode(self, data: bytes) -> dict[str, int | float]:
        """cantools ``decode(data, decode_choices=False, scaling=True)``."""
        if not self.fast or len(data) != self.length:
            return dict(self.message.decode(data, decode_choices=False, scaling=True))
        return self._decode_fast(data)

    def _decode_loop(self, data: bytes) -> dict[str, int | float]:
        """The table-driven decode the compiled one is generated from (kept as its
        reference: ``tests/perf_equivalence``)."""
        word = int.from_bytes(data, "little")
        out: dict[str, int | float] = {}
        for name, kind, scale, offset, shift, mask, sign in self._dec:
            raw = (word >> shift) & mask
            if sign and raw & sign:
                raw -= sign << 1
            out[name] = raw if kind == _IDENTITY else raw * scale + offset
        return out


#: compiled (encode, decode) per layout: every node, peer and test that loads the DBC builds
#: codecs for the same messages, and generating the code is the expensive part
_COMPILED: dict[tuple[Any, ...], tuple[Any, Any]] = {}


def _compiled(enc: tuple[tuple[Any, ...], ...], dec: tuple[tuple[Any, ...], ...],
              length: int) -> tuple[Any, Any]:
    # choices matter only as a set of raw values (``raw in choices``); the key is the repr,
    # which tells 1 from 1.0 and 0.0 from -0.0 (equal as keys, not as constants)
    enc = tuple((*e[:4], None if e[4] is None else frozenset(e[4]), *e[5:]) for e in enc)
    key = repr((tuple((*e[:4], None if e[4] is None else sorted(e[4], key=repr), *e[5:])
                      for e in enc), dec, length))
    got = _COMPILED.get(key)
    if got is None:
        got = _COMPILED[key] = _compile(enc, dec, length)
    return got


def _compile(enc: tuple[tuple[Any, ...], ...], dec: tuple[tuple[Any, ...], ...],
             length: int) -> tuple[Any, Any]:
    """Straight-line encode and decode functions for one message, generated from the same
    tables as ``_encode_loop`` / ``_decode_loop``: the same operations in the same order,
    with the per-signal branches on kind and limits resolved once. Constants are bound by
    name (never printed), so every float is the DBC's own value."""
    env: dict[str, Any] = {"_Fallback": _Fallback, "round": round, "divmod": divmod,
                           "int": int, "float": float}
    lines = ["def encode(signals):", "    word = 0"]
    for i, (name, kind, scale, offset, choices, lo, hi, shift, mask, lo_raw, hi_raw) in \
            enumerate(enc):
        env.update({f"S{i}": scale, f"O{i}": offset, f"C{i}": choices, f"L{i}": lo,
                    f"H{i}": hi, f"M{i}": mask, f"A{i}": lo_raw, f"B{i}": hi_raw})
        lines += [f"    v = signals[{name!r}]",
                  "    tv = type(v)",
                  "    if tv is not int and tv is not float:",
                  "        raise _Fallback"]
        if kind == _IDENTITY:
            lines.append("    raw = round(v)")
        elif kind == _LINEAR:
            lines.append(f"    raw = round((v - O{i}) / S{i})")
        else:
            lines += [f"    r = v - O{i}", f"    q, rem = divmod(r, S{i})",
                      f"    raw = round(q if rem == 0 else r / S{i})"]
        checks = ([f"v < L{i}"] if lo is not None else []) + (
            [f"v > H{i}"] if hi is not None else [])
        if checks:
            cond = " or ".join(checks)
            if choices is not None:
                cond = f"raw not in C{i} and ({cond})"
            lines += [f"    if {cond}:", "        raise _Fallback"]
        lines += [f"    if raw < A{i} or raw > B{i}:", "        raise _Fallback",
                  f"    word |= (raw & M{i}) << {int(shift)}"]
    lines.append(f"    return word.to_bytes({int(length)}, 'little')")
    lines += ["", "def decode(data):", "    word = int.from_bytes(data, 'little')"]
    items = []
    for i, (name, kind, scale, offset, shift, mask, sign) in enumerate(dec):
        env.update({f"DS{i}": scale, f"DO{i}": offset, f"DM{i}": mask, f"DG{i}": sign})
        lines.append(f"    r{i} = (word >> {int(shift)}) & DM{i}")
        if sign:
            lines += [f"    if r{i} & DG{i}:", f"        r{i} -= DG{i} << 1"]
        if kind != _IDENTITY:
            lines.append(f"    r{i} = r{i} * DS{i} + DO{i}")
        items.append(f"{name!r}: r{i}")
    lines.append("    return {" + ", ".join(items) + "}")
    exec("\n".join(lines) + "\n", env)  # noqa: S102 - generated from the DBC tables above
    return env["encode"], env["decode"]
