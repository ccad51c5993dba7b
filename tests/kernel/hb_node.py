"""One firmware node in its own process, for the kernel test's heartbeat exchange.

The node is the runtime's own ``Node`` (heartbeat task at 10 Hz with a rolling counter, the
DBC's ``HB_<NODE>`` frame, kernel receive filters built from its subscriptions) with a
``HeartbeatMonitor`` on its peer, scheduled by the runtime's ``Scheduler`` on the board
clock (``MonotonicClock``) and talking through ``LinuxCanBus`` on a SocketCAN interface.
It runs for ``--seconds`` of wall time. It prints ``heard <peer>`` (flushed) when the
peer's first heartbeat arrives, so a test can act once both are up, and at the end one JSON
line: what it sent, what it heard of its peer, when it lost and found the peer again, and
the bus's counters.

    python tests/kernel/hb_node.py --name nav --peer vehicle --channel vcan0 --seconds 3
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from typing import Any

from bus.dictionary import MessageDictionary
from firmware.runtime.heartbeat import HeartbeatMonitor
from firmware.runtime.node import Node, NodeContext, Task
from firmware.runtime.scheduler import Scheduler
from hal.linux.can import CanRestartPolicy, LinuxCanBus
from hal.linux.clock import MonotonicClock


class HeartbeatNode(Node):
    tick_hz = 100

    def __init__(self, ctx: NodeContext, peer: str, timeout_ns: int,
                 boot_grace_ns: int) -> None:
        super().__init__(ctx)
        self.heartbeat_message = f"HB_{ctx.name.upper()}"
        self.peer = peer
        self.hb = HeartbeatMonitor((peer,), timeout_ns=timeout_ns,
                                   boot_grace_ns=boot_grace_ns, start_ns=ctx.clock.now_ns())
        self.heard = 0
        self.first_heard_s: float | None = None
        self.max_gap_ns = 0
        self._last_rx_ns: int | None = None
        self.counters: list[int] = []
        self.events: list[tuple[float, str]] = []
        self._t0 = ctx.clock.now_ns()
        self.subscribe(f"HB_{peer.upper()}", self._on_heartbeat)

    def _on_heartbeat(self, sig: dict[str, Any], t_ns: int) -> None:
        was_lost = self.hb.state[self.peer].lost
        self.hb.beat(self.peer, int(sig["counter"]), int(sig["state"]), int(sig["health"]),
                     t_ns)
        self.heard += 1
        self.counters.append(int(sig["counter"]))
        if self._last_rx_ns is not None:
            self.max_gap_ns = max(self.max_gap_ns, t_ns - self._last_rx_ns)
        self._last_rx_ns = t_ns
        if self.first_heard_s is None:
            self.first_heard_s = round((t_ns - self._t0) / 1e9, 3)
            print(f"heard {self.peer}", flush=True)
        if was_lost:
            self.events.append((round((t_ns - self._t0) / 1e9, 3), "heard again"))

    def rate_table(self) -> list[Task]:
        return [Task("supervise", 100, 200, self._supervise, "logic")]

    def _supervise(self, t_ns: int) -> None:
        for peer in self.hb.check(t_ns):
            self.events.append((round((t_ns - self._t0) / 1e9, 3), f"lost {peer}"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--name", required=True)
    ap.add_argument("--peer", required=True)
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--timeout-ms", type=float, default=200.0,
                    help="heartbeat timeout (the vehicle node's default is 200 ms)")
    ap.add_argument("--boot-grace-ms", type=float, default=1000.0,
                    help="how long the peer may take to be heard first")
    ap.add_argument("--restart", action="store_true",
                    help="restart the interface after bus-off (CanRestartPolicy)")
    ap.add_argument("--restart-grace-ms", type=float, default=300.0,
                    help="the restart policy's wait after bus-off")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr,
                        format=f"%(levelname)s {args.name}: %(message)s")
    bus = LinuxCanBus.open(args.channel, interface="socketcan", restart=False)
    if args.restart:
        grace_ns = int(args.restart_grace_ms * 1e6)
        bus.restart_policy = CanRestartPolicy(args.channel, grace_ns=grace_ns,
                                              min_interval_ns=grace_ns)
    clock = MonotonicClock()
    ctx = NodeContext(name=args.name, clock=clock, can_bus=bus,
                      dictionary=MessageDictionary(), log=logging.getLogger(args.name))
    node = HeartbeatNode(ctx, args.peer, int(args.timeout_ms * 1e6),
                         int(args.boot_grace_ms * 1e6))
    node.setup()
    sched = Scheduler(clock, [node], cost_ns=time.perf_counter_ns)
    t_end = sched.t0_ns + int(args.seconds * 1e9)
    try:
        sched.run_until(t_end)
    finally:
        bus.shutdown()
    peer = node.hb.state[args.peer]
    print(json.dumps({
        "name": args.name, "tx_frames": node.tx_frames,
        "tx_errors": node.tx_errors, "heard": node.heard, "counters": node.counters,
        "first_heard_s": node.first_heard_s, "max_gap_ms": round(node.max_gap_ns / 1e6, 1),
        "counter_jumps": peer.counter_jumps, "lost_now": peer.lost, "events": node.events,
        "rx_accepted": node.rx.accepted, "rx_filtered": node.rx.filtered,
        "rx_dropped": dict(node.rx.dropped), "overruns": node.stats.overruns,
        "bus": bus.as_summary()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
