"""A simulated CAN bus that python-can nodes talk to through ``can.BusABC``.

``SimCanNetwork`` is the wire: it arbitrates by identifier (lowest wins, data beats remote,
standard beats extended with the same base ID), times each frame from its exact stuffed
length at the configured bitrate, and delivers it to every other attached node when its
last bit is on the wire. ``SimCanBus`` is one node's controller on that wire. Nothing here
blocks: a receive with nothing due returns ``None`` at once.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import can
import numpy as np

from hal.errors import BusOffError
from sim_backend.can_timing import frame_bits


@dataclass(slots=True)
class _Pending:
    queued_ns: int
    seq: int
    msg: can.Message
    sender: SimCanBus
    #: arbitration key, fixed when the frame is queued (see ``_arbitration_key``)
    key: tuple[int, int, int, int] | None = field(default=None, compare=False)


@dataclass
class CanStats:
    frames: int = 0
    busy_ns: int = 0
    dropped: int = 0
    errors: int = 0
    window_ns: int = 100_000_000
    windows: dict[int, int] = field(default_factory=dict)

    def add_busy(self, start_ns: int, end_ns: int) -> None:
        self.busy_ns += end_ns - start_ns
        w = self.window_ns
        t = start_ns
        while t < end_ns:
            k = t // w
            seg_end = min(end_ns, (k + 1) * w)
            self.windows[k] = self.windows.get(k, 0) + seg_end - t
            t = seg_end

    def load_pct_max(self) -> float:
        if not self.windows:
            return 0.0
        return 100.0 * max(self.windows.values()) / self.window_ns

    def load_pct_series(self) -> list[tuple[float, float]]:
        return [(k * self.window_ns * 1e-9, 100.0 * v / self.window_ns)
                for k, v in sorted(self.windows.items())]


class SimCanNetwork:
    """The shared medium. ``advance_to`` is a clock hook."""

    def __init__(self, bitrate: int, rng: np.random.Generator, name: str = "can0") -> None:
        self.bitrate = bitrate
        self.bit_ns = 1e9 / bitrate
        self.name = name
        self.rng = rng
        self.now_ns = 0
        self.bus_free_ns = 0
        self.nodes: list[SimCanBus] = []
        self._seq = 0
        self.stats = CanStats()
        self.frame_loss_p = 0.0
        self.log: list[can.Message] = []
        self.keep_log = True
        self.on_frame: list = []

    def attach(self, bus: SimCanBus) -> None:
        self.nodes.append(bus)

    def _frame_ns(self, msg: can.Message) -> int:
        bits = frame_bits(msg.arbitration_id, msg.is_extended_id, bytes(msg.data),
                          msg.is_remote_frame)
        return round(bits * self.bit_ns)

    def queue(self, sender: SimCanBus, msg: can.Message) -> None:
        self._seq += 1
        p = _Pending(self.now_ns, self._seq, msg, sender)
        p.key = _arbitration_key(p)
        sender.tx_queue.append(p)

    def advance_to(self, t_ns: int) -> None:
        """Run arbitration and transmission for every frame that starts before ``t_ns``."""
        nodes = self.nodes
        while True:
            # one pass over every controller's queue: the earliest queued time, the best
            # frame among those already queued when the bus frees up, and the best among
            # the earliest ones (the contenders when the bus is idle before any is queued)
            bus_free = self.bus_free_ns
            first = None
            w_busy = k_busy = w_first = k_first = None
            for n in nodes:
                for p in n.tx_queue:
                    q = p.queued_ns
                    k = p.key or _arbitration_key(p)
                    if q <= bus_free and (k_busy is None or k < k_busy):
                        w_busy, k_busy = p, k
                    if first is None or q < first:
                        first, w_first, k_first = q, p, k
                    elif q == first and k < k_first:  # type: ignore[operator]
                        w_first, k_first = p, k
            if first is None:
                break
            if bus_free >= first:
                start, winner = bus_free, w_busy
            else:
                start, winner = first, w_first
            if start >= t_ns:
                break
            assert winner is not None
            winner.sender.tx_queue.remove(winner)
            end = start + self._frame_ns(winner.msg)
            self.stats.add_busy(start, end)
            self.bus_free_ns = end
            if self.frame_loss_p > 0.0 and self.rng.random() < self.frame_loss_p:
                self.stats.dropped += 1
                continue
            self.stats.frames += 1
            m = winner.msg
            delivered = can.Message(
                timestamp=end * 1e-9,
                arbitration_id=m.arbitration_id,
                is_extended_id=m.is_extended_id,
                is_remote_frame=m.is_remote_frame,
                dlc=m.dlc,
                data=bytes(m.data),
                channel=self.name,
            )
            if self.keep_log:
                self.log.append(delivered)
            for fn in self.on_frame:
                fn(delivered, winner.sender.node_name)
            aid = m.arbitration_id
            ext = m.is_extended_id
            sender = winner.sender
            for n in nodes:
                if n is sender or n.bus_off:
                    continue
                accept = n.accept_ids
                if accept is not None and (aid not in accept or ext):
                    n.filtered += 1  # hardware acceptance filter: never reaches the FIFO
                    continue
                if len(n.rx_queue) >= n.rx_capacity:
                    n.rx_overflow += 1
                    continue
                n.rx_queue.append(delivered)
        self.now_ns = t_ns


def _arbitration_key(p: _Pending) -> tuple[int, int, int, int]:
    m = p.msg
    # compare the bits in wire order: base ID, then (RTR/SRR) then IDE then extension
    if m.is_extended_id:
        base = (m.arbitration_id >> 18) & 0x7FF
        return (base, 1, m.arbitration_id & 0x3FFFF, p.seq) if not m.is_remote_frame else (
            base, 1, (m.arbitration_id & 0x3FFFF) * 2 + 1, p.seq)
    return (m.arbitration_id, 0, 1 if m.is_remote_frame else 0, p.seq)


class SimCanBus(can.BusABC):
    """One node's CAN controller on a ``SimCanNetwork``.

    Transmit buffers are sent lowest identifier first (priority mailboxes, as the DCAN and
    M_CAN message RAM are set up); receive is a FIFO of frames already on the wire.
    """

    def __init__(self, network: SimCanNetwork, node_name: str, **kwargs: object) -> None:
        self.network = network
        self.node_name = node_name
        self.tx_queue: list[_Pending] = []
        self.rx_queue: deque[can.Message] = deque()
        self.bus_off = False
        self.babbling = False
        self.rx_overflow = 0
        self.rx_capacity = 4096
        #: standard IDs the acceptance filter passes (None: everything), set from set_filters
        self.accept_ids: frozenset[int] | None = None
        self.filtered = 0
        network.attach(self)
        super().__init__(channel=network.name, **kwargs)  # type: ignore[arg-type]
        self.channel_info = f"sim:{network.name}:{node_name}"

    def _apply_filters(self, filters) -> None:  # type: ignore[no-untyped-def]
        """Exact-ID filters (mask 0x7FF, standard) become a hardware acceptance list, as
        the DCAN/M_CAN message RAM would hold; anything else stays a software filter."""
        self.accept_ids = None
        if filters and all(f.get("can_mask") == 0x7FF and not f.get("extended", False)
                           for f in filters):
            self.accept_ids = frozenset(int(f["can_id"]) for f in filters)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.bus_off:
            raise BusOffError(f"{self.node_name}: controller is bus-off")
        if msg.is_fd:
            raise can.CanOperationError("classic CAN bus: FD frame refused")
        self.network.queue(self, msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.bus_off or not self.rx_queue:
            return None, False
        now_s = self.network.now_ns * 1e-9
        if self.rx_queue[0].timestamp > now_s + 1e-12:
            return None, False
        return self.rx_queue.popleft(), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Non-blocking in simulation whatever the timeout: the clock is the only wait."""
        while True:
            msg, filtered = self._recv_internal(0.0)
            if msg is None:
                return None
            if filtered or self._matches_filters(msg):
                return msg

    def shutdown(self) -> None:
        super().shutdown()

    def __del__(self) -> None:
        # a simulated controller holds no OS resource: nothing to warn about when it is
        # dropped without shutdown() (python-can's BusABC warns for real interfaces)
        self._is_shutdown = True
