"""SOC section of the BMS benchmark: the DEKF on the simulated pack, the conservative figure
it reports, the cell model it was given, and the check against PyBaMM.

``soc_section(quick)`` returns the ``soc`` block of ``bench-results/bms.json``
(``bench/bms_bench.py`` calls it). Run alone from the repository root::

    python -m bench.soc_bench [--quick] [--no-pybamm] [--out FILE]

Keys (fractions in %):

* today's: ``rmse_pct``, ``pack_rmse_pct``, ``worst_cell_rmse_pct``, ``max_error_pct`` (the
  RMSE run: 108 cells from a stored SOC with 1 % error, prior sigma 2 %, true SOC from 95 %,
  the repeated pod profile; now over ``RMSE_SEEDS`` seeds, not one), ``rmse_run``,
  ``converge_s_from_20pct``, ``convergence``, ``step_cost_us_all_cells`` (and its min
  block), as ``bench.bms_bench`` measured them;
* ``max_overestimate_pct``: the largest estimate-minus-truth of the weakest cell over the
  runs, for the estimate the BMS reports of it (the pack SOC the power node sends: the
  weakest cell's lower confidence bound) against the lowest true SOC -- the safety figure,
  as in a scenario's ``summary.json``; ``reported_weakest_rmse_pct``: how far that figure
  sits from the true weakest cell on average; ``weakest_central_max_overestimate_pct``: the
  same overestimate for the lowest central estimate;
* ``pybamm_rmse_pct``, ``pybamm_max_overestimate_pct`` and the rest of
  ``bench.bms_pybamm.pybamm_check`` (None when PyBaMM is not installed: the ``bench`` extra);
* ``cell_model``: the firmware's frozen HV cell model against the plant's nominal cell and
  the characterised sample cell's truth.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

RMSE_SEEDS = 3
TARGETS = {
    "soc_rmse_pct": 1.0,
    "soc_max_overestimate_pct": 1.0,
    "soc_pybamm_rmse_pct": 2.0,
}


def _bb() -> Any:
    """``bench.bms_bench``, imported late (it imports this module)."""
    from bench import bms_bench

    return bms_bench


def run_soc_detailed(seed: int, duration_s: float, true_soc0: float,
                     init_std: float = 0.02) -> dict[str, np.ndarray]:
    """``bench.bms_bench.run_soc``'s RMSE run (the same seeds and draws, stored-SOC start),
    also recording every cell's lower confidence bound."""
    from firmware.bms.soc_dekf import DekfConfig, SocDekf
    from sim_backend.battery import BatteryPack

    bb = _bb()
    rng = np.random.default_rng([seed, 101])
    pack = BatteryPack.hv(np.random.default_rng([seed, 1]), initial_soc=true_soc0)
    sens = bb.Sensors(pack.n_cells, np.random.default_rng([seed, 2]), bb.SensorModel())
    prof = bb.pod_profile(np.random.default_rng([seed, 3]), duration_s, bb.SIM_DT_S, 30.0)
    soc0 = pack.true_soc() + 0.01 * rng.standard_normal(pack.n_cells)
    est = SocDekf(pack.n_cells, DekfConfig(), initial_soc=soc0)
    est.reset_soc(soc0, init_std)
    every = int(round(bb.BQ_PERIOD_S / bb.SIM_DT_S))
    t_l, err_l, true_l, low_l = [], [], [], []
    acc = 0.0
    for k, i_a in enumerate(prof.current_a):
        pack.step(bb.SIM_DT_S, float(i_a))
        acc += float(i_a)
        if (k + 1) % every:
            continue
        v = sens.voltages(pack.cell_voltages_v())
        i_mean = sens.mean_current(acc / every)
        est.step(v, sens.current(float(i_a)), bb.BQ_PERIOD_S, mean_current_a=i_mean)
        acc = 0.0
        truth = pack.true_soc()
        t_l.append((k + 1) * bb.SIM_DT_S)
        err_l.append(est.soc - truth)
        true_l.append(truth)
        low_l.append(est.soc_lower())
    return {"t_s": np.array(t_l), "err": np.array(err_l), "true": np.array(true_l),
            "low": np.array(low_l)}


def cell_model_section() -> dict[str, object]:
    """The frozen HV cell model next to the plant's nominal cell and the sample's truth."""
    from bench.cell_characterisation import _truth_of, plant_sample
    from firmware.bms.cell_model import HV_CELL
    from sim_backend.battery import CellParams

    _, _, sample = plant_sample("hv")
    nominal = CellParams()
    keys = ("capacity_ah", "r0_ohm", "r1_ohm", "tau1_s", "r2_ohm", "tau2_s")
    return {
        "firmware": {k: getattr(HV_CELL, k) for k in keys},
        "plant_nominal": {k: getattr(nominal, k) for k in keys},
        "sample_cell_truth": _truth_of(sample),
        "ocv_points": len(HV_CELL.ocv_points),
        "source": HV_CELL.source,
    }


def soc_section(quick: bool, pybamm: bool = True) -> dict[str, object]:
    """The ``soc`` block of bench-results/bms.json (module docstring)."""
    bb = _bb()
    duration = 1200.0 if quick else 2400.0
    seeds = 2 if quick else RMSE_SEEDS
    runs = [run_soc_detailed(s, duration, 0.95) for s in range(seeds)]
    err = np.concatenate([r["err"] for r in runs])
    per_cell = np.sqrt(np.mean(np.concatenate([r["err"] for r in runs]) ** 2, axis=0))
    weak_true = np.concatenate([r["true"].min(axis=1) for r in runs])
    weak_est = np.concatenate([(r["err"] + r["true"]).min(axis=1) for r in runs])
    weak_low = np.concatenate([r["low"].min(axis=1) for r in runs])
    out: dict[str, object] = {
        "rmse_pct": 100.0 * float(np.sqrt(np.mean(err**2))),
        "pack_rmse_pct": 100.0 * float(np.sqrt(np.mean(err.mean(axis=1) ** 2))),
        "worst_cell_rmse_pct": 100.0 * float(per_cell.max()),
        "max_error_pct": 100.0 * float(np.abs(err).max()),
        "max_overestimate_pct": 100.0 * float(np.max(weak_low - weak_true)),
        "weakest_central_max_overestimate_pct": 100.0 * float(np.max(weak_est - weak_true)),
        "reported_weakest_rmse_pct": 100.0 * float(np.sqrt(np.mean((weak_low - weak_true)
                                                                    ** 2))),
        "rmse_run": {
            "duration_s": float(runs[0]["t_s"][-1]),
            "seeds": seeds,
            "true_soc_start_end": [float(runs[0]["true"][0].mean()),
                                   float(runs[0]["true"][-1].mean())],
            "init": "stored SOC with 1 % (1 sigma) error per cell, prior sigma 2 %",
        },
    }
    # convergence and step cost exactly as bench.bms_bench measures them
    legacy = bb.soc_section(quick)
    for key in ("converge_s_from_20pct", "convergence", "convergence_note",
                "step_cost_us_all_cells", "step_cost_us_all_cells_min_block"):
        out[key] = legacy[key]
    out["cell_model"] = cell_model_section()
    if pybamm:
        try:
            from bench.bms_pybamm import pybamm_check

            out.update(pybamm_check(quick))
        except ImportError as exc:
            out["pybamm_rmse_pct"] = None
            out["pybamm_max_overestimate_pct"] = None
            out["pybamm_note"] = f"PyBaMM not installed (the bench extra): {exc}"
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-pybamm", action="store_true")
    ap.add_argument("--out", default=None, help="write the section as JSON here")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    sec = soc_section(args.quick, pybamm=not args.no_pybamm)
    sec["wall_s"] = time.perf_counter() - t0
    text = json.dumps(sec, indent=2, default=float)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
