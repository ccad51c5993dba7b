"""The internal-short detector: a step at the first conversion, cold or warm, named right;
silence on a healthy pack through launches and cuts; the balancer never feeds a suspect."""

from __future__ import annotations

import numpy as np
import pytest

from bench.bms_chain import ChainConfig, PackChain
from firmware.bms.balancing import BalancingPolicy
from firmware.bms.short_detector import METHOD_DRIFT, METHOD_STEP, MonitorShortDetector
from firmware.bms.slot_current import CYCLE_NS, SLOT_NS, CurrentHistory


def _rest_monitor(det: MonitorShortDetector, rng: np.random.Generator, n_conv: int,
                  t0_s: float = 0.0, offsets: np.ndarray | None = None,
                  dip: dict[int, float] | None = None, noise_v: float = 0.4e-3) -> list:
    n = det.n
    base = 3.28 + (offsets if offsets is not None else np.zeros(n))
    flags = []
    for k in range(n_conv):
        v = base + noise_v * rng.standard_normal(n)
        for cell, dv in (dip or {}).items():
            v[cell] -= dv
        upd = det.update(v, np.zeros(n), 0.0, t0_s + 0.25 * k)
        flags.extend(upd.new_flags)
    return flags


@pytest.mark.parametrize("dip_v", [0.080, 0.0043])
def test_a_step_at_rest_is_flagged_at_its_first_conversion_even_cold(dip_v: float) -> None:
    """0.05 ohm (80 mV) and 1 ohm (4.3 mV) signatures, 2 s after boot: no arming gate."""
    rng = np.random.default_rng(1)
    det = MonitorShortDetector(12)
    offsets = 0.005 * rng.standard_normal(12)  # SOC and trim spread: unknown at boot
    assert _rest_monitor(det, rng, 8, offsets=offsets) == []
    flags = _rest_monitor(det, rng, 1, t0_s=2.0, offsets=offsets, dip={7: dip_v})
    assert [(f.cell, f.method) for f in flags] == [(7, METHOD_STEP)]
    assert flags[0].step_v == pytest.approx(-dip_v, abs=1.5e-3)


def test_the_first_flag_is_latched_and_the_monitor_stays_quiet_after_it() -> None:
    rng = np.random.default_rng(2)
    det = MonitorShortDetector(12)
    _rest_monitor(det, rng, 40)
    flags = _rest_monitor(det, rng, 40, t0_s=10.0, dip={3: 0.08})
    assert [f.cell for f in flags] == [3]  # the reference is damaged: nobody else
    assert det.flagged[3] and det.flagged.sum() == 1


def test_a_soft_short_is_caught_by_the_drift_test() -> None:
    """0.6 mV: a few ohm short; well below one conversion's threshold, caught over blocks."""
    rng = np.random.default_rng(3)
    det = MonitorShortDetector(12)
    assert _rest_monitor(det, rng, 240) == []
    flags = _rest_monitor(det, rng, 240, t0_s=60.0, dip={5: 0.6e-3})
    assert [(f.cell, f.method) for f in flags] == [(5, METHOD_DRIFT)]


def test_noise_is_learnt_on_line() -> None:
    rng = np.random.default_rng(4)
    det = MonitorShortDetector(12)
    assert det.noise_v == det.cfg.noise_prior_v
    _rest_monitor(det, rng, 80, noise_v=0.5e-3)
    # a cell minus the mean of its 11 neighbours: sqrt(1 + 1/11) of one reading
    assert det.noise_v == pytest.approx(0.5e-3 * np.sqrt(12 / 11), rel=0.15)


def test_healthy_pack_through_launches_and_cuts_raises_nothing() -> None:
    """The real chain: slot timing, random phases, 600 A/s ramps, regen, a hard cut; the
    model starts cold. Without the slot currents (every cell given the cycle mean) the same
    run raises flags: the alignment is what makes it quiet."""
    def run(aligned: bool) -> int:
        ch = PackChain(7, ChainConfig())
        if not aligned:
            for det in ch.dets:
                orig = det.update

                def blind(v, slot_i, cyc, t, bal=None, current_jump_a=None, _o=orig):
                    return _o(v, np.full_like(slot_i, cyc), cyc, t, bal, current_jump_a)
                det.update = blind  # type: ignore[method-assign]
        profile = [0.0] * 300 + list(np.linspace(0, 280, 50)) + [280.0] * 700 \
            + [10.0] * 500 + list(np.linspace(10, -90, 50)) + [-90.0] * 500 + [0.0] * 400 \
            + [87.0] * 600 + [0.0] * 400
        for i_a in profile:
            ch.step(float(i_a))
        return len(ch.flags)

    assert run(aligned=True) == 0
    assert run(aligned=False) > 0


def test_a_short_under_load_is_found_and_named() -> None:
    ch = PackChain(11, ChainConfig())
    for _ in range(600):
        ch.step(0.0)
    for i_a in np.linspace(0, 200, 50):
        ch.step(float(i_a))
    for _ in range(1000):
        ch.step(200.0)
    ch.pack.inject_internal_short(57, 0.5)
    for _ in range(100):
        ch.step(200.0)
    assert [f.cell for f in ch.flags] == [57]
    assert ch.flags[0].t_s - 16.5 <= 0.5


def test_slot_means_follow_a_current_step() -> None:
    h = CurrentHistory()
    t_end = 1_000_000_000
    for k in range(60):
        t = t_end - CYCLE_NS - 100_000_000 + k * 10_000_000
        h.add(t, 0.0 if t < t_end - 2 * SLOT_NS else 100.0)
    per, cyc = h.slot_means(t_end)
    assert per[:2] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert per[3:] == pytest.approx([100.0, 100.0])
    assert 0.0 < per[2] < 100.0 and cyc == pytest.approx(per.mean())
    h.add(t_end - 5, 1.0)  # older than the last sample: ignored
    assert h.last_t_ns > t_end - 5


def test_balancing_never_bleeds_towards_a_suspect_cell() -> None:
    pol = BalancingPolicy(10)
    v = np.full(10, 3.30)
    v[4] = 3.27  # a cell draining into a short
    v[8] = 3.32
    plain = pol.select(v, 25.0, 0.0)
    assert plain[0] and plain[8]  # the healthy cells would be bled down to cell 4
    pol.reset()
    suspect = np.zeros(10, dtype=bool)
    suspect[4] = True
    guarded = pol.select(v, 25.0, 0.0, exclude=suspect)
    assert not guarded[4] and not guarded[0] and guarded[8]  # only the real outlier
