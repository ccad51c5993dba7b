"""The harness's modules import each other one way only (no cycle, lazy and
``TYPE_CHECKING`` imports included), and it reads the nodes through their declared topics,
not their attributes."""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]


def cycles(graph: grimp.ImportGraph, package: str) -> list[tuple[tuple[str, ...], ...]]:
    """Every pair of ``package``'s modules that reach each other: (chain a->b, chain b->a)."""
    mods = sorted(m for m in graph.modules if m == package or m.startswith(package + "."))
    out = []
    for a, b in itertools.combinations(mods, 2):
        there = graph.find_shortest_chain(importer=a, imported=b)
        if there is None:
            continue
        back = graph.find_shortest_chain(importer=b, imported=a)
        if back is not None:
            out.append((there, back))
    return out


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph("harness")


def test_no_two_harness_modules_import_each_other(graph: grimp.ImportGraph) -> None:
    found = cycles(graph, "harness")
    assert not found, "import cycles in harness:\n" + "\n".join(
        f"  {' -> '.join(a)}  and back  {' -> '.join(b)}" for a, b in found)


def test_the_cycle_check_finds_a_cycle(graph: grimp.ImportGraph) -> None:
    """The check itself: an import of ``harness.run`` back from ``harness.types`` (where
    ``run`` imports ``types``) is reported."""
    assert graph.chain_exists(importer="harness.run", imported="harness.types")
    graph.add_import(importer="harness.types", imported="harness.run")
    found = cycles(graph, "harness")
    graph.remove_import(importer="harness.types", imported="harness.run")
    assert any({a[0], a[-1]} == {"harness.run", "harness.types"} for a, _b in found)


def test_shared_vocabulary_lives_in_types(graph: grimp.ImportGraph) -> None:
    """The errors, the run plan and the run result are in ``harness.types``; it imports no
    module that runs, reports or writes a run."""
    import harness.types as t

    for name in ("InputError", "InternalError", "RunPlan", "RunResult"):
        assert getattr(t, name).__module__ == "harness.types"
    reached = graph.find_upstream_modules("harness.types")  # what it imports
    assert not reached & {"harness.run", "harness.hybrid", "harness.sweep", "harness.rundir",
                          "harness.report", "harness.cli", "harness.faults"}


def _duck_typing(path: Path) -> list[str]:
    """``getattr(x, ...)``/``hasattr(x, ...)`` calls whose first argument names a node."""
    hits = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in ("getattr", "hasattr") and node.args:
            src = ast.unparse(node.args[0])
            if "topics.get(" in src:
                continue  # a field of a topic value: a declared type (or a device sample)
            if any(w in src for w in ("node", "nav", "veh", "power", "front", "rear", "ours",
                                      "detector")):
                hits.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
    return hits


def test_telemetry_summary_and_hybrid_read_no_node_attributes_by_name() -> None:
    hits = [h for f in ("telemetry.py", "summary.py", "hybrid.py")
            for h in _duck_typing(ROOT / "harness" / f)]
    assert not hits, "node internals read by name:\n" + "\n".join(hits)


# ------------------------------------------------------------------ the declared topics


def _pose(x_m: float = 1.0) -> object:
    from firmware.nav.types import PoseEstimate

    return PoseEstimate(0, x_m, 0.0, 0.0, 0.0, 0.0, 0, 0, False, None, frozenset())


def test_a_checked_blackboard_refuses_a_wrong_type_or_an_undeclared_name() -> None:
    from firmware.runtime.topic_types import PowerStatus, TopicTypeError
    from firmware.runtime.topics import Topics

    t = Topics(check=True)
    t.publish("nav.pose", _pose(), 1)
    t.publish("bno055", object(), 1)  # a device sample: its driver's own type
    with pytest.raises(TopicTypeError, match="vehicle.state.*PoseEstimate"):
        t.publish("vehicle.state", _pose(), 2)
    with pytest.raises(TopicTypeError, match="nav.psoe"):
        t.publish("nav.psoe", _pose(), 2)
    with pytest.raises(TopicTypeError, match="power.status"):
        t.publish("power.status", {"contactor_cmd": True, "fault_bits": 0}, 2)
    t.publish("power.status", PowerStatus(True, 0), 2)
    Topics().publish("vehicle.state", _pose(), 2)  # unchecked: the firmware's own choice


def test_a_log_topic_gives_every_value_once_and_says_when_some_were_lost() -> None:
    import numpy as np

    from firmware.runtime.topic_types import TOPICS, IccUpdate
    from firmware.runtime.topics import Topics

    t = Topics(check=True)

    def upd(k: int) -> IccUpdate:
        return IccUpdate(k, np.zeros(3), np.ones(3, dtype=bool), 0.5)

    t.append("power.icc", upd(1), 1)
    t.append("power.icc", upd(2), 1)  # two updates between two reads
    got, n = t.log_since("power.icc", 0)
    assert [u.t_ns for u, _t in got] == [1, 2] and n == 2
    assert t.get("power.icc").t_ns == 2  # the newest is the topic's value too
    assert t.log_since("power.icc", n) == ([], 2)
    keep = TOPICS["power.icc"].keep
    for k in range(keep + 1):
        t.append("power.icc", upd(10 + k), 2)
    with pytest.raises(OverflowError, match="power.icc"):
        t.log_since("power.icc", n)
    with pytest.raises(KeyError, match="nav.pose"):
        t.append("nav.pose", _pose(), 3)  # not a log topic


def test_the_feed_ships_what_changed_and_replays_it_into_a_mirror() -> None:
    from firmware.runtime.topic_types import TOPICS, StripUsed
    from firmware.runtime.topics import TopicFeed, Topics

    src, mirror = Topics(check=True), Topics(check=True)
    feed = TopicFeed(src, TOPICS)
    p = _pose(5.0)
    src.publish("nav.pose", p, 10)
    src.publish("bq1", object(), 10)  # not declared: not shipped
    src.append("nav.strip_used", StripUsed(7, 0), 10)
    src.append("nav.strip_used", StripUsed(9, 1), 10)
    items = feed.take()
    assert [(n, logged) for n, _v, _t, logged in items] == [
        ("nav.pose", False), ("nav.strip_used", True), ("nav.strip_used", True)]
    assert feed.take() == []  # nothing new
    TopicFeed.apply(mirror, items)
    assert mirror.get("nav.pose") is p and mirror.stamp("nav.pose") == 10
    assert [u.strip_index for u, _t in mirror.log_since("nav.strip_used", 0)[0]] == [0, 1]
    assert "bq1" not in mirror


def test_a_sim_run_publishes_every_declared_topic_with_checks_on() -> None:
    """The nodes publish what the harness reads, each value of its declared type (a wrong
    one would crash the node: ``no_node_crash``)."""
    from firmware.runtime.topic_types import TOPICS
    from harness.run import SimRun
    from harness.scenario import load_scenario

    sc = load_scenario("short_run").model_copy(update={"duration_s": 3.0})
    sim = SimRun(sc)
    result = sim.run()
    assert result.run_summary.crashed == {}
    published = {name for n in sim.asm.nodes for name in n.topics.names()}
    assert all(n.topics.check for n in sim.asm.nodes)
    missing = set(TOPICS) - published - {"nav.strip_used"}  # no strip in 3 s
    assert not missing
    icc = sim.asm.nodes[[n.name for n in sim.asm.nodes].index("power")].topics
    assert len(result.telemetry.icc_t_s) == icc.appended("power.icc") > 0
