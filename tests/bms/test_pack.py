"""Battery pack model (simulation truth): bookkeeping, faults, determinism."""

import numpy as np
import pytest

from sim_backend.battery import LFP_OCV_TABLE, BatteryPack, CellParams, CellSpread, OcvTable


def _profile(n: int, dt_s: float) -> np.ndarray:
    t = np.arange(n) * dt_s
    return 120.0 * np.sin(2 * np.pi * t / 40.0) + 60.0 * (np.sin(2 * np.pi * t / 7.0) > 0.5)


def test_ocv_table_is_monotone_and_passes_through_the_points():
    ocv = OcvTable()
    s = np.linspace(0.0, 1.0, 20001)
    v = ocv.ocv_v(s)
    assert np.all(np.diff(v) >= 0.0)
    pts = np.array(LFP_OCV_TABLE)
    np.testing.assert_allclose(ocv.ocv_v(pts[:, 0]), pts[:, 1], atol=1e-12)
    # the derivative is the derivative
    mid = s[:-1] + 0.5 * (s[1] - s[0])
    np.testing.assert_allclose(np.diff(v) / (s[1] - s[0]), ocv.slope_v_per_unit(mid), atol=1e-4)
    # plateau included: 45..55 % moves only a few mV
    assert ocv.ocv_v(0.55) - ocv.ocv_v(0.45) < 0.005


def test_coulomb_counting_matches_soc_change():
    pack = BatteryPack(12, np.random.default_rng(3), initial_soc=0.8)
    soc0 = pack.true_soc()
    dt = 0.1
    prof = _profile(3000, dt)
    for i_a in prof:
        pack.step(dt, float(i_a))
    ah = float(np.sum(prof)) * dt / 3600.0
    np.testing.assert_allclose(pack.charge_out_ah, ah, rtol=1e-12)
    np.testing.assert_allclose((soc0 - pack.true_soc()) * pack.capacity_ah, ah, rtol=1e-9)


def test_energy_bookkeeping_closes():
    pack = BatteryPack(6, np.random.default_rng(4), initial_soc=0.7)
    dt = 0.005
    for i_a in _profile(20000, dt):
        pack.step(dt, float(i_a))
    chem = pack.chemical_energy_j
    out = pack.terminal_energy_j + pack.heat_j + pack.stored_rc_energy_j()
    # first-order bookkeeping with the start-of-step operating point: O(dt) residue
    np.testing.assert_allclose(out, chem, rtol=2e-3)
    assert np.all(pack.heat_j > 0.0)


def test_internal_short_drains_and_heats_only_the_faulted_cell():
    pack = BatteryPack(8, np.random.default_rng(5), initial_soc=0.6)
    before = pack.true_soc()
    pack.inject_internal_short(3, 1.0)
    v0 = pack.cell_voltages_v()
    i_short = pack.short_currents_a()
    assert i_short[3] == pytest.approx(v0[3] / 1.0, rel=1e-12)
    assert np.all(np.delete(i_short, 3) == 0.0)
    dt = 1.0
    for _ in range(1800):
        pack.step(dt, 0.0)  # the pack rests: only the short draws current
    drop = before - pack.true_soc()
    assert drop[3] * pack.capacity_ah[3] == pytest.approx(pack.short_charge_ah[3], rel=1e-9)
    assert pack.short_charge_ah[3] == pytest.approx(3.2 * 0.5, rel=0.05)  # ~3.2 A for 30 min
    assert np.all(np.abs(np.delete(drop, 3)) < 1e-12)
    temps = pack.temperatures_c()
    assert temps[3] > np.max(np.delete(temps, 3)) + 1.0
    assert pack.cell_voltages_v()[3] < np.min(np.delete(pack.cell_voltages_v(), 3))
    pack.clear_internal_short(3)
    assert pack.short_currents_a()[3] == 0.0


def test_tab_resistance_shows_only_under_load():
    pack = BatteryPack(4, np.random.default_rng(6), spread=CellSpread(0, 0, 0, 0))
    pack.step(1.0, 0.0)
    pack.inject_tab_resistance(2, 2e-3)
    v_rest = pack.cell_voltages_v()
    assert v_rest[2] == pytest.approx(v_rest[1], abs=1e-12)
    pack.step(0.1, 100.0)
    v_load = pack.cell_voltages_v()
    assert v_load[1] - v_load[2] == pytest.approx(0.2, rel=1e-9)
    assert pack.tab_heat_j[2] == pytest.approx(100.0**2 * 2e-3 * 0.1, rel=1e-9)


def test_over_temperature_and_ambient():
    cell = CellParams(heat_capacity_j_per_k=100.0, thermal_resistance_k_per_w=2.0)
    pack = BatteryPack(3, np.random.default_rng(7), cell=cell, ambient_c=20.0)
    pack.inject_over_temperature(1, heat_w=10.0)
    for _ in range(3000):
        pack.step(1.0, 0.0)
    temps = pack.temperatures_c()
    assert temps[1] == pytest.approx(20.0 + 10.0 * 2.0, abs=0.01)  # steady state
    assert temps[0] == pytest.approx(20.0, abs=1e-9)
    pack.inject_over_temperature(2, ambient_c=60.0)
    for _ in range(3000):
        pack.step(1.0, 0.0)
    assert pack.temperatures_c()[2] == pytest.approx(60.0, abs=0.01)


def test_balancing_bleed_drains_selected_cells():
    pack = BatteryPack(5, np.random.default_rng(8))
    soc0 = pack.true_soc()
    pack.set_balance_current(np.array([True, False, True, False, False]))
    for _ in range(360):
        pack.step(10.0, 0.0)
    drop_ah = (soc0 - pack.true_soc()) * pack.capacity_ah
    np.testing.assert_allclose(drop_ah[[0, 2]], 0.1 * 1.0, rtol=1e-9)  # 0.1 A for 1 h
    np.testing.assert_allclose(drop_ah[[1, 3, 4]], 0.0, atol=1e-15)
    pack.set_balance_current(np.array([0.0, 0.2, 0.0, 0.0, 0.0]))
    assert pack.balance_currents_a()[1] == 0.2
    with pytest.raises(ValueError):
        pack.set_balance_current(np.zeros(4))


def test_deterministic_given_the_generator():
    def run(seed: int) -> np.ndarray:
        pack = BatteryPack.hv(np.random.default_rng(seed), initial_soc=0.9)
        for i_a in _profile(200, 0.05):
            pack.step(0.05, float(i_a))
        return np.concatenate([pack.cell_voltages_v(), pack.true_soc(), pack.temperatures_c()])

    a, b, c = run(11), run(11), run(12)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_pack_sizes_and_voltage():
    hv = BatteryPack.hv(np.random.default_rng(1))
    lv = BatteryPack.lv(np.random.default_rng(1))
    assert hv.n_cells == 108 and lv.n_cells == 8
    assert 340.0 < hv.pack_voltage_v() < 370.0
    assert hv.pack_voltage_v() == pytest.approx(float(np.sum(hv.cell_voltages_v())))
    assert lv.cell.capacity_ah < hv.cell.capacity_ah


def test_aging_takes_capacity_and_adds_resistance_on_one_cell_only():
    pack = BatteryPack(4, np.random.default_rng(3), initial_soc=0.8)
    ref = BatteryPack(4, np.random.default_rng(3), initial_soc=0.8)
    q0 = pack.capacity_ah.copy()
    soc0 = pack.true_soc()
    r0 = pack.resistances_ohm()
    pack.inject_aging(2, capacity_fraction=0.8, resistance_factor=1.5)
    assert pack.capacity_ah[2] == pytest.approx(0.8 * q0[2])
    assert pack.resistances_ohm()[0][2] == pytest.approx(1.5 * r0[0][2])
    assert pack.resistances_ohm()[2][2] == pytest.approx(1.5 * r0[2][2])
    for _ in range(200):
        pack.step(0.5, 50.0)
        ref.step(0.5, 50.0)
    others = [0, 1, 3]
    np.testing.assert_array_equal(pack.true_soc()[others], ref.true_soc()[others])
    np.testing.assert_array_equal(pack.cell_voltages_v()[others], ref.cell_voltages_v()[others])
    # the same charge out of a smaller cell: a fifth more SOC gone ... (1 / 0.8)
    assert soc0[2] - pack.true_soc()[2] == pytest.approx((soc0[2] - ref.true_soc()[2]) / 0.8,
                                                         rel=1e-9)
    assert pack.cell_voltages_v()[2] < ref.cell_voltages_v()[2]
    with pytest.raises(ValueError):
        pack.inject_aging(1, capacity_fraction=1.2, resistance_factor=1.0)


def test_a_loosening_tab_grows_to_its_ceiling_and_shows_under_load():
    pack = BatteryPack(3, np.random.default_rng(4), initial_soc=0.6)
    pack.inject_tab_ramp(1, rate_ohm_per_s=1e-4, max_ohm=1.5e-3)
    pack.step(5.0, 0.0)
    assert pack.tab_resistances_ohm()[1] == pytest.approx(5e-4)
    v_rest = pack.cell_voltages_v()
    pack.step(20.0, 0.0)
    assert pack.tab_resistances_ohm()[1] == pytest.approx(1.5e-3)  # the ceiling
    assert pack.tab_resistances_ohm()[[0, 2]].tolist() == [0.0, 0.0]
    np.testing.assert_allclose(pack.cell_voltages_v(), v_rest, atol=1e-6)  # no load, no drop
    ref = BatteryPack(3, np.random.default_rng(4), initial_soc=0.6)
    ref.step(25.0, 0.0)
    pack.step(0.01, 100.0)
    ref.step(0.01, 100.0)
    assert ref.cell_voltages_v()[1] - pack.cell_voltages_v()[1] == pytest.approx(0.15, rel=1e-6)
    pack.clear_faults()
    pack.step(1.0, 100.0)
    assert pack.tab_resistances_ohm()[1] == 0.0
