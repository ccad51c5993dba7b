"""The message dictionary: one DBC file, read by cantools, used by every node, peer and test.

Transmit saturates: ``encode(name, signals, saturations)`` clamps a value outside its
signal's DBC range to the limit and counts it (``bus.saturate``); NaN or a value that is
not a number raises ``SignalValueError`` (the sender drops that frame and counts it).

Receive is hardened: an unknown identifier, a wrong length, or a payload cantools cannot
decode (or that lies outside a signal's range) is counted by reason and dropped, never
raised into node logic.

Encode and decode go through ``bus.codec.MessageCodec``: the layouts cantools reads
from the DBC, precompiled once per message, with cantools' strict semantics (pinned by
``tests/perf_equivalence/test_codec_equivalence.py``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.database.can import Database, Message

from bus.codec import MessageCodec
from bus.saturate import Saturator, SignalValueError

__all__ = ["DBC_PATH", "MessageDictionary", "RxCounters", "SignalValueError", "load_database"]

DBC_PATH = Path(str(resources.files("bus") / "pod.dbc"))


def load_database(path: Path | None = None) -> Database:
    """The DBC at ``path`` (default: the pod's), loaded strictly (overlapping signals or
    bad ranges are errors)."""
    db = cantools.database.load_file(str(path or DBC_PATH), strict=True)
    assert isinstance(db, Database)
    return db


@dataclass
class RxCounters:
    """What one receiver's decode saw: frames, accepted, filtered, dropped by reason."""

    frames: int = 0
    accepted: int = 0
    #: valid frames this node does not subscribe to (acceptance filter, not an error)
    filtered: int = 0
    dropped: Counter[str] = field(default_factory=Counter)

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class MessageDictionary:
    """Encode by message name, saturating to the DBC ranges; decode by identifier, with
    every signal range-checked (a bad frame is counted and dropped)."""

    def __init__(self, db: Database | None = None) -> None:
        self.db = db if db is not None else load_database()
        self.by_name: dict[str, Message] = {m.name: m for m in self.db.messages}
        self.by_id: dict[int, Message] = {m.frame_id: m for m in self.db.messages}
        attr = self.db.dbc.attributes.get("Baudrate") if self.db.dbc else None
        self.bitrate = int(attr.value) if attr is not None else 500_000
        self._codecs: dict[str, MessageCodec] = {
            m.name: MessageCodec(m) for m in self.db.messages}
        #: per identifier: message, codec, each ranged signal's (name, low, high) with the
        #: half-LSB tolerance already applied, and the message's extended flag, length and
        #: name (cantools properties, read once: the database is not changed after loading)
        self._rx: dict[int, tuple[Message, MessageCodec, tuple[tuple[str, Any, Any], ...],
                                  bool, int, str]] = {}
        #: per name: codec, identifier, extended flag, length
        self._tx: dict[str, tuple[MessageCodec, int, bool, int]] = {
            m.name: (self._codecs[m.name], m.frame_id, m.is_extended_frame, m.length)
            for m in self.db.messages}
        #: per name: the saturation table, used only when the fast path declines
        self._saturators: dict[str, Saturator] = {m.name: Saturator(m) for m in self.db.messages}
        for m in self.db.messages:
            limits = []
            for sig in m.signals:
                eps = abs(sig.scale) * 0.5
                lo = None if sig.minimum is None else sig.minimum - eps
                hi = None if sig.maximum is None else sig.maximum + eps
                if lo is not None or hi is not None:
                    limits.append((sig.name, lo, hi))
            self._rx[m.frame_id] = (m, self._codecs[m.name], tuple(limits),
                                    m.is_extended_frame, m.length, m.name)
        #: (identifier, payload) -> decoded signals, or the drop reason: decoding is a pure
        #: function of the two, and each frame on the wire reaches several nodes
        self._decoded: dict[tuple[int, bytes], dict[str, Any] | str] = {}

    def message(self, name: str) -> Message:
        """The cantools message of that name (``KeyError`` if the DBC has none)."""
        return self.by_name[name]

    def encode(self, name: str, signals: dict[str, Any],
               saturations: Counter[str] | None = None) -> can.Message:
        """The frame of ``signals``, each value outside its DBC range clamped to the limit
        (then rounded to the signal's scale) and counted in ``saturations["NAME.signal"]``.

        Raises ``SignalValueError`` for NaN, a non-number or a bad choice, cantools'
        ``EncodeError`` for a missing or unknown signal, ``KeyError`` for an unknown
        message: the frame is not made."""
        codec, frame_id, extended, length = self._tx[name]
        data = codec.try_encode(signals)  # in range: the compiled path, nothing else
        if data is None:
            data = codec.encode(self._saturators[name].saturate(signals, saturations))
        return can.Message(arbitration_id=frame_id, is_extended_id=extended,
                           data=data, dlc=length)

    def decode(self, msg: can.Message, counters: RxCounters | None = None,
               wanted: frozenset[int] | None = None) -> tuple[str, dict[str, Any]] | None:
        """Decode a received frame or count why it was dropped. Never raises."""
        c = counters
        if c is not None:
            c.frames += 1
        if msg.is_error_frame or msg.is_remote_frame:
            return self._drop(c, "error_or_remote")
        if msg.is_fd:
            return self._drop(c, "fd_on_classic_bus")
        entry = self._rx.get(msg.arbitration_id)
        if entry is None or msg.is_extended_id != entry[3]:
            return self._drop(c, "unknown_id")
        m, codec, limits, _ext, length, name = entry
        if wanted is not None and msg.arbitration_id not in wanted:
            if c is not None:
                c.filtered += 1
            return None
        data = msg.data
        if len(data) != length or msg.dlc != length:
            return self._drop(c, "wrong_dlc")
        payload = bytes(data)
        key = (msg.arbitration_id, payload)
        outcome = self._decoded.get(key)
        if outcome is None:
            outcome = self._decode_checked(m, codec, limits, payload)
            if len(self._decoded) >= 4096:
                self._decoded.clear()
            self._decoded[key] = outcome
        if type(outcome) is str:
            return self._drop(c, outcome)
        if c is not None:
            c.accepted += 1
        return name, dict(outcome)  # a fresh dict per receiver, as a decode gives

    @staticmethod
    def _decode_checked(m: Message, codec: MessageCodec,
                        limits: tuple[tuple[str, Any, Any], ...],
                        payload: bytes) -> dict[str, Any] | str:
        """The decoded signals of a payload of the right length, or why it is dropped."""
        try:
            values = codec.decode(payload)
        except Exception:  # noqa: BLE001 - cantools raises several types; all mean "bad frame"
            return "undecodable"
        if not codec.fast:  # the precompiled decoder only ever yields numbers
            for sig in m.signals:
                if not isinstance(values.get(sig.name), int | float):
                    return "undecodable"
        for sig_name, lo, hi in limits:
            v = values[sig_name]
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                return "out_of_range"
        return values

    @staticmethod
    def _drop(c: RxCounters | None, reason: str) -> None:
        if c is not None:
            c.dropped[reason] += 1
        return None

    def choices(self, message: str, signal: str) -> dict[int, str]:
        """The value table of a signal: code -> label."""
        sig = self.by_name[message].get_signal_by_name(signal)
        return {int(k): str(v) for k, v in (sig.choices or {}).items()}

    def code(self, message: str, signal: str, label: str) -> int:
        """The code of a choice label (``KeyError`` if the signal has no such choice)."""
        for k, v in self.choices(message, signal).items():
            if v == label:
                return k
        raise KeyError(f"{message}.{signal} has no choice {label!r}")
