"""The cell-fault bench's measurement chain: a simulated HV pack read the way the pod reads
it, fast enough for tens of hours.

Truth is ``sim_backend.battery.BatteryPack`` (108 LFP cells with their spreads) stepped
every 10 ms. Each of its nine BQ76940s converts its 12 cells on inputs 1-3 and 5 of each
group of five, every input over its own 50 ms slot of the 250 ms cycle (groups in
parallel), each chip at its own phase; a reading is the slot mean plus the cell-ADC noise
of the simulator's BQ76940 model (``CELL_ADC_NOISE_V``, the one noise figure the model and
this bench share), a static per-input offset, and the 382 uV quantisation. The pack current
reaches the firmware as the Hall sensor's 100 Hz samples (offset and white noise); the
firmware's ``CurrentHistory`` turns them into slot means at the conversion time it knows,
optionally wrong by ``misalign_ms`` (what a late ALERT timestamp would do).

Nothing here is firmware logic: the detector under test is fed exactly what the power node
gives it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from firmware.bms.short_detector import MonitorShortDetector, ShortDetectorConfig
from firmware.bms.slot_current import CYCLE_NS, SLOT_NS, CurrentHistory, slot_of_input
from sim_backend.battery import BatteryPack

try:  # the model's own figure (the BQ76940 model names it once)
    from sim_backend.models.bq769x0 import CELL_ADC_NOISE_V
except ImportError:  # pragma: no cover - older model without the constant
    CELL_ADC_NOISE_V = 0.38e-3

STEP_NS = 10_000_000
LSB_V = 0.382e-3
#: the 12 cells of a monitor on a BQ76940: inputs 1, 2, 3 and 5 of each group of five
INPUTS_12 = (1, 2, 3, 5, 6, 7, 8, 10, 11, 12, 13, 15)


@dataclass(frozen=True)
class ChainConfig:
    n_cells: int = 108
    per_monitor: int = 12
    noise_v: float = CELL_ADC_NOISE_V
    offset_std_v: float = 1.0e-3  # per-input trim residual (static)
    current_noise_a: float = 0.25
    current_offset_a: float = 0.5
    misalign_ms: float = 0.0
    soc0: float = 0.8
    #: a fixed phase for every chip (ms, multiple of 10) instead of a random one
    phase_ms: float | None = None


@dataclass
class FlagEvent:
    t_s: float
    cell: int
    method: str
    step_v: float
    z: float


class PackChain:
    """Pack + monitors + current sensor + one detector per monitor."""

    def __init__(self, seed: int, cfg: ChainConfig | None = None,
                 det_cfg: ShortDetectorConfig | None = None,
                 monitors: Iterable[int] | None = None) -> None:
        """``monitors``: the monitors whose detector runs (default all). The others still
        convert (their noise is drawn, so the random stream and every active monitor's
        numbers are the same as with all of them running); only their detector is skipped,
        which is most of the cost when one monitor is under test."""
        self.cfg = c = cfg if cfg is not None else ChainConfig()
        rng = np.random.default_rng(seed)
        self.rng = rng
        self.pack = BatteryPack.hv(np.random.default_rng(seed + 1_000_003), c.n_cells,
                                   initial_soc=c.soc0)
        self.n_mon = c.n_cells // c.per_monitor
        inputs = INPUTS_12 if c.per_monitor == 12 else tuple(range(1, c.per_monitor + 1))
        slots = np.array([slot_of_input(i) for i in inputs])
        self.slot_of_cell = np.tile(slots, self.n_mon)
        self.mon_of_cell = np.repeat(np.arange(self.n_mon), c.per_monitor)
        steps_per_cycle = CYCLE_NS // STEP_NS
        if c.phase_ms is None:
            self.phase_steps = rng.integers(0, steps_per_cycle, self.n_mon)
        else:
            self.phase_steps = np.full(self.n_mon, int(c.phase_ms * 1e6) // STEP_NS)
        self.offset_v = c.offset_std_v * rng.standard_normal(c.n_cells)
        self.cur_offset = c.current_offset_a * rng.standard_normal()
        self.acc = np.zeros(c.n_cells)
        self.history = CurrentHistory()
        self.dets = [MonitorShortDetector(c.per_monitor, det_cfg) for _ in range(self.n_mon)]
        self.slots_local = slots
        self.k = 0
        self.flags: list[FlagEvent] = []
        self.z_min = 0.0
        self.cycles = 0
        self._per_slot = SLOT_NS // STEP_NS
        self.active = np.zeros(self.n_mon, dtype=bool)
        self.active[list(range(self.n_mon)) if monitors is None else list(monitors)] = True
        # which cells' slot each 10 ms step falls into, and which chips convert at its end,
        # depend only on the step's place in the 250 ms cycle: tabulated once
        self._cycle_steps = n_cyc = CYCLE_NS // STEP_NS
        self._mask_of: list[np.ndarray] = []
        self._done_of: list[tuple[int, ...]] = []
        for r in range(n_cyc):
            pos = (r - self.phase_steps) % n_cyc
            self._mask_of.append(self.slot_of_cell == (pos // self._per_slot)[self.mon_of_cell])
            self._done_of.append(tuple(int(m) for m in np.flatnonzero(pos == n_cyc - 1)))

    def step(self, current_a: float) -> None:
        """Advance 10 ms at ``current_a`` (A, + = discharge)."""
        c = self.cfg
        self.pack.step(STEP_NS * 1e-9, current_a)
        self.k += 1
        t_ns = self.k * STEP_NS
        # the step just ended falls into this slot of each chip's cycle
        r = (self.k - 1) % self._cycle_steps
        v = self.pack.cell_voltages_v()
        mask = self._mask_of[r]
        self.acc[mask] += v[mask]
        self.history.add(t_ns, current_a + self.cur_offset
                         + c.current_noise_a * self.rng.standard_normal())
        for m in self._done_of[r]:
            self._convert(m, t_ns)

    def _convert(self, m: int, t_ns: int) -> None:
        c = self.cfg
        sl = slice(m * c.per_monitor, (m + 1) * c.per_monitor)
        mean_v = self.acc[sl] / self._per_slot
        self.acc[sl] = 0.0
        if self.k < CYCLE_NS // STEP_NS:
            return  # the first, partial cycle
        noise = self.rng.standard_normal(c.per_monitor)
        if not self.active[m]:
            return  # its noise drawn all the same: the random stream does not change
        noisy = mean_v + self.offset_v[sl] + c.noise_v * noise
        reading = np.round(noisy / LSB_V) * LSB_V
        t_known = t_ns + int(c.misalign_ms * 1e6)
        per_slot, cyc = self.history.slot_means(t_known)
        upd = self.dets[m].update(reading, per_slot[self.slots_local], cyc, t_ns * 1e-9,
                                  current_jump_a=self.history.max_jump_a(t_known))
        self.cycles += 1
        self.z_min = min(self.z_min, float(upd.z.min()))
        for f in upd.new_flags:
            self.flags.append(FlagEvent(t_ns * 1e-9, m * c.per_monitor + f.cell, f.method,
                                        f.step_v, f.z))
