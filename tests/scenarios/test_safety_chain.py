"""The safety chain end to end on the simulated pod (in-process ``SimRun``).

Nominal: accelerate, coast, brake, stop before the track end, no emergency. A lost heartbeat
and an emergency frame from the power node: emergency braking, then stopped with the HV
contactors open and the fault latched; latencies measured on the simulated clock. The runs
are shared with the fault matrix (``conftest.run_builtin``): each scenario runs once.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def nominal(builtin_run):
    return builtin_run("nominal")


@pytest.fixture(scope="module")
def heartbeat_loss(builtin_run):
    return builtin_run("heartbeat_loss")


@pytest.fixture(scope="module")
def power_emergency(builtin_run):
    return builtin_run("over_temperature")


@pytest.fixture(scope="module")
def cell_short(builtin_run):
    return builtin_run("cell_internal_short")


def _states(result) -> list[str]:
    return [b for _t, _a, b, _why in result.summary["node_detail"]["vehicle"]["transitions"]]


def test_nominal_run_accelerates_coasts_brakes_and_stops(nominal) -> None:
    s = nominal.summary
    assert nominal.failed_expectations == []
    assert _states(nominal) == ["safe", "ready", "accelerating", "coasting", "braking",
                                "stopped"]
    assert s["final_state"] == "stopped" and s["emergency"]["triggered"] is False
    assert 0 < s["stop_position_m"] < 1250 and s["track_end_margin_m"] >= 50
    assert s["max_speed_mps"] == pytest.approx(25.0, abs=1.0)
    assert s["hv_contactor_closed"] is True
    assert set(s["soc"]) == {"rmse_pct", "max_error_pct", "max_overestimate_pct",
                             "reported_weakest_rmse_pct",
                             "weakest_central_max_overestimate_pct"}
    assert 0 < s["soc"]["rmse_pct"] < 10 and s["soc"]["max_overestimate_pct"] <= 1.0
    assert set(s["bms"]) == {"faults", "balancing_cells_max", "min_cell_v", "max_cell_v",
                             "max_temp_c"} and s["bms"]["faults"] == []
    assert 3.0 < s["bms"]["min_cell_v"] < s["bms"]["max_cell_v"] < 3.5
    est = s["estimation"]
    assert est["strips_missed"] == 0 and est["strips_seen"] >= 35
    assert est["position_rmse_m"] < 0.5 and est["max_position_error_m"] < 2.0


def test_nominal_every_sensor_on_the_bus_and_fresh(nominal) -> None:
    s = nominal.summary
    assert set(s["sensors"]) >= {
        "nav.bno055", "front.bmp280", "front.tmp007", "front.ild1", "front.ild2", "front.ild3",
        "front.ild4", "rear.bno055", "rear.bmp280", "rear.hsc", "rear.sptw", "rear.strips",
        "rear.tachometer", "rear.encoder", "power.lm75a", "power.current", "power.bq1",
        "power.bq9", "power.bq_lv"}
    for name, h in s["sensors"].items():
        assert h["samples"] > 0, name
        assert h["stale"] == 0 and h["errors"] == 0, (name, h)


def test_nominal_frame_rates_match_the_dictionary(nominal) -> None:
    from bus.dictionary import MessageDictionary

    d = MessageDictionary()
    counts = nominal.frame_counts
    duration = nominal.summary["duration_s"]
    for m in d.db.messages:
        if not m.cycle_time or m.name.startswith("EMCY_"):
            continue
        expected = duration * 1000.0 / m.cycle_time
        assert counts[m.frame_id] == pytest.approx(expected, rel=0.1), m.name


@pytest.mark.parametrize("which", ["heartbeat_loss", "power_emergency", "cell_short"])
def test_fault_ends_in_emergency_braking_then_latched_with_contactors_open(
        which, request) -> None:
    result = request.getfixturevalue(which)
    s = result.summary
    assert result.failed_expectations == []
    states = _states(result)
    assert "emergency_braking" in states and states[-1] == "fault_latched"
    assert s["final_state"] == "fault_latched" and s["hv_contactor_closed"] is False
    ebp = s["node_detail"]["vehicle"]["ebp"]
    assert ebp["t_contactors_open_s"] is not None and ebp["t_confirmed_s"] is not None
    f = s["faults"][0]
    assert f["detected_t_s"] is not None and f["brake_cmd_t_s"] is not None
    assert f["injected_t_s"] <= f["detected_t_s"] <= f["brake_cmd_t_s"]


def test_heartbeat_loss_latencies(heartbeat_loss) -> None:
    s = heartbeat_loss.summary
    f = s["faults"][0]
    assert s["emergency"]["reason"] == "heartbeat_lost" and s["emergency"]["sender"] == "vehicle"
    # the last beat left at or before the injection; the timeout is 200 ms after it
    assert 0.1 <= f["detected_t_s"] - f["injected_t_s"] <= 0.31
    # detected by the vehicle itself: the brake command is issued in the same tick
    assert f["brake_cmd_t_s"] - f["detected_t_s"] < 0.011


def test_power_emergency_frame_reaches_the_vehicle(power_emergency) -> None:
    s = power_emergency.summary
    f = s["faults"][0]
    assert s["emergency"]["reason"] == "over_temperature"
    assert s["emergency"]["sender"] == "power" and f["detected_by"] == "power"
    # the power node's frame crosses the bus (arbitration + frame time) and is acted on at
    # the vehicle's next tick
    lat = f["brake_cmd_t_s"] - f["detected_t_s"]
    assert 0.0 < lat <= 0.011


def test_internal_short_names_the_cell(cell_short) -> None:
    s = cell_short.summary
    assert s["emergency"]["reason"] == "cell_internal_short"
    assert s["emergency"]["sender"] == "power"
    faults = s["bms"]["faults"]
    assert faults and all(f["detail"] == 40 for f in faults)  # the shorted cell, 0-based
    assert s["node_detail"]["power"]["flagged_cell"] == 40
