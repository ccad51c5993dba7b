"""The BQ769x0 model's conversion timing and the driver's view of it.

The datasheet (TI SLUSBK2I §8.3.1.1.2): each cell of a group of five is measured over its
own 50 ms decimation window, a complete update every 250 ms, the groups above the first in
parallel; a group with a cell being balanced is measured over 12.5 ms. The model reads slot
s = (VC input - 1) mod 5 as [s x 50, (s + 1) x 50) ms of its cycle, its cycle at a phase of
its own, and the driver stamps each sample with the cycle's end (from the ALERT edge when
the board wires the pin, else bracketed between its polls).

Expected readings are computed here from the truth the test sets (the model's ideal
encoding ADC = (V - OFFSET) / GAIN with its default trim: GAIN 380 uV, OFFSET -20 mV), never
with the driver's decoding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from chips.bq769x0 import ADC_PERIOD_NS, CELLBAL1, VC1_HI
from drivers.bq769x0 import Bq769x0Sample, Bq76920, Bq76940
from sim_backend.clock import SimClock
from sim_backend.imperfections import Imperfections
from sim_backend.models.bq769x0 import CELL_ADC_NOISE_V, Bq76920Model, Bq76940Model
from sim_backend.mounting import mount
from sim_backend.world import World

MS = 1_000_000
P = ADC_PERIOD_NS
GAIN_UV = 380
OFFSET_MV = -20
LSB_V = GAIN_UV * 1e-6


def model(cls: type = Bq76940Model, seed: int = 7, name: str = "bq",
          **params: object) -> tuple[World, Bq76940Model]:
    world = World(seed=seed)
    params = {"noise_scale": 0.0, "adc_phase_ns": 0, **params}
    return world, cls(world, name, params)


def codes(m: Bq76940Model) -> list[int]:
    return [m.regs[VC1_HI + 2 * i] << 8 | m.regs[VC1_HI + 2 * i + 1]
            for i in range(m.variant.inputs)]


def volts(code: int) -> float:
    """What a code stands for under the model's trim (this test's own arithmetic)."""
    return (code * GAIN_UV + OFFSET_MV * 1000) * 1e-6


def read_v(m: Bq76940Model, vc_input: int) -> float:
    return volts(codes(m)[vc_input - 1])


def run_to(world: World, t_end: int, step: int = 10 * MS) -> None:
    t = world.t_ns
    while t < t_end:
        t = min(t + step, t_end)
        world.advance_to(t)


def slot_mean(v0: float, v1: float, t_step_ms: float, lo_ms: float, hi_ms: float) -> float:
    """Mean over [lo, hi) of a voltage that is v0 before t_step and v1 from it on."""
    before = min(max(t_step_ms - lo_ms, 0.0), hi_ms - lo_ms)
    return (v0 * before + v1 * (hi_ms - lo_ms - before)) / (hi_ms - lo_ms)


# --- slot averaging ---------------------------------------------------------------------------
@pytest.mark.parametrize("step_ms", [10, 7])
def test_a_step_shows_partly_in_its_slot_fully_later_not_earlier(step_ms: int) -> None:
    world, m = model(Bq76920Model)
    m.fixed.set_all_v(3.2)
    t_step = 130 * MS  # inside slot 2 = [100, 150) ms of the first cycle [0, 250)
    run_to(world, t_step, step_ms * MS)
    assert m.conversions == 0 and codes(m) == [0] * 5  # nothing before the cycle's end
    m.fixed.set_all_v(3.3)
    run_to(world, P - MS, step_ms * MS)
    assert m.conversions == 0  # the registers update at the cycle end, not before
    run_to(world, P, step_ms * MS)
    assert m.conversions == 1 and m.last_conversion_ns == P
    got = [read_v(m, i) for i in range(1, 6)]
    want = [slot_mean(3.2, 3.3, 130, 50 * s, 50 * (s + 1)) for s in range(5)]
    assert want[2] == pytest.approx(3.24)
    for g, w in zip(got, want, strict=True):
        assert abs(g - w) <= LSB_V / 2 + 1e-9, (got, want)
    assert got[0] == got[1] < got[2] < got[3] == got[4]
    # the next cycle is all new
    run_to(world, 2 * P, step_ms * MS)
    assert all(abs(read_v(m, i) - 3.3) <= LSB_V / 2 for i in range(1, 6))


def test_groups_of_five_convert_in_parallel() -> None:
    world, m = model(Bq76940Model)
    m.fixed.set_all_v(3.0)
    run_to(world, P + 130 * MS)  # the second cycle [250, 500): step in slot 2 again
    m.fixed.set_all_v(3.4)
    run_to(world, 2 * P)
    partial = slot_mean(3.0, 3.4, 130, 100, 150)
    for g in range(3):
        got = [read_v(m, 5 * g + i) for i in range(1, 6)]
        assert abs(got[0] - 3.0) <= LSB_V / 2 and abs(got[1] - 3.0) <= LSB_V / 2
        assert abs(got[2] - partial) <= LSB_V / 2
        assert abs(got[3] - 3.4) <= LSB_V / 2 and abs(got[4] - 3.4) <= LSB_V / 2
    c = codes(m)
    assert c[0:5] == c[5:10] == c[10:15]


def test_a_step_across_an_advance_is_split_at_the_slot_boundary() -> None:
    """One 40 ms advance spanning the boundary of slots 0 and 1: its value counts in each
    slot for its own part (the source's value at an advance holds back to the previous)."""
    world, m = model(Bq76920Model)
    m.fixed.set_all_v(3.2)
    world.advance_to(30 * MS)
    m.fixed.set_all_v(3.3)  # seen at 70 ms: holds over (30, 70]
    world.advance_to(70 * MS)
    run_to(world, P)
    assert abs(read_v(m, 1) - (3.2 * 30 + 3.3 * 20) / 50) <= LSB_V / 2
    assert abs(read_v(m, 2) - 3.3) <= LSB_V / 2


# --- balancing: 12.5 ms windows ---------------------------------------------------------------
def test_a_balancing_group_is_measured_over_the_last_12_5_ms_of_each_slot() -> None:
    world, m = model(Bq76940Model)
    m.fixed.set_all_v(3.2)
    m.regs[CELLBAL1 + 1] = 0b00100  # CB8: group 2 (inputs 6..10) balances
    m.on_write(CELLBAL1 + 1, 0b00100)
    run_to(world, P)  # the cycle [250, 500) starts with the group balancing
    m.fixed.set_all_v(3.2)
    run_to(world, P + 130 * MS)
    m.fixed.set_all_v(3.3)  # in slot 2, before its reduced window [137.5, 150)
    run_to(world, P + 145 * MS, 5 * MS)
    m.fixed.set_all_v(3.4)  # inside the reduced window
    run_to(world, 2 * P, 5 * MS)
    assert m.last_reduced.tolist() == [False] * 5 + [True] * 5 + [False] * 5
    # group 1 (full windows): slot 2 = 30 ms of 3.2, 15 of 3.3, 5 of 3.4
    assert abs(read_v(m, 3) - (3.2 * 30 + 3.3 * 15 + 3.4 * 5) / 50) <= LSB_V / 2
    # group 2 (12.5 ms): slot 2's window holds 7.5 ms of 3.3 and 5 of 3.4, none of 3.2
    assert abs(read_v(m, 8) - (3.3 * 7.5 + 3.4 * 5) / 12.5) <= LSB_V / 2
    assert abs(read_v(m, 6) - 3.2) <= LSB_V / 2  # slot 0: before the step, reduced or not
    lo, hi = m.last_windows_ns[7]  # cell 8 (all 15 inputs in use)
    assert (lo, hi) == (P + 137_500_000, P + 150 * MS)
    assert m.last_windows_ns[2] == (P + 100 * MS, P + 150 * MS)


def test_the_reduced_window_reads_twice_the_noise() -> None:
    world, m = model(Bq76940Model, noise_scale=1.0)
    m.fixed.set_all_v(3.3)
    m.regs[CELLBAL1 + 2] = 0b00001  # group 3 balances (CB11)
    m.on_write(CELLBAL1 + 2, 0b00001)
    reads = []
    for k in range(1, 401):
        run_to(world, k * P, 50 * MS)
        reads.append(codes(m))
    r = np.array(reads[1:], dtype=float) * LSB_V
    full = (r[:, 0:5] - r[:, 0:5].mean(axis=0)).std()
    reduced = (r[:, 10:15] - r[:, 10:15].mean(axis=0)).std()
    q = LSB_V / math.sqrt(12)  # the quantisation's own share
    assert full == pytest.approx(math.hypot(CELL_ADC_NOISE_V, q), rel=0.08)
    assert reduced == pytest.approx(math.hypot(2 * CELL_ADC_NOISE_V, q), rel=0.08)


# --- phase ------------------------------------------------------------------------------------
def test_each_chip_has_its_own_seeded_phase() -> None:
    def phase(seed: int, name: str) -> int:
        w = World(seed=seed)
        return Bq76940Model(w, name, {"noise_scale": 0.0}).adc_phase_ns

    a = phase(5, "power.bq1")
    assert a == phase(5, "power.bq1")  # same seed, same chip: same phase
    names = [f"power.bq{k}" for k in range(1, 10)]
    phases = {phase(5, n) for n in names}
    assert len(phases) == 9 and all(0 <= x < P for x in phases)
    assert phase(6, "power.bq1") != a
    # the first conversion is one cycle after boot + phase
    w = World(seed=5)
    m = Bq76940Model(w, "power.bq1", {"noise_scale": 0.0})
    run_to(w, 2 * P)
    assert m.conversion_times[0] == a + P
    assert Bq76940Model(World(seed=5), "x", {"adc_phase_ns": 12 * MS}).adc_phase_ns == 12 * MS


# --- the ideal chip ---------------------------------------------------------------------------
def test_noise_scale_zero_is_bit_exact_and_seed_free() -> None:
    regs = []
    for seed in (1, 2):
        world, m = model(Bq76940Model, seed=seed, adc_phase_ns=40 * MS)
        for k in range(1, 41):
            m.fixed.set_all_v(3.0 + 0.01 * (k % 7))  # changes mid-cycle
            run_to(world, world.t_ns + 60 * MS, 10 * MS)
        assert not m.cell_offset_v.any() and not m.cell_offset_drift_v_per_c.any()
        regs.append(dict(m.regs))
    assert regs[0] == regs[1]
    # a constant input reads exactly its own code, every input, every conversion
    world, m = model(Bq76940Model, adc_phase_ns=123_456_789)
    m.fixed.set_all_v(3.123456)
    for k in range(1, 9):
        run_to(world, k * P + 123_456_789, 7 * MS)
        assert codes(m) == [round((3.123456 * 1e6 - OFFSET_MV * 1e3) / GAIN_UV)] * 15


def test_offsets_are_terms_per_input_and_drift_with_the_die() -> None:
    world = World(seed=3)
    world.imperfections = Imperfections(3, {"bq769x0.cell_offset_drift_v_per_c": 100.0})
    m = Bq76940Model(world, "power.bq4", {"adc_phase_ns": 0, "cell_noise_v": 0.0})
    off, drift = m.cell_offset_v, m.cell_offset_drift_v_per_c
    assert off.shape == (15,) and len(set(off.tolist())) == 15
    assert 0.3e-3 < off.std() < 3e-3
    m.fixed.set_all_v(3.3)
    world.env.power_board_temp_c = 25.0
    run_to(world, 2 * P)
    at25 = np.array([read_v(m, i) for i in range(1, 16)])
    assert np.abs(at25 - (3.3 + off)).max() <= LSB_V / 2 + 1e-9
    world.env.power_board_temp_c = 45.0
    run_to(world, 4 * P)
    at45 = np.array([read_v(m, i) for i in range(1, 16)])
    assert np.abs(at45 - (3.3 + off + 20.0 * drift)).max() <= LSB_V / 2 + 1e-9
    # another unit draws its own; the ideal world draws nothing
    other = Bq76940Model(world, "power.bq5", {})
    assert not np.array_equal(other.cell_offset_v, off)
    ideal = World(seed=3)
    ideal.imperfections = Imperfections(3, enabled=False)
    assert not Bq76940Model(ideal, "power.bq4", {}).cell_offset_v.any()


# --- the driver: conversion time, every conversion once ---------------------------------------
def rig(alert: bool, phase: int | None, cls=(Bq76940Model, Bq76940), seed: int = 11,
        model_params: dict | None = None, driver_params: dict | None = None):
    world = World(seed=seed)
    clock = SimClock(world)
    params = {"noise_scale": 0.0, "alert_gpio": alert, "cells": 12, **(model_params or {})}
    if phase is not None:
        params["adc_phase_ns"] = phase
    m = cls[0](world, "power.bq1", params)
    handle = mount(m, "i2c", address=0x08, clock_now=clock.now_ns)
    drv = cls[1]("bq1", handle, {"cells": 12, **(driver_params or {})})
    clock.sleep_until(20 * MS)
    drv.probe()
    return world, clock, m, drv


def poll_run(clock: SimClock, drv, seconds: float, period_ns: int,
             start_ns: int | None = None) -> list[Bq769x0Sample]:
    out = []
    t = clock.now_ns() if start_ns is None else start_ns
    end = clock.now_ns() + int(seconds * 1e9)
    while t < end:
        clock.sleep_until(t)
        s = drv.poll(t)
        if s is not None:
            out.append(s)
        t += period_ns
    return out


def true_conversion(m: Bq76940Model, t_ns: int) -> int:
    """The model's latest cycle end at or before ``t_ns``."""
    return max(c for c in m.conversion_times if c <= t_ns)


@pytest.mark.parametrize("phase", [0, 37 * MS + 123, 249 * MS])
def test_alert_edge_gives_the_exact_cycle_end(phase: int) -> None:
    world, clock, m, drv = rig(alert=True, phase=phase)
    assert drv.alert_line is not None
    samples = poll_run(clock, drv, 10.0, 250 * MS, start_ns=20 * MS)
    assert len(samples) >= 38
    for s in samples:
        assert s.new_conversion and s.conversion_tol_ns == 0
        assert s.conversion_t_ns == true_conversion(m, s.t_ns)
        assert (s.conversion_t_ns - phase) % P == 0
    assert drv.missed_conversions == 0


@pytest.mark.parametrize("period_ms,tol_ms", [(250, 125), (50, 25), (60, 30)])
def test_without_alert_the_bracket_holds_the_true_cycle_end(period_ms: int,
                                                            tol_ms: int) -> None:
    world, clock, m, drv = rig(alert=False, phase=83 * MS + 7)
    assert drv.alert_line is None
    samples = poll_run(clock, drv, 20.0, period_ms * MS, start_ns=20 * MS)
    late = samples[10:]  # the bracket has settled
    for s in samples:
        true = true_conversion(m, s.t_ns)
        assert abs(s.conversion_t_ns - true) <= s.conversion_tol_ns, (s.t_ns, true)
    assert max(s.conversion_tol_ns for s in late) <= tol_ms * MS


@pytest.mark.parametrize("alert", [True, False])
@pytest.mark.parametrize("period_ms", [250, 200, 60, 10])
def test_every_conversion_is_collected_once_over_a_minute(alert: bool, period_ms: int) -> None:
    """Random phase (the model's own draw), polls on the node's grid: over 60 s every
    conversion after the first is published once, none twice, none skipped."""
    world, clock, m, drv = rig(alert=alert, phase=None, seed=29 + period_ms)
    samples = poll_run(clock, drv, 60.0, period_ms * MS, start_ns=20 * MS)
    assert all(s.new_conversion for s in samples)
    held = [true_conversion(m, s.t_ns) for s in samples]
    assert len(set(held)) == len(held), "a conversion was published twice"
    assert np.all(np.diff(held) == P), "a conversion was skipped"
    first = held[0]
    assert held[-1] == m.last_conversion_ns or m.last_conversion_ns - held[-1] == P
    assert len(held) == (held[-1] - first) // P + 1 >= 230
    assert drv.conversions == len(held) and drv.missed_conversions == 0


def test_a_slow_poll_counts_the_conversions_it_lost() -> None:
    world, clock, m, drv = rig(alert=True, phase=10 * MS)
    samples = poll_run(clock, drv, 10.0, 300 * MS, start_ns=20 * MS)  # 3.33 Hz < 4 Hz
    held = [true_conversion(m, s.t_ns) for s in samples]
    assert len(set(held)) == len(held)
    lost = sum(int(d // P) - 1 for d in np.diff(held))
    assert lost > 0 and drv.missed_conversions == lost


# --- per cell: slot, window, balancing --------------------------------------------------------
def test_sample_says_each_cells_slot_window_and_balancing() -> None:
    world, clock, m, drv = rig(alert=True, phase=71 * MS)
    assert drv.cell_inputs == (1, 2, 3, 5, 6, 7, 8, 10, 11, 12, 13, 15)
    assert drv.cell_slots == (0, 1, 2, 4, 0, 1, 2, 4, 0, 1, 2, 4)
    seen = []
    t = 20 * MS
    for k in range(16):
        clock.sleep_until(t)
        s = drv.poll(t)
        if k == 6:  # after the step, as the power node's logic does (the driver dates a
            drv.set_balancing([5])  # write by its step): cell 6 = input 7, group 2
        if s is not None:
            # at a poll the registers hold the model's latest conversion
            assert s.conversion_t_ns == m.last_conversion_ns
            assert s.cell_slots == drv.cell_slots
            truth = tuple(bool(m.last_reduced[i - 1]) for i in drv.cell_inputs)
            assert s.cell_balancing == truth
            assert list(s.cell_windows_ns) == m.last_windows_ns
            seen.append(s.cell_balancing)
        t += 250 * MS
    no, group2 = (False,) * 12, (False,) * 4 + (True,) * 4 + (False,) * 4
    assert no in seen and group2 in seen
    # the conversion the write fell in: the slots begun before it kept their full windows
    assert any(b not in (no, group2) for b in seen)


def test_bq76920_lv_monitor_without_alert_still_collects() -> None:
    world, clock, m, drv = rig(alert=False, phase=5 * MS, cls=(Bq76920Model, Bq76920),
                               model_params={"cells": 4}, driver_params={"cells": 4})
    samples = poll_run(clock, drv, 5.0, 250 * MS, start_ns=20 * MS)
    assert len(samples) >= 18 and all(len(s.cell_v) == 4 for s in samples)


@pytest.mark.parametrize("alert", [True, False])
def test_a_silent_reset_is_found_when_cc_ready_is_overdue(alert: bool) -> None:
    """A reset chip has lost CC_EN (no more CC_READY, no samples) and restarts its cycle at
    a new phase: the driver checks the config as soon as CC_READY is overdue, not at the next
    periodic re-check (1 s), so the samples resume within the power node's 1.5 s
    monitor-lost tolerance, on the chip's new cycle. The reset falls just after a periodic
    re-check (the worst case for it)."""
    world, clock, m, drv = rig(alert=alert, phase=30 * MS)
    t = 20 * MS
    stamps = []
    while t < 8_000 * MS:
        clock.sleep_until(t)
        if t == 3_270 * MS:
            m.inject("silent_reset")
        if drv.recheck_due(t):  # as the node's device task does before each poll
            drv.check_config(t)
        s = drv.poll(t)
        if s is not None:
            stamps.append(s.t_ns)
            true = true_conversion(m, s.t_ns)
            assert abs(s.conversion_t_ns - true) <= s.conversion_tol_ns
            if alert:
                assert s.conversion_tol_ns == 0
        t += 250 * MS
    assert drv.health.resets == 1
    assert max(np.diff(stamps)) <= 1_250 * MS
    assert m.cycle_origin_ns == 3_270 * MS + 30 * MS  # the chip's new grid
