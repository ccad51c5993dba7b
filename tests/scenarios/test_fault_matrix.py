"""The fault matrix: every fault kind has a built-in scenario of the same name, and each one
ends the way safety needs it to.

Two outcome classes (docs/scenarios.md says why for each kind):

- emergency stop: a fault the pod cannot ride out. The fault is declared, the vehicle
  commands the brakes, the pod stands still with the HV contactors open.
- degraded but completed: redundancy covers the fault. The run ends normally (``stopped`` at
  the planned stop point, contactors closed), nothing declared an emergency, and the fault
  was still noticed: the record carries a detection time from the node's health watch,
  the estimator's missed strips or the receivers' counter gaps (``evidence_t_s``).
- reported: a cell's state of health (an aged cell, a loosening tab). The power node's SOH
  report names the cell (``expect.soh_flags``, the record's ``evidence_t_s``), and the
  cell-fault detector never takes it for an internal short: no emergency, the run ends
  normally.

Each scenario runs once per session (``conftest.run_builtin``; the safety-chain tests share
the runs).
"""

from __future__ import annotations

import pytest

from harness.scenario import FAULT_KINDS, builtin_names, load_scenario

EMERGENCY_STOP = "emergency stop"
DEGRADED = "degraded but completed"
REPORTED = "reported"

#: the outcome safety needs for each fault kind (decided here, checked against the scenario
#: file's own expectations and against the run)
OUTCOME = {
    "cell_internal_short": EMERGENCY_STOP,
    "bq_crc_storm": EMERGENCY_STOP,
    "sensor_nack": DEGRADED,
    "sensor_stuck": DEGRADED,
    "sensor_dead": DEGRADED,
    "strip_missed": DEGRADED,
    "encoder_frame_errors": DEGRADED,
    "over_temperature": EMERGENCY_STOP,
    "pressure_loss": EMERGENCY_STOP,
    "heartbeat_loss": EMERGENCY_STOP,
    "node_hang": EMERGENCY_STOP,
    "can_babbler": EMERGENCY_STOP,
    "can_bus_off": EMERGENCY_STOP,
    "can_frame_loss": DEGRADED,
    "motor_controller_silent": EMERGENCY_STOP,
    "cell_aged": REPORTED,
    "tab_loosening": REPORTED,
}


def test_every_fault_kind_has_an_outcome_and_a_builtin_scenario() -> None:
    assert set(OUTCOME) == set(FAULT_KINDS)
    missing = sorted(set(FAULT_KINDS) - set(builtin_names()))
    assert not missing, f"fault kinds without a built-in scenario: {missing}"
    for kind in FAULT_KINDS:
        sc = load_scenario(kind)
        assert [f.kind for f in sc.faults] == [kind], kind
        assert sc.description.strip(), kind
        # the scenario file says the same as the matrix, and bounds its detection latency
        assert sc.expect.max_detection_latency_s is not None, kind
        assert sc.expect.standstill is True, kind
        if OUTCOME[kind] == REPORTED:
            assert sc.expect.emergency is False, kind
            assert sc.expect.soh_flags, kind
        else:
            assert sc.expect.emergency is (OUTCOME[kind] == EMERGENCY_STOP), kind
            assert sc.expect.contactors_open is (OUTCOME[kind] == EMERGENCY_STOP), kind
        # as short as shows the behaviour: CI runs every one of them
        assert sc.duration_s <= 40, kind


@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_fault_scenario_outcome(kind: str, builtin_run) -> None:
    run = builtin_run(kind)
    s = run.summary
    assert run.failed_expectations == [], run.failed_expectations
    (f,) = s["faults"]
    assert f["kind"] == kind
    sc = load_scenario(kind)
    # detected, within the scenario's bound, never before the injection
    assert f["detected_t_s"] is not None, f
    latency = f["detected_t_s"] - f["injected_t_s"]
    assert 0.0 <= latency <= sc.expect.max_detection_latency_s, f
    # the pod stands still at the end whatever the class (truth, not the firmware's belief)
    assert abs(s["final_speed_mps"]) <= 0.05
    if OUTCOME[kind] == REPORTED:
        assert f["evidence_t_s"] is not None
        flags = s["node_detail"]["power"]["soh"]["flags"]
        assert [fl["cell"] for fl in flags] == [int(f["target"].removeprefix("hv:"))]
        # never taken for a short
        assert s["emergency"]["triggered"] is False and s["final_state"] == "stopped"
    elif OUTCOME[kind] == EMERGENCY_STOP:
        assert s["emergency"]["triggered"] is True
        assert f["emergency_t_s"] is not None and f["brake_cmd_t_s"] is not None
        assert f["injected_t_s"] <= f["detected_t_s"] <= f["emergency_t_s"] \
            <= f["brake_cmd_t_s"]
        assert s["hv_contactor_closed"] is False
        states = [b for _t, _a, b, _w in s["node_detail"]["vehicle"]["transitions"]]
        assert "emergency_braking" in states
    else:
        assert s["emergency"]["triggered"] is False and f["emergency_t_s"] is None
        assert f["brake_cmd_t_s"] is None
        assert f["evidence_t_s"] == f["detected_t_s"]
        assert s["final_state"] == "stopped" and s["hv_contactor_closed"] is True
        assert s["track_end_margin_m"] >= 50
        assert s["estimation"]["max_position_error_m"] < 2.0


# what each scenario shows beyond its class ---------------------------------------------------

def test_sensor_nack_burst_is_counted_and_the_device_comes_back(builtin_run) -> None:
    s = builtin_run("sensor_nack").summary
    assert s["sensors"]["rear.bmp280"]["errors"] >= 1
    codes = [c for _t, dev, c in s["node_detail"]["rear"]["health_events"] if dev == "bmp280"]
    assert codes[0] != 0 and codes[-1] == 0  # degraded, then healthy again after the burst
    back_s = max(t for t, dev, c in s["node_detail"]["rear"]["health_events"]
                 if dev == "bmp280" and c == 0)
    assert back_s - s["faults"][0]["injected_t_s"] <= 0.5 + 1.1  # the burst + one re-check


def test_sensor_stuck_imu_is_set_aside(builtin_run) -> None:
    s = builtin_run("sensor_stuck").summary
    events = [e for e in s["node_detail"]["rear"]["health_events"] if e[1] == "bno055"]
    assert [c for _t, _d, c in events] == [2]  # suspect (stuck) from detection to the end
    assert s["estimation"]["position_rmse_m"] < 0.5


def test_encoder_frame_errors_counted_dropped_and_recovered(builtin_run) -> None:
    s = builtin_run("encoder_frame_errors").summary
    assert s["sensors"]["rear.encoder"]["errors"] >= 10
    events = s["node_detail"]["rear"]["health_events"]
    assert events[-1][1:] == ["encoder", 0]  # re-probed once the interference ended
    assert "encoder" in s["node_detail"]["nav"]["active_sources"]
    assert s["estimation"]["strips_missed"] == 0


def test_bq_crc_storm_counted_then_declared_without_a_false_cell_fault(builtin_run) -> None:
    s = builtin_run("bq_crc_storm").summary
    power = s["node_detail"]["power"]
    assert power["crc_errors"]["bq3"] > 0
    f = s["faults"][0]
    # the emergency comes at the BMS's tolerance for a silent monitor (1.5 s), no sooner
    assert 1.5 <= f["emergency_t_s"] - f["injected_t_s"] <= 1.8
    assert s["emergency"]["sender"] == "power"
    # the stale monitor's cells were kept out of the cell-fault detector
    assert {b["reason"] for b in s["bms"]["faults"]} == {"bms_crc_failure"}
    assert power["incoherent_cycles"] > 0


def test_can_frame_loss_is_noticed_in_the_counters(builtin_run) -> None:
    s = builtin_run("can_frame_loss").summary
    veh = s["node_detail"]["vehicle"]
    assert sum(veh["frames_missed"].values()) > 0
    assert veh["heartbeats_lost"] == []
    assert s["can"]["errors"] > 0  # the simulated bus dropped frames


def test_can_babbler_vehicle_brakes_alone_and_power_opens_the_contactors(builtin_run) -> None:
    s = builtin_run("can_babbler").summary
    assert s["can"]["bus_load_pct_max"] == pytest.approx(100.0)
    ebp = s["node_detail"]["vehicle"]["ebp"]
    # no pad feedback can arrive: the secondary brake path is added by the deadline
    assert ebp["secondary_reasons"] == ["brake_confirm_timeout"]
    assert ebp["t_secondary_s"] - ebp["t_brake_cmd_s"] == pytest.approx(0.3, abs=0.011)
    opened = [b for b in s["bms"]["faults"] if b["reason"] == "can_bus_fault"]
    assert opened and opened[0]["t_s"] - s["faults"][0]["injected_t_s"] <= 1.2
    assert set(s["node_detail"]["vehicle"]["heartbeats_lost"]) == {
        "nav", "front", "rear", "power", "mc"}


def test_strip_missed_skipped_not_aliased(builtin_run) -> None:
    s = builtin_run("strip_missed").summary
    assert s["estimation"]["strips_missed"] == 2
    assert s["estimation"]["position_rmse_m"] < 0.5


def test_sensor_dead_is_reported_not_hidden(builtin_run) -> None:
    s = builtin_run("sensor_dead").summary
    assert s["sensors"]["nav.bno055"]["stale"] > 0
    assert "imu1" not in s["node_detail"]["nav"]["active_sources"]
