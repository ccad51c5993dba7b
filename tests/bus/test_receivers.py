"""The DBC's receivers are the subscribers: every node (or simulated peer) the DBC names as a
receiver of a message subscribes to it, and every subscription is declared in the DBC.

The simulated pod is built as a run builds it (``boards.loader.build_sim``), each node set
up, and its subscriptions (``Node.subscriptions``) read; the simulated peers on the wire
(motor controller ``mc``, base station ``base``) declare theirs on their ``PeerPort``.
"""

from __future__ import annotations

import pytest

from boards.loader import build_sim
from bus.dictionary import MessageDictionary
from sim_backend.peers.port import PeerPort


def _subscriptions() -> tuple[MessageDictionary, dict[str, frozenset[str]]]:
    asm = build_sim(seed=1)
    subs: dict[str, frozenset[str]] = {}
    for node in asm.nodes:
        node.setup()
        subs[node.name] = node.subscriptions
    for part in asm.sim.world.parts.values():
        port = getattr(part, "port", None)
        if isinstance(port, PeerPort):
            subs[port.node_name] = port.subscriptions
    return asm.nodes[0].dict, subs


DICT, SUBS = _subscriptions()


def test_the_pod_and_its_peers_are_all_seen() -> None:
    assert set(SUBS) == {"nav", "front", "rear", "vehicle", "power", "mc", "base"}
    # every CAN node of the DBC is a node or a peer of the simulated pod
    assert {n.name for n in DICT.db.nodes} == set(SUBS)


@pytest.mark.parametrize("name", sorted(DICT.by_name))
def test_declared_receivers_are_the_subscribers(name: str) -> None:
    declared = set(DICT.message(name).receivers)
    subscribed = {node for node, names in SUBS.items() if name in names}
    assert declared - subscribed == set(), f"{name}: DBC receivers that do not subscribe"
    assert subscribed - declared == set(), f"{name}: subscribers the DBC does not declare"


def test_no_message_lists_its_sender_as_a_receiver() -> None:
    for name, m in DICT.by_name.items():
        assert not set(m.senders) & set(m.receivers), name
