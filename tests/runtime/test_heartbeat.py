from firmware.runtime.heartbeat import HeartbeatMonitor

MS = 1_000_000


def test_loss_after_timeout_names_the_node_once() -> None:
    hb = HeartbeatMonitor(("a", "b"), timeout_ns=200 * MS, boot_grace_ns=1000 * MS)
    for k in range(10):
        hb.beat("a", k, 1, 0, k * 100 * MS)
        hb.beat("b", k, 1, 0, k * 100 * MS)
    assert hb.check(900 * MS) == [] and hb.all_alive(900 * MS)
    hb.beat("a", 10, 1, 0, 1000 * MS)
    assert hb.check(1100 * MS) == [] and hb.check(1101 * MS) == ["b"]
    assert hb.check(1200 * MS) == []  # reported once
    assert not hb.all_alive(1200 * MS)
    hb.beat("b", 11, 1, 0, 1250 * MS)
    assert hb.lost() == [] or hb.lost() == ["a"]


def test_never_heard_is_lost_after_boot_grace() -> None:
    hb = HeartbeatMonitor(("a",), boot_grace_ns=1000 * MS)
    assert hb.check(999 * MS) == [] and hb.check(1001 * MS) == ["a"]


def test_counter_jumps_counted() -> None:
    hb = HeartbeatMonitor(("a",))
    hb.beat("a", 1, 0, 0, 0)
    hb.beat("a", 3, 0, 0, 1)
    hb.beat("a", 4, 0, 0, 2)
    assert hb.state["a"].counter_jumps == 1
