"""Heartbeat supervision: every node's heartbeat at 10 Hz; one missing past its timeout is a
fault naming the node."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class PeerState:
    last_ns: int | None = None
    last_counter: int | None = None
    counter_jumps: int = 0
    state: int = 0
    health: int = 0
    lost: bool = False


@dataclass
class HeartbeatMonitor:
    """Tracks heartbeats of ``peers``.

    ``timeout_ns`` applies after a peer was first heard; a peer never heard by
    ``boot_grace_ns`` after start is lost too (a node that never came up).
    """

    peers: tuple[str, ...]
    timeout_ns: int = 200_000_000
    boot_grace_ns: int = 1_000_000_000
    start_ns: int = 0
    state: dict[str, PeerState] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.state = {p: PeerState() for p in self.peers}

    def beat(self, peer: str, counter: int, node_state: int, health: int, t_ns: int) -> None:
        s = self.state[peer]
        if s.last_counter is not None and counter != (s.last_counter + 1) & 0xFF:
            s.counter_jumps += 1
        s.last_counter, s.last_ns, s.state, s.health = counter, t_ns, node_state, health
        s.lost = False

    def check(self, t_ns: int) -> list[str]:
        """Peers newly lost at ``t_ns`` (each reported once until heard again)."""
        newly = []
        for peer, s in self.state.items():
            if s.lost:
                continue
            if s.last_ns is None:
                late = t_ns - self.start_ns > self.boot_grace_ns
            else:
                late = t_ns - s.last_ns > self.timeout_ns
            if late:
                s.lost = True
                newly.append(peer)
        return newly

    def all_alive(self, t_ns: int) -> bool:
        return all(s.last_ns is not None and not s.lost and t_ns - s.last_ns <= self.timeout_ns
                   for s in self.state.values())

    def lost(self) -> list[str]:
        return [p for p, s in self.state.items() if s.lost]
