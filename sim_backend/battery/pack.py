"""Series battery pack of LiFePO4 cells: the simulation's ground truth.

Each cell is a second-order equivalent circuit

    v_term = OCV(soc) + M*h - v1 - v2 - R0*i_cell          (i_cell > 0: discharge)
    dv1/dt = -v1/(R1*C1) + i_cell/C1,   dv2/dt = -v2/(R2*C2) + i_cell/C2
    dsoc/dt = -i_cell / (3600 * Q_ah)

with an optional one-state hysteresis h in [-1, 1] (Plett's ESC form, off by default), a
lumped thermal node per cell (Joule heat in R0, R1, R2 and in a fault short, Newton cooling
to the ambient) and resistances that may fall with temperature. All cells are updated with
array operations: one ``step`` advances the whole pack, no Python loop over cells.

Currents: the load current (pack current in A, + = discharge) flows through every cell;
each cell additionally supplies its balancing bleed current (set by the BQ769x0 model) and,
when an internal short is injected, the current through the short resistance, which sits
across the electrodes inside the can (it drains the cell and heats it, but is never seen by
the current sensor). A tab-resistance fault adds series resistance between the cell and its
voltage-sense point, so the measured cell voltage drops by R_tab * I_load; a loosening tab
(``inject_tab_ramp``) is one whose resistance grows with time. An aged cell
(``inject_aging``) has lost capacity and gained resistance.

Everything random comes from the ``numpy.random.Generator`` handed in, so a pack is fully
deterministic for a given generator state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_backend.battery.ocv import OcvTable


@dataclass(frozen=True)
class CellParams:
    """Nominal cell (a high-power LFP pouch in the 20-30 Ah class)."""

    capacity_ah: float = 25.0
    r0_ohm: float = 1.3e-3
    r1_ohm: float = 0.7e-3
    tau1_s: float = 6.0
    r2_ohm: float = 0.8e-3
    tau2_s: float = 90.0
    coulomb_efficiency: float = 1.0
    #: hysteresis amplitude (V) and rate (per unit SOC throughput); 0 V disables it
    hysteresis_v: float = 0.0
    hysteresis_rate: float = 40.0
    #: lumped thermal node: J/K and K/W to the ambient
    heat_capacity_j_per_k: float = 650.0
    thermal_resistance_k_per_w: float = 4.0
    #: resistances scale with exp(-k * (T - T_ref)); 0 disables the dependence
    resistance_temp_coeff_per_c: float = 0.0
    reference_temp_c: float = 25.0
    #: bleed current of a cell whose balancing switch is on (boolean mask form)
    balance_current_a: float = 0.1


@dataclass(frozen=True)
class CellSpread:
    """Cell-to-cell manufacturing spread (1-sigma, relative unless noted)."""

    capacity_rel: float = 0.02
    resistance_rel: float = 0.05
    tau_rel: float = 0.05
    soc_abs: float = 0.01


#: an LV pack cell: smaller, higher resistance
LV_CELL = CellParams(
    capacity_ah=10.0, r0_ohm=3.5e-3, r1_ohm=1.8e-3, r2_ohm=2.0e-3, heat_capacity_j_per_k=260.0
)


def _spread_factor(rng: np.random.Generator, n: int, sigma: float) -> np.ndarray:
    """Multiplicative spread 1 + sigma*N(0,1), kept positive."""
    return np.clip(1.0 + sigma * rng.standard_normal(n), 0.5, 1.5)


class BatteryPack:
    """N LiFePO4 cells in series, vectorised."""

    def __init__(
        self,
        n_cells: int,
        rng: np.random.Generator,
        cell: CellParams | None = None,
        spread: CellSpread | None = None,
        initial_soc: float | np.ndarray = 0.9,
        ambient_c: float = 25.0,
        ocv: OcvTable | None = None,
    ) -> None:
        if n_cells < 1:
            raise ValueError("a pack needs at least one cell")
        self.n_cells = int(n_cells)
        self.cell = cell if cell is not None else CellParams()
        self.spread = spread if spread is not None else CellSpread()
        self.ocv = ocv if ocv is not None else OcvTable()
        n, c, s = self.n_cells, self.cell, self.spread
        # draw order is fixed so a given generator always builds the same pack
        self.capacity_ah = c.capacity_ah * _spread_factor(rng, n, s.capacity_rel)
        self._r0_base = c.r0_ohm * _spread_factor(rng, n, s.resistance_rel)
        self._r1_base = c.r1_ohm * _spread_factor(rng, n, s.resistance_rel)
        self._r2_base = c.r2_ohm * _spread_factor(rng, n, s.resistance_rel)
        self.tau1_s = c.tau1_s * _spread_factor(rng, n, s.tau_rel)
        self.tau2_s = c.tau2_s * _spread_factor(rng, n, s.tau_rel)
        soc0 = np.broadcast_to(np.asarray(initial_soc, dtype=float), (n,)).copy()
        self._soc = soc0 + s.soc_abs * rng.standard_normal(n)
        self._v1 = np.zeros(n)
        self._v2 = np.zeros(n)
        self._h = np.zeros(n)
        self._temp_c = np.full(n, float(ambient_c))
        self._ambient_c = np.full(n, float(ambient_c))
        self._heat_extra_w = np.zeros(n)
        self._g_short = np.zeros(n)  # 1/R_short, 0 = healthy
        self._shorted = False  # any _g_short != 0 (kept by the fault methods, its only writers)
        self._extra_heat = False  # any _heat_extra_w != 0 (idem)
        self._r_tab = np.zeros(n)
        self._i_bal = np.zeros(n)
        self._r_tab_any = False
        #: loosening tabs: (cell, ohm per second, ceiling ohm), advanced by ``step``
        self._tab_ramps: list[tuple[int, float, float]] = []
        self._load_a = 0.0
        self._decay_dt = -1.0
        self._decay: tuple[np.ndarray, np.ndarray, float] = (self._v1, self._v2, 1.0)
        #: OCV of the SOC array it was computed from (``_soc`` is replaced, never changed in
        #: place, by ``step``): the terminal voltages after a step and the next step need the
        #: same curve values, computed once
        self._ocv_of: np.ndarray | None = None
        self._rc_key: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._rc_gain: tuple[np.ndarray, np.ndarray] = (self._v1, self._v2)
        self._ocv_val: np.ndarray = self._soc
        self.time_s = 0.0
        # bookkeeping, integrated over every step (per cell)
        self.charge_out_ah = np.zeros(n)  # integral of the cell's internal current
        self.short_charge_ah = np.zeros(n)
        self.chemical_energy_j = np.zeros(n)  # integral of (OCV + M h) * i_cell
        self.terminal_energy_j = np.zeros(n)  # energy leaving the electrodes (load + bleed)
        self.heat_j = np.zeros(n)  # Joule heat inside the cell: R0, R1, R2 and the short
        self.tab_heat_j = np.zeros(n)  # heat in a faulty tab (drawn from the load's energy)

    # ----------------------------------------------------------------- constructors
    @classmethod
    def hv(cls, rng: np.random.Generator, n_cells: int = 108, **kw: object) -> BatteryPack:
        """The HV propulsion pack (default 108 cells, ~350 V)."""
        return cls(n_cells, rng, **kw)  # type: ignore[arg-type]

    @classmethod
    def lv(cls, rng: np.random.Generator, n_cells: int = 8, **kw: object) -> BatteryPack:
        """The LV pack for boards and sensors (default 8 cells, ~26 V)."""
        kw.setdefault("cell", LV_CELL)
        return cls(n_cells, rng, **kw)  # type: ignore[arg-type]

    # ----------------------------------------------------------------- internals
    def _resistances(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = self.cell.resistance_temp_coeff_per_c
        if k == 0.0:
            return self._r0_base, self._r1_base, self._r2_base
        scale = np.exp(-k * (self._temp_c - self.cell.reference_temp_c))
        return self._r0_base * scale, self._r1_base * scale, self._r2_base * scale

    def _ocv_v(self) -> np.ndarray:
        """``ocv.ocv_v(self._soc)``, cached on the identity of the SOC array (callers never
        change the returned array in place)."""
        soc = self._soc
        if soc is not self._ocv_of:
            self._ocv_val = self.ocv.ocv_v(soc)
            self._ocv_of = soc
        return self._ocv_val

    def _emf_v(self) -> np.ndarray:
        """Open-circuit voltage including hysteresis, minus the RC polarisation."""
        emf = self._ocv_v() - self._v1 - self._v2
        if self.cell.hysteresis_v != 0.0:
            emf = emf + self.cell.hysteresis_v * self._h
        return emf

    def _electrode_v(self, r0: np.ndarray, load_a: float) -> np.ndarray:
        """Voltage across the electrodes, solving the short's parallel path:
        v = e - R0*(I_ext + v*g)  ->  v = (e - R0*I_ext) / (1 + R0*g)."""
        i_ext = load_a + self._i_bal
        if not self._shorted:
            return self._emf_v() - r0 * i_ext  # / (1 + R0*0) = / 1.0: the same numbers
        return (self._emf_v() - r0 * i_ext) / (1.0 + r0 * self._g_short)

    # ----------------------------------------------------------------- stepping
    def step(self, dt_s: float, current_a: float) -> None:
        """Advance all cells by ``dt_s`` with the pack load ``current_a`` (+ = discharge)
        held constant over the step (exact exponential update of the RC branches).

        Terms that are exactly zero for a healthy pack (no short, no extra heat) are left
        out: each would add a signed zero to a non-negative sum or an accumulator, which
        changes no bit of the result."""
        if dt_s <= 0.0:
            raise ValueError("dt_s must be positive")
        c = self.cell
        load = float(current_a)
        r0, r1, r2 = self._resistances()
        i_ext = load + self._i_bal
        emf = self._ocv_v()
        if c.hysteresis_v != 0.0:
            emf = emf + c.hysteresis_v * self._h
        v1, v2 = self._v1, self._v2
        g = self._g_short
        shorted = self._shorted
        if shorted:
            v_el = (emf - v1 - v2 - r0 * i_ext) / (1.0 + r0 * g)
        else:
            v_el = emf - v1 - v2 - r0 * i_ext
        i_short = v_el * g
        i_cell = i_ext + i_short
        # bookkeeping with the start-of-step operating point
        heat_w = i_cell * i_cell * r0 + v1 * v1 / r1 + v2 * v2 / r2
        if shorted:
            heat_w = heat_w + v_el * i_short
        self.chemical_energy_j += emf * i_cell * dt_s
        self.terminal_energy_j += v_el * i_ext * dt_s
        self.heat_j += heat_w * dt_s
        dq_ah = i_cell * (dt_s / 3600.0)
        self.charge_out_ah += dq_ah
        if shorted:
            self.short_charge_ah += i_short * (dt_s / 3600.0)
        # electrical states
        a1, a2, a_th = self._decays(dt_s)
        k1, k2 = self._rc_gains(r1, r2)
        self._v1 = a1 * v1 + k1 * i_cell
        self._v2 = a2 * v2 + k2 * i_cell
        if c.coulomb_efficiency != 1.0:
            dq_ah = dq_ah * np.where(i_cell < 0.0, c.coulomb_efficiency, 1.0)
        self._soc = self._soc - dq_ah / self.capacity_ah
        if c.hysteresis_v != 0.0:
            decay = np.exp(-np.abs(c.hysteresis_rate * dq_ah / self.capacity_ah))
            self._h = decay * self._h - (1.0 - decay) * np.sign(i_cell)
        # thermal node: exact first-order response to this step's heat
        p_w = heat_w + self._heat_extra_w if self._extra_heat else heat_w
        if self._r_tab_any:
            tab_w = load * load * self._r_tab
            self.tab_heat_j += tab_w * dt_s
            p_w = p_w + tab_w
        t_ss = self._ambient_c + p_w * c.thermal_resistance_k_per_w
        self._temp_c = t_ss + (self._temp_c - t_ss) * a_th
        self._load_a = load
        self.time_s += dt_s
        if self._tab_ramps:
            for cell, rate, ceiling in self._tab_ramps:
                self._r_tab[cell] = min(ceiling, self._r_tab[cell] + rate * dt_s)

    def _rc_gains(self, r1: np.ndarray, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(1 - a1) * R1 and (1 - a2) * R2 (the products the RC update starts with, left to
        right), cached while the decays and the resistance arrays stay the same objects."""
        a1, a2, _ = self._decay
        key = self._rc_key
        if key is None or key[0] is not a1 or key[1] is not r1 or key[2] is not r2:
            self._rc_gain = ((1.0 - a1) * r1, (1.0 - a2) * r2)
            self._rc_key = (a1, r1, r2)
        return self._rc_gain

    def _decays(self, dt_s: float) -> tuple[np.ndarray, np.ndarray, float]:
        """exp(-dt/tau) of both RC branches and the thermal node, cached per dt."""
        if dt_s != self._decay_dt:
            tau_th = self.cell.heat_capacity_j_per_k * self.cell.thermal_resistance_k_per_w
            self._decay = (
                np.exp(-dt_s / self.tau1_s),
                np.exp(-dt_s / self.tau2_s),
                float(np.exp(-dt_s / tau_th)),
            )
            self._decay_dt = dt_s
        return self._decay

    # ----------------------------------------------------------------- balancing
    def set_balance_current(self, mask_or_array: np.ndarray | list[bool] | list[float]) -> None:
        """Per-cell bleed current: a boolean mask switches ``balance_current_a`` on the
        selected cells; a float array gives the bleed current of every cell in A."""
        arr = np.asarray(mask_or_array)
        if arr.shape != (self.n_cells,):
            raise ValueError(f"expected {self.n_cells} entries, got shape {arr.shape}")
        if arr.dtype == bool:
            self._i_bal = np.where(arr, self.cell.balance_current_a, 0.0)
        else:
            cur = arr.astype(float)
            if np.any(cur < 0.0):
                raise ValueError("a bleed current cannot be negative")
            self._i_bal = cur.copy()

    # ----------------------------------------------------------------- faults
    def _check_cell(self, cell: int) -> int:
        if not 0 <= int(cell) < self.n_cells:
            raise IndexError(f"cell {cell} out of range 0..{self.n_cells - 1}")
        return int(cell)

    def inject_internal_short(self, cell: int, r_short_ohm: float) -> None:
        """Put a resistance ``r_short_ohm`` across the electrodes of ``cell``."""
        if r_short_ohm <= 0.0:
            raise ValueError("r_short_ohm must be positive")
        self._g_short[self._check_cell(cell)] = 1.0 / r_short_ohm
        self._shorted = bool(np.any(self._g_short != 0.0))

    def clear_internal_short(self, cell: int) -> None:
        self._g_short[self._check_cell(cell)] = 0.0
        self._shorted = bool(np.any(self._g_short != 0.0))

    def inject_tab_resistance(self, cell: int, r_tab_ohm: float) -> None:
        """Extra series resistance between ``cell`` and its sense point (corroded or
        loose tab); it also dissipates I^2 R heat into the cell."""
        if r_tab_ohm < 0.0:
            raise ValueError("r_tab_ohm cannot be negative")
        self._r_tab[self._check_cell(cell)] = r_tab_ohm
        self._r_tab_any = bool(np.any(self._r_tab != 0.0))

    def inject_tab_ramp(self, cell: int, rate_ohm_per_s: float, max_ohm: float) -> None:
        """A tab working loose on ``cell``: its resistance grows by ``rate_ohm_per_s`` (from
        what it is now) up to ``max_ohm``, one step at a time (applied from the next step)."""
        if rate_ohm_per_s <= 0.0 or max_ohm <= 0.0:
            raise ValueError("rate_ohm_per_s and max_ohm must be positive")
        i = self._check_cell(cell)
        self._tab_ramps = [r for r in self._tab_ramps if r[0] != i]
        self._tab_ramps.append((i, float(rate_ohm_per_s), float(max_ohm)))
        self._r_tab_any = True

    def inject_aging(self, cell: int, capacity_fraction: float, resistance_factor: float) -> None:
        """Age ``cell``: its capacity becomes ``capacity_fraction`` of what it is (its SOC, a
        fraction, is kept) and R0, R1, R2 are multiplied by ``resistance_factor``. The arrays
        are replaced, not changed in place (the RC gains are cached on their identity)."""
        if not 0.0 < capacity_fraction <= 1.0 or resistance_factor < 1.0:
            raise ValueError("capacity_fraction must lie in (0, 1], resistance_factor >= 1")
        i = self._check_cell(cell)
        cap = self.capacity_ah.copy()
        cap[i] *= capacity_fraction
        self.capacity_ah = cap
        for name in ("_r0_base", "_r1_base", "_r2_base"):
            r = getattr(self, name).copy()
            r[i] *= resistance_factor
            setattr(self, name, r)

    def inject_over_temperature(
        self, cell: int, heat_w: float = 0.0, ambient_c: float | None = None
    ) -> None:
        """Force a heat input (W) into ``cell`` and/or change its local ambient."""
        i = self._check_cell(cell)
        self._heat_extra_w[i] = heat_w
        self._extra_heat = bool(np.any(self._heat_extra_w != 0.0))
        if ambient_c is not None:
            self._ambient_c[i] = ambient_c

    def set_ambient_c(self, ambient_c: float) -> None:
        """Ambient temperature of every cell."""
        self._ambient_c[:] = ambient_c

    def clear_faults(self) -> None:
        self._g_short[:] = 0.0
        self._shorted = False
        self._r_tab[:] = 0.0
        self._r_tab_any = False
        self._tab_ramps = []
        self._heat_extra_w[:] = 0.0
        self._extra_heat = False

    # ----------------------------------------------------------------- accessors
    def cell_voltages_v(self) -> np.ndarray:
        """Cell voltages at the sense points, at the present state and load current."""
        r0 = self._resistances()[0]
        v = self._electrode_v(r0, self._load_a)
        if not self._r_tab_any:
            return v  # minus 0 * I: the same numbers (cell voltages are never -0.0)
        return v - self._r_tab * self._load_a

    def pack_voltage_v(self) -> float:
        return float(np.sum(self.cell_voltages_v()))

    def true_soc(self) -> np.ndarray:
        return self._soc.copy()

    def temperatures_c(self) -> np.ndarray:
        return self._temp_c.copy()

    def short_currents_a(self) -> np.ndarray:
        """Current through each cell's internal short (0 for healthy cells)."""
        r0 = self._resistances()[0]
        return self._electrode_v(r0, self._load_a) * self._g_short

    def cell_currents_a(self) -> np.ndarray:
        """Current leaving each cell's electrodes: load + bleed + short."""
        return self._load_a + self._i_bal + self.short_currents_a()

    def balance_currents_a(self) -> np.ndarray:
        return self._i_bal.copy()

    def rc_voltages_v(self) -> tuple[np.ndarray, np.ndarray]:
        return self._v1.copy(), self._v2.copy()

    def resistances_ohm(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Present (temperature-adjusted) R0, R1, R2 of every cell."""
        r0, r1, r2 = self._resistances()
        return r0.copy(), r1.copy(), r2.copy()

    def tab_resistances_ohm(self) -> np.ndarray:
        """Present tab resistance of every cell (0 for a sound tab)."""
        return self._r_tab.copy()

    def stored_rc_energy_j(self) -> np.ndarray:
        """Energy in the RC capacitors (C = tau / R)."""
        _, r1, r2 = self._resistances()
        c1 = self.tau1_s / r1
        c2 = self.tau2_s / r2
        return 0.5 * c1 * self._v1 * self._v1 + 0.5 * c2 * self._v2 * self._v2
