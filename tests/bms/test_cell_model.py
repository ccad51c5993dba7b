"""The firmware's own cell models: frozen from the characterisation procedure, which must
still give them, and no copy of the plant's."""

from __future__ import annotations

import numpy as np
import pytest

from bench.cell_characterisation import (
    PLANT_HV,
    LabChannel,
    PlantCell,
    _pool_adjacent_violators,
    characterise,
    characterise_plant,
)
from firmware.bms.cell_model import HV_CELL, LV_CELL
from firmware.bms.ocv_lfp import LFP_OCV_POINTS
from sim_backend.battery import LFP_OCV_TABLE, BatteryPack, CellParams, CellSpread, OcvTable
from sim_backend.battery import LV_CELL as PLANT_LV_CELL

KEYS = ("capacity_ah", "r0_ohm", "r1_ohm", "tau1_s", "r2_ohm", "tau2_s")
#: how far the frozen numbers may sit from what the procedure gives today (relative):
#: the procedure is seeded, so only a change of it (or of the plant) moves them
TOL_REL = {"capacity_ah": 1e-3, "r0_ohm": 5e-3, "r1_ohm": 1e-2, "tau1_s": 1e-2,
           "r2_ohm": 1e-2, "tau2_s": 1e-2}


@pytest.mark.parametrize("kind, frozen", [("hv", HV_CELL), ("lv", LV_CELL)])
def test_frozen_cell_model_is_what_the_procedure_gives(kind: str, frozen) -> None:
    fit = characterise_plant(kind)
    for k in KEYS:
        assert getattr(frozen, k) == pytest.approx(getattr(fit, k), rel=TOL_REL[k]), k
    assert len(frozen.ocv_points) == len(fit.ocv_points)
    got = np.array(fit.ocv_points)
    want = np.array(frozen.ocv_points)
    np.testing.assert_allclose(want[:, 0], got[:, 0], atol=1e-3)
    np.testing.assert_allclose(want[:, 1], got[:, 1], atol=3e-4)
    assert "bench/cell_characterisation.py" in frozen.source


def test_the_firmware_carries_no_copy_of_the_plant() -> None:
    """The table and the figures are measured, not the simulation's own."""
    assert tuple(LFP_OCV_POINTS) == HV_CELL.ocv_points
    assert tuple(LFP_OCV_POINTS) != tuple(LFP_OCV_TABLE)
    assert not set(LFP_OCV_POINTS) & set(LFP_OCV_TABLE)
    plant = CellParams()
    assert all(getattr(HV_CELL, k) != getattr(plant, k) for k in KEYS)
    assert all(getattr(LV_CELL, k) != getattr(PLANT_LV_CELL, k) for k in KEYS)
    # ... yet close to the truth they were measured on (the plant's table at the test's SOCs)
    soc = np.array([p[0] for p in HV_CELL.ocv_points])
    v = np.array([p[1] for p in HV_CELL.ocv_points])
    inner = (soc > 0.05) & (soc < 0.97)
    assert np.max(np.abs(OcvTable().ocv_v(soc[inner]) - v[inner])) < 2e-3


def test_the_procedure_recovers_a_known_cell() -> None:
    """A cell unlike the plant's nominal (no production spread): the fit finds it."""
    truth = CellParams(capacity_ah=31.0, r0_ohm=2.2e-3, r1_ohm=1.1e-3, tau1_s=9.0,
                       r2_ohm=0.6e-3, tau2_s=150.0)
    spread = CellSpread(capacity_rel=0, resistance_rel=0, tau_rel=0, soc_abs=0)
    pack = BatteryPack(1, np.random.default_rng(5), cell=truth, spread=spread, initial_soc=0.4)
    fit = characterise(PlantCell(pack), PLANT_HV, LabChannel(), np.random.default_rng(6),
                       quick=True)
    assert fit.capacity_ah == pytest.approx(31.0, rel=0.01)
    assert fit.r0_ohm == pytest.approx(2.2e-3, rel=0.02)
    assert fit.r1_ohm == pytest.approx(1.1e-3, rel=0.05)
    assert fit.tau1_s == pytest.approx(9.0, rel=0.1)
    assert fit.r2_ohm == pytest.approx(0.6e-3, rel=0.1)
    assert fit.tau2_s == pytest.approx(150.0, rel=0.15)


def test_pool_adjacent_violators_is_monotone_and_keeps_the_mean() -> None:
    y = np.array([1.0, 3.0, 2.0, 2.0, 5.0, 4.0])
    out = _pool_adjacent_violators(y)
    assert np.all(np.diff(out) >= 0) and out.mean() == pytest.approx(y.mean())
    np.testing.assert_allclose(out, [1.0, 7 / 3, 7 / 3, 7 / 3, 4.5, 4.5])
