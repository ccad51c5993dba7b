"""State of health of every cell from the SOC filter's parameter filter, and the
connection check.

The dual EKF (``firmware.bms.soc_dekf``) estimates each cell's R0 and, when its capacity
prior is open, its capacity. This module turns those estimates into a report:

* **Resistance.** R0 of each cell against the pack's median (cells of one lot age alike, so
  the median is the reference; the fitted ``HV_CELL.r0_ohm`` would mix in temperature and the
  lot's offset). R0 is observable at every current step: it is reported once the parameter
  filter has seen ``min_param_updates`` readings under current and the cell's R0 sigma is
  below ``r0_settled_std_ohm``. Each cell's first settled R0 of the session is its
  baseline.
* **Connections.** A resistance that grows while the pod runs is a connection working loose
  (a tab, a bus-bar bolt): a cell ages over months, not minutes. A cell whose R0 rose since
  its baseline by ``connection_rise_rel`` times the pack median is flagged ``connection``;
  one that is high against the median (``resistance_rel_high``) without such a rise is
  flagged ``resistance_high`` -- an aged cell, or a connection that was already bad when
  the BMS started (the two cannot be told apart without a trend).
* **Capacity.** Capacity enters the voltage only through the SOC change it causes, times the
  OCV slope: over a pod run (a few % SOC, mostly on the LFP plateau) it is barely
  observable, and estimating it inside the SOC filter lets it wander with every model error
  (measured: it cost the bench's SOC RMSE half a percent). So the filter keeps its capacity
  fixed and this module estimates it apart, by Plett's two-point method: between two
  instants at which the voltage pinned a cell's SOC (its sigma below
  ``capacity_anchor_std``: a knee, a long rest) the counted charge over the SOC change is one
  observation of the capacity, weighted by both SOC variances. ``capacity_low`` is flagged
  only for a cell whose capacity sigma is below ``capacity_settled_rel`` of nominal and whose
  estimate is below ``capacity_rel_low`` of the pack median; until then the report says the
  capacity is not observed (``capacity_observed`` False).

Pure computation: no I/O, no clock (the caller passes the filter, its time and the
charge counted since the last call).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware.bms.soc_dekf import SocDekf

#: flag kinds of a report
CONNECTION, RESISTANCE_HIGH, CAPACITY_LOW = "connection", "resistance_high", "capacity_low"


@dataclass(frozen=True)
class SohConfig:
    min_param_updates: int = 4
    r0_settled_std_ohm: float = 1.5e-4
    #: R0 above this times the pack median: resistance_high (an aged cell's R0 has grown by
    #: half or more at end of life; the lot's spread is ~5 %)
    resistance_rel_high: float = 1.35
    #: R0 risen since its baseline by this times the pack median: connection
    connection_rise_rel: float = 0.3
    #: a capacity is reported once its sigma is below this fraction of nominal
    capacity_settled_rel: float = 0.02
    capacity_rel_low: float = 0.9
    #: an SOC estimate counts as pinned by the voltage below this sigma; two pinned
    #: estimates at least ``capacity_min_dsoc`` apart are one capacity observation
    capacity_anchor_std: float = 0.01
    capacity_min_dsoc: float = 0.1
    #: ... taken only after the pack has rested this long below C/20 (the voltage relaxed:
    #: three times the slow RC branch's time constant)
    capacity_rest_s: float = 300.0


@dataclass(frozen=True)
class SohReport:
    """The cells' state of health (arrays per cell; NaN before a value is settled)."""

    r0_ohm: np.ndarray
    #: R0 over the pack median R0
    resistance_rel: np.ndarray
    #: R0 now minus the cell's first settled R0 of the session
    r0_rise_ohm: np.ndarray
    capacity_ah: np.ndarray
    capacity_std_ah: np.ndarray
    #: capacity over the nominal capacity (the SOH in the capacity sense)
    capacity_rel: np.ndarray
    capacity_observed: np.ndarray
    #: (cell, kind) of every flagged cell, by cell index
    flags: tuple[tuple[int, str], ...]
    settled: bool


class SohTracker:
    """Keeps each cell's baseline R0, the first time each flag was raised, and the
    two-point capacity estimate; builds a ``SohReport`` from the filter every cycle."""

    def __init__(self, n_cells: int, config: SohConfig | None = None) -> None:
        self.config = config if config is not None else SohConfig()
        self.n_cells = n = int(n_cells)
        self._baseline = np.full(n, np.nan)
        #: (cell, kind) -> time (ns) the flag was first raised
        self.first_flag_ns: dict[tuple[int, str], int] = {}
        # capacity by weighted least squares on dSOC = dAh / Q between pairs of SOC
        # estimates that the voltage pinned (sigma below capacity_anchor_std): the anchor's
        # SOC and the charge counted at it, and the sums of the fit of 1/Q
        self._ah = 0.0
        self._anchor_soc = np.full(n, np.nan)
        self._anchor_var = np.zeros(n)
        self._anchor_ah = np.zeros(n)
        self._sxx = np.zeros(n)
        self._sxy = np.zeros(n)
        self._t_last_ns: int | None = None
        self._rest_s = 0.0
        self.last: SohReport | None = None

    def update(self, filt: SocDekf, t_ns: int = 0, charge_ah: float | None = None) -> SohReport:
        """One report from the filter's present estimates. ``charge_ah``: the charge the pack
        delivered since the last call (Ah, + = discharge), for the capacity estimate; None
        leaves the capacity at the filter's."""
        cfg = self.config
        r0, r0_std = filt.r0_ohm, filt.r0_std_ohm
        enough = filt.param_updates >= cfg.min_param_updates
        settled_now = enough & (r0_std < cfg.r0_settled_std_ohm)
        new = settled_now & np.isnan(self._baseline)
        self._baseline[new] = r0[new]
        have = ~np.isnan(self._baseline)
        r0_rep = np.where(have, r0, np.nan)
        median = float(np.median(r0[have])) if have.any() else float("nan")
        rel = r0_rep / median if have.any() else np.full(self.n_cells, np.nan)
        rise = r0_rep - self._baseline
        if charge_ah is not None and self._t_last_ns is not None and t_ns > self._t_last_ns:
            dt = (t_ns - self._t_last_ns) * 1e-9
            quiet = abs(charge_ah) * 3600.0 / dt < filt.config.capacity_ah / 20.0
            self._rest_s = self._rest_s + dt if quiet else 0.0
        self._t_last_ns = t_ns
        cap, cap_std, observed = self._capacity(filt, charge_ah)
        nominal_q = filt.config.capacity_ah
        flags: list[tuple[int, str]] = []
        if have.any():
            conn = have & (rise > cfg.connection_rise_rel * median)
            high = have & ~conn & (rel > cfg.resistance_rel_high)
            flags += [(int(j), CONNECTION) for j in np.flatnonzero(conn)]
            flags += [(int(j), RESISTANCE_HIGH) for j in np.flatnonzero(high)]
        if observed.any():
            q_med = float(np.median(cap[observed]))
            low = observed & (cap < cfg.capacity_rel_low * q_med)
            flags += [(int(j), CAPACITY_LOW) for j in np.flatnonzero(low)]
        for f in flags:
            self.first_flag_ns.setdefault(f, int(t_ns))
        rep = SohReport(r0_rep, rel, rise, cap, cap_std, cap / nominal_q, observed,
                        tuple(sorted(flags)), bool(have.any()))
        self.last = rep
        return rep

    def _capacity(self, filt: SocDekf, charge_ah: float | None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each cell's capacity (Ah), its sigma and whether it was observed. Between two
        instants at which the filter's SOC sigma is below ``capacity_anchor_std`` (the
        voltage pinned it: a knee, a long rest), the counted charge over the SOC change
        is one observation of Q, weighted by the SOC variances (Plett's weighted least
        squares on 1/Q). Only relaxed instants count: after ``capacity_rest_s`` at rest."""
        cfg = self.config
        q_nom = filt.config.capacity_ah
        if charge_ah is None:
            std = filt.capacity_std_ah
            return filt.capacity_ah, std, (std > 0) & (std < cfg.capacity_settled_rel * q_nom)
        self._ah += float(charge_ah)
        soc, var = filt.soc, filt.soc_std ** 2
        pinned = (var < cfg.capacity_anchor_std ** 2) & (self._rest_s >= cfg.capacity_rest_s)
        have = pinned & ~np.isnan(self._anchor_soc)
        d_soc = self._anchor_soc - soc  # + when discharged
        d_ah = self._ah - self._anchor_ah
        use = have & (np.abs(d_soc) >= cfg.capacity_min_dsoc)
        if use.any():
            w = 1.0 / (var + self._anchor_var)
            self._sxx[use] += (w * d_ah * d_ah)[use]
            self._sxy[use] += (w * d_ah * d_soc)[use]
        # a pinned cell re-anchors whenever it used a pair or had none yet
        anchor = pinned & (use | np.isnan(self._anchor_soc))
        self._anchor_soc[anchor] = soc[anchor]
        self._anchor_var[anchor] = var[anchor]
        self._anchor_ah[anchor] = self._ah
        fitted = self._sxx > 0.0
        inv_q = np.where(fitted, self._sxy / np.where(fitted, self._sxx, 1.0), 1.0 / q_nom)
        inv_q = np.clip(inv_q, 1.0 / (2.0 * q_nom), 2.0 / q_nom)
        cap = np.where(fitted, 1.0 / inv_q, q_nom)
        # sigma of 1/Q is 1/sqrt(sxx); of Q, Q^2 times that
        std = np.where(fitted, cap * cap / np.sqrt(np.where(fitted, self._sxx, 1.0)), np.inf)
        return cap, std, fitted & (std < cfg.capacity_settled_rel * q_nom)

    def summary(self) -> dict[str, object]:
        """Plain data for a node summary: the flags and the extremes, rounded."""
        rep = self.last
        if rep is None or not rep.settled:
            return {"settled": False, "flags": []}
        rel = rep.resistance_rel
        j_hi = int(np.nanargmax(rel))
        obs = rep.capacity_observed
        out: dict[str, object] = {
            "settled": True,
            "flags": [{"cell": c, "kind": k,
                       "first_t_s": round(self.first_flag_ns[(c, k)] * 1e-9, 3),
                       "resistance_rel": round(float(rep.resistance_rel[c]), 3),
                       "r0_rise_mohm": round(float(rep.r0_rise_ohm[c]) * 1e3, 4),
                       "capacity_rel": round(float(rep.capacity_rel[c]), 4)
                       if obs[c] else None}
                      for c, k in rep.flags],
            "resistance_rel_max": round(float(rel[j_hi]), 3),
            "resistance_rel_max_cell": j_hi,
            "r0_median_mohm": round(float(np.nanmedian(rep.r0_ohm)) * 1e3, 4),
            "capacity_observed_cells": int(np.count_nonzero(obs)),
        }
        if obs.any():
            q = np.where(obs, rep.capacity_rel, np.inf)
            j_lo = int(np.argmin(q))
            out["capacity_rel_min"] = round(float(q[j_lo]), 4)
            out["capacity_rel_min_cell"] = j_lo
        return out
