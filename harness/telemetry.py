"""Telemetry of one sim run: truth against estimates, sampled on the simulated clock.

Three rates keep the per-tick cost small (another part of the CLI measures the realtime
factor, so sampling must stay in the noise):

* every 10 ms: pose truth / our estimator / the paper's estimator, the vehicle state;
* every 100 ms: pack-level SOC (estimate and truth), true cell-voltage extremes, the newest
  ICC detector output, each node's status and fault count, and the environment and
  actuator columns (``ENV_FIELDS``, ``ACTUATOR_FIELDS``: pressures and temperatures, truth
  and what the firmware measured; brakes, HV contactor, motor command) -- held in the 10 ms
  rows between two samples;
* every 100 ms also the per-cell arrays (true and measured voltage, SOC estimate and
  truth, balancing: numpy copies, no per-cell Python), written to ``cells.npz``;
* every 1 s: the SOC error statistics of summary.json.

Everything of the firmware is read from the nodes' declared topics
(``firmware.runtime.topic_types``: ``nav.pose``, ``nav.pose_paper``, ``vehicle.state``,
``power.soc``, ``power.cells``, ``power.status``, the device samples) and the runtime's
public counters (status, fault events); the world's truth from the simulator. The ICC
detector runs at 1..4 Hz inside the power node and appends each update to the log topic
``power.icc``; the log is drained after every tick (at most one update per tick, the log
keeps 16), so the ICC plot shows every value the detector compared against its threshold.

telemetry.csv is streamed (``open_stream`` / ``flush`` / ``close``): a row, once written,
never changes, so a reader (or a ``kill -9``) sees a final file up to its last line. Every
column but ``bus_load_pct`` is known when the row is sampled. ``bus_load_pct`` is the load
of the wire's 100 ms window holding the row's time, and that window is final only once the
wire has carried every frame that starts before the window's end (the wire's ``now_ns`` has
passed it: a frame starting inside the window counts in it in full, even if it ends after).
So ``flush`` writes the rows whose window has closed, and holds back the rest (at most one
window, 100 ms of simulated time, plus the time since the last flush); ``close`` writes the
rest with the windows as they stand at the end of the run, which is what ``table()`` gives
then. The streamed file is byte for byte ``np.savetxt(table(), fmt="%.6g")``: six
significant digits (``nan`` for a missing value), the project's rule for telemetry that
reads the same on every machine.

``telemetry_legend.json`` (``write_legend``) names the unit and meaning of every column,
and for code columns every code (vehicle state, node status, brake command and path, valve,
contactor and motor states) or bit (the power node's fault bits).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

import numpy as np

#: node status codes in the ``<node>_status`` columns
NODE_RUNNING, NODE_HEARTBEAT_OFF, NODE_HUNG, NODE_CRASHED = 0, 1, 2, 3
NODE_STATUS_NAMES = {NODE_RUNNING: "running", NODE_HEARTBEAT_OFF: "heartbeat off",
                     NODE_HUNG: "hung", NODE_CRASHED: "crashed"}
#: the sim pod's nodes, in the order the board loader builds them (the legend's default)
NODE_NAMES = ("power", "rear", "front", "nav", "vehicle")
#: the CSV number format: six significant digits read the same on every machine
CSV_FORMAT = "%.6g"

POSE_PERIOD_NS = 10_000_000
SLOW_PERIOD_NS = 100_000_000
SOC_STATS_PERIOD_NS = 1_000_000_000

#: the 10 ms columns
POSE_FIELDS = ("t_s", "x_true_m", "v_true_mps", "a_true_mps2", "x_est_m", "v_est_mps",
               "a_est_mps2", "x_paper_m", "v_paper_mps", "a_paper_mps2", "state")
#: the 100 ms columns (held between samples); NaN until the quantity exists
SLOW_FIELDS = ("soc_est_mean_pct", "soc_est_min_pct", "soc_est_max_pct", "soc_true_mean_pct",
               "soc_true_min_pct", "soc_true_max_pct", "cell_v_true_min_v", "cell_v_true_max_v",
               "pack_current_a", "icc_min", "icc_min_gate_open", "icc_threshold")
#: from the wire's load windows (written once the row's window has closed)
BUS_FIELDS = ("bus_load_pct",)
#: 100 ms, held: pressures and temperatures, the truth of the world and what the firmware
#: measured (the node's newest sample of the device; NaN before the first one)
ENV_FIELDS = (
    "cabin_pressure_true_pa", "cabin_pressure_meas_pa",  # front BMP280
    "tube_pressure_true_pa", "tube_pressure_meas_pa",  # rear HSC
    "rear_internal_pressure_true_pa", "rear_internal_bmp_pa", "rear_internal_sptw_pa",
    "cabin_temp_true_c", "cabin_temp_meas_c",  # front BMP280
    "ir_object_temp_true_c", "ir_object_temp_meas_c",  # front TMP007 (battery bay wall)
    "power_board_temp_true_c", "power_board_temp_meas_c",  # power LM75A
    "cell_temp_true_max_c", "cell_temp_meas_max_c",  # HV pack / BQ769x0 thermistors
)
#: 100 ms, held: brakes, HV contactor, motor command, the power node's fault bits
ACTUATOR_FIELDS = (
    "brake_cmd", "brake_path",  # the vehicle's VC_BRAKE_CMD
    "brake_valve_primary", "brake_valve_secondary",  # truth: valve paths applying
    "brake_line_pressure_pa", "brake_pads_in_contact",  # truth
    "brake_pressure_switch",  # the vehicle's brake-line pressure switch reading
    "brake_gap1_true_mm", "brake_gap2_true_mm", "brake_gap3_true_mm", "brake_gap4_true_mm",
    "brake_gap1_meas_mm", "brake_gap2_meas_mm", "brake_gap3_meas_mm", "brake_gap4_meas_mm",
    "hv_contactor_cmd", "hv_contactor_coil", "hv_contactor_aux", "hv_contactor_closed",
    "hv_bus_v",
    "motor_enabled", "motor_torque_cmd_nm", "motor_torque_true_nm",
    "power_fault_bits",
)
#: the columns added after ``bus_load_pct`` (older readers know the ones before)
EXTRA_FIELDS = ENV_FIELDS + ACTUATOR_FIELDS
GAP_DEVICES = ("ild1", "ild2", "ild3", "ild4")

_NAN = float("nan")
#: the ufunc reduction ``ndarray.max`` calls, without its wrapper (small arrays, 10 Hz)
_MAX = np.maximum.reduce


def _topic(node: Any, topic: str, field: str) -> float:
    """A field of a node's newest sample of ``topic`` as a float (bools as 0/1; NaN without
    the node, before the first sample, or when the sample has no such value)."""
    if node is None:
        return _NAN
    v = getattr(node.topics.get(topic), field, None)
    return _NAN if v is None else float(v)


def _value(node: Any, topic: str) -> Any:
    """A node's newest value of a declared topic (None without the node or before it)."""
    return None if node is None else node.topics.get(topic)


def pose_columns(nav: Any, vehicle: Any) -> tuple[float, ...]:
    """The firmware's part of a 10 ms row: our pose and the paper's (``nav.pose``,
    ``nav.pose_paper``; NaN before the first), the vehicle state (``vehicle.state``; -1
    without one). ``nav``/``vehicle``: anything with ``topics`` (a node, a mirror)."""
    est = _value(nav, "nav.pose")
    pap = _value(nav, "nav.pose_paper")
    veh = _value(vehicle, "vehicle.state")
    nan = _NAN
    return (est.position_m if est else nan, est.velocity_mps if est else nan,
            est.accel_mps2 if est else nan, pap.position_m if pap else nan,
            pap.velocity_mps if pap else nan, pap.accel_mps2 if pap else nan,
            veh.state if veh is not None else -1)


def estimation_errors(rows: list[tuple[float, ...]]) -> dict[str, Any]:
    """Errors of our estimator (columns 4-6) and the paper's (7-9) against truth (1-3) in
    telemetry rows ``(t_s, x, v, a, x_est, v_est, a_est, x_paper, v_paper, a_paper, ...)``."""
    if not rows:
        return {}
    a = np.asarray([r[:10] for r in rows], dtype=float)
    ok = ~np.isnan(a[:, 4])
    if not ok.any():
        return {}
    dx, dv, da = (a[ok, 4] - a[ok, 1]), (a[ok, 5] - a[ok, 2]), (a[ok, 6] - a[ok, 3])

    def rms(x: Any) -> float:
        return round(float(np.sqrt(np.mean(x * x))), 4)

    out: dict[str, Any] = {"position_rmse_m": rms(dx), "velocity_rmse_mps": rms(dv),
                           "acceleration_rmse_mps2": rms(da),
                           "max_position_error_m": round(float(np.max(np.abs(dx))), 4)}
    pok = ~np.isnan(a[:, 7])
    if pok.any():
        out["paper_method"] = {
            "position_rmse_m": rms(a[pok, 7] - a[pok, 1]),
            "velocity_rmse_mps": rms(a[pok, 8] - a[pok, 2]),
            "acceleration_rmse_mps2": rms(a[pok, 9] - a[pok, 3])}
    return out


class Telemetry:
    """Truth against estimates on the simulated clock (the CLI sees both)."""

    #: the pose columns, kept for readers that know only those; ``fields`` has them all
    FIELDS = POSE_FIELDS

    def __init__(self, asm: Any) -> None:
        self.asm = asm
        self.nodes = {n.name: n for n in asm.nodes}
        self.node_names = [n.name for n in asm.nodes]
        self.rows: list[tuple[float, ...]] = []  # pose columns, every 10 ms
        self.slow_rows: list[tuple[float, ...]] = []  # one per pose row (held values)
        #: the held 100 ms values: SLOW_FIELDS, the per-node columns, then EXTRA_FIELDS
        self._n_slow = len(SLOW_FIELDS) + 2 * len(self.node_names)
        self._slow: tuple[float, ...] = (_NAN,) * (self._n_slow + len(EXTRA_FIELDS))
        world = asm.sim.world
        self._brakes = world.parts.get("brakes")
        self._mc = world.parts.get("motor_controller")
        #: the streamed telemetry.csv: open file, rows written so far
        self._stream: IO[str] | None = None
        self._written = 0
        #: the row's three runs of formatted values: pose, held 100 ms, the added columns
        self._formats = tuple(",".join([CSV_FORMAT] * k) for k in (
            len(POSE_FIELDS), self._n_slow, len(EXTRA_FIELDS)))
        self._next = 0
        self._next_slow = 0
        self._next_soc = 0
        self.soc_sq_sum = 0.0
        self.soc_n = 0
        self.soc_max_err = 0.0
        #: the reported pack SOC (the weakest cell's lower bound) against the true weakest
        #: cell, and the central estimate of the weakest cell against it (%)
        self.soc_max_over = -np.inf
        self.soc_weak_sq_sum = 0.0
        self.soc_weak_n = 0
        self.soc_central_max_over = -np.inf
        #: per-cell arrays, every 100 ms
        self.cell_t_s: list[float] = []
        self.cell_v_true: list[np.ndarray] = []
        self.cell_v_measured: list[np.ndarray] = []
        self.cell_soc_est: list[np.ndarray] = []
        self.cell_soc_true: list[np.ndarray] = []
        self.cell_balancing: list[np.ndarray] = []
        #: every ICC detector update: time, per-pair ICC, gate, threshold
        self.icc_t_s: list[float] = []
        self.icc_values: list[np.ndarray] = []
        self.icc_gate_open: list[np.ndarray] = []
        self.icc_thresholds: list[float] = []
        self._icc_last: Any = None
        #: how far the ``power.icc`` and ``nav.strip_used`` logs have been read
        self._icc_read = 0
        self._strips_read = 0
        #: (edge t_s, strip index) of every strip our estimator used
        self.strips_used: list[tuple[float, int]] = []

    # ---------------------------------------------------------------- columns
    @property
    def fields(self) -> tuple[str, ...]:
        """Every telemetry.csv column, in order."""
        per_node = tuple(f"{n}_{k}" for n in self.node_names for k in ("status", "faults"))
        return POSE_FIELDS + SLOW_FIELDS + per_node + BUS_FIELDS + EXTRA_FIELDS

    def table(self) -> np.ndarray:
        """All telemetry.csv columns as one float array (rows every 10 ms)."""
        return self._block(0, len(self.rows))

    def _block(self, start: int, stop: int) -> np.ndarray:
        """Rows ``start..stop`` of ``table()`` (the bus load from the windows as they are)."""
        if stop <= start:
            return np.empty((0, len(self.fields)))
        pose = np.asarray(self.rows[start:stop], dtype=float)
        slow = np.asarray(self.slow_rows[start:stop], dtype=float)
        n = self._n_slow
        return np.column_stack([pose, slow[:, :n], self.bus_load_at(pose[:, 0]), slow[:, n:]])

    def _window_of(self, t_s: float) -> int:
        """The load window of a row's time, as ``bus_load_at`` finds it."""
        return int(np.floor(t_s * 1e9 / self.asm.sim.can.stats.window_ns + 1e-9))

    # ---------------------------------------------------------------- streamed CSV
    def open_stream(self, path: Path) -> None:
        """Create ``path`` (telemetry.csv) and write its header line; rows follow with
        ``flush``. Opening again starts a new file from the first row."""
        self.close()
        self._stream = open(path, "w", encoding="ascii", newline="")
        self._stream.write(",".join(self.fields) + "\n")
        self._stream.flush()
        self._written = 0

    def flush(self) -> None:
        """Append every row sampled since the last flush whose bus-load window has closed
        (the rest follow at the next flush: they lag by at most one 100 ms window), then
        hand the file to the OS."""
        if self._stream is None:
            return
        wire = self.asm.sim.can
        closed = wire.now_ns // wire.stats.window_ns  # windows before this one are final
        stop = len(self.rows)
        while stop > self._written and self._window_of(self.rows[stop - 1][0]) >= closed:
            stop -= 1
        self._write_rows(stop)

    def close(self) -> None:
        """Write every remaining row (bus load from the windows as they stand) and close
        the file. Safe to call without a stream and more than once."""
        if self._stream is None:
            return
        try:
            self._write_rows(len(self.rows))
        finally:
            self._stream.close()
            self._stream = None

    def _write_rows(self, stop: int) -> None:
        """Rows ``_written..stop`` as ``np.savetxt(fmt="%.6g")`` writes them. Each value
        is formatted on its own (``"%.6g,%.6g" % (a, b)`` is ``"%.6g" % a + "," + "%.6g" %
        b``), and the held 100 ms values once per sample, not once per row: the flush runs
        inside the timed loop."""
        stream = self._stream
        assert stream is not None
        start = self._written
        if stop > start:
            rows, slow_rows, n = self.rows, self.slow_rows, self._n_slow
            pose_fmt, slow_fmt, extra_fmt = self._formats
            bus = self.bus_load_at(np.array([r[0] for r in rows[start:stop]])).tolist()
            out = []
            held: tuple[float, ...] | None = None
            a = b = ""
            for r, s, load in zip(rows[start:stop], slow_rows[start:stop], bus, strict=True):
                if s is not held:
                    held, a, b = s, slow_fmt % s[:n], extra_fmt % s[n:]
                out.append(f"{pose_fmt % r},{a},{CSV_FORMAT % load},{b}\n")
            stream.write("".join(out))
            self._written = stop
        stream.flush()

    @property
    def rows_written(self) -> int:
        """Rows of the streamed telemetry.csv on disk so far."""
        return self._written

    def bus_load_at(self, t_s: np.ndarray) -> np.ndarray:
        """Bus load (%) of the wire's load window that holds each time (0 for an idle one)."""
        st = self.asm.sim.can.stats
        k = np.floor(np.asarray(t_s) * 1e9 / st.window_ns + 1e-9).astype(np.int64)
        busy = np.array([st.windows.get(int(i), 0) for i in k], dtype=float)
        return 100.0 * busy / st.window_ns

    def bus_load_series(self) -> tuple[np.ndarray, np.ndarray]:
        """(window start s, load %) for every window up to the last sample, idle ones at 0."""
        st = self.asm.sim.can.stats
        t_end_s = self.rows[-1][0] if self.rows else 0.0
        n = int(t_end_s * 1e9 // st.window_ns) + 1
        t = np.arange(n) * st.window_ns * 1e-9
        busy = np.array([st.windows.get(i, 0) for i in range(n)], dtype=float)
        return t, 100.0 * busy / st.window_ns

    # ---------------------------------------------------------------- logs
    def _drain_logs(self) -> None:
        """Read what the log topics got since the last call: every ICC detector update
        (``power.icc``), every strip our estimator used (``nav.strip_used``)."""
        power = self.nodes.get("power")
        if power is not None and power.topics.appended("power.icc") != self._icc_read:
            updates, self._icc_read = power.topics.log_since("power.icc", self._icc_read)
            for u, _t in updates:
                self._icc_last = u
                self.icc_t_s.append(u.t_ns * 1e-9)
                self.icc_values.append(np.array(u.icc, dtype=np.float32))
                self.icc_gate_open.append(np.array(u.gate_open, dtype=bool))
                self.icc_thresholds.append(float(u.threshold))
        nav = self.nodes.get("nav")
        if nav is not None and nav.topics.appended("nav.strip_used") != self._strips_read:
            used, self._strips_read = nav.topics.log_since("nav.strip_used", self._strips_read)
            self.strips_used += [(u.t_edge_ns * 1e-9, u.strip_index) for u, _t in used]

    # ---------------------------------------------------------------- sampling
    def _sample_soc(self, t_ns: int) -> None:
        if t_ns < self._next_soc:
            return
        self._next_soc = t_ns + SOC_STATS_PERIOD_NS
        soc = _value(self.nodes.get("power"), "power.soc")
        pack = self.asm.sim.world.parts.get("pack_hv")
        if soc is None or pack is None or not soc.initialised:
            return
        true = pack.pack.true_soc()
        est = np.asarray(soc.soc)
        err = (est - true) * 100.0
        self.soc_sq_sum += float(np.sum(err * err))
        self.soc_n += err.size
        self.soc_max_err = max(self.soc_max_err, float(np.max(np.abs(err))))
        weakest = float(true.min())
        self.soc_central_max_over = max(self.soc_central_max_over,
                                        (float(est.min()) - weakest) * 100.0)
        rep = _value(self.nodes.get("power"), "power.soc_report")
        if rep is not None:
            over = (float(rep.pack_soc) - weakest) * 100.0
            self.soc_max_over = max(self.soc_max_over, over)
            self.soc_weak_sq_sum += over * over
            self.soc_weak_n += 1

    def _sample_slow(self, t_ns: int) -> None:
        if t_ns < self._next_slow:
            return
        self._next_slow = t_ns + SLOW_PERIOD_NS
        power = self.nodes.get("power")
        pack = self.asm.sim.world.parts.get("pack_hv")
        est = (_NAN,) * 3
        soc_est = None
        soc = _value(power, "power.soc")
        cells = _value(power, "power.cells")
        if soc is not None and soc.initialised:
            soc_est = s = np.array(soc.soc, dtype=float)
            est = (float(s.mean()) * 100.0, float(s.min()) * 100.0, float(s.max()) * 100.0)
        true = (_NAN,) * 5
        if pack is not None:
            s = pack.pack.true_soc()
            v = pack.voltages()
            true = (float(s.mean()) * 100.0, float(s.min()) * 100.0, float(s.max()) * 100.0,
                    float(v.min()), float(v.max()))
            self._sample_cells(t_ns, cells, s, v, soc_est)
        current = float(cells.current_a) if cells is not None else _NAN
        icc = (_NAN,) * 3
        res = self._icc_last
        if res is not None:
            finite = np.isfinite(res.icc)
            trusted = finite & res.gate_open
            icc = (float(res.icc[finite].min()) if finite.any() else _NAN,
                   float(res.icc[trusted].min()) if trusted.any() else _NAN,
                   float(res.threshold))
        node_cols: list[float] = []
        for name in self.node_names:
            n = self.nodes[name]
            code = NODE_CRASHED if n.crashed else NODE_HUNG if n.hung else \
                NODE_RUNNING if n.heartbeat_enabled else NODE_HEARTBEAT_OFF
            node_cols += [float(code), float(len(n.fault_events))]
        self._slow = (*est, *true, current, *icc, *node_cols, *self._sample_env(pack, power, cells),
                      *self._sample_actuators(power))

    def _sample_env(self, pack: Any, power: Any, cells: Any) -> tuple[float, ...]:
        """Pressures and temperatures: the world's truth and the nodes' newest samples
        (read only: topic lookups, nothing the firmware sees)."""
        env = self.asm.sim.world.env
        front, rear = self.nodes.get("front"), self.nodes.get("rear")
        cell_true = float(_MAX(pack.pack.temperatures_c())) if pack is not None else _NAN
        temps = cells.cell_temps_c if cells is not None else None
        cell_meas = _NAN
        if temps is not None and len(temps):
            cell_meas = float(_MAX(temps))  # NaN only until every monitor has reported
            if cell_meas != cell_meas and not np.isnan(temps).all():
                cell_meas = float(np.nanmax(temps))
        return (
            env.cabin_pressure_pa, _topic(front, "bmp280", "pressure_pa"),
            env.tube_pressure_pa, _topic(rear, "hsc", "pressure_pa"),
            env.rear_internal_pressure_pa, _topic(rear, "bmp280", "pressure_pa"),
            _topic(rear, "sptw", "pressure_pa"),
            env.cabin_temp_c, _topic(front, "bmp280", "temperature_c"),
            env.ir_object_temp_c, _topic(front, "tmp007", "object_temperature_c"),
            env.power_board_temp_c, _topic(power, "lm75a", "temperature_c"),
            cell_true, cell_meas,
        )

    def _sample_actuators(self, power: Any) -> tuple[float, ...]:
        """Brakes, HV contactor, motor: what the vehicle commands, what the power node
        drives and reads back, and the truth of the simulated parts."""
        world = self.asm.sim.world
        veh, front = self.nodes.get("vehicle"), self.nodes.get("front")
        b = self._brakes
        if b is not None:
            brakes = (float(b.primary_open), float(b.secondary_open), float(b.pressure_pa),
                      float(sum(b.in_contact)))
        else:
            brakes = (_NAN,) * 4
        mc = self._mc
        return (
            _topic(veh, "vehicle.state", "brake_cmd"), _topic(veh, "vehicle.state", "brake_path"),
            *brakes,
            _topic(veh, "brake_valves", "pressure_switch"),
            *(float(x) for x in (list(world.pod.brake_target_mm) + [_NAN] * 4)[:4]),
            *(_topic(front, d, "distance_mm") for d in GAP_DEVICES),
            _topic(veh, "vehicle.state", "contactors_close"),
            _topic(power, "power.status", "contactor_cmd"),
            _topic(power, "hv_contactor", "closed"), float(world.elec.hv_contactor_closed),
            float(world.elec.hv_bus_v),
            _topic(veh, "vehicle.state", "motor_enabled"),
            _topic(veh, "vehicle.state", "torque_cmd_nm"),
            float(mc.torque_nm) if mc is not None else _NAN,
            _topic(power, "power.status", "fault_bits"),
        )

    def _sample_cells(self, t_ns: int, cells: Any, soc_true: np.ndarray, v_true: np.ndarray,
                      soc_est: np.ndarray | None) -> None:
        n = soc_true.shape
        self.cell_t_s.append(t_ns * 1e-9)
        self.cell_v_true.append(v_true.astype(np.float32))
        measured = cells.cell_v if cells is not None else None
        self.cell_v_measured.append(np.array(measured, dtype=np.float32) if measured is not None
                                    else np.full(n, np.nan, dtype=np.float32))
        self.cell_soc_est.append(soc_est.astype(np.float32) if soc_est is not None
                                 else np.full(n, np.nan, dtype=np.float32))
        self.cell_soc_true.append(soc_true.astype(np.float32))
        bal = cells.balancing if cells is not None else None
        self.cell_balancing.append(np.array(bal, dtype=bool) if bal is not None
                                   else np.zeros(n, dtype=bool))

    def sample(self, t_ns: int) -> None:
        """After every tick: read the log topics; every 10 ms a row."""
        self._drain_logs()
        if t_ns < self._next:
            return
        self._sample_soc(t_ns)
        self._sample_slow(t_ns)
        self._next = t_ns + POSE_PERIOD_NS
        pod = self.asm.sim.world.pod
        self.rows.append((t_ns * 1e-9, pod.position_m, pod.velocity_mps, pod.accel_mps2,
                          *pose_columns(self.nodes.get("nav"), self.nodes.get("vehicle"))))
        self.slow_rows.append(self._slow)

    # ---------------------------------------------------------------- arrays for the report
    def cell_arrays(self) -> dict[str, np.ndarray]:
        """The per-cell samples (100 ms) and every ICC detector update, as ``cells.npz`` holds
        them: ``t_s`` (n), ``cell_v_true_v`` / ``cell_v_measured_v`` / ``soc_est`` /
        ``soc_true`` (n x cells, SOC as a fraction), ``balancing`` (n x cells), ``icc_t_s``
        (m), ``icc`` / ``icc_gate_open`` (m x pairs; pair i is cells i and i+1 mod N),
        ``icc_threshold`` (m)."""
        self._drain_logs()

        def stack(rows: list[np.ndarray], dtype: Any) -> np.ndarray:
            return np.vstack(rows).astype(dtype) if rows else np.empty((0, 0), dtype=dtype)

        return {
            "t_s": np.asarray(self.cell_t_s, dtype=float),
            "cell_v_true_v": stack(self.cell_v_true, np.float32),
            "cell_v_measured_v": stack(self.cell_v_measured, np.float32),
            "soc_est": stack(self.cell_soc_est, np.float32),
            "soc_true": stack(self.cell_soc_true, np.float32),
            "balancing": stack(self.cell_balancing, bool),
            "icc_t_s": np.asarray(self.icc_t_s, dtype=float),
            "icc": stack(self.icc_values, np.float32),
            "icc_gate_open": stack(self.icc_gate_open, bool),
            "icc_threshold": np.asarray(self.icc_thresholds, dtype=float),
        }

    def events(self) -> dict[str, Any]:
        """What the state timeline needs: vehicle state transitions, every node's declared
        faults, the strips our estimator used, the strip positions (truth)."""
        self._drain_logs()
        veh = _value(self.nodes.get("vehicle"), "vehicle.state")
        transitions = [(t * 1e-9, a, b, why) for t, a, b, why in veh.transitions] \
            if veh is not None else []
        faults = sorted((t * 1e-9, n.name, r) for n in self.asm.nodes
                        for (t, r, _d) in n.fault_events)
        track = self.asm.sim.world.track
        return {"transitions": transitions, "node_faults": faults,
                "strips_used": list(self.strips_used),
                "strip_positions_m": list(track.strip_positions_m()),
                "missing_strips": sorted(getattr(track, "missing_strips", ()))}

    def alarm_limits(self) -> dict[str, float]:
        """The firmware's alarm limits as its nodes were configured for this run (the
        environment plots draw them): cabin pressure and IR temperature (front), internal
        pressure (rear), cell temperature and voltages (power)."""
        out: dict[str, float] = {}
        for node, keys in (("front", ("min_cabin_pressure_pa", "over_temp_c")),
                           ("rear", ("min_internal_pressure_pa",)),
                           ("power", ("cell_over_temp_c", "cell_ov_v", "cell_uv_v"))):
            n = self.nodes.get(node)
            if n is None:
                continue
            cfg = n.cfg.model_dump()  # the node's typed configuration, defaults filled in
            for key in keys:
                if cfg.get(key) is not None:
                    out[key] = float(cfg[key])
        return out

    def tick_hz(self) -> dict[str, float]:
        """Each node's tick rate (its tick period is its tick-cost budget)."""
        return {n.name: float(n.tick_hz) for n in self.asm.nodes}

    # ---------------------------------------------------------------- summary figures
    def soc(self) -> dict[str, float]:
        if not self.soc_n:
            return {}
        out = {"rmse_pct": round((self.soc_sq_sum / self.soc_n) ** 0.5, 4),
               "max_error_pct": round(self.soc_max_err, 4),
               "weakest_central_max_overestimate_pct": round(self.soc_central_max_over, 4)}
        if self.soc_weak_n:
            out["max_overestimate_pct"] = round(self.soc_max_over, 4)
            out["reported_weakest_rmse_pct"] = round(
                (self.soc_weak_sq_sum / self.soc_weak_n) ** 0.5, 4)
        return out

    def estimation(self) -> dict[str, Any]:
        return estimation_errors(self.rows)


# -------------------------------------------------------------------- the legend
_POWER_FAULT_WORDS = {
    "OV": "cell over-voltage (monitor trip)", "UV": "cell under-voltage (monitor trip)",
    "OCD": "over-current in discharge", "SCD": "short circuit in discharge",
    "OT": "cell over-temperature", "ICC": "cell internal short (ICC detector)",
    "CRC": "monitor CRC failures", "LOST": "monitor lost", "LIMIT": "cell voltage limit"}
_OPEN_CLOSED = {"0": "open", "1": "closed"}
_NO_YES = {"0": "no", "1": "yes"}

#: unit and description of every fixed column (per-node columns are made per node)
_COLUMNS: dict[str, tuple[str, str]] = {
    "t_s": ("s", "simulated time of the sample"),
    "x_true_m": ("m", "pod position along the track, truth"),
    "v_true_mps": ("m/s", "pod velocity, truth"),
    "a_true_mps2": ("m/s^2", "pod acceleration, truth"),
    "x_est_m": ("m", "position, our estimator (nav node)"),
    "v_est_mps": ("m/s", "velocity, our estimator"),
    "a_est_mps2": ("m/s^2", "acceleration, our estimator"),
    "x_paper_m": ("m", "position, the paper's hierarchical KF (nav node)"),
    "v_paper_mps": ("m/s", "velocity, the paper's KF"),
    "a_paper_mps2": ("m/s^2", "acceleration, the paper's KF"),
    "state": ("code", "vehicle controller state (VC_STATE.state)"),
    "soc_est_mean_pct": ("%", "HV pack SOC, power node estimate, mean over cells"),
    "soc_est_min_pct": ("%", "HV SOC estimate, lowest cell"),
    "soc_est_max_pct": ("%", "HV SOC estimate, highest cell"),
    "soc_true_mean_pct": ("%", "HV pack SOC, truth, mean over cells"),
    "soc_true_min_pct": ("%", "HV SOC truth, lowest cell"),
    "soc_true_max_pct": ("%", "HV SOC truth, highest cell"),
    "cell_v_true_min_v": ("V", "lowest HV cell voltage, truth"),
    "cell_v_true_max_v": ("V", "highest HV cell voltage, truth"),
    "pack_current_a": ("A", "HV pack current the power node measured (+ = discharge)"),
    "icc_min": ("1", "lowest ICC over all cell pairs, newest detector update"),
    "icc_min_gate_open": ("1", "lowest ICC over the pairs whose gate is open"),
    "icc_threshold": ("1", "the ICC detector's adaptive threshold"),
    "bus_load_pct": ("%", "CAN bus load of the 100 ms window holding the sample"),
    "cabin_pressure_true_pa": ("Pa", "cabin pressure, truth"),
    "cabin_pressure_meas_pa": ("Pa", "cabin pressure, front node BMP280 (alarm below "
                                     "min_cabin_pressure_pa)"),
    "tube_pressure_true_pa": ("Pa", "tube pressure, truth"),
    "tube_pressure_meas_pa": ("Pa", "tube pressure, rear node Honeywell HSC (no alarm)"),
    "rear_internal_pressure_true_pa": ("Pa", "rear module internal pressure, truth"),
    "rear_internal_bmp_pa": ("Pa", "rear internal pressure, rear node BMP280 (alarm below "
                                   "min_internal_pressure_pa with the SPTW)"),
    "rear_internal_sptw_pa": ("Pa", "rear internal pressure, rear node FESTO SPTW"),
    "cabin_temp_true_c": ("degC", "cabin air temperature, truth"),
    "cabin_temp_meas_c": ("degC", "cabin temperature, front node BMP280"),
    "ir_object_temp_true_c": ("degC", "battery bay wall temperature (what the TMP007 sees), "
                                      "truth"),
    "ir_object_temp_meas_c": ("degC", "battery bay wall, front node TMP007 IR object "
                                      "temperature (alarm above over_temp_c)"),
    "power_board_temp_true_c": ("degC", "power board temperature, truth"),
    "power_board_temp_meas_c": ("degC", "power board, power node LM75A"),
    "cell_temp_true_max_c": ("degC", "hottest HV cell, truth"),
    "cell_temp_meas_max_c": ("degC", "hottest BQ769x0 thermistor, power node (alarm above "
                                     "cell_over_temp_c)"),
    "brake_cmd": ("code", "brake command the vehicle sends (VC_BRAKE_CMD.brake_cmd)"),
    "brake_path": ("code", "valve path the vehicle commands (VC_BRAKE_CMD.path)"),
    "brake_valve_primary": ("code", "primary valve path, truth (brakes model)"),
    "brake_valve_secondary": ("code", "secondary valve path, truth"),
    "brake_line_pressure_pa": ("Pa", "brake line pressure (gauge), truth"),
    "brake_pads_in_contact": ("count", "actuators whose pads touch the rail, truth (0..4)"),
    "brake_pressure_switch": ("code", "brake-line pressure switch, vehicle node reading"),
    **{f"brake_gap{i}_true_mm": ("mm", f"brake actuator {i} target distance as the "
                                       "optoNCDT sees it (mm from its start of measuring "
                                       "range; 40 released, 15 at rail contact), truth")
       for i in range(1, 5)},
    **{f"brake_gap{i}_meas_mm": ("mm", f"brake actuator {i}, front node optoNCDT ild{i} "
                                       "(NaN: no valid value)")
       for i in range(1, 5)},
    "hv_contactor_cmd": ("code", "HV contactor state the vehicle commands "
                                 "(VC_CONTACTOR_CMD.hv_close)"),
    "hv_contactor_coil": ("code", "HV contactor coil as the power node drives it"),
    "hv_contactor_aux": ("code", "HV contactor auxiliary contact, power node reading"),
    "hv_contactor_closed": ("code", "HV contactor, truth"),
    "hv_bus_v": ("V", "HV bus voltage, truth (0 with the contactor open)"),
    "motor_enabled": ("code", "motor enabled by the vehicle (VC_MOTOR_CMD.enable)"),
    "motor_torque_cmd_nm": ("N m", "torque the vehicle commands (VC_MOTOR_CMD)"),
    "motor_torque_true_nm": ("N m", "motor torque (thrust x wheel radius), truth"),
    "power_fault_bits": ("bits", "the power node's latched fault bits (BMS_STATUS)"),
}


def _codes() -> dict[str, dict[str, str]]:
    """{column: {code: name}} of every code column but the per-node ones."""
    from firmware.vehicle.state_machine import PodState

    brake_cmd = {"0": "release", "1": "nominal", "2": "emergency"}
    path = {"0": "none", "1": "primary", "2": "secondary", "3": "both"}
    return {
        "state": {"-1": "no vehicle node", **{str(s.value): s.name.lower() for s in PodState}},
        "brake_cmd": brake_cmd, "brake_path": path,
        "brake_valve_primary": {"0": "released (vented)", "1": "applying"},
        "brake_valve_secondary": {"0": "released (vented)", "1": "applying"},
        "brake_pressure_switch": {"0": "open (line vented)", "1": "closed (line pressurised)"},
        "hv_contactor_cmd": _OPEN_CLOSED, "hv_contactor_coil": _OPEN_CLOSED,
        "hv_contactor_aux": _OPEN_CLOSED, "hv_contactor_closed": _OPEN_CLOSED,
        "motor_enabled": _NO_YES,
    }


def legend(node_names: Iterable[str] = NODE_NAMES) -> dict[str, Any]:
    """What ``telemetry_legend.json`` holds: per column (in CSV order) its unit and
    description, for a code column ``codes`` ({code: name}), for a bit column ``bits``
    ({bit value: name}; a value is the sum of the bits set)."""
    names = list(node_names)
    per_node: dict[str, tuple[str, str]] = {}
    for n in names:
        per_node[f"{n}_status"] = ("code", f"{n} node status, as the simulation sees it")
        per_node[f"{n}_faults"] = ("count", f"faults the {n} node declared so far")
    spec = {**_COLUMNS, **per_node}
    fields = (*POSE_FIELDS, *SLOW_FIELDS, *per_node, *BUS_FIELDS, *EXTRA_FIELDS)
    codes = _codes()
    status = {str(k): v for k, v in NODE_STATUS_NAMES.items()}
    columns: dict[str, Any] = {}
    for f in fields:
        unit, text = spec[f]
        col: dict[str, Any] = {"unit": unit, "description": text}
        if f in codes:
            col["codes"] = codes[f]
        elif f.endswith("_status"):
            col["codes"] = status
        elif f == "power_fault_bits":
            from firmware.nodes.power import FAULT_BIT

            col["bits"] = {str(1 << i): f"{b}: {_POWER_FAULT_WORDS.get(b, b)}"
                           for b, i in sorted(FAULT_BIT.items(), key=lambda kv: kv[1])}
        columns[f] = col
    return {
        "file": "telemetry.csv",
        "format": "one row every 10 ms of simulated time; comma-separated, %.6g (six "
                  "significant digits), nan where a value does not exist yet; the 100 ms "
                  "columns hold their value between two samples",
        "columns": columns,
    }


def write_legend(path: Path, node_names: Iterable[str] = NODE_NAMES) -> None:
    """Write ``telemetry_legend.json`` (``legend``) to ``path``."""
    Path(path).write_text(json.dumps(legend(node_names), indent=2) + "\n")
