"""ICC cell-fault detection: the recursion, the gate, the both-pairs rule, the fallbacks."""

import numpy as np
import pytest

from firmware.bms.icc import (
    METHOD_ABSOLUTE,
    METHOD_DIFFERENTIAL,
    METHOD_ICC,
    IccConfig,
    IccDetector,
    RingIcc,
    icc_direct,
)
from sim_backend.battery import BatteryPack


def _direct_all(window: np.ndarray) -> np.ndarray:
    n = window.shape[1]
    return np.array([icc_direct(window[:, p], window[:, (p + 1) % n]) for p in range(n)])


def test_direct_formula_basics():
    rng = np.random.default_rng(0)
    x = 3.3 + 0.05 * np.sin(np.arange(50) * 0.3)
    assert icc_direct(x, x) == pytest.approx(1.0)
    noisy = x + 0.001 * rng.standard_normal(50)
    assert 0.98 < icc_direct(x, noisy) < 1.0
    assert icc_direct(x, x - 0.05) < icc_direct(x, x - 0.005)  # an offset lowers ICC
    assert np.isnan(icc_direct(np.full(5, 3.3), np.full(5, 3.3)))


@pytest.mark.parametrize("recompute_every", [0, 10**9])
def test_recursive_icc_equals_the_direct_formula(recompute_every: int):
    """O(1) running sums == definition, also after the periodic exact recompute (0 = every
    window) and with recompute switched off over a long run."""
    rng = np.random.default_rng(1)
    n_cells, window, steps = 7, 25, 3000
    common = np.cumsum(0.004 * rng.standard_normal(steps))
    data = 3.3 + common[:, None] + 0.002 * rng.standard_normal((steps, n_cells))
    data[:, 3] -= np.where(np.arange(steps) > 1500, 0.02, 0.0)  # a dip half way
    ring = RingIcc(n_cells, window, v_ref_v=3.3, recompute_every=recompute_every)
    worst = 0.0
    for k in range(steps):
        ring.push(data[k])
        if k + 1 >= window:
            icc, cm_var, diff_ms = ring.values()
            w = data[k + 1 - window : k + 1]
            worst = max(worst, float(np.max(np.abs(icc - _direct_all(w)))))
            mean = 0.5 * (w + w[:, (np.arange(n_cells) + 1) % n_cells])
            np.testing.assert_allclose(cm_var, mean.var(axis=0), atol=1e-12)
    assert worst < 1e-9
    if recompute_every == 0:
        assert ring.recomputes >= steps // window - 1
    else:
        assert ring.recomputes == 0


def test_partial_window_uses_the_samples_so_far():
    ring = RingIcc(3, 10)
    rng = np.random.default_rng(2)
    rows = 3.3 + 0.01 * rng.standard_normal((4, 3))
    for r in rows:
        ring.push(r)
    assert not ring.ready
    np.testing.assert_allclose(ring.values()[0], _direct_all(rows), atol=1e-12)


def _feed(
    det: IccDetector,
    pack: BatteryPack,
    rng: np.random.Generator,
    seconds: float,
    current,
    context=(3000.0, 40.0, 3.0),
    dt: float = 0.05,
) -> list:
    """Run the pack and the detector at 20 Hz; ``current(t)`` gives the load in A."""
    out = []
    for _ in range(int(round(seconds / dt))):
        i_a = float(current(pack.time_s))
        pack.step(dt, i_a)
        det.update_context(*context)
        v = pack.cell_voltages_v() + 0.002 * rng.standard_normal(pack.n_cells)
        out.append(det.update(np.round(v / 0.000382) * 0.000382, i_a, dt))
    return out


def _pod_load(t: float) -> float:
    return 120.0 + 100.0 * np.sin(2 * np.pi * t / 3.0) + 60.0 * ((t % 17.0) < 6.0)


def test_icc_flags_a_shorted_cell_on_both_pairs_under_dynamic_load():
    rng = np.random.default_rng(3)
    pack = BatteryPack(16, np.random.default_rng(4), initial_soc=0.7)
    det = IccDetector(16, IccConfig(rate_max_hz=20.0))
    warm = _feed(det, pack, rng, 90.0, _pod_load)
    assert not warm[-1].flagged and not warm[-1].gated
    pack.inject_internal_short(9, 0.03)  # a hard short: ~100 A inside the cell
    res = _feed(det, pack, rng, 5.0, _pod_load)
    icc_flags = [f for f in res[-1].flagged if f.method == METHOD_ICC]
    assert [f.cell for f in icc_flags] == [9]
    hit = next(r for r in res if any(f.method == METHOD_ICC for f in r.new_flags))
    assert hit.icc[8] < hit.threshold and hit.icc[9] < hit.threshold  # pairs (8,9), (9,10)
    assert hit.t_s - warm[-1].t_s < 2.0
    assert res[-1].flagged_cells == [9]  # nothing else, whatever the method


def test_at_rest_the_icc_is_gated_and_never_flags():
    rng = np.random.default_rng(5)
    pack = BatteryPack(12, np.random.default_rng(6), initial_soc=0.6)
    det = IccDetector(12, IccConfig(rate_max_hz=20.0))
    rest = _feed(det, pack, rng, 60.0, lambda t: 0.0, context=(0.0, 0.0, 0.0), dt=1.0)
    assert all(r.gated for r in rest) and not rest[-1].flagged
    assert det.sample_period_s == pytest.approx(1.0)  # slow sampling at rest
    # a hard short at rest: the ICC stays gated, the differential limit catches it
    pack.inject_internal_short(4, 0.03)
    res = _feed(det, pack, rng, 20.0, lambda t: 0.0, context=(0.0, 0.0, 0.0), dt=1.0)
    assert all(r.gated for r in res)
    methods = {(f.cell, f.method) for f in res[-1].flagged}
    assert (4, METHOD_DIFFERENTIAL) in methods
    assert not any(m == METHOD_ICC for _, m in methods)


def test_gate_opens_with_excitation_only():
    rng = np.random.default_rng(7)
    pack = BatteryPack(8, np.random.default_rng(8), initial_soc=0.6)
    det = IccDetector(8, IccConfig(rate_max_hz=20.0))
    still = _feed(det, pack, rng, 5.0, lambda t: 50.0)  # moving, constant current
    assert still[-1].gated
    moving = _feed(det, pack, rng, 5.0, _pod_load)
    assert not moving[-1].gated


def _synthetic(det: IccDetector, dips: dict[int, float], steps: int = 60) -> list:
    rng = np.random.default_rng(9)
    out = []
    for k in range(steps):
        v = 3.3 + 0.05 * np.sin(0.9 * k) + 0.001 * rng.standard_normal(det.n_cells)
        for c, d in dips.items():
            v[c] -= d if k >= 25 else 0.0
        det.update_context(3000.0, 40.0, 3.0)
        out.append(det.update(v, 100.0, 0.05))
    return out


def test_a_cell_needs_both_of_its_pairs_low():
    cfg = IccConfig(residual_enabled=False, rate_max_hz=20.0)
    # one cell dips: both its pairs fall -> flagged
    res = _synthetic(IccDetector(10, cfg), {4: 0.08})
    assert [(f.cell, f.method) for f in res[-1].flagged] == [(4, METHOD_ICC)]
    # two neighbours dip together: pairs (3,4) and (5,6) fall but (4,5) does not, so
    # neither cell has two low pairs -> no ICC flag
    res = _synthetic(IccDetector(10, cfg), {4: 0.08, 5: 0.08})
    last = res[-1]
    assert last.icc[3] < last.threshold and last.icc[5] < last.threshold
    assert last.icc[4] > last.threshold
    assert not last.flagged
    # the ring: the last cell pairs with the first
    res = _synthetic(IccDetector(10, cfg), {0: 0.08})
    assert res[-1].icc[9] < res[-1].threshold and res[-1].flagged_cells == [0]


def test_context_sets_rate_and_threshold():
    det = IccDetector(4, IccConfig(rate_rest_hz=1.0, rate_max_hz=4.0))
    det.update_context(0.0, 0.0, 0.0)
    slow, loose = det.sample_period_s, det.threshold
    det.update_context(0.0, 0.0, 10.0)  # hard acceleration alone is enough
    assert det.dynamics_level == 1.0
    assert det.sample_period_s == pytest.approx(0.25) and slow == pytest.approx(1.0)
    assert det.threshold > loose
    # the gate never falls as the threshold tightens, and rises once the threshold is
    # high enough for the healthy-mismatch term to dominate the noise floor
    assert det.gate_variance_v2(det.threshold) >= det.gate_variance_v2(loose)
    assert det.gate_variance_v2(0.9) > det.gate_variance_v2(det.threshold)


def test_absolute_limits_and_latching():
    det = IccDetector(6, IccConfig())
    v = np.full(6, 3.3)
    v[2] = 2.1
    for _ in range(3):
        res = det.update(v, 0.0, 0.5)
    assert [(f.cell, f.method) for f in res.flagged] == [(2, METHOD_ABSOLUTE)]
    v[2] = 3.3
    res = det.update(v, 0.0, 0.5)
    assert res.flagged_cells == [2] and not res.new_flags  # latched until cleared
    det.clear_latched()
    assert not det.update(v, 0.0, 0.5).flagged


def test_a_sample_with_missing_cells_changes_nothing():
    det = IccDetector(5, IccConfig())
    det.update(np.full(5, 3.3), 0.0, 0.5)
    before = det.samples
    res = det.update(np.array([3.3, np.nan, 3.3, 3.3, 3.3]), 0.0, 0.5)
    assert res.gated and not res.flagged and det.samples == before
    assert det.missing_samples == 1
    res = det.update(np.full(5, 3.3), 0.0, 0.5)
    assert det.samples == before + 1 and np.all(np.isfinite(res.cusum))
