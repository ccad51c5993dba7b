"""Power node (SAMA5D27): battery management of the HV and LV packs.

Every 250 ms (the BQ769x0 ADC cycle) it gathers the HV cell voltages from all monitors,
runs the dual-EKF SOC estimator over every cell, the ICC cell-fault detector over adjacent
pairs, the balancing policy, and the protection checks (monitor trips, absolute and
differential cell-voltage limits, cell over-temperature, a monitor lost). Any fault sends the
power node's emergency frame with its reason and, for a cell fault, the cell index. The HV
contactor follows the vehicle controller's VC_CONTACTOR_CMD.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field, model_validator

from firmware.bms.balancing import BalancingPolicy, make_groups
from firmware.bms.cell_model import LV_CELL
from firmware.bms.icc import RingIcc
from firmware.bms.ocv_lfp import OcvCurve
from firmware.bms.short_detector import MonitorShortDetector
from firmware.bms.slot_current import CurrentHistory, slot_of_input
from firmware.bms.soc_dekf import DekfConfig, SocDekf, config_for
from firmware.bms.soh import SohTracker
from firmware.runtime.node import Node, NodeConfig
from firmware.runtime.topic_types import (
    CellState,
    IccUpdate,
    PowerStatus,
    SocReport,
    SocState,
    SohState,
)

FAULT_BIT = {"OV": 0, "UV": 1, "OCD": 2, "SCD": 3, "OT": 4, "ICC": 5, "CRC": 6, "LOST": 7,
             "LIMIT": 8}


class PowerNode(Node):
    tick_hz = 100
    heartbeat_message = "HB_POWER"

    class Config(NodeConfig):
        """Pack layout, protection limits, supervision timing, and the LV SOC filter's
        nominal cell model."""

        #: HV cells in series, split over monitors (BQ76940s ``bq1``..) of
        #: ``cells_per_monitor`` each
        hv_cells: int = Field(108, gt=0, le=255)
        cells_per_monitor: int = Field(12, ge=1, le=15)
        cell_ov_v: float = Field(3.60, gt=0.0, le=5.0)
        cell_uv_v: float = Field(2.60, ge=0.0, le=5.0)
        cell_over_temp_c: float = Field(60.0, gt=-40.0, le=150.0)
        #: a monitor silent this long is lost (``sensor_failure``, ``bms_crc_failure``)
        monitor_lost_s: float = Field(1.5, gt=0.0, le=60.0)
        #: a monitor whose last reading is older than this (one and a half ADC cycles)
        #: holds back the cell algorithms: ICC, balancing and SOC need one coherent set
        cell_fresh_s: float = Field(0.375, gt=0.0, le=60.0)
        #: the vehicle repeats VC_CONTACTOR_CMD at 10 Hz; this long without one (after the
        #: first) means the supervisor is gone or the bus is jammed: the HV side fails safe
        contactor_cmd_timeout_s: float = Field(1.0, gt=0.0, le=60.0)
        #: the LV pack (BQ76920): its cells and the SOC filter's nominal model of one cell
        #: (defaults: the LV sample cell's characterisation, firmware.bms.cell_model.LV_CELL)
        lv_cells: int = Field(4, ge=3, le=5)
        lv_cell_capacity_ah: float = Field(LV_CELL.capacity_ah, gt=0.0, le=1000.0)
        lv_cell_r0_ohm: float = Field(LV_CELL.r0_ohm, gt=0.0, le=1.0)
        lv_cell_r1_ohm: float = Field(LV_CELL.r1_ohm, gt=0.0, le=1.0)
        lv_cell_r2_ohm: float = Field(LV_CELL.r2_ohm, gt=0.0, le=1.0)
        lv_cell_tau1_s: float = Field(LV_CELL.tau1_s, gt=0.0, le=1e4)
        lv_cell_tau2_s: float = Field(LV_CELL.tau2_s, gt=0.0, le=1e5)

        @model_validator(mode="after")
        def _monitors_whole(self) -> PowerNode.Config:
            if self.hv_cells % self.cells_per_monitor:
                raise ValueError(f"hv_cells {self.hv_cells} do not split into monitors of "
                                 f"cells_per_monitor {self.cells_per_monitor}")
            if self.cell_uv_v >= self.cell_ov_v:
                raise ValueError(f"cell_uv_v {self.cell_uv_v} is not below cell_ov_v "
                                 f"{self.cell_ov_v}")
            return self

    cfg: Config
    TASKS = (  # name, Hz, budget us, phase, method
        ("bms", 4, 2000, "logic", "_bms_and_publish"),
        # every monitor's conversion is tested as soon as it is collected (each BQ76940
        # converts at its own phase), with the current over each cell's slot
        ("cells", 100, 1500, "logic", "_test_conversions"),
        ("contactor", 50, 100, "logic", "_drive_contactor"),
        ("send_pack", 10, 200, "tx", "_send_pack"),
        ("send_cells", 50, 200, "tx", "_send_cell_block"),
        ("send_lv", 1, 200, "tx", "_send_lv"),
        ("observe", 100, 50, "tx", "_publish_status"),
    )

    def setup(self) -> None:
        c = self.cfg
        self.hv_cells = c.hv_cells
        self.per_monitor = c.cells_per_monitor
        self.monitors = [f"bq{k + 1}" for k in range(self.hv_cells // self.per_monitor)]
        # the limits the run's telemetry draws (alarm_limits)
        self.cell_ov_v = c.cell_ov_v
        self.cell_uv_v = c.cell_uv_v
        self.cell_ot_c = c.cell_over_temp_c
        self.monitor_lost_ns = int(c.monitor_lost_s * 1e9)
        self.cell_fresh_ns = int(c.cell_fresh_s * 1e9)
        self.incoherent_cycles = 0
        self.cell_v = np.full(self.hv_cells, np.nan)
        self.cell_t_ns = np.zeros(len(self.monitors), dtype=np.int64)
        self.cell_temps = np.full(len(self.monitors) * 3, np.nan)
        self.soc_filter = SocDekf(self.hv_cells, DekfConfig(), initial_soc=0.5)
        self.soh = SohTracker(self.hv_cells)
        self.soc_rest_v: list[np.ndarray] = []  # the first readings, averaged to start SOC
        self.soc_pack_reported = float("nan")
        self.soc_i_prev = 0.0
        # the paper's ICC (Li & Wang 2018) kept as a reported statistic over the pack ring,
        # on the voltages with each cell's modelled deviation removed
        self.icc = RingIcc(self.hv_cells, window=20)
        self.compensated_v = np.full(self.hv_cells, np.nan)
        self.short_dets = [MonitorShortDetector(self.per_monitor) for _ in self.monitors]
        self.cell_slot = np.array([self._slots_of(m) for m in self.monitors])
        self.current_hist = CurrentHistory()
        self.conversion_seen: list[int | None] = [None] * len(self.monitors)
        self.suspect = np.zeros(self.hv_cells, dtype=bool)
        self.z_min_seen = 0.0
        self.conversions_tested = 0
        self.conversions_unaligned = 0
        self.connection_cells: list[int] = []
        self._connection_seen = [0] * len(self.monitors)
        self.balancer = BalancingPolicy(self.hv_cells, groups=make_groups(
            self.hv_cells, cells_per_group=5, group_starts=self._group_starts()))
        self.balance_cycle = 0
        self.balance_errors = 0
        self.icc_flag_methods: dict[int, str] = {}
        self.soc_initialised = False
        self.lv_soc_filter = SocDekf(c.lv_cells, config_for(
            LV_CELL, capacity_ah=c.lv_cell_capacity_ah, r0_ohm=c.lv_cell_r0_ohm,
            r1_ohm=c.lv_cell_r1_ohm, r2_ohm=c.lv_cell_r2_ohm, tau1_s=c.lv_cell_tau1_s,
            tau2_s=c.lv_cell_tau2_s), initial_soc=0.5, ocv=OcvCurve(LV_CELL.ocv_points))
        self.lv_initialised = False
        self.fault_bits = 0
        self.flagged_cell = 255
        self.icc_min = 1.0
        self.balancing = np.zeros(self.hv_cells, dtype=bool)
        self.balancing_max = 0
        self.contactor_cmd = True
        self.contactor_cmd_timeout_ns = int(c.contactor_cmd_timeout_s * 1e9)
        self.contactor_cmd_t_ns: int | None = None
        self.contactor_cmd_lost = False
        self.last_soc_t: int | None = None
        self.current_a = 0.0
        self._cell_block = 0
        self.min_cell_seen = float("inf")
        self.max_cell_seen = float("-inf")
        self.max_temp_seen = float("-inf")
        self.subscribe("VC_CONTACTOR_CMD", self._on_contactor_cmd)
        self.subscribe("NAV_POSE", self._on_pose)
        self.subscribe("MC_STATUS", self._on_mc)
        self.context = {"rpm": 0.0, "velocity_mps": 0.0, "accel_mps2": 0.0}
        self._publish_cells(self.clock.now_ns())
        self._publish_status(self.clock.now_ns())
        super().setup()

    def device_order(self) -> tuple[str, ...]:
        """The HV monitors (as many as the config's pack layout has), then the rest."""
        return (*self.monitors, "bq_lv", "lm75a", "current", "hv_contactor")

    # receive ------------------------------------------------------------------------------
    def _on_contactor_cmd(self, sig: dict[str, Any], t_ns: int) -> None:
        self.contactor_cmd_t_ns = t_ns
        close = bool(sig["hv_close"])
        self.clear_emergency("can_bus_fault")  # the supervisor is heard again
        if self.contactor_cmd_lost and close:
            # opened on a lost supervisor: a stale "close" must not re-close it; the vehicle
            # has to command open first (its protocol does at standstill)
            return
        self.contactor_cmd_lost = False
        self.contactor_cmd = close

    def _on_pose(self, sig: dict[str, Any], t_ns: int) -> None:
        self.context["velocity_mps"] = float(sig["velocity_mps"])
        self.context["accel_mps2"] = float(sig["accel_mps2"])

    def _on_mc(self, sig: dict[str, Any], t_ns: int) -> None:
        self.context["rpm"] = float(sig["rpm"])

    # BMS cycle ----------------------------------------------------------------------------
    def _gather(self, t_ns: int) -> None:
        for k, m in enumerate(self.monitors):
            s = self.topics.get(m)
            if s is None:
                continue
            stamp = self.topics.stamp(m) or 0
            self.cell_t_ns[k] = stamp
            self.cell_v[k * self.per_monitor:(k + 1) * self.per_monitor] = s.cell_v
            self.cell_temps[k * 3:k * 3 + len(s.temps_c)] = s.temps_c
            for f in s.faults & {"OV", "UV", "OCD", "SCD"}:
                self._fault(f, k * self.per_monitor, t_ns, "bms_protection")

    def _fault(self, bit: str, detail: int, t_ns: int, reason: str) -> None:
        self.fault_bits |= 1 << FAULT_BIT[bit]
        self.raise_emergency(reason, detail, t_ns)

    def _bms_cycle(self, t_ns: int) -> None:
        self._gather(t_ns)
        cur = self.topics.get("current")
        if cur is not None and getattr(cur, "current_a", None) is not None:
            self.current_a = float(cur.current_a)
        else:
            bq = self.topics.get(self.monitors[0]) if self.monitors else None
            if bq is not None and bq.current_a is not None:
                self.current_a = float(bq.current_a)
        # a monitor that has not reported for too long leaves its cells unwatched
        for k, m in enumerate(self.monitors):
            drv = self.devices.get(m)
            silent = t_ns - int(self.cell_t_ns[k]) > self.monitor_lost_ns
            if t_ns > self.monitor_lost_ns and (drv is None or silent):
                crc = getattr(drv, "crc_errors", 0) if drv is not None else 0
                self.fault_bits |= 1 << FAULT_BIT["LOST"]
                self._fault("CRC" if crc else "LOST", k * self.per_monitor, t_ns,
                            "bms_crc_failure" if crc else "sensor_failure")
        v = self.cell_v
        if np.isnan(v).any():
            return
        # a stale monitor's cells hold an old voltage: compared with fresh neighbours under a
        # changed load they would look like a cell fault (false ICC flags), so they feed the
        # limit checks only until the monitor reports again
        coherent = bool((t_ns - self.cell_t_ns <= self.cell_fresh_ns).all())
        if not coherent:
            self.incoherent_cycles += 1
        vmin, vmax = float(v.min()), float(v.max())
        self.min_cell_seen = min(self.min_cell_seen, vmin)
        self.max_cell_seen = max(self.max_cell_seen, vmax)
        temps = self.cell_temps[~np.isnan(self.cell_temps)]
        if temps.size:
            tmax = float(temps.max())
            self.max_temp_seen = max(self.max_temp_seen, tmax)
            if tmax > self.cell_ot_c:
                self._fault("OT", int(np.nanargmax(self.cell_temps)) // 3 * self.per_monitor,
                            t_ns, "over_temperature")
        if vmax > self.cell_ov_v or vmin < self.cell_uv_v:
            idx = int(np.argmax(v)) if vmax > self.cell_ov_v else int(np.argmin(v))
            self._fault("LIMIT", idx, t_ns, "cell_voltage_limit")
        if coherent:
            self._icc_statistic(t_ns)
            self._balance(v, t_ns)
            self._step_soc(v, t_ns)
        lv = self.topics.get("bq_lv")
        if lv is not None:
            lvv = np.asarray(lv.cell_v)
            if not self.lv_initialised:
                self.lv_soc_filter.init_from_rest_voltages(lvv)
                self.lv_initialised = True
            else:
                self.lv_soc_filter.step(lvv, float(lv.current_a or 0.0), 0.25)

    def _bms_and_publish(self, t_ns: int) -> None:
        self._bms_cycle(t_ns)
        self._publish_cells(t_ns)

    # observers (firmware.runtime.topic_types) ---------------------------------------------
    def _publish_cells(self, t_ns: int) -> None:
        """``power.cells`` and ``power.soc`` after a BMS cycle (copies: the arrays change
        in place)."""
        self.topics.publish("power.cells", CellState(
            self.cell_v.copy(), self.cell_temps.copy(), np.array(self.balancing, dtype=bool),
            float(self.current_a)), t_ns)
        self.topics.publish("power.soc", SocState(
            np.array(self.soc_filter.soc, dtype=float), self.soc_initialised), t_ns)

    def _publish_status(self, t_ns: int) -> None:
        """``power.status`` at the end of every tick."""
        self.topics.publish("power.status", PowerStatus(bool(self.contactor_cmd),
                                                        int(self.fault_bits)), t_ns)

    #: coherent readings averaged before SOC starts (one second of the BQ769x0's 4 Hz)
    SOC_INIT_READINGS = 4

    def _step_soc(self, v: np.ndarray, t_ns: int) -> None:
        """SOC: start from the mean of the first ``SOC_INIT_READINGS`` rest voltages (the
        filter's ``init_from_rest_voltages``: the rest current is not taken from the current
        sensor), then the dual EKF every cycle (a skipped cycle only makes the next step
        longer); SOH from its parameter filter; ``power.soc_report`` carries what the node
        reports (the weakest cell's lower bound) and ``power.soh`` the cells' health."""
        filt = self.soc_filter
        charge_ah = 0.0
        if not self.soc_initialised:
            self.soc_rest_v.append(np.array(v, dtype=float))
            if len(self.soc_rest_v) < self.SOC_INIT_READINGS:
                self.soc_i_prev = self.current_a
                self.last_soc_t = t_ns
                return
            filt.init_from_rest_voltages(np.mean(self.soc_rest_v, axis=0),
                                         readings=len(self.soc_rest_v))
            self.soc_rest_v = []
            self.soc_initialised = True
        else:
            dt = (t_ns - (self.last_soc_t or t_ns)) * 1e-9
            if dt > 0:
                # the monitors' voltages come from a conversion inside the last cycle, the
                # current is this instant's: the cycle's mid-point current matches them better
                i_mid = 0.5 * (self.current_a + self.soc_i_prev)
                filt.step(v, i_mid, dt, mean_current_a=i_mid)
                charge_ah = i_mid * dt / 3600.0
        self.soc_i_prev = self.current_a
        self.last_soc_t = t_ns
        low = filt.soc_lower()
        self.soc_pack_reported = float(np.min(low))
        self.topics.publish("power.soc_report", SocReport(
            low, filt.soc_std, self.soc_pack_reported), t_ns)
        rep = self.soh.update(filt, t_ns, charge_ah)
        self.topics.publish("power.soh", SohState(
            rep.r0_ohm, rep.resistance_rel, rep.capacity_ah, rep.capacity_rel,
            rep.flags), t_ns)

    def _group_starts(self) -> list[int]:
        """First pack cell of every BQ76940 balancing group (5 inputs per group; the cells a
        monitor uses are spread over its groups by its ``cell_inputs`` mapping)."""
        starts = []
        for k, m in enumerate(self.monitors):
            drv = self.devices.get(m)
            inputs = list(getattr(drv, "cell_inputs", range(1, self.per_monitor + 1)))
            seen = set()
            for local, inp in enumerate(inputs):
                g = (int(inp) - 1) // 5
                if g not in seen:
                    seen.add(g)
                    starts.append(k * self.per_monitor + local)
        return starts

    def _balance(self, v: np.ndarray, t_ns: int) -> None:
        """Passive balancing once a second: the policy picks the cells (never two adjacent
        in a group, not above its temperature limit, only at rest or while charging); each
        monitor gets its own cells' CELLBAL bits."""
        self.balance_cycle = (self.balance_cycle + 1) % 4
        if self.balance_cycle:
            return
        per = self.per_monitor
        temps = np.repeat(np.nan_to_num(np.nanmax(
            self.cell_temps.reshape(len(self.monitors), 3), axis=1), nan=25.0), per)
        # a cell under suspicion is neither bled nor a target: bleeding the others down
        # to a cell that is draining into a short would feed the short
        mask = self.balancer.select(v, temps, self.current_a, exclude=self.suspect)
        if self.fault_bits:
            mask[:] = False  # no bleeding with a fault active: keep the evidence, save energy
        for k, m in enumerate(self.monitors):
            drv = self.devices.get(m)
            local = np.flatnonzero(mask[k * per:(k + 1) * per])
            if drv is None or not drv.health.present:
                continue
            try:
                drv.set_balancing(local.tolist())
            except Exception as exc:  # noqa: BLE001 - a bus error or a refused mask
                self.balance_errors += 1
                self.log.debug("power: balancing %s failed: %s", m, exc)
        self.balancing = mask
        self.balancing_max = max(self.balancing_max, int(mask.sum()))

    def _slots_of(self, monitor: str) -> list[int]:
        """Conversion slot of each cell of a monitor, from its driver's input wiring."""
        drv = self.devices.get(monitor)
        inputs = list(getattr(drv, "cell_inputs", range(1, self.per_monitor + 1)))
        return [slot_of_input(i) for i in inputs[: self.per_monitor]]

    def _test_conversions(self, t_ns: int) -> None:
        """Every 10 ms: take the current sample into the history, then test each monitor
        whose new conversion arrived; a flagged cell is an emergency naming it."""
        cur = self.topics.get("current")
        if cur is not None and getattr(cur, "current_a", None) is not None:
            self.current_hist.add(int(getattr(cur, "t_ns", None) or self.topics.stamp(
                "current") or t_ns), float(cur.current_a))
        per = self.per_monitor
        for k, m in enumerate(self.monitors):
            s = self.topics.get(m)
            if s is None or not getattr(s, "new_conversion", True):
                continue
            conv = getattr(s, "conversion_t_ns", None)
            # without a timestamped ALERT edge the driver only brackets the conversion
            tol = getattr(s, "conversion_tol_ns", None)
            tol = 125_000_000 if tol is None else int(tol)
            if conv is None:
                conv = getattr(s, "t_ns", None) or self.topics.stamp(m)
                self.conversions_unaligned += 1
            if conv is None or conv == self.conversion_seen[k]:
                continue
            self.conversion_seen[k] = conv
            if self.current_hist.last_t_ns is None:
                continue
            slot_i, cycle_i = self.current_hist.slot_means(int(conv))
            slots = self.cell_slot[k]
            bal = getattr(s, "cell_balancing", ())
            v = np.asarray(s.cell_v, dtype=float)
            if v.shape != (per,) or not np.isfinite(v).all():
                continue
            det = self.short_dets[k]
            upd = det.update(v, slot_i[slots], cycle_i, conv * 1e-9,
                             np.asarray(bal, dtype=bool) if len(bal) == per else None,
                             current_jump_a=self.current_hist.max_jump_a(int(conv)),
                             timing_tol_s=tol * 1e-9)
            self.conversions_tested += 1
            sl = slice(k * per, (k + 1) * per)
            self.suspect[sl] = upd.suspect
            self.compensated_v[sl] = upd.compensated_v
            self.z_min_seen = min(self.z_min_seen, float(upd.z.min()))
            while len(det.connection_flags) > self._connection_seen[k]:
                f = det.connection_flags[self._connection_seen[k]]
                self._connection_seen[k] += 1
                # a resistance that follows the current: a connection, reported (SOH), not
                # a short
                self.connection_cells.append(k * per + f.cell)
                self.log.warning("power: cell %d: its voltage follows the current (a "
                                 "connection's resistance rising), not a short", k * per + f.cell)
            for f in upd.new_flags:
                cell = k * per + f.cell
                self.icc_flag_methods[cell] = f.method
                self.flagged_cell = cell if self.flagged_cell == 255 else self.flagged_cell
                self.log.warning("power: cell %d flagged (%s): step %.1f mV, z %.1f",
                                 cell, f.method, f.step_v * 1e3, f.z)
                # a step or a drift of one cell against its own monitor's neighbours: an
                # internal short (the absolute limits are checked in the BMS cycle)
                self._fault("ICC", cell, t_ns, "cell_internal_short")

    def _icc_statistic(self, t_ns: int) -> None:
        """The paper's ICC over adjacent pairs on the compensated voltages, reported (the
        decision is the step test's)."""
        x = self.compensated_v
        if np.isnan(x).any():
            return
        self.icc.push(x)
        icc, _cm, _d = self.icc.values()
        ready = self.icc.ready
        self.topics.append("power.icc", IccUpdate(
            self.clock.now_ns(), np.array(icc if ready else np.full_like(icc, np.nan)),
            np.full(self.hv_cells, ready), float("nan")), t_ns)
        finite = icc[np.isfinite(icc)] if ready else icc[:0]
        if finite.size:
            self.icc_min = float(finite.min())

    def _drive_contactor(self, t_ns: int) -> None:
        last = self.contactor_cmd_t_ns
        if last is not None and not self.contactor_cmd_lost and \
                t_ns - last > self.contactor_cmd_timeout_ns:
            # no word from the vehicle controller: open rather than leave the pack live on
            # a pod nobody supervises (the vehicle brakes on its own on a lost bus)
            self.contactor_cmd_lost = True
            self.contactor_cmd = False
            self.raise_emergency("can_bus_fault", 0, t_ns)
        k = self.devices.get("hv_contactor")
        if k is not None and k.health.present:
            k.command(self.contactor_cmd, t_ns)

    # transmit -----------------------------------------------------------------------------
    def _contactor_closed(self) -> bool:
        s = self.topics.get("hv_contactor")
        return bool(s.closed) if s is not None else self.contactor_cmd

    def _send_pack(self, t_ns: int) -> None:
        v = self.cell_v
        valid = not np.isnan(v).any()
        # what the pack can be vouched for: the weakest cell's lower confidence bound
        soc = self.soc_pack_reported * 100.0 if self.soc_initialised else 0.0
        self.send("BMS_PACK", {
            "hv_pack_v": float(np.nansum(v)) if valid else 0.0,
            "hv_current_a": self.current_a, "soc_pct": soc,
            "hv_contactor_closed": int(self._contactor_closed()), "lv_contactor_closed": 1,
            # polled at 100 Hz: a sample older than 50 ms is stale
            "current_health": self.sensor_code("current", self._fresh("current", t_ns)),
            "counter": self._count("pack")})
        if valid:
            self.send("BMS_CELL_STATS", {
                "min_cell_mv": float(v.min()) * 1000, "max_cell_mv": float(v.max()) * 1000,
                "min_cell_idx": int(np.argmin(v)), "max_cell_idx": int(np.argmax(v)),
                "balancing_count": int(self.balancing.sum()), "counter": self._count("stats")})
        board = self.topics.get("lm75a")
        temps = self.cell_temps
        self.send("BMS_TEMP", {
            "max_cell_temp_c": float(np.nanmax(temps)) if not np.isnan(temps).all() else 0.0,
            "board_temp_c": board.temperature_c if board is not None else 0.0,
            "max_temp_cell_idx": int(np.nanargmax(temps)) // 3 * self.per_monitor
            if not np.isnan(temps).all() else 0,
            # a reading every 500 ms: one older than two of them is stale
            "lm75_health": self.sensor_code("lm75a", self._fresh("lm75a", t_ns, 1_000_000_000)),
            "counter": self._count("temp")})
        ok_mask = 0
        for k, m in enumerate(self.monitors):
            if self.device_health(m) == 0:
                ok_mask |= 1 << k
        self.send("BMS_STATUS", {
            "fault_bits": self.fault_bits, "icc_min": self.icc_min,
            "flagged_cell": self.flagged_cell, "monitor_ok_mask": ok_mask,
            "counter": self._count("status")})

    def _send_cell_block(self, t_ns: int) -> None:
        v = self.cell_v
        blocks = (self.hv_cells + 2) // 3
        k = self._cell_block
        self._cell_block = (k + 1) % blocks

        def mv(i: int) -> float:
            return 0 if i >= self.hv_cells or np.isnan(v[i]) else float(v[i]) * 1000

        self.send("BMS_CELL_V", {"block": k, "cell_a_mv": mv(3 * k), "cell_b_mv": mv(3 * k + 1),
                                 "cell_c_mv": mv(3 * k + 2), "counter": self._count("cellv")})

    def _send_lv(self, t_ns: int) -> None:
        lv = self.topics.get("bq_lv")
        if lv is None:
            return
        cells = np.asarray(lv.cell_v)
        self.send("BMS_LV", {
            "lv_pack_v": float(cells.sum()),
            "lv_soc_pct": float(np.mean(self.lv_soc_filter.soc)) * 100.0,
            "lv_min_cell_mv": float(cells.min()) * 1000,
            "lv_max_cell_mv": float(cells.max()) * 1000, "counter": self._count("lv")})

    def health_bits(self) -> int:
        bits = 0
        for i, name in enumerate([*self.monitors, "bq_lv", "lm75a", "current", "hv_contactor"]):
            if self.device_health(name) >= 1 and i < 16:
                bits |= 1 << i
        return bits

    def summary(self) -> dict[str, Any]:
        return {"fault_bits": self.fault_bits, "flagged_cell": self.flagged_cell,
                "health_events": self.health_watch.summary(),
                # CRC-failed reads per monitor (each retried up to crc_retries times)
                "crc_errors": {m: int(getattr(self.devices[m], "crc_errors", 0))
                               for m in [*self.monitors, "bq_lv"] if m in self.devices
                               and getattr(self.devices[m], "crc_errors", 0)},
                "incoherent_cycles": self.incoherent_cycles,
                "flag_methods": {str(k): v for k, v in self.icc_flag_methods.items()},
                # the cell-fault detector's own record (docs/cell_faults.md)
                "short_detector": {
                    "conversions_tested": self.conversions_tested,
                    "conversions_unaligned": self.conversions_unaligned,
                    "z_min": round(self.z_min_seen, 2),
                    "noise_mv": [round(d.noise_v * 1e3, 3) for d in self.short_dets],
                    "connection_cells": self.connection_cells},
                "balancing_cells_max": self.balancing_max,
                "min_cell_v": round(self.min_cell_seen, 4),
                "max_cell_v": round(self.max_cell_seen, 4),
                "max_temp_c": round(self.max_temp_seen, 2),
                "soc_pct_mean": round(float(np.mean(self.soc_filter.soc)) * 100, 3)
                if self.soc_initialised else None,
                "soh": self.soh.summary()}
