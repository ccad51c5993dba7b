"""Passive balancing policy: BQ769x0 group rules, temperature, pack state, hysteresis."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware.bms.balancing import BalancingConfig, BalancingPolicy, make_groups


def _position_pairs(groups: list[np.ndarray]) -> list[tuple[int, int]]:
    return [(int(g[k]), int(g[k + 1])) for g in groups for k in range(len(g) - 1)]


@st.composite
def packs(draw):
    n = draw(st.integers(min_value=2, max_value=40))
    per_group = draw(st.integers(min_value=1, max_value=5))
    cuts = sorted(draw(st.sets(st.integers(min_value=1, max_value=n - 1), max_size=n // 2)))
    starts = [0]
    for c in cuts:
        if c - starts[-1] > per_group:
            starts.extend(range(starts[-1] + per_group, c, per_group))
        starts.append(c)
    while n - starts[-1] > per_group:
        starts.append(starts[-1] + per_group)
    volts = draw(st.lists(st.floats(3.0, 3.6), min_size=n, max_size=n))
    temps = draw(st.lists(st.floats(0.0, 80.0), min_size=n, max_size=n))
    current = draw(st.floats(-100.0, 100.0))
    k = draw(st.integers(min_value=1, max_value=3))
    return n, per_group, starts, np.array(volts), np.array(temps), current, k


@settings(max_examples=300, deadline=None, derandomize=True)
@given(packs())
def test_selection_obeys_every_rule(case):
    n, per_group, starts, volts, temps, current, k = case
    groups = make_groups(n, per_group, starts)
    cfg = BalancingConfig(max_per_group=k, max_temp_c=50.0)
    pol = BalancingPolicy(n, cfg, groups)
    for _ in range(2):  # second call exercises the hysteresis path
        mask = pol.select(volts, temps, current)
        assert mask.dtype == bool and mask.shape == (n,)
        for a, b in _position_pairs(groups):
            assert not (mask[a] and mask[b]), "adjacent cells in one group"
        for g in groups:
            assert mask[g].sum() <= k
        assert not np.any(mask & (temps >= cfg.max_temp_c))
        assert np.all(volts[mask] - volts.min() > cfg.stop_delta)
        if current > cfg.rest_current_a:
            assert not mask.any()  # discharging: no balancing by default


def test_only_cells_above_min_plus_threshold_start():
    pol = BalancingPolicy(10, BalancingConfig(start_delta=0.01, max_per_group=3))
    v = np.array([3.30, 3.305, 3.315, 3.30, 3.33, 3.30, 3.30, 3.30, 3.30, 3.34])
    mask = pol.select(v, 25.0, 0.0)
    assert np.flatnonzero(mask).tolist() == [2, 4, 9]


def test_adjacent_cells_alternate_highest_first():
    pol = BalancingPolicy(5, BalancingConfig(max_per_group=5))
    v = np.array([3.40, 3.41, 3.42, 3.41, 3.30])
    mask = pol.select(v, 25.0, 0.0)
    assert np.flatnonzero(mask).tolist() == [0, 2]  # 2 first, then 0; 1 and 3 touch 2


def test_adjacency_across_group_boundary_is_allowed():
    pol = BalancingPolicy(10, BalancingConfig(max_per_group=1))
    v = np.full(10, 3.30)
    v[4] = v[5] = 3.40  # last of group 0, first of group 1
    mask = pol.select(v, 25.0, 0.0)
    assert np.flatnonzero(mask).tolist() == [4, 5]


def test_temperature_limit_and_unknown_temperature():
    pol = BalancingPolicy(5, BalancingConfig(max_temp_c=45.0))
    v = np.array([3.40, 3.30, 3.40, 3.30, 3.40])
    temps = np.array([46.0, 25.0, np.nan, 25.0, 30.0])
    assert np.flatnonzero(pol.select(v, temps, 0.0)).tolist() == [4]


def test_pack_state_rest_charge_discharge():
    v = np.array([3.40, 3.30, 3.30, 3.30, 3.30])
    rest_only = BalancingPolicy(5, BalancingConfig(balance_while_charging=False))
    assert rest_only.select(v, 25.0, 0.5).any()
    assert not rest_only.select(v, 25.0, -20.0).any()
    default = BalancingPolicy(5)
    assert default.select(v, 25.0, -20.0).any()  # charging
    assert not default.select(v, 25.0, 50.0).any()  # discharging
    anytime = BalancingPolicy(5, BalancingConfig(balance_while_discharging=True))
    assert anytime.select(v, 25.0, 50.0).any()


def test_hysteresis_keeps_bleeding_until_stop_delta():
    pol = BalancingPolicy(5, BalancingConfig(start_delta=0.010, stop_delta=0.004))
    v = np.array([3.312, 3.30, 3.30, 3.30, 3.30])
    assert pol.select(v, 25.0, 0.0)[0]
    v[0] = 3.306  # below start, above stop: keeps going
    assert pol.select(v, 25.0, 0.0)[0]
    v[0] = 3.303
    assert not pol.select(v, 25.0, 0.0)[0]
    v[0] = 3.306  # not restarted below the start threshold
    assert not pol.select(v, 25.0, 0.0)[0]


def test_soc_basis_and_groups():
    pol = BalancingPolicy(6, BalancingConfig.for_soc(), make_groups(6, 5, [0, 3]))
    soc = np.array([0.80, 0.70, 0.71, 0.75, 0.70, 0.70])
    assert np.flatnonzero(pol.select(soc, 25.0, 0.0)).tolist() == [0, 3]
    assert [g.tolist() for g in make_groups(7)] == [[0, 1, 2, 3, 4], [5, 6]]
    with pytest.raises(ValueError):
        make_groups(12, 5, [0, 6])  # a group of 6
    with pytest.raises(ValueError):
        BalancingPolicy(4, groups=[np.array([0, 1]), np.array([1, 2])])
