"""A simulated CAN bus that python-can nodes talk to through ``can.BusABC``.

``SimCanNetwork`` is the wire: it arbitrates by identifier (lowest wins, data beats remote,
standard beats extended with the same base ID), times each frame from its exact stuffed
length at the configured bitrate, and delivers it to every other attached node when its
last bit is on the wire. ``SimCanBus`` is one node's controller on that wire. Nothing here
blocks: a receive with nothing due returns ``None`` at once.
"""

from __future__ import annotations

import heapq
from collections import deque
from dataclasses import dataclass, field

import can
import numpy as np

from hal.errors import BusOffError
from sim_backend.can_timing import frame_bits


@dataclass(slots=True, eq=False)
class _Pending:
    """A frame in a controller's transmit buffer (compared by identity: each is one frame)."""

    queued_ns: int
    seq: int
    msg: can.Message
    sender: SimCanBus
    #: arbitration key, fixed when the frame is queued (see ``_arbitration_key``)
    key: tuple[int, int, int, int] | None = None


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
        k = start_ns // w
        if start_ns < end_ns <= (k + 1) * w:  # the frame lies in one window (nearly always)
            windows = self.windows
            windows[k] = windows.get(k, 0) + end_ns - start_ns
            return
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
        #: frames waiting in every controller's transmit buffer (``queue`` is the only way in
        #: and ``advance_to`` the only way out): lets an advance with nothing to send return
        #: at once, as the motor controller syncs the wire every 1 ms sub-step
        self._queued = 0
        #: the same frames as heaps: (queued ns, key, frame) and, once due, (key, frame)
        self._waiting: list[tuple[int, tuple[int, int, int, int], _Pending]] = []
        self._ready: list[tuple[tuple[int, int, int, int], _Pending]] = []
        #: (identifier, extended, sender) -> receivers and filtering controllers
        self._routes: dict[tuple[int, bool, SimCanBus],
                           tuple[tuple[SimCanBus, ...], tuple[SimCanBus, ...]]] = {}
        self.stats = CanStats()
        self.frame_loss_p = 0.0
        self.log: list[can.Message] = []
        self.keep_log = True
        self.on_frame: list = []

    def attach(self, bus: SimCanBus) -> None:
        self.nodes.append(bus)
        self._routes.clear()

    def _frame_ns(self, msg: can.Message) -> int:
        bits = frame_bits(msg.arbitration_id, msg.is_extended_id, bytes(msg.data),
                          msg.is_remote_frame)
        return round(bits * self.bit_ns)

    def queue(self, sender: SimCanBus, msg: can.Message) -> None:
        self._seq += 1
        p = _Pending(self.now_ns, self._seq, msg, sender)
        p.key = key = _arbitration_key(p)
        sender.tx_queue.append(p)
        self._queued += 1
        heapq.heappush(self._waiting, (p.queued_ns, key, p))

    def advance_to(self, t_ns: int) -> None:
        """Run arbitration and transmission for every frame that starts before ``t_ns``.

        Every queued frame sits in one of two heaps: ``_waiting`` by (queued time, key) and,
        once it was queued by the time the bus frees up, ``_ready`` by key. The winner of an
        arbitration is the lowest key among the frames queued when the bus frees up or, if
        the bus idles before any is queued, the lowest key among the earliest queued ones:
        the top of ``_ready``, else the top of ``_waiting``. (The scan over every
        controller's buffer it replaces is ``tests/perf_equivalence``'s reference.)"""
        waiting, ready = self._waiting, self._ready
        if not self._queued or (self.bus_free_ns >= t_ns if ready or waiting[0][0] <=
                                self.bus_free_ns else waiting[0][0] >= t_ns):
            self.now_ns = t_ns  # nothing starts before t_ns (the usual 1 ms sync)
            return
        routes = self._routes
        heappush, heappop = heapq.heappush, heapq.heappop
        stats = self.stats
        window_ns, windows = stats.window_ns, stats.windows
        bit_ns = self.bit_ns
        name = self.name
        while True:
            bus_free = self.bus_free_ns
            while waiting and waiting[0][0] <= bus_free:
                _q, key, p = heappop(waiting)
                heappush(ready, (key, p))
            if ready:
                if bus_free >= t_ns:
                    break
                start = bus_free
                winner = heappop(ready)[1]
            elif waiting:
                start = waiting[0][0]
                if start >= t_ns:
                    break
                winner = heappop(waiting)[2]
            else:
                break
            sender = winner.sender
            sender.tx_queue.remove(winner)
            self._queued -= 1
            m = winner.msg
            data = m.data
            end = start + round(frame_bits(m.arbitration_id, m.is_extended_id, bytes(data),
                                           m.is_remote_frame) * bit_ns)
            # ``stats.add_busy`` inline for a frame inside one load window (nearly all)
            k = start // window_ns
            if start < end <= (k + 1) * window_ns:
                stats.busy_ns += end - start
                windows[k] = windows.get(k, 0) + end - start
            else:
                stats.add_busy(start, end)
            self.bus_free_ns = end
            if self.frame_loss_p > 0.0 and self.rng.random() < self.frame_loss_p:
                stats.dropped += 1
                continue
            stats.frames += 1
            delivered = can.Message(
                timestamp=end * 1e-9,
                arbitration_id=m.arbitration_id,
                is_extended_id=m.is_extended_id,
                is_remote_frame=m.is_remote_frame,
                dlc=m.dlc,
                data=bytearray(data),  # the copy Message keeps (it copies anything else)
                channel=name,
            )
            if self.keep_log:
                self.log.append(delivered)
            for fn in self.on_frame:
                fn(delivered, sender.node_name)
            key = (m.arbitration_id, m.is_extended_id, sender)
            route = routes.get(key)
            if route is None:
                route = routes[key] = self._route(*key)
            receivers, filtering = route
            for n in filtering:
                n.filtered += 1  # hardware acceptance filter: never reaches the FIFO
            for n in receivers:
                q = n.rx_queue
                if len(q) >= n.rx_capacity:
                    n.rx_overflow += 1
                else:
                    q.append(delivered)
        self.now_ns = t_ns

    def _route(self, aid: int, ext: bool, sender: SimCanBus
               ) -> tuple[tuple[SimCanBus, ...], tuple[SimCanBus, ...]]:
        """(controllers whose FIFO gets a frame, controllers whose acceptance filter drops
        it) for one identifier from one sender. Cached in ``_routes``, which attaching a
        controller, a filter change and a bus-off change clear."""
        receivers, filtering = [], []
        for n in self.nodes:
            if n is sender or n.bus_off:
                continue
            accept = n.accept_ids
            if accept is not None and (aid not in accept or ext):
                filtering.append(n)
            else:
                receivers.append(n)
        return tuple(receivers), tuple(filtering)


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
        self._bus_off = False
        self._accept_ids: frozenset[int] | None = None
        self.babbling = False
        self.rx_overflow = 0
        self.rx_capacity = 4096
        #: the same list as python-can's filters match it (identifier & 0x7FF, standard only)
        self._accept_masked: frozenset[int] | None = None
        self.filtered = 0
        network.attach(self)
        super().__init__(channel=network.name, **kwargs)  # type: ignore[arg-type]
        self.channel_info = f"sim:{network.name}:{node_name}"

    @property
    def bus_off(self) -> bool:
        return self._bus_off

    @bus_off.setter
    def bus_off(self, value: bool) -> None:
        self._bus_off = value
        self.network._routes.clear()

    @property
    def accept_ids(self) -> frozenset[int] | None:
        """Standard IDs the acceptance filter passes (None: everything), from set_filters."""
        return self._accept_ids

    @accept_ids.setter
    def accept_ids(self, value: frozenset[int] | None) -> None:
        self._accept_ids = value
        self.network._routes.clear()

    def _apply_filters(self, filters) -> None:  # type: ignore[no-untyped-def]
        """Exact-ID filters (mask 0x7FF, standard) become a hardware acceptance list, as
        the DCAN/M_CAN message RAM would hold; anything else stays a software filter."""
        self.accept_ids = None
        self._accept_masked = None
        if filters and all(f.get("can_mask") == 0x7FF and not f.get("extended", False)
                           for f in filters):
            self.accept_ids = frozenset(int(f["can_id"]) for f in filters)
            if all(f.get("extended", True) is False for f in filters):
                # a filter without "extended" would match extended frames too in python-can
                self._accept_masked = frozenset(int(f["can_id"]) & 0x7FF for f in filters)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._bus_off:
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
        """Non-blocking in simulation whatever the timeout: the clock is the only wait.

        The software filter check is python-can's ``_matches_filters``; with exact-ID
        standard filters it is the set lookup below (the same test, done once per frame
        without walking the filter list)."""
        q = self.rx_queue
        if self._bus_off or not q:
            return None
        due_s = self.network.now_ns * 1e-9 + 1e-12
        accept = self._accept_masked
        while q:
            if q[0].timestamp > due_s:
                return None
            msg = q.popleft()
            if accept is not None:
                if not msg.is_extended_id and (msg.arbitration_id & 0x7FF) in accept:
                    return msg
            elif self._filters is None or self._matches_filters(msg):
                return msg  # (no filters: python-can's check passes everything)
        return None

    def shutdown(self) -> None:
        super().shutdown()

    def __del__(self) -> None:
        # a simulated controller holds no OS resource: nothing to warn about when it is
        # dropped without shutdown() (python-can's BusABC warns for real interfaces)
        self._is_shutdown = True
