"""The paper's ICC statistic: the O(1) recursion against the definition."""

import numpy as np
import pytest

from firmware.bms.icc import RingIcc, icc_direct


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
