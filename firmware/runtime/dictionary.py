"""The message dictionary: one DBC file, read by cantools, used by every node, peer and test.

Receive is hardened: an unknown identifier, a wrong length, or a payload cantools cannot
decode (or that lies outside a signal's range) is counted by reason and dropped, never
raised into node logic.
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

DBC_PATH = Path(str(resources.files("firmware") / "dbc" / "pod.dbc"))


def load_database(path: Path | None = None) -> Database:
    db = cantools.database.load_file(str(path or DBC_PATH), strict=True)
    assert isinstance(db, Database)
    return db


@dataclass
class RxCounters:
    frames: int = 0
    accepted: int = 0
    #: valid frames this node does not subscribe to (acceptance filter, not an error)
    filtered: int = 0
    dropped: Counter[str] = field(default_factory=Counter)

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class MessageDictionary:
    """Encode/decode by message name with strict range checks."""

    def __init__(self, db: Database | None = None) -> None:
        self.db = db if db is not None else load_database()
        self.by_name: dict[str, Message] = {m.name: m for m in self.db.messages}
        self.by_id: dict[int, Message] = {m.frame_id: m for m in self.db.messages}
        attr = self.db.dbc.attributes.get("Baudrate") if self.db.dbc else None
        self.bitrate = int(attr.value) if attr is not None else 500_000

    def message(self, name: str) -> Message:
        return self.by_name[name]

    def encode(self, name: str, signals: dict[str, Any]) -> can.Message:
        """Encode with strict range checking (cantools raises on an out-of-range value)."""
        m = self.by_name[name]
        data = m.encode(signals, scaling=True, strict=True)
        return can.Message(arbitration_id=m.frame_id, is_extended_id=m.is_extended_frame,
                           data=data, dlc=m.length)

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
        m = self.by_id.get(msg.arbitration_id)
        if m is None or msg.is_extended_id != m.is_extended_frame:
            return self._drop(c, "unknown_id")
        if wanted is not None and msg.arbitration_id not in wanted:
            if c is not None:
                c.filtered += 1
            return None
        if len(msg.data) != m.length or msg.dlc != m.length:
            return self._drop(c, "wrong_dlc")
        try:
            values = m.decode(bytes(msg.data), decode_choices=False, scaling=True)
        except Exception:  # noqa: BLE001 - cantools raises several types; all mean "bad frame"
            return self._drop(c, "undecodable")
        for sig in m.signals:
            v = values.get(sig.name)
            if not isinstance(v, int | float):
                return self._drop(c, "undecodable")
            lo, hi = sig.minimum, sig.maximum
            eps = abs(sig.scale) * 0.5
            if (lo is not None and v < lo - eps) or (hi is not None and v > hi + eps):
                return self._drop(c, "out_of_range")
        if c is not None:
            c.accepted += 1
        return m.name, dict(values)

    @staticmethod
    def _drop(c: RxCounters | None, reason: str) -> None:
        if c is not None:
            c.dropped[reason] += 1
        return None

    def choices(self, message: str, signal: str) -> dict[int, str]:
        sig = self.by_name[message].get_signal_by_name(signal)
        return {int(k): str(v) for k, v in (sig.choices or {}).items()}

    def code(self, message: str, signal: str, label: str) -> int:
        for k, v in self.choices(message, signal).items():
            if v == label:
                return k
        raise KeyError(f"{message}.{signal} has no choice {label!r}")
