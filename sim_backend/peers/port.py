"""A simulated peer's CAN port: its controller on the simulated wire and the pod's message
dictionary (``bus.dictionary.MessageDictionary``), nothing of its own.

Transmit goes through the dictionary's saturating encode, as a node's does: a value outside
its DBC range goes out as the limit (counted in ``tx_saturations``); a frame with NaN or a
non-number is dropped (counted in ``tx_invalid`` and ``tx_errors``, logged once per
signal). Receive goes through the dictionary's hardened decode: a malformed frame on a
subscribed identifier is counted by reason in ``rx`` and dropped, never raised.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable
from functools import cache
from typing import Any

import can

from bus.dictionary import MessageDictionary, RxCounters, SignalValueError
from hal.errors import HalError
from sim_backend.can_bus import SimCanBus, SimCanNetwork

log = logging.getLogger("sim.peers")


@cache
def pod_dictionary() -> MessageDictionary:
    """The pod's dictionary, loaded once for all peers (decoding is a pure function of the
    frame, so they can share its decode cache)."""
    return MessageDictionary()


class PeerPort:
    """A simulated peer's CAN controller with the message dictionary.

    ``sync(t)`` advances the shared wire to ``t`` (idempotent: the clock's own CAN hook does
    the same at the end of each advance); ``send`` encodes (saturating) and never raises: a
    bus-off or refused frame is counted in ``tx_errors``. ``frames()`` yields every frame
    that has arrived (a monitor's view); ``receive()`` decodes those on the peer's
    ``subscriptions`` and counts the malformed ones (``bad_frames``).
    """

    def __init__(self, network: SimCanNetwork, node_name: str,
                 subscriptions: Iterable[str] = (),
                 dictionary: MessageDictionary | None = None) -> None:
        self.network = network
        self.node_name = node_name
        self.bus = SimCanBus(network, node_name)
        self.dict = dictionary if dictionary is not None else pod_dictionary()
        for name in subscriptions:
            if name not in self.dict.by_name:
                raise KeyError(f"{node_name}: no message {name} in the dictionary")
        #: the messages this peer acts on (the DBC lists it as their receiver)
        self.subscriptions = frozenset(subscriptions)
        self._wanted = frozenset(self.dict.message(n).frame_id for n in self.subscriptions)
        #: decode counters of the frames on subscribed identifiers
        self.rx = RxCounters()
        self.tx_saturations: Counter[str] = Counter()
        self.tx_invalid: Counter[str] = Counter()
        self.tx_frames = 0
        self.tx_errors = 0
        self.rx_frames = 0

    @property
    def bad_frames(self) -> int:
        """Frames on a subscribed identifier that were dropped (wrong length or type,
        undecodable, a signal outside its range)."""
        return self.rx.dropped_total

    def shutdown(self) -> None:
        self.bus.shutdown()

    def sync(self, t_ns: int) -> None:
        if self.network.now_ns < t_ns:
            self.network.advance_to(t_ns)

    def encode(self, name: str, signals: dict[str, Any]) -> can.Message | None:
        """The frame (values saturated to their DBC ranges), or None for a value no frame
        can carry (counted and logged, as ``Node.send`` does)."""
        try:
            return self.dict.encode(name, signals, self.tx_saturations)
        except SignalValueError as exc:
            key = f"{exc.message}.{exc.signal}"
            self.tx_invalid[key] += 1
            self.tx_errors += 1
            if self.tx_invalid[key] == 1:
                log.warning("%s: frame dropped: %s", self.node_name, exc)
            return None

    def send(self, name: str, signals: dict[str, Any]) -> bool:
        msg = self.encode(name, signals)
        return msg is not None and self.send_raw(msg)

    def send_raw(self, msg: can.Message) -> bool:
        try:
            self.bus.send(msg)
        except (HalError, can.CanError):
            self.tx_errors += 1
            return False
        self.tx_frames += 1
        return True

    def frames(self) -> list[can.Message]:
        """Frames whose last bit is on the wire by now, oldest first (what ``recv`` would
        return one by one; taken from the controller's FIFO in one go, as a driver's receive
        interrupt drains the message RAM). A bus-off controller receives nothing."""
        bus = self.bus
        q = bus.rx_queue
        if not q or bus._bus_off:
            return []
        now_s = self.network.now_ns * 1e-9 + 1e-12
        out = []
        while q and q[0].timestamp <= now_s:
            out.append(q.popleft())
        self.rx_frames += len(out)
        return out

    def receive(self) -> list[tuple[str, dict[str, Any], int]]:
        """``(name, signals, wire time in ns)`` of each arrived frame on a subscribed
        identifier, oldest first; the others are passed over, the malformed ones on our
        identifiers (an extended or remote frame, a wrong length, a signal out of range)
        counted in ``rx`` and dropped."""
        wanted = self._wanted
        out = []
        for msg in self.frames():
            if msg.arbitration_id not in wanted:
                continue
            got = self.dict.decode(msg, self.rx)
            if got is not None:
                out.append((got[0], got[1], int(round(msg.timestamp * 1e9))))
        return out
