"""BMS benchmark: DEKF state of charge and ICC cell-fault detection on the simulated pack.

Run from the repository root::

    python -m bench.bms_bench [--quick] [--workers N]

It writes ``bench-results/bms.json`` and prints a table with PASS/MISS against the targets
(it never fails). Truth comes from ``sim_backend.battery.BatteryPack`` (108 LFP cells); the
firmware algorithms see only what a BQ76940-class monitor and a Hall current sensor would
report: cell voltages with a per-channel static offset, white noise and 0.382 mV
quantisation, and a pack current with noise and a small bias.

The benchmark is the only place that may import both the simulation and the firmware.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware.bms.icc import IccConfig, IccDetector
from firmware.bms.soc_dekf import DekfConfig, SocDekf
from sim_backend.battery import BatteryPack

# ---------------------------------------------------------------------------- measurement


@dataclass(frozen=True)
class SensorModel:
    """What the firmware sees of the truth."""

    lsb_v: float = 0.382e-3  # BQ76940 cell ADC, ~365-396 uV/LSB (bms_facts.md section 1)
    noise_v: float = 2.0e-3  # white, per sample
    offset_std_v: float = 1.0e-3  # static per-channel error
    current_noise_a: float = 0.5  # Hall sensor, per instantaneous sample
    current_bias_a: float = 0.1
    cc_noise_a: float = 0.05  # interval-mean (coulomb-counter) current noise


class Sensors:
    """Seeded measurement chain for one pack."""

    def __init__(self, n_cells: int, rng: np.random.Generator, model: SensorModel) -> None:
        self.m = model
        self.rng = rng
        self.offset_v = model.offset_std_v * rng.standard_normal(n_cells)
        self.n = n_cells

    def voltages(self, true_v: np.ndarray) -> np.ndarray:
        v = true_v + self.offset_v + self.m.noise_v * self.rng.standard_normal(self.n)
        return np.round(v / self.m.lsb_v) * self.m.lsb_v

    def current(self, true_a: float) -> float:
        return true_a + self.m.current_bias_a + self.m.current_noise_a * self.rng.standard_normal()

    def mean_current(self, true_mean_a: float) -> float:
        return true_mean_a + self.m.current_bias_a + self.m.cc_noise_a * self.rng.standard_normal()


# ---------------------------------------------------------------------------- load profile


@dataclass
class Profile:
    """Pack current and pod kinematics sampled every ``dt_s``."""

    dt_s: float
    current_a: np.ndarray
    accel_mps2: np.ndarray
    velocity_mps: np.ndarray
    rpm: np.ndarray
    #: start index of each dynamic phase (for fault injection)
    run_starts: list[int] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return len(self.current_a) * self.dt_s


WHEEL_RADIUS_M = 0.1


def pod_profile(
    rng: np.random.Generator,
    duration_s: float,
    dt_s: float,
    lead_rest_s: float = 30.0,
    long_rest_prob: float = 0.15,
) -> Profile:
    """Repeated pod runs: accelerate at 150-300 A for ~10 s, coast, regenerative braking
    to standstill, rest in the station; now and then a long rest. Current ramps over 0.5 s
    (a motor controller does not step). + = discharge."""
    cur: list[float] = []
    acc: list[float] = []
    vel: list[float] = []
    starts: list[int] = []
    v = 0.0

    def hold(i_target: float, a_mps2: float, dur_s: float, ramp_s: float = 0.5) -> None:
        nonlocal v
        n = max(1, int(round(dur_s / dt_s)))
        i0 = cur[-1] if cur else 0.0
        nr = max(1, int(round(ramp_s / dt_s)))
        for k in range(n):
            cur.append(i0 + (i_target - i0) * min(1.0, (k + 1) / nr))
            v = max(0.0, v + a_mps2 * dt_s)
            acc.append(a_mps2 if v > 0.0 or a_mps2 > 0.0 else 0.0)
            vel.append(v)

    hold(0.0, 0.0, lead_rest_s)
    while len(cur) * dt_s < duration_s:
        starts.append(len(cur))
        i_acc = rng.uniform(150.0, 300.0)
        t_acc = rng.uniform(8.0, 12.0)
        a_acc = 0.03 * i_acc  # ~4.5-9 m/s^2 for a 250 kg pod
        hold(i_acc, a_acc, t_acc)
        hold(rng.uniform(2.0, 10.0), -0.3, rng.uniform(5.0, 15.0))
        t_brk = rng.uniform(6.0, 10.0)
        hold(-rng.uniform(60.0, 120.0), -v / t_brk, t_brk)
        v = 0.0
        hold(0.0, 0.0, rng.uniform(20.0, 60.0))
        if rng.random() < long_rest_prob:
            hold(0.0, 0.0, rng.uniform(120.0, 300.0))
    n = int(round(duration_s / dt_s))
    vel_a = np.array(vel[:n])
    return Profile(
        dt_s=dt_s,
        current_a=np.array(cur[:n]),
        accel_mps2=np.array(acc[:n]),
        velocity_mps=vel_a,
        rpm=vel_a / (2.0 * math.pi * WHEEL_RADIUS_M) * 60.0,
        run_starts=[s for s in starts if s < n],
    )


# ---------------------------------------------------------------------------- SOC


SIM_DT_S = 0.05
BQ_PERIOD_S = 0.25  # the cell monitor delivers a full set of voltages every 250 ms


def run_soc(
    seed: int,
    duration_s: float,
    true_soc0: float,
    init_error: float | None,
    init_std: float,
    cfg: DekfConfig | None = None,
    sensors: SensorModel | None = None,
    lead_rest_s: float = 30.0,
) -> dict[str, np.ndarray]:
    """One SOC run on the 108-cell pack. ``init_error=None``: the estimator starts from a
    stored SOC with a 1 % (1 sigma) error per cell; else from truth + ``init_error``."""
    rng = np.random.default_rng([seed, 101])
    pack = BatteryPack.hv(np.random.default_rng([seed, 1]), initial_soc=true_soc0)
    sens = Sensors(pack.n_cells, np.random.default_rng([seed, 2]), sensors or SensorModel())
    prof = pod_profile(np.random.default_rng([seed, 3]), duration_s, SIM_DT_S, lead_rest_s)
    if init_error is None:
        soc0 = pack.true_soc() + 0.01 * rng.standard_normal(pack.n_cells)
    else:
        soc0 = pack.true_soc() + init_error
    est = SocDekf(pack.n_cells, cfg or DekfConfig(), initial_soc=soc0)
    est.reset_soc(soc0, init_std)
    every = int(round(BQ_PERIOD_S / SIM_DT_S))
    t_list, err_list, true_list = [], [], []
    acc = 0.0
    for k, i_a in enumerate(prof.current_a):
        pack.step(SIM_DT_S, float(i_a))
        acc += float(i_a)
        if (k + 1) % every:
            continue
        v = sens.voltages(pack.cell_voltages_v())
        est.step(v, sens.current(float(i_a)), BQ_PERIOD_S, mean_current_a=sens.mean_current(acc / every))
        acc = 0.0
        truth = pack.true_soc()
        t_list.append((k + 1) * SIM_DT_S)
        err_list.append(est.soc - truth)
        true_list.append(truth)
    return {"t_s": np.array(t_list), "err": np.array(err_list), "true": np.array(true_list)}


def soc_step_cost_us(n_cells: int = 108, steps: int = 3000) -> float:
    """Median-of-blocks cost of one all-cells DEKF step (perf_counter_ns)."""
    rng = np.random.default_rng(7)
    est = SocDekf(n_cells, DekfConfig(), initial_soc=0.8)
    v = 3.3 + 0.002 * rng.standard_normal((steps, n_cells))
    cur = 150.0 * np.sin(np.arange(steps) * 0.05)
    for k in range(200):  # warm-up
        est.step(v[k], float(cur[k]), BQ_PERIOD_S)
    blocks = []
    block = 100
    for b in range(steps // block):
        t0 = time.perf_counter_ns()
        for k in range(b * block, (b + 1) * block):
            est.step(v[k], float(cur[k]), BQ_PERIOD_S)
        blocks.append((time.perf_counter_ns() - t0) / block / 1e3)
    return float(np.median(blocks))


def converge_time_s(t_s: np.ndarray, err: np.ndarray, tol: float = 0.02) -> np.ndarray:
    """Per cell: the first time after which |error| stays below ``tol`` to the end."""
    bad = np.abs(err) >= tol
    out = np.zeros(err.shape[1])
    for j in range(err.shape[1]):
        idx = np.nonzero(bad[:, j])[0]
        out[j] = 0.0 if idx.size == 0 else (np.inf if idx[-1] == len(t_s) - 1 else t_s[idx[-1] + 1])
    return out


# ---------------------------------------------------------------------------- ICC


@dataclass
class IccRunResult:
    latency_s: float | None  # injection -> first flag of the faulted cell (None: missed)
    method: str | None
    wrong_cells: int  # other cells flagged during the run
    hours: float


def _drive(
    pack: BatteryPack,
    det: IccDetector,
    sens: Sensors,
    prof: Profile,
    on_step: object = None,
    stop_after_flag_s: float | None = None,
    fault: tuple[int, int, float] | None = None,
) -> tuple[float | None, str | None, int, float]:
    """Step the pack through ``prof``; sample the detector at its requested period.
    ``fault = (step index, cell, r_short_ohm)``. Returns (latency, method, wrong cells,
    simulated seconds)."""
    dt = prof.dt_s
    t_since = 0.0
    t_inject: float | None = None
    fault_cell = -1
    latency: float | None = None
    method: str | None = None
    n = len(prof.current_a)
    k = 0
    t = 0.0
    while k < n:
        if fault is not None and k == fault[0]:
            pack.inject_internal_short(fault[1], fault[2])
            t_inject = t
            fault_cell = fault[1]
        i_a = float(prof.current_a[k])
        # aggregate quiet stretches (constant current) when the detector samples slowly
        m = 1
        period = det.sample_period_s
        while (
            k + m < n
            and prof.current_a[k + m] == i_a
            and (t_since + (m + 1) * dt) < period - 1e-9
            and (fault is None or k + m != fault[0])
            and m < 20
        ):
            m += 1
        pack.step(dt * m, i_a)
        k += m
        t += dt * m
        t_since += dt * m
        if t_since + 1e-9 < period:
            continue
        j = k - 1
        det.update_context(float(prof.rpm[j]), float(prof.velocity_mps[j]), float(prof.accel_mps2[j]))
        res = det.update(sens.voltages(pack.cell_voltages_v()), sens.current(i_a), t_since)
        t_since = 0.0
        if res.new_flags and t_inject is not None and latency is None:
            for f in res.new_flags:
                if f.cell == fault_cell:
                    latency = t - t_inject
                    method = f.method
                    break
        if latency is not None and stop_after_flag_s is not None:
            if t - t_inject >= latency + stop_after_flag_s:  # type: ignore[operator]
                break
    wrong = len({f.cell for f in det._latched.values() if f.cell != fault_cell})
    return latency, method, wrong, t


def run_icc_fault(
    seed: int,
    r_short_ohm: float,
    cfg: IccConfig,
    warmup_s: float = 150.0,
    observe_s: float = 30.0,
    sensors: SensorModel | None = None,
) -> IccRunResult:
    """Inject an internal short on a random cell during a dynamic phase after warm-up."""
    rng = np.random.default_rng([seed, 11])
    pack = BatteryPack.hv(np.random.default_rng([seed, 12]), initial_soc=rng.uniform(0.5, 0.9))
    sens = Sensors(pack.n_cells, np.random.default_rng([seed, 13]), sensors or SensorModel())
    prof = pod_profile(np.random.default_rng([seed, 14]), warmup_s + 900.0, SIM_DT_S)
    starts = [s for s in prof.run_starts if s * SIM_DT_S >= warmup_s]
    k_inj = starts[0] + int(rng.uniform(0.0, 25.0) / SIM_DT_S)
    cell = int(rng.integers(pack.n_cells))
    end = min(len(prof.current_a), k_inj + int(observe_s / SIM_DT_S))
    sub = Profile(
        prof.dt_s,
        prof.current_a[:end],
        prof.accel_mps2[:end],
        prof.velocity_mps[:end],
        prof.rpm[:end],
    )
    det = IccDetector(pack.n_cells, cfg)
    lat, method, wrong, t = _drive(pack, det, sens, sub, fault=(k_inj, cell, r_short_ohm))
    return IccRunResult(lat, method, wrong, t / 3600.0)


def run_icc_nominal(
    seed: int, duration_s: float, cfg: IccConfig, sensors: SensorModel | None = None
) -> IccRunResult:
    """A healthy pack through runs and rests: every flag is a false alarm."""
    rng = np.random.default_rng([seed, 21])
    pack = BatteryPack.hv(np.random.default_rng([seed, 22]), initial_soc=rng.uniform(0.75, 0.95))
    sens = Sensors(pack.n_cells, np.random.default_rng([seed, 23]), sensors or SensorModel())
    prof = pod_profile(np.random.default_rng([seed, 24]), duration_s, SIM_DT_S, long_rest_prob=0.3)
    det = IccDetector(pack.n_cells, cfg)
    _, _, wrong, t = _drive(pack, det, sens, prof)
    return IccRunResult(None, None, wrong, t / 3600.0)
