"""The battery packs in the world: stepped as physics, seen by the BQ769x0 models.

``PackPhysics`` steps a ``BatteryPack`` with the load current the world carries (HV: the
motor controller's DC current while the contactors are closed; LV: the electronics). It
steps every ``step_ns`` (10 ms by default: far below the BQ769x0's 250 ms ADC cycle and the
pack's RC time constants) and caches the terminal voltages between steps.

``PackSlice`` is the ``CellSource`` one BQ769x0 model reads: a contiguous run of cells of
the pack, the pack current, the temperatures at its thermistor positions, and the bleed
currents its CELLBAL bits switch on.
"""

from __future__ import annotations

import numpy as np

from sim_backend.battery.pack import BatteryPack
from sim_backend.world import World

_MIN, _MAX, _SUM = np.minimum.reduce, np.maximum.reduce, np.add.reduce


class PackPhysics:
    def __init__(
        self,
        world: World,
        pack: BatteryPack,
        current_attr: str,
        step_ns: int = 10_000_000,
        gated_by_contactor: bool = False,
        name: str = "hv",
    ) -> None:
        self.world = world
        self.pack = pack
        self.current_attr = current_attr
        self.step_ns = step_ns
        self.gated = gated_by_contactor
        self.name = name
        self._next_ns = world.t_ns + step_ns
        self._bleed = np.zeros(pack.n_cells)
        self._v_cache = pack.cell_voltages_v()
        self.min_cell_v = float(self._v_cache.min())
        self.max_cell_v = float(self._v_cache.max())
        self.max_temp_c = float(pack.temperatures_c().max())

    def load_a(self) -> float:
        if self.gated and not self.world.elec.hv_contactor_closed:
            return 0.0
        return float(getattr(self.world.elec, self.current_attr))

    def step(self, t_ns: int, dt_s: float) -> None:
        if t_ns < self._next_ns:
            return
        self._next_ns += self.step_ns
        pack = self.pack
        pack.step(self.step_ns * 1e-9, self.load_a())
        v = self._v_cache = pack.cell_voltages_v()
        # the ufunc reductions ndarray.min/max/sum call, without the method wrappers (and
        # without the copy ``temperatures_c`` makes)
        self.min_cell_v = min(self.min_cell_v, float(_MIN(v)))
        self.max_cell_v = max(self.max_cell_v, float(_MAX(v)))
        self.max_temp_c = max(self.max_temp_c, float(_MAX(pack._temp_c)))
        if self.name == "hv":
            elec = self.world.elec
            elec.hv_bus_v = float(_SUM(v)) if elec.hv_contactor_closed else 0.0

    def voltages(self) -> np.ndarray:
        return self._v_cache

    def set_bleed(self, start: int, amps: np.ndarray) -> None:
        self._bleed[start : start + len(amps)] = amps
        self.pack.set_balance_current(self._bleed.copy())


class PackSlice:
    """Cells ``start .. start+n-1`` of a pack, as one BQ769x0 sees them."""

    def __init__(self, physics: PackPhysics, start: int, n: int, n_temps: int = 3) -> None:
        if start < 0 or start + n > physics.pack.n_cells:
            raise ValueError(f"slice {start}+{n} outside a {physics.pack.n_cells}-cell pack")
        self.physics = physics
        self.start = start
        self.n = n
        # thermistors spread along the slice
        self._ts_idx = np.linspace(start, start + n - 1, n_temps).round().astype(int)

    def cell_voltages_v(self) -> np.ndarray:
        return self.physics.voltages()[self.start : self.start + self.n]

    def current_a(self) -> float:
        return self.physics.load_a()

    def temperatures_c(self) -> np.ndarray:
        return self.physics.pack.temperatures_c()[self._ts_idx]

    def set_balance_current(self, mask_or_amps: np.ndarray) -> None:
        self.physics.set_bleed(self.start, np.asarray(mask_or_amps, dtype=float))
