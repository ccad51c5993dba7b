"""The SOC filter against a cell no one here wrote: PyBaMM's LFP parameter set Prada2013.

Run from the repository root (needs the ``bench`` extra: ``pip install -e '.[dev,bench]'``)::

    python -m bench.bms_pybamm [--quick] [--model SPM|SPMe]

1. The PyBaMM cell is characterised by the same procedure as the plant's sample cells
   (``bench/cell_characterisation.py``: OCV test and pulse test through a lab cycler's noise),
   and the DEKF is given the fitted model (``firmware.bms.soc_dekf.config_for``): it knows
   nothing of the cell but what the tests measured.
2. The cell is driven by the pod's current profile (``bench.bms_bench.pod_profile``: the
   108-cell pack's current, scaled to this cell by C-rate), from 95 % SOC as the bench's
   RMSE run. Its voltage is read through a BQ-like chain every 250 ms: a static offset per
   input (the imperfection table's ``bq769x0.cell_offset_v``), white noise (the BQ model's
   ``CELL_ADC_NOISE_V``) and the ADC's 0.382 mV step; the current through a Hall sensor with
   the bench's bias and noise, scaled like the current.
3. The filter starts from a stored SOC with 1 % (1 sigma) error, prior sigma 2 %, as the
   bench's RMSE run does, over ``SENSOR_SEEDS`` draws of the sensor errors and the start
   (the PyBaMM run is the expensive part and is shared); and, as a second figure, boots from
   the rest voltages after the profile's 30 s lead rest.

Truth is PyBaMM's own SOC, linear in lithium stoichiometry between its 0 % and 100 % OCV
limits: SOC(t) = SOC0 - (discharged charge) / Q, with Q from PyBaMM's electrode
state-of-health solver. The filter's 0 % and 100 % are where the characterisation's cut-offs
put them, so the comparison includes that definitional gap, as a real cell would.

PyBaMM is a bench dependency only: nothing outside ``bench/`` imports it.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.cell_characterisation import (
    CellFit,
    Datasheet,
    LabChannel,
    Log,
    Step,
    characterise,
)

PARAMETER_SET = "Prada2013"
#: the pack cell the pod profile's currents are for (firmware.bms.cell_model.HV_CELL, Ah)
PACK_CELL_AH = 25.0
START_SOC = 0.95
SENSOR_SEEDS = 8
LSB_V = 0.382e-3
BQ_PERIOD_S = 0.25


def _pybamm() -> Any:
    os.environ.setdefault("PYBAMM_DISABLE_TELEMETRY", "true")
    import pybamm

    pybamm.set_logging_level("ERROR")
    return pybamm


def bq_noise_v() -> float:
    """The BQ769x0 model's cell-ADC noise (1 sigma per reading)."""
    from sim_backend.models import bq769x0

    # TODO(integrator): once sim_backend.models.bq769x0.CELL_ADC_NOISE_V is merged, drop
    # this fallback (0.38 mV: one ADC LSB, the figure that constant carries)
    return float(getattr(bq769x0, "CELL_ADC_NOISE_V", 0.38e-3))


def bq_offset_std_v() -> float:
    """The BQ769x0's per-input static offset (1 sigma), from the imperfection table."""
    from sim_backend.imperfections import TERMS

    term = TERMS.get("bq769x0.cell_offset_v")
    # TODO(integrator): the term comes with the BQ769x0 model's offsets; 1 mV until then
    return float(term.sigma) if term is not None else 1.0e-3


# ---------------------------------------------------------------------------- the cell


class PybammCell:
    """A PyBaMM cell driven by ``Step`` schedules (``bench.cell_characterisation.Cell``); its
    state carries over from one schedule to the next."""

    def __init__(self, model_name: str = "SPM", initial_soc: float = 0.5) -> None:
        pb = _pybamm()
        self.pb = pb
        self.params = pb.ParameterValues(PARAMETER_SET)
        self.model = getattr(pb.lithium_ion, model_name)()
        self.initial_soc = initial_soc
        self._last: Any = None
        self.t_s = 0.0

    def datasheet(self, pulse_c_rate: float = 6.0) -> Datasheet:
        p = self.params
        return Datasheet(f"PyBaMM {PARAMETER_SET}", float(p["Nominal cell capacity [A.h]"]),
                         float(p["Upper voltage cut-off [V]"]),
                         float(p["Lower voltage cut-off [V]"]), pulse_c_rate)

    def capacity_ah(self) -> float:
        """Capacity between PyBaMM's 0 % and 100 % SOC (electrode SOH solver)."""
        pb = self.pb
        lp = pb.LithiumIonParameters()
        p = self.params
        esoh = pb.lithium_ion.ElectrodeSOHSolver(p, param=lp)
        sol = esoh.solve({"Q_n": p.evaluate(lp.n.Q_init), "Q_p": p.evaluate(lp.p.Q_init),
                          "Q_Li": p.evaluate(lp.Q_Li_particles_init)})
        return float(sol["Q"])

    @staticmethod
    def _text(st: Step) -> str:
        if st.kind == "rest":
            return f"Rest for {st.duration_s:.6g} seconds"
        if st.kind == "cv":
            return (f"Hold at {st.voltage_v:.6g} V for {st.duration_s:.6g} seconds or until "
                    f"{st.i_cutoff_a:.6g} A")
        verb = "Discharge" if st.current_a > 0 else "Charge"
        text = f"{verb} at {abs(st.current_a):.6g} A for {st.duration_s:.6g} seconds"
        if st.v_limit_v is not None:
            text += f" or until {st.v_limit_v:.6g} V"
        return text

    def run(self, steps: Sequence[Step]) -> Log:
        pb = self.pb
        exp = pb.Experiment([pb.step.string(self._text(s), period=f"{s.period_s} seconds")
                             for s in steps])
        model = self.model if self._last is None else \
            self.model.set_initial_conditions_from(self._last, inplace=False)
        sim = pb.Simulation(model, parameter_values=self.params, experiment=exp)
        sol = sim.solve(initial_soc=self.initial_soc if self._last is None else None)
        self._last = sol
        t_all, i_all, v_all, k_all = [], [], [], []
        for k, sub in enumerate(s for cyc in sol.cycles for s in cyc.steps):
            t = sub["Time [s]"].entries
            i = sub["Current [A]"].entries
            v = sub["Voltage [V]"].entries
            keep = slice(1, None)  # the first point is the previous interval's end
            t_all.append(t[keep] - t[0] + 0.0)
            i_all.append(i[keep])
            v_all.append(v[keep])
            k_all.append(np.full(len(t) - 1, k))
        # absolute times: each step starts where the previous one ended
        out_t = []
        t0 = self.t_s
        for t in t_all:
            out_t.append(t0 + t)
            t0 = out_t[-1][-1] if len(t) else t0
        self.t_s = t0
        return Log(np.concatenate(out_t), np.concatenate(i_all), np.concatenate(v_all),
                   np.concatenate(k_all))

    def drive(self, t_s: np.ndarray, current_a: np.ndarray, soc0: float,
              t_out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A fresh cell at ``soc0`` under the current profile; voltage and discharged
        charge (Ah) at ``t_out``."""
        pb = self.pb
        p = self.params.copy()
        p["Current function [A]"] = pb.Interpolant(t_s, current_a, pb.t, interpolator="linear")
        sim = pb.Simulation(self.model, parameter_values=p)
        sol = sim.solve(t_eval=[float(t_out[0]), float(t_out[-1])], t_interp=t_out,
                        initial_soc=soc0)
        return sol["Voltage [V]"].entries, sol["Discharge capacity [A.h]"].entries


# ---------------------------------------------------------------------------- the check


@dataclass
class DriveTruth:
    t_s: np.ndarray  # sample times (every BQ_PERIOD_S)
    v_true: np.ndarray
    soc_true: np.ndarray
    i_sample: np.ndarray  # current at the sample
    i_mean: np.ndarray  # mean current over the interval ending at the sample


def drive_truth(cell: PybammCell, q_ref_ah: float, duration_s: float, seed: int = 0
                ) -> DriveTruth:
    from bench.bms_bench import SIM_DT_S, pod_profile

    prof = pod_profile(np.random.default_rng([seed, 3]), duration_s, SIM_DT_S, 30.0)
    scale = cell.datasheet().nominal_capacity_ah / PACK_CELL_AH
    cur = prof.current_a * scale
    t = np.arange(len(cur)) * SIM_DT_S
    t_out = np.arange(0.0, t[-1] + 1e-9, BQ_PERIOD_S)
    v, q_out = cell.drive(t, cur, START_SOC, t_out)
    every = int(round(BQ_PERIOD_S / SIM_DT_S))
    i_mean = np.r_[cur[0], cur[: (len(t_out) - 1) * every].reshape(-1, every).mean(axis=1)]
    return DriveTruth(t_out, v, START_SOC - q_out / q_ref_ah, np.interp(t_out, t, cur), i_mean)


def run_filter(fit: CellFit, truth: DriveTruth, seed: int, boot_from_rest: bool,
               nominal_ah: float) -> dict[str, np.ndarray]:
    """The DEKF with the fitted model on the truth read through the BQ-like chain."""
    from bench.bms_bench import SensorModel
    from firmware.bms.cell_model import CellModel
    from firmware.bms.ocv_lfp import OcvCurve
    from firmware.bms.soc_dekf import SocDekf, config_for

    rng = np.random.default_rng([seed, 41])
    k_i = nominal_ah / PACK_CELL_AH
    sens = SensorModel()
    offset = bq_offset_std_v() * rng.standard_normal()
    noise = bq_noise_v()
    model = CellModel(fit.name, fit.capacity_ah, fit.r0_ohm, fit.r1_ohm, fit.tau1_s,
                      fit.r2_ohm, fit.tau2_s, fit.ocv_points, "bench.bms_pybamm")
    est = SocDekf(1, config_for(model), ocv=OcvCurve(fit.ocv_points))
    n = len(truth.t_s)
    v = truth.v_true + offset + noise * rng.standard_normal(n)
    v = np.round(v / LSB_V) * LSB_V
    i_meas = truth.i_sample + k_i * (sens.current_bias_a
                                     + sens.current_noise_a * rng.standard_normal(n))
    i_cc = truth.i_mean + k_i * (sens.current_bias_a + sens.cc_noise_a * rng.standard_normal(n))
    soc_stored = truth.soc_true[0] + 0.01 * rng.standard_normal()
    err, low = np.full(n, np.nan), np.full(n, np.nan)
    start = 0
    if boot_from_rest:
        start = 4
        est.init_from_rest_voltages(v[:4].mean(keepdims=True), readings=4)
    else:
        est.reset_soc(soc_stored, 0.02)
    for k in range(start, n):
        est.step(v[k : k + 1], float(i_meas[k]), BQ_PERIOD_S, mean_current_a=float(i_cc[k]))
        err[k] = est.soc[0] - truth.soc_true[k]
        low[k] = est.soc_lower()[0] - truth.soc_true[k]
    return {"err": err[start:], "low": low[start:]}


def pybamm_check(quick: bool = False, model_name: str = "SPM") -> dict[str, object]:
    """Characterise the PyBaMM cell, drive it with the pod profile, and score the DEKF."""
    t0 = time.perf_counter()
    cell = PybammCell(model_name)
    ds = cell.datasheet()
    fit = characterise(cell, ds, LabChannel(), np.random.default_rng([7, 2]), quick)
    t_char = time.perf_counter() - t0
    q_ref = cell.capacity_ah()
    duration = 600.0 if quick else 1200.0
    truth = drive_truth(PybammCell(model_name), q_ref, duration)
    seeds = 3 if quick else SENSOR_SEEDS
    runs = [run_filter(fit, truth, s, False, ds.nominal_capacity_ah) for s in range(seeds)]
    boots = [run_filter(fit, truth, s, True, ds.nominal_capacity_ah) for s in range(seeds)]
    err = np.concatenate([r["err"] for r in runs])
    low = np.concatenate([r["low"] for r in runs])
    berr = np.concatenate([r["err"] for r in boots])
    blow = np.concatenate([r["low"] for r in boots])
    return {
        "pybamm_rmse_pct": 100.0 * float(np.sqrt(np.mean(err**2))),
        "pybamm_max_error_pct": 100.0 * float(np.max(np.abs(err))),
        "pybamm_max_overestimate_pct": 100.0 * float(np.max(low)),
        "pybamm_central_max_overestimate_pct": 100.0 * float(np.max(err)),
        "pybamm_boot_from_rest": {
            "rmse_pct": 100.0 * float(np.sqrt(np.mean(berr**2))),
            "max_overestimate_pct": 100.0 * float(np.max(blow)),
            "central_max_overestimate_pct": 100.0 * float(np.max(berr)),
        },
        "pybamm_setup": {
            "parameter_set": PARAMETER_SET, "model": model_name,
            "capacity_ah_pybamm": q_ref, "profile_s": duration, "start_soc": START_SOC,
            "true_soc_end": float(truth.soc_true[-1]), "sensor_seeds": seeds,
            "bq_noise_v": bq_noise_v(), "bq_offset_std_v": bq_offset_std_v(),
            "fit": {"capacity_ah": fit.capacity_ah, "r0_ohm": fit.r0_ohm,
                    "r1_ohm": fit.r1_ohm, "tau1_s": fit.tau1_s, "r2_ohm": fit.r2_ohm,
                    "tau2_s": fit.tau2_s, "ocv_points": len(fit.ocv_points),
                    "test_hours": fit.test_hours,
                    "pulse_rms_residual_mv": [1e3 * p.rms_residual_v for p in fit.pulses]},
            "wall_s": {"characterisation": t_char, "total": time.perf_counter() - t0},
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="coarser tests, shorter profile")
    ap.add_argument("--model", default="SPM", choices=("SPM", "SPMe"))
    args = ap.parse_args(argv)
    res = pybamm_check(args.quick, args.model)
    print(json.dumps(res, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
