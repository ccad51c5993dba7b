"""State of health from the SOC filter: resistance, connections, capacity."""

from __future__ import annotations

import numpy as np
import pytest

from firmware.bms.soc_dekf import DekfConfig, SocDekf
from firmware.bms.soh import CAPACITY_LOW, CONNECTION, RESISTANCE_HIGH, SohTracker
from sim_backend.battery import BatteryPack

N = 16


def _launch(pack: BatteryPack, est: SocDekf, soh: SohTracker, seconds: float = 30.0,
            seed: int = 3, ramp=None) -> None:
    """Rest 2 s, a 6 s current ramp to 80 A (a launch), rest: the filter and the tracker
    every 250 ms, the monitor's noise on the voltages. ``ramp(t)`` is called every step."""
    rng = np.random.default_rng(seed)
    dt = 0.25
    for k in range(int(seconds / dt)):
        t = k * dt
        if ramp is not None:
            ramp(t)
        i = 80.0 * min(1.0, (t - 2.0) / 6.0) if 2.0 <= t < 8.0 else 0.2
        pack.step(dt, i)
        v = pack.cell_voltages_v() + 0.38e-3 * rng.standard_normal(N)
        if k == 0:
            est.init_from_rest_voltages(v)
            continue
        est.step(v, i + 0.05 * rng.standard_normal(), dt)
        soh.update(est, int(t * 1e9), i * dt / 3600.0)


def _setup(seed: int = 7) -> tuple[BatteryPack, SocDekf, SohTracker]:
    pack = BatteryPack(N, np.random.default_rng(seed), initial_soc=0.8)
    return pack, SocDekf(N, DekfConfig()), SohTracker(N)


def test_a_healthy_pack_flags_nothing() -> None:
    pack, est, soh = _setup()
    _launch(pack, est, soh)
    rep = soh.last
    assert rep is not None and rep.settled and rep.flags == ()
    assert np.nanmax(rep.resistance_rel) < 1.25
    assert not rep.capacity_observed.any()  # a launch does not show capacity
    assert soh.summary()["flags"] == []


def test_an_aged_cell_is_named_for_its_resistance() -> None:
    pack, est, soh = _setup()
    pack.inject_aging(5, capacity_fraction=0.8, resistance_factor=1.6)
    _launch(pack, est, soh)
    assert soh.last.flags == ((5, RESISTANCE_HIGH),)
    assert soh.last.resistance_rel[5] > 1.4
    s = soh.summary()
    assert s["flags"][0]["cell"] == 5 and s["resistance_rel_max_cell"] == 5


def test_a_loosening_tab_is_a_connection() -> None:
    """A resistance that grows while current flows: not an aged cell."""
    pack, est, soh = _setup()
    started = []

    def loosen(t: float) -> None:
        if t >= 2.0 and not started:
            pack.inject_tab_ramp(11, 4.0e-4, 2.5e-3)
            started.append(t)

    _launch(pack, est, soh, ramp=loosen)
    assert pack.tab_resistances_ohm()[11] == pytest.approx(2.5e-3)
    assert soh.last.flags == ((11, CONNECTION),)
    assert soh.last.r0_rise_ohm[11] > 3.0e-4
    assert (11, CONNECTION) in soh.first_flag_ns


def test_capacity_from_two_pinned_socs() -> None:
    """A long discharge from the top knee to the bottom one pins SOC at both ends: the
    two-point estimate finds the cell that lost a fifth of its capacity."""
    pack = BatteryPack(N, np.random.default_rng(2), initial_soc=0.985)
    pack.inject_aging(3, capacity_fraction=0.8, resistance_factor=1.0)
    est = SocDekf(N, DekfConfig())
    soh = SohTracker(N)
    rng = np.random.default_rng(4)
    dt = 1.0
    v0 = pack.cell_voltages_v()
    est.init_from_rest_voltages(v0)
    t = 0.0
    # 600 s rest (the top knee pins SOC), 25 A (1C) until the aged cell nears 8 %, rest
    phases = [(600.0, 0.0), (3600.0 * 0.985 * 0.8 - 3600.0 * 0.08 * 0.8, 25.0), (900.0, 0.0)]
    for dur, i in phases:
        for _ in range(int(dur / dt)):
            pack.step(dt, i)
            t += dt
            v = pack.cell_voltages_v() + 0.38e-3 * rng.standard_normal(N)
            est.step(v, i, dt)
            soh.update(est, int(t * 1e9), i * dt / 3600.0)
    rep = soh.last
    assert rep.capacity_observed[3]
    assert rep.capacity_ah[3] == pytest.approx(pack.capacity_ah[3], rel=0.05)
    assert (3, CAPACITY_LOW) in rep.flags
    assert not [f for f in rep.flags if f[1] == CAPACITY_LOW and f[0] != 3]
