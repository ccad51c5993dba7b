"""Built-in fault scenarios: each meets its own expectations (emergency stop where safety needs
one, a completed run where redundancy covers the fault). The nominal, heartbeat-loss,
over-temperature and internal-short scenarios are covered in test_safety_chain.py."""

from __future__ import annotations

import pytest

from firmware.cli.run import SimRun
from firmware.scenario import load_scenario

EMERGENCY_STOP = ["motor_controller_silent", "node_hang", "can_bus_off", "pressure_loss"]
DEGRADED_BUT_COMPLETED = ["sensor_dead", "strip_missed"]


@pytest.mark.parametrize("name", EMERGENCY_STOP + DEGRADED_BUT_COMPLETED)
def test_builtin_fault_scenario_meets_its_expectations(name: str) -> None:
    sc = load_scenario(name)
    result = SimRun(sc).run()
    s = result.summary
    assert result.failed_expectations == []
    f = s["faults"][0]
    if name in EMERGENCY_STOP:
        assert s["final_state"] == "fault_latched" and s["emergency"]["triggered"]
        assert f["detected_t_s"] is not None and f["detected_t_s"] >= f["injected_t_s"]
        assert f["brake_cmd_t_s"] is not None
    else:
        assert s["final_state"] == "stopped" and not s["emergency"]["triggered"]
        assert s["estimation"]["max_position_error_m"] < 2.0
    if name == "strip_missed":
        # skipped, never aliased to the neighbouring strip
        assert s["estimation"]["strips_missed"] == 2
        assert s["estimation"]["position_rmse_m"] < 0.5
    if name == "sensor_dead":
        assert s["sensors"]["nav.bno055"]["stale"] > 0  # the dead IMU is reported, not hidden
