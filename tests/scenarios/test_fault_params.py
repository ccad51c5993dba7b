"""Fault preparation: a bad target or parameter is refused before the run (a typed error the
CLI turns into exit 2), and a fault with ``duration_s`` goes away when its time is up."""

from __future__ import annotations

import pytest

from boards.loader import build_sim
from harness.cli import main
from harness.scenario import FAULT_KINDS, load_scenario
from sim_backend.faults import FaultTargetError, prepare


@pytest.fixture()
def asm():
    return build_sim(1)


@pytest.mark.parametrize("kind, target, params, needle", [
    ("bq_crc_storm", "power.bq3", {"probability": 2}, "probability"),
    ("bq_crc_storm", "rear.bmp280", {}, "not a BQ769x0"),
    ("bq_crc_storm", "power.bq3", {"duration_s": 0}, "duration_s"),
    ("sensor_stuck", "power.hv_contactor", {}, "freeze"),
    ("sensor_nack", "rear.toaster", {}, "no such device"),
    ("sensor_nack", "rear.bmp280", {"duration_s": -1}, "duration_s"),
    ("sensor_nack", "rear.bmp280", {"duration_s": "long"}, "duration_s"),
    ("encoder_frame_errors", "rear.bno055", {}, "not an SSI encoder"),
    ("encoder_frame_errors", "rear.encoder", {"count": 0}, "count"),
    ("strip_missed", "rear.encoder", {}, "strip sensors"),
    ("can_frame_loss", "can1", {}, "can0"),
    ("can_frame_loss", "can0", {"probability": -0.1}, "probability"),
    ("can_babbler", "can0", {"id": 0x800}, "0..0x7FF"),
    ("can_bus_off", "toaster", {}, "no such CAN node"),
    ("cell_internal_short", "hv:999", {}, "cell index"),
    ("cell_internal_short", "hv:1", {"resistance_ohm": [1]}, "resistance_ohm"),
    ("motor_controller_silent", "inverter", {}, "use mc"),
])
def test_bad_fault_is_refused_before_the_run(asm, kind, target, params, needle) -> None:
    assert kind in FAULT_KINDS
    with pytest.raises(FaultTargetError, match=needle):
        prepare(asm.sim, kind, target, params)


def _run_to(asm, t_s: float) -> None:
    asm.clock.sleep_until(int(round(t_s * 1e9)))


def test_windowed_faults_end_on_time(asm) -> None:
    sim = asm.sim
    bmp, bq, enc = sim.models["rear.bmp280"], sim.models["power.bq3"], sim.models["rear.encoder"]
    actions = [prepare(sim, "sensor_nack", "rear.bmp280", {"duration_s": 0.2}),
               prepare(sim, "bq_crc_storm", "power.bq3", {"probability": 0.7,
                                                           "duration_s": 0.2}),
               prepare(sim, "encoder_frame_errors", "rear.encoder", {"duration_s": 0.2}),
               prepare(sim, "can_frame_loss", "can0", {"probability": 0.5, "duration_s": 0.2})]
    _run_to(asm, 0.1)
    for a in actions:
        a()
    _run_to(asm, 0.25)
    assert bmp.faults.nack and bq.crc_storm_p == 0.7 and sim.can.frame_loss_p == 0.5
    assert enc.faults.corrupt_next_reads >= 1  # every frame read meanwhile is corrupted
    _run_to(asm, 0.35)
    assert not bmp.faults.nack and bq.crc_storm_p == 0.0 and sim.can.frame_loss_p == 0.0
    assert enc.faults.corrupt_next_reads == 0


def test_list_scenarios_shows_every_fault_kind_with_its_description(capsys) -> None:
    assert main(["--list-scenarios"]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines() if ln.strip()}
    for kind in (*FAULT_KINDS, "nominal"):
        sc = load_scenario(kind)
        # the first sentence, shortened at a word to fit a terminal line
        words = sc.description.strip().split(". ")[0].split()[:8]
        assert kind in lines and " ".join(words) in lines[kind], kind
        assert f"{sc.duration_s:.0f} s" in lines[kind] and len(lines[kind]) <= 130, kind


def test_bad_fault_param_is_exit_2_without_a_run_directory(tmp_path, capsys) -> None:
    sc = tmp_path / "storm.yaml"
    sc.write_text("name: storm\nduration_s: 1\nfaults:\n"
                  "  - {at_s: 0.5, kind: bq_crc_storm, target: power.bq3, "
                  "params: {probability: 1.5}}\n")
    out = tmp_path / "never"
    assert main(["--scenario", str(sc), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "params.probability: Input should be less than or equal to 1 (value 1.5)" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()
