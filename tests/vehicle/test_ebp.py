"""Emergency braking protocol steps, on injected time."""

from __future__ import annotations

from firmware.vehicle.ebp import EbpConfig, EmergencyBrakingProtocol, Phase

MS = 1_000_000


class Act:
    def __init__(self) -> None:
        self.log: list[tuple[str, str, int]] = []

    def cut_propulsion(self, t_ns: int) -> None:
        self.log.append(("cut", "", t_ns))

    def apply_brakes(self, path: str, t_ns: int) -> None:
        self.log.append(("brake", path, t_ns))

    def open_contactors(self, t_ns: int) -> None:
        self.log.append(("open", "", t_ns))


def test_nominal_protocol_order() -> None:
    act = Act()
    ebp = EmergencyBrakingProtocol(act, EbpConfig())
    assert ebp.trigger(1000 * MS, "heartbeat_lost", "vehicle", 2)
    assert act.log[:2] == [("cut", "", 1000 * MS), ("brake", "primary", 1000 * MS)]
    released = [40.0] * 4
    ebp.step(1010 * MS, released, 30.0, True)
    assert ebp.phase is Phase.CONFIRMING
    ebp.step(1100 * MS, [15.0, 15.0, 15.0, 40.0], 29.0, True)
    assert ebp.phase is Phase.WAIT_STANDSTILL and ebp.record.t_confirmed_ns == 1100 * MS
    t = 1100 * MS
    while t < 5000 * MS:
        t += 10 * MS
        ebp.step(t, [15.0] * 4, max(0.0, 29.0 - (t - 1100 * MS) * 1e-9 * 12), True)
        if ebp.phase is Phase.OPENING_CONTACTORS:
            break
    assert ebp.phase is Phase.OPENING_CONTACTORS
    assert act.log[-1][0] == "open"
    ebp.step(t + 10 * MS, [15.0] * 4, 0.0, True)
    assert ebp.phase is Phase.OPENING_CONTACTORS  # waits for the power node's report
    ebp.step(t + 20 * MS, [15.0] * 4, 0.0, False)
    assert ebp.phase is Phase.LATCHED


def test_no_pad_travel_switches_to_the_second_path_with_its_own_reason() -> None:
    act = Act()
    ebp = EmergencyBrakingProtocol(act, EbpConfig(confirm_deadline_ns=300 * MS))
    ebp.trigger(0, "cell_internal_short", "power", 17)
    ebp.step(299 * MS, [40.0] * 4, 30.0, True)
    assert ebp.phase is Phase.CONFIRMING
    ebp.step(300 * MS, [40.0] * 4, 30.0, True)
    assert ebp.phase is Phase.SECONDARY
    assert ("brake", "both", 300 * MS) in act.log
    assert ebp.record.secondary_reasons == ["brake_confirm_timeout"]
    assert ebp.record.reason == "cell_internal_short" and ebp.record.detail == 17


def test_later_triggers_recorded_first_reason_kept() -> None:
    act = Act()
    ebp = EmergencyBrakingProtocol(act)
    ebp.trigger(0, "a", "x")
    assert not ebp.trigger(5, "b", "y")
    assert ebp.record.reason == "a" and ebp.later_triggers == [(5, "b", "y", 0)]


def test_clear_only_when_latched_and_still() -> None:
    act = Act()
    ebp = EmergencyBrakingProtocol(act)
    ebp.trigger(0, "a", "x")
    assert not ebp.clear(1, 0.0)
    ebp.phase = Phase.LATCHED
    assert not ebp.clear(2, 3.0)
    assert ebp.clear(3, 0.0) and not ebp.active
