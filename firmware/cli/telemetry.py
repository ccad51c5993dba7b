"""Telemetry of one sim run: truth against estimates, sampled on the simulated clock.

Three rates keep the per-tick cost small (another part of the CLI measures the realtime
factor, so sampling must stay in the noise):

* every 10 ms: pose truth / our estimator / the paper's estimator, the vehicle state;
* every 100 ms: pack-level SOC (estimate and truth), true cell-voltage extremes, the newest
  ICC detector output, each node's status and fault count -- held in the 10 ms rows
  between two samples;
* every 100 ms also the per-cell arrays (true and measured voltage, SOC estimate and
  truth, balancing: numpy copies, no per-cell Python), written to ``cells.npz``;
* every 1 s: the SOC error statistics of summary.json.

The ICC detector runs at 1..4 Hz inside the power node; each of its updates is recorded as
it happens (a pass-through wrapper on the detector instance, see ``_tap_icc``), so the ICC
plot shows every value the detector compared against its threshold. Bus load comes from
the simulated wire's 100 ms windows when the run is over: nothing per tick.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: node status codes in the ``<node>_status`` columns
NODE_RUNNING, NODE_HEARTBEAT_OFF, NODE_HUNG, NODE_CRASHED = 0, 1, 2, 3
NODE_STATUS_NAMES = {NODE_RUNNING: "running", NODE_HEARTBEAT_OFF: "heartbeat off",
                     NODE_HUNG: "hung", NODE_CRASHED: "crashed"}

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
#: filled when the run is over, from the wire's load windows
BUS_FIELDS = ("bus_load_pct",)

_NAN = float("nan")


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
        self._slow: tuple[float, ...] = (_NAN,) * (len(SLOW_FIELDS) + 2 * len(self.node_names))
        self._next = 0
        self._next_slow = 0
        self._next_soc = 0
        self.soc_sq_sum = 0.0
        self.soc_n = 0
        self.soc_max_err = 0.0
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
        self._tap_icc()

    # ---------------------------------------------------------------- columns
    @property
    def fields(self) -> tuple[str, ...]:
        """Every telemetry.csv column, in order."""
        per_node = tuple(f"{n}_{k}" for n in self.node_names for k in ("status", "faults"))
        return POSE_FIELDS + SLOW_FIELDS + per_node + BUS_FIELDS

    def table(self) -> np.ndarray:
        """All telemetry.csv columns as one float array (rows every 10 ms)."""
        n_cols = len(self.fields)
        if not self.rows:
            return np.empty((0, n_cols))
        pose = np.asarray(self.rows, dtype=float)
        slow = np.asarray(self.slow_rows, dtype=float)
        return np.column_stack([pose, slow, self.bus_load_at(pose[:, 0])])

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

    # ---------------------------------------------------------------- ICC tap
    def _tap_icc(self) -> None:
        """Record each result of the power node's ICC detector; the call itself is untouched
        (same arguments, same return value), so the firmware behaves identically."""
        power = self.nodes.get("power")
        detector = getattr(power, "icc", None)
        if detector is None or not hasattr(detector, "update"):
            return
        update = detector.update
        clock = self.asm.clock

        def recorded_update(*args: Any, **kwargs: Any) -> Any:
            res = update(*args, **kwargs)
            self._icc_last = res
            self.icc_t_s.append(clock.now_ns() * 1e-9)
            self.icc_values.append(np.array(res.icc, dtype=np.float32))
            self.icc_gate_open.append(np.array(res.pair_gate_open, dtype=bool))
            self.icc_thresholds.append(float(res.threshold))
            return res

        detector.update = recorded_update

    # ---------------------------------------------------------------- sampling
    def _sample_soc(self, t_ns: int) -> None:
        if t_ns < self._next_soc:
            return
        self._next_soc = t_ns + SOC_STATS_PERIOD_NS
        power = self.nodes.get("power")
        pack = self.asm.sim.world.parts.get("pack_hv")
        if power is None or pack is None or not getattr(power, "soc_initialised", False):
            return
        err = (np.asarray(power.soc_filter.soc) - pack.pack.true_soc()) * 100.0
        self.soc_sq_sum += float(np.sum(err * err))
        self.soc_n += err.size
        self.soc_max_err = max(self.soc_max_err, float(np.max(np.abs(err))))

    def _sample_slow(self, t_ns: int) -> None:
        if t_ns < self._next_slow:
            return
        self._next_slow = t_ns + SLOW_PERIOD_NS
        power = self.nodes.get("power")
        pack = self.asm.sim.world.parts.get("pack_hv")
        est = (_NAN,) * 3
        soc_est = None
        if power is not None and getattr(power, "soc_initialised", False):
            soc_est = s = np.array(power.soc_filter.soc, dtype=float)
            est = (float(s.mean()) * 100.0, float(s.min()) * 100.0, float(s.max()) * 100.0)
        true = (_NAN,) * 5
        if pack is not None:
            s = pack.pack.true_soc()
            v = pack.voltages()
            true = (float(s.mean()) * 100.0, float(s.min()) * 100.0, float(s.max()) * 100.0,
                    float(v.min()), float(v.max()))
            self._sample_cells(t_ns, power, s, v, soc_est)
        current = float(getattr(power, "current_a", _NAN)) if power is not None else _NAN
        icc = (_NAN,) * 3
        res = self._icc_last
        if res is not None:
            finite = np.isfinite(res.icc)
            trusted = finite & res.pair_gate_open
            icc = (float(res.icc[finite].min()) if finite.any() else _NAN,
                   float(res.icc[trusted].min()) if trusted.any() else _NAN,
                   float(res.threshold))
        node_cols: list[float] = []
        for name in self.node_names:
            n = self.nodes[name]
            code = NODE_CRASHED if n.crashed else NODE_HUNG if n.hung else \
                NODE_RUNNING if n.heartbeat_enabled else NODE_HEARTBEAT_OFF
            node_cols += [float(code), float(len(n.fault_events))]
        self._slow = (*est, *true, current, *icc, *node_cols)

    def _sample_cells(self, t_ns: int, power: Any, soc_true: np.ndarray, v_true: np.ndarray,
                      soc_est: np.ndarray | None) -> None:
        n = soc_true.shape
        self.cell_t_s.append(t_ns * 1e-9)
        self.cell_v_true.append(v_true.astype(np.float32))
        measured = getattr(power, "cell_v", None)
        self.cell_v_measured.append(np.array(measured, dtype=np.float32) if measured is not None
                                    else np.full(n, np.nan, dtype=np.float32))
        self.cell_soc_est.append(soc_est.astype(np.float32) if soc_est is not None
                                 else np.full(n, np.nan, dtype=np.float32))
        self.cell_soc_true.append(soc_true.astype(np.float32))
        bal = getattr(power, "balancing", None)
        self.cell_balancing.append(np.array(bal, dtype=bool) if bal is not None
                                   else np.zeros(n, dtype=bool))

    def sample(self, t_ns: int) -> None:
        if t_ns < self._next:
            return
        self._sample_soc(t_ns)
        self._sample_slow(t_ns)
        self._next = t_ns + POSE_PERIOD_NS
        pod = self.asm.sim.world.pod
        nav = self.nodes.get("nav")
        est = getattr(nav, "estimate", None)
        pap = getattr(nav, "paper_estimate", None)
        veh = self.nodes.get("vehicle")
        state = int(veh.sm.state) if veh is not None and hasattr(veh, "sm") else -1
        nan = _NAN
        self.rows.append((
            t_ns * 1e-9, pod.position_m, pod.velocity_mps, pod.accel_mps2,
            est.position_m if est else nan, est.velocity_mps if est else nan,
            est.accel_mps2 if est else nan, pap.position_m if pap else nan,
            pap.velocity_mps if pap else nan, pap.accel_mps2 if pap else nan, state))
        self.slow_rows.append(self._slow)

    # ---------------------------------------------------------------- arrays for the report
    def cell_arrays(self) -> dict[str, np.ndarray]:
        """The per-cell samples (100 ms) and every ICC detector update, as ``cells.npz`` holds
        them: ``t_s`` (n), ``cell_v_true_v`` / ``cell_v_measured_v`` / ``soc_est`` /
        ``soc_true`` (n x cells, SOC as a fraction), ``balancing`` (n x cells), ``icc_t_s``
        (m), ``icc`` / ``icc_gate_open`` (m x pairs; pair i is cells i and i+1 mod N),
        ``icc_threshold`` (m)."""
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
        veh = self.nodes.get("vehicle")
        sm = getattr(veh, "sm", None)
        transitions = [(t * 1e-9, int(a), int(b), why) for t, a, b, why in sm.history] \
            if sm is not None else []
        faults = sorted((t * 1e-9, n.name, r) for n in self.asm.nodes
                        for (t, r, _d) in n.fault_events)
        nav = self.nodes.get("nav")
        ours = getattr(nav, "ours", None)
        strip_log = [(t * 1e-9, int(j)) for t, j in getattr(ours, "strip_log", [])]
        track = self.asm.sim.world.track
        return {"transitions": transitions, "node_faults": faults, "strips_used": strip_log,
                "strip_positions_m": list(track.strip_positions_m()),
                "missing_strips": sorted(getattr(track, "missing_strips", ()))}

    # ---------------------------------------------------------------- summary figures
    def soc(self) -> dict[str, float]:
        if not self.soc_n:
            return {}
        return {"rmse_pct": round((self.soc_sq_sum / self.soc_n) ** 0.5, 4),
                "max_error_pct": round(self.soc_max_err, 4)}

    def estimation(self) -> dict[str, Any]:
        from firmware.cli.summary import estimation_errors

        return estimation_errors(self.rows)
