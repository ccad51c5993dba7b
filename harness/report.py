"""The run report: PNG plots drawn with matplotlib (Agg canvas: no screen, no pyplot global
state) and a ``report.html`` that stands alone: every plot is embedded in it (base64 data
URIs), so the one file can be mailed, archived or attached to a review and still shows
everything. The PNGs are also written beside it for tools that want the images.

``report_data`` turns a run's result into plain data; ``write_report`` draws the plots and
the page from that alone, so a failing plot can never touch the run itself (the run
directory writer catches any error and keeps summary.json, can.blf and telemetry.csv).
The page has no scripts and fetches nothing: inline CSS, inline images.

Sections: completion and verdict, provenance, the scenario (description and parameters),
key figures, expectations, faults with detection and brake latencies against their limits,
state transitions, sensor health, environment (pressures and temperatures against the
firmware's alarm limits), BMS, node tick cost against the tick period, then the plots.
A run without telemetry (hybrid mode) gets every section the summary can fill.
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from firmware.vehicle.state_machine import PodState
from harness.telemetry import NODE_STATUS_NAMES

if TYPE_CHECKING:
    from harness.types import RunResult

#: every plot: file name -> caption
PLOTS = {
    "pose.png": "Position, velocity and acceleration: truth against our estimator and the "
                "paper's hierarchical KF; grey lines are strip crossings (truth), green "
                "markers the strips our estimator used, red lines missing strips.",
    "cells.png": "HV cells every 100 ms: the true voltage of every cell (thin grey lines) "
                 "and their mean, and SOC (estimate against truth: pack mean and min..max "
                 "band); faulted or flagged cells in red.",
    "icc.png": "ICC cell-fault detector: the lowest ICC of the pairs whose gate is open, "
               "against the adaptive threshold; the faulted cell's two pairs in red; "
               "grey spans = every pair gated (no excitation).",
    "timeline.png": "Vehicle state and node status over time, with fault injection, "
                    "detection and brake-command marks.",
    "bus_load.png": "CAN bus load per 100 ms window.",
    "environment.png": "Pressures and temperatures: truth (thin) against what the firmware "
                       "measured (thick), with the firmware's alarm limits (dashed).",
}
#: figure size (inches) and resolution: every PNG is 1200 x 800 px
FIG_SIZE_IN = (12.0, 8.0)
DPI = 100

_TRUTH, _OURS, _PAPER, _FAULT = "black", "tab:blue", "tab:orange", "tab:red"
_STATUS_COLOURS = {0: "tab:green", 1: "gold", 2: "tab:orange", 3: "tab:red"}


@dataclass
class ReportData:
    """Everything the report draws, as plain data (no live simulation objects)."""

    summary: dict[str, Any]
    expect: dict[str, Any] = field(default_factory=dict)
    failed: list[str] = field(default_factory=list)
    fields: tuple[str, ...] = ()
    table: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    cells: dict[str, np.ndarray] = field(default_factory=dict)
    events: dict[str, Any] = field(default_factory=dict)
    bus_t_s: np.ndarray = field(default_factory=lambda: np.empty(0))
    bus_load_pct: np.ndarray = field(default_factory=lambda: np.empty(0))
    #: the scenario as plain data (``Scenario.model_dump(mode="json")``); None: not known
    scenario: dict[str, Any] | None = None
    #: the firmware's alarm limits as configured for the run (``Telemetry.alarm_limits``)
    limits: dict[str, float] = field(default_factory=dict)
    #: each node's tick rate (its period is the tick-cost budget)
    tick_hz: dict[str, float] = field(default_factory=dict)
    #: every expectation as ``{key, expected, got, pass}`` (``RunResult.expectations``)
    expectations: list[dict[str, Any]] = field(default_factory=list)

    def col(self, name: str) -> np.ndarray:
        """One telemetry column (empty when the run had no telemetry)."""
        if name not in self.fields or self.table.size == 0:
            return np.empty(0)
        return self.table[:, self.fields.index(name)]

    @property
    def node_names(self) -> list[str]:
        return [f[:-len("_status")] for f in self.fields if f.endswith("_status")]


def report_data(result: RunResult, table: np.ndarray | None = None) -> ReportData:
    """The report's data from a run result; ``table`` reuses an already built telemetry
    table (the run directory writer builds it once for the CSV)."""
    tm = result.telemetry
    data = ReportData(summary=result.summary, expect=dict(result.expect),
                      failed=list(result.failed_expectations))
    data.expectations = list(result.expectations)
    sc = result.scenario
    if sc is not None:
        data.scenario = sc.model_dump(mode="json")
        if not data.expect:
            data.expect = {k: v for k, v in (data.scenario.get("expect") or {}).items()
                           if v is not None}
    if tm is None:
        return data
    data.fields = tm.fields
    data.table = tm.table() if table is None else table
    data.cells = tm.cell_arrays()
    data.events = tm.events()
    data.bus_t_s, data.bus_load_pct = tm.bus_load_series()
    data.limits = tm.alarm_limits()
    data.tick_hz = tm.tick_hz()
    return data


def write_report(out_dir: Path, data: ReportData) -> list[str]:
    """Draw every plot and report.html into ``out_dir``; returns the file names written."""
    out_dir = Path(out_dir)
    images: dict[str, bytes] = {}
    # looked up at call time, so a test can swap one drawing function for a broken one
    for name, draw in (("pose.png", _plot_pose), ("cells.png", _plot_cells),
                       ("icc.png", _plot_icc), ("timeline.png", _plot_timeline),
                       ("bus_load.png", _plot_bus_load),
                       ("environment.png", _plot_environment)):
        fig = Figure(figsize=FIG_SIZE_IN, dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        draw(fig, data)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=DPI)
        images[name] = buf.getvalue()
        (out_dir / name).write_bytes(images[name])
    (out_dir / "report.html").write_text(render_html(data, images), encoding="utf-8")
    return [*images, "report.html"]


# ------------------------------------------------------------------------- helpers
def _fault_marks(data: ReportData) -> list[tuple[float, str, str]]:
    """(t_s, colour, label) of every fault injection, detection and brake command."""
    marks = []
    for f in data.summary.get("faults", []):
        what = f"{f.get('kind')} on {f.get('target')}"
        marks.append((f["injected_t_s"], "tab:orange", f"injected: {what}"))
        if f.get("detected_t_s") is not None:
            marks.append((f["detected_t_s"], _FAULT,
                          f"detected by {f.get('detected_by')}: {f.get('detected_reason')}"))
        if f.get("brake_cmd_t_s") is not None:
            marks.append((f["brake_cmd_t_s"], "tab:purple", "emergency brake command"))
    return marks


def _draw_marks(ax: Any, marks: list[tuple[float, str, str]], label: bool = False) -> None:
    seen = set()
    for t, colour, text in marks:
        lab = text if label and text not in seen else None
        seen.add(text)
        ax.axvline(t, color=colour, lw=1.2, ls="--", alpha=0.8, label=lab)


def _faulted_cells(data: ReportData) -> list[int]:
    """HV cells a fault was injected into (targets ``hv:N``) and cells the BMS flagged."""
    cells = set()
    for f in data.summary.get("faults", []):
        tgt = str(f.get("target", ""))
        if tgt.startswith("hv:") and tgt[3:].isdigit():
            cells.add(int(tgt[3:]))
    flagged = data.summary.get("node_detail", {}).get("power", {}).get("flagged_cell")
    if isinstance(flagged, int) and flagged != 255:
        cells.add(flagged)
    return sorted(cells)


def _no_data(ax: Any, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this run", ha="center", va="center",
            transform=ax.transAxes, color="grey")


def _strip_crossings(t: np.ndarray, x: np.ndarray, positions: list[float]) -> np.ndarray:
    """Times (s) the true position first reached each strip (NaN for strips not reached)."""
    reach = np.maximum.accumulate(x)
    idx = np.searchsorted(reach, positions, side="left")
    return np.where(idx < len(t), t[np.minimum(idx, len(t) - 1)], np.nan)


# ------------------------------------------------------------------------- plots
def _plot_pose(fig: Figure, data: ReportData) -> None:
    axes = fig.subplots(4, 1, sharex=True)
    t = data.col("t_s")
    if t.size == 0:
        _no_data(axes[0], "telemetry")
        return
    marks = _fault_marks(data)
    ev = data.events
    positions = ev.get("strip_positions_m", [])
    x_true = data.col("x_true_m")
    crossings = _strip_crossings(t, x_true, positions)
    missing = set(ev.get("missing_strips", []))
    for k, (key, unit) in enumerate((("x", "position [m]"), ("v", "velocity [m/s]"),
                                     ("a", "acceleration [m/s²]"))):
        ax = axes[k]
        suffix = {"x": "m", "v": "mps", "a": "mps2"}[key]
        for j, tc in enumerate(crossings):
            if np.isfinite(tc):
                ax.axvline(tc, color=_FAULT if j in missing else "0.85",
                           lw=1.0 if j in missing else 0.6, ls=":" if j in missing else "-",
                           zorder=0)
        ax.plot(t, data.col(f"{key}_true_{suffix}"), color=_TRUTH, lw=1.6, label="truth")
        ax.plot(t, data.col(f"{key}_est_{suffix}"), color=_OURS, lw=1.1, label="ours")
        ax.plot(t, data.col(f"{key}_paper_{suffix}"), color=_PAPER, lw=1.0, ls="--",
                label="paper KF")
        _draw_marks(ax, marks)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    used = ev.get("strips_used", [])
    if used:
        tu = [u[0] for u in used]
        xu = [positions[j] if 0 <= j < len(positions) else np.nan for _, j in used]
        axes[0].plot(tu, xu, ls="none", marker="|", ms=9, mew=1.5, color="tab:green",
                     label=f"strips used ({len(used)})")
    axes[0].legend(loc="upper left", fontsize=8, ncol=4)
    axes[0].set_title(f"{data.summary.get('scenario', '')}: pose, truth against estimates")
    ax = axes[3]
    ax.plot(t, data.col("x_est_m") - x_true, color=_OURS, lw=1.0, label="ours - truth")
    ax.plot(t, data.col("x_paper_m") - x_true, color=_PAPER, lw=1.0, ls="--",
            label="paper KF - truth")
    ax.axhline(0.0, color="0.5", lw=0.6)
    _draw_marks(ax, marks, label=True)
    ax.set_ylabel("position error [m]")
    ax.set_xlabel("simulated time [s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, ncol=3)


def _plot_cells(fig: Figure, data: ReportData) -> None:
    ax_v, ax_s = fig.subplots(2, 1, sharex=True)
    cells = data.cells
    tc = cells.get("t_s", np.empty(0))
    v = cells.get("cell_v_true_v", np.empty((0, 0)))
    if tc.size == 0 or v.size == 0:
        _no_data(ax_v, "cell samples")
        return
    faulted = [c for c in _faulted_cells(data) if 0 <= c < v.shape[1]]
    ax_v.plot(tc, v, color="0.55", lw=0.4, alpha=0.5)
    ax_v.plot([], [], color="0.55", lw=0.8, label="each cell")
    ax_v.plot(tc, v.mean(axis=1), color=_TRUTH, lw=1.4, label=f"mean of {v.shape[1]} cells")
    for c in faulted:
        ax_v.plot(tc, v[:, c], color=_FAULT, lw=1.8, label=f"cell {c}")
    ax_v.set_ylabel("true cell voltage [V]")
    ax_v.set_title("HV cells")
    ax_v.grid(alpha=0.3)
    ax_v.legend(loc="lower left", fontsize=8, ncol=4)
    marks = _fault_marks(data)
    _draw_marks(ax_v, marks)

    est, true = cells.get("soc_est") * 100.0, cells.get("soc_true") * 100.0
    ax_s.fill_between(tc, true.min(axis=1), true.max(axis=1), color="0.8", alpha=0.7,
                      label="truth min..max")
    ax_s.plot(tc, true.mean(axis=1), color=_TRUTH, lw=1.5, label="truth mean")
    started = np.isfinite(est).all(axis=1)  # NaN rows: the SOC filter had not started
    if started.any():
        te, es = tc[started], est[started]
        ax_s.fill_between(te, es.min(axis=1), es.max(axis=1), color=_OURS, alpha=0.2,
                          label="estimate min..max")
        ax_s.plot(te, es.mean(axis=1), color=_OURS, lw=1.2, label="estimate mean")
    for c in faulted:
        ax_s.plot(tc, true[:, c], color=_FAULT, lw=1.5, label=f"cell {c} truth")
        ax_s.plot(tc, est[:, c], color=_FAULT, lw=1.2, ls="--", label=f"cell {c} estimate")
    _draw_marks(ax_s, marks, label=True)
    ax_s.set_ylabel("SOC [%]")
    ax_s.set_xlabel("simulated time [s]")
    ax_s.grid(alpha=0.3)
    ax_s.legend(loc="lower left", fontsize=8, ncol=3)


def _plot_icc(fig: Figure, data: ReportData) -> None:
    ax = fig.subplots(1, 1)
    cells = data.cells
    ti = cells.get("icc_t_s", np.empty(0))
    icc = cells.get("icc", np.empty((0, 0)))
    ax.set_title("ICC cell-fault detector")
    if ti.size == 0 or icc.size == 0:
        _no_data(ax, "ICC detector updates")
        return
    gate = cells["icc_gate_open"]
    thr = cells["icc_threshold"]
    finite = np.isfinite(icc)
    trusted = finite & gate
    min_all = np.where(finite.any(axis=1), np.min(np.where(finite, icc, np.inf), axis=1), np.nan)
    min_open = np.where(trusted.any(axis=1), np.min(np.where(trusted, icc, np.inf), axis=1),
                        np.nan)
    all_gated = ~gate.any(axis=1)
    if all_gated.any():
        ax.fill_between(ti, -1.05, 1.05, where=all_gated, step="mid", color="0.9",
                        label="all pairs gated")
    ax.plot(ti, min_all, color="0.6", lw=0.8, label="lowest ICC, any pair")
    n = icc.shape[1]
    for c in _faulted_cells(data):
        if 0 <= c < n:
            for p, ls in (((c - 1) % n, "-"), (c, "--")):
                ax.plot(ti, icc[:, p], color=_FAULT, lw=2.5, ls=ls, alpha=0.6,
                        label=f"pair {p}-{(p + 1) % n} (cell {c})")
    ax.plot(ti, min_open, color=_OURS, lw=1.0, marker=".", ms=4,
            label="lowest ICC, gate-open pairs")
    ax.step(ti, thr, where="post", color="tab:purple", lw=1.5, label="threshold")
    _draw_marks(ax, _fault_marks(data), label=True)
    ax.set_ylim(-1.05, 1.05)
    ax.set_ylabel("ICC")
    ax.set_xlabel("simulated time [s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8, ncol=3)


def _runs(values: np.ndarray) -> list[tuple[int, int, float]]:
    """(start index, end index exclusive, value) of each run of equal values."""
    if values.size == 0:
        return []
    change = np.flatnonzero(np.diff(values) != 0) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [values.size]])
    return [(int(s), int(e), float(values[s])) for s, e in zip(starts, ends, strict=True)]


def _plot_timeline(fig: Figure, data: ReportData) -> None:
    ax_s, ax_n = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    t = data.col("t_s")
    if t.size == 0:
        _no_data(ax_s, "telemetry")
        return
    state = data.col("state")
    ax_s.step(t, state, where="post", color=_TRUTH, lw=1.8)
    ax_s.set_yticks([s.value for s in PodState], [s.name.lower() for s in PodState])
    ax_s.set_ylim(-0.5, max(s.value for s in PodState) + 0.5)
    marks = _fault_marks(data)
    _draw_marks(ax_s, marks, label=True)
    em = data.summary.get("emergency") or {}
    if em.get("triggered") and em.get("t_s") is not None:
        ax_s.plot([em["t_s"]], [PodState.EMERGENCY_BRAKING.value], marker="*", ms=14,
                  color=_FAULT, ls="none", label=f"emergency: {em.get('reason')}")
    ax_s.set_title("vehicle state, faults and node status")
    ax_s.grid(alpha=0.3)
    if ax_s.get_legend_handles_labels()[1]:  # a nominal run has no fault to label
        ax_s.legend(loc="upper left", fontsize=8)

    names = data.node_names
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.01
    for row, name in enumerate(names):
        status = data.col(f"{name}_status")
        status = np.where(np.isfinite(status), status, 0.0)
        for s, e, code in _runs(status):
            ax_n.broken_barh([(t[s], t[e - 1] - t[s] + dt)], (row - 0.35, 0.7),
                             color=_STATUS_COLOURS.get(int(code), "grey"))
    for t_f, who, reason in data.events.get("node_faults", []):
        if who in names:
            row = names.index(who)
            ax_n.plot([t_f], [row], marker="v", color="black", ms=8)
            ax_n.annotate(reason, (t_f, row), xytext=(4, 6), textcoords="offset points",
                          fontsize=7)
    for code, colour in _STATUS_COLOURS.items():
        ax_n.plot([], [], color=colour, lw=8, label=NODE_STATUS_NAMES[code])
    ax_n.plot([], [], marker="v", color="black", ls="none", label="fault declared")
    _draw_marks(ax_n, marks)
    ax_n.set_yticks(range(len(names)), names)
    ax_n.set_ylim(-0.6, len(names) - 0.4)
    ax_n.set_xlabel("simulated time [s]")
    ax_n.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), fontsize=8, ncol=5)


def _plot_bus_load(fig: Figure, data: ReportData) -> None:
    ax = fig.subplots(1, 1)
    ax.set_title("CAN bus load")
    if data.bus_t_s.size == 0:
        _no_data(ax, "bus load windows")
        return
    ax.step(data.bus_t_s, data.bus_load_pct, where="post", color=_OURS, lw=1.0,
            label="load per 100 ms window")
    peak = float(data.bus_load_pct.max())
    ax.axhline(peak, color="0.4", ls=":", lw=1.0, label=f"max {peak:.1f} %")
    limit = data.expect.get("max_bus_load_pct")
    if limit is not None:
        ax.axhline(limit, color=_FAULT, ls="--", lw=1.2, label=f"expected max {limit} %")
    _draw_marks(ax, _fault_marks(data), label=True)
    ax.set_ylim(0, max(peak, limit or 0.0) * 1.15 + 1.0)
    ax.set_ylabel("bus load [%]")
    ax.set_xlabel("simulated time [s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)


def _plot_environment(fig: Figure, data: ReportData) -> None:
    ax_p, ax_t = fig.subplots(2, 1, sharex=True)
    t = data.col("t_s")
    ax_p.set_title("environment: pressures and temperatures against the alarm limits")
    if t.size == 0 or "cabin_pressure_true_pa" not in data.fields:
        _no_data(ax_p, "environment telemetry")
        return
    marks = _fault_marks(data)
    lim = data.limits
    for col, colour, label in (("cabin_pressure", "tab:blue", "cabin (front BMP280)"),
                               ("tube_pressure", "tab:purple", "tube (rear HSC)")):
        ax_p.plot(t, data.col(f"{col}_true_pa") / 1e3, color=colour, lw=0.8, alpha=0.6)
        ax_p.plot(t, data.col(f"{col}_meas_pa") / 1e3, color=colour, lw=1.8, label=label)
    ax_p.plot(t, data.col("rear_internal_pressure_true_pa") / 1e3, color="tab:green", lw=0.8,
              alpha=0.6)
    ax_p.plot(t, data.col("rear_internal_bmp_pa") / 1e3, color="tab:green", lw=1.8,
              label="rear internal (BMP280)")
    ax_p.plot(t, data.col("rear_internal_sptw_pa") / 1e3, color="tab:olive", lw=1.4, ls="--",
              label="rear internal (SPTW)")
    for key, ls, what in (("min_cabin_pressure_pa", "--", "front alarm: cabin below"),
                          ("min_internal_pressure_pa", "-.", "rear alarm: internal below")):
        if key in lim:
            ax_p.axhline(lim[key] / 1e3, color=_FAULT, ls=ls, lw=1.3,
                         label=f"{what} {lim[key] / 1e3:.0f} kPa")
    _draw_marks(ax_p, marks)
    ax_p.plot([], [], color="0.4", lw=0.8, alpha=0.6, label="thin: truth")
    ax_p.set_ylabel("pressure [kPa]")
    ax_p.grid(alpha=0.3)
    ax_p.legend(loc="lower left", fontsize=8, ncol=3)
    for col, colour, label in (("ir_object_temp", "tab:red", "battery bay wall (TMP007)"),
                               ("cell_temp", "tab:orange", "hottest cell (BQ769x0)"),
                               ("cabin_temp", "tab:blue", "cabin (BMP280)"),
                               ("power_board_temp", "tab:brown", "power board (LM75A)")):
        true, meas = (f"{col}_true_max_c", f"{col}_meas_max_c") if col == "cell_temp" \
            else (f"{col}_true_c", f"{col}_meas_c")
        ax_t.plot(t, data.col(true), color=colour, lw=0.8, alpha=0.6)
        ax_t.plot(t, data.col(meas), color=colour, lw=1.8, label=label)
    for key, colour, what in (("over_temp_c", _FAULT, "front alarm: bay wall above"),
                              ("cell_over_temp_c", "tab:orange", "power alarm: cell above")):
        if key in lim:
            ax_t.axhline(lim[key], color=colour, ls="--", lw=1.3,
                         label=f"{what} {lim[key]:.0f} °C")
    _draw_marks(ax_t, marks, label=True)
    ax_t.set_ylabel("temperature [°C]")
    ax_t.set_xlabel("simulated time [s]")
    ax_t.grid(alpha=0.3)
    ax_t.legend(loc="upper left", fontsize=8, ncol=3)


# ------------------------------------------------------------------------- page
NA = "n/a"


def _fmt(v: Any) -> str:
    """A value as a person reads it: yes/no for booleans, n/a for a missing value."""
    if v is None:
        return NA
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not np.isfinite(v):
            return NA
        return f"{v:.0f}" if abs(v) >= 1e4 else f"{v:.4g}"  # 101325, not 1.013e+05
    if isinstance(v, (list, tuple)):
        return ", ".join(_fmt(x) for x in v) if v else "none"
    if isinstance(v, dict):
        return ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items()) if v else "none"
    return str(v)


def _cell(v: Any) -> str:
    """A table cell: ``_Mark`` values carry a pass/fail class."""
    if isinstance(v, _Mark):
        return f'<td class="{v.css}">{html.escape(v.text)}</td>'
    return f"<td>{html.escape(_fmt(v))}</td>"


@dataclass
class _Mark:
    text: str
    ok: bool | None  # None: neither (not applicable)

    @property
    def css(self) -> str:
        return "na" if self.ok is None else "pass" if self.ok else "fail"


def _verdict(ok: bool | None, good: str = "pass", bad: str = "FAIL") -> _Mark:
    return _Mark(NA if ok is None else good if ok else bad, ok)


def _table(rows: list[tuple[Any, ...]], head: tuple[str, ...] | None = None) -> str:
    out = ["<table>"]
    if head:
        out.append("<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>")
    for r in rows:
        out.append("<tr>" + "".join(_cell(c) for c in r) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def expectation_results(data: ReportData) -> list[tuple[str, Any, bool]]:
    """(expectation, expected value, met) for every expectation the scenario set; a failure
    line names its expectation first (``check_expectations``)."""
    failed_keys = {line.split(":", 1)[0] for line in data.failed}
    return [(k, v, k not in failed_keys) for k, v in sorted(data.expect.items())]


def expectation_rows(data: ReportData) -> list[tuple[str, Any, Any, bool]]:
    """(key, expected, got, pass): summary.json's ``expectations`` when the run recorded
    them, else derived from the scenario's expectations and the failure lines (no "got")."""
    recorded = data.summary.get("expectations") or data.expectations
    if isinstance(recorded, list) and recorded:
        return [(str(e.get("key")), e.get("expected"), e.get("got"), bool(e.get("pass")))
                for e in recorded if isinstance(e, dict)]
    return [(k, v, None, ok) for k, v, ok in expectation_results(data)]


def _state_name(code: Any) -> str:
    try:
        return PodState(int(code)).name.lower()
    except (TypeError, ValueError):
        return f"code {code}"


def state_transitions(data: ReportData) -> list[tuple[float, str, str, str]]:
    """(t_s, from, to, why) of every vehicle-state change: from the telemetry state column
    (10 ms samples, so a change shows at the first sample after it), the reason from the
    state machine's history; without telemetry, the vehicle's own record in the summary."""
    t, state = data.col("t_s"), data.col("state")
    history = [(float(h[0]), int(h[1]), int(h[2]), str(h[3]))
               for h in data.events.get("transitions", [])]
    if t.size:
        out = []
        idx = np.flatnonzero(np.diff(state) != 0) + 1
        for i in idx:
            a, b = int(state[i - 1]), int(state[i])
            why = next((h for h in history if h[1] == a and h[2] == b
                        and h[0] <= float(t[i]) + 1e-9), None)
            if why is not None:
                history.remove(why)
            out.append((float(t[i]), _state_name(a), _state_name(b),
                        why[3] if why else ""))
        return out
    rec = data.summary.get("node_detail", {}).get("vehicle", {}).get("transitions", [])
    return [(float(r[0]), str(r[1]), str(r[2]), str(r[3]) if len(r) > 3 else "")
            for r in rec if isinstance(r, (list, tuple)) and len(r) >= 3]


def key_figures(s: dict[str, Any]) -> list[tuple[str, Any]]:
    est = s.get("estimation", {})
    paper = est.get("paper_method", {})
    can = s.get("can", {})
    em = s.get("emergency", {}) or {}
    closed = s.get("hv_contactor_closed")
    return [
        ("final state", s.get("final_state")),
        ("emergency", f"{em.get('reason')} at {em.get('t_s')} s by {em.get('sender')}"
         if em.get("triggered") else "none"),
        ("stop position [m]", s.get("stop_position_m")),
        ("margin to the track end [m]", s.get("track_end_margin_m")),
        ("max speed [m/s]", s.get("max_speed_mps")),
        ("final speed [m/s]", s.get("final_speed_mps")),
        ("HV contactor at the end", None if closed is None else
         "closed" if closed else "open"),
        ("position RMSE ours / paper [m]",
         f"{_fmt(est.get('position_rmse_m'))} / {_fmt(paper.get('position_rmse_m'))}"),
        ("velocity RMSE ours / paper [m/s]",
         f"{_fmt(est.get('velocity_rmse_mps'))} / {_fmt(paper.get('velocity_rmse_mps'))}"),
        ("acceleration RMSE ours / paper [m/s²]",
         f"{_fmt(est.get('acceleration_rmse_mps2'))} / "
         f"{_fmt(paper.get('acceleration_rmse_mps2'))}"),
        ("strips seen / missed", f"{_fmt(est.get('strips_seen'))} / "
                                 f"{_fmt(est.get('strips_missed'))}"),
        ("CAN frames", can.get("frames")),
        ("CAN bus load max [%]", can.get("bus_load_pct_max")),
        ("CAN errors", can.get("errors")),
        ("CAN log sha256", s.get("can_sha256")),
        ("crashed nodes", s.get("crashed") or "none"),
        ("simulated / wall time [s]", f"{_fmt(s.get('duration_s'))} / {_fmt(s.get('wall_s'))}"),
        ("realtime factor", s.get("realtime_factor")),
    ]


#: provenance keys in display order (summary.json's ``provenance``), with their labels
PROVENANCE_KEYS = (("git_commit", "git commit"), ("git_dirty", "local changes (dirty)"),
                   ("package_version", "package version"), ("command_line", "command line"),
                   ("started_utc", "started (UTC)"), ("host", "host"), ("python", "Python"),
                   ("libraries", "libraries"), ("scenario_file", "scenario file"),
                   ("scenario_sha256", "scenario sha256"))


def provenance_rows(s: dict[str, Any]) -> list[tuple[str, Any]]:
    prov = s.get("provenance")
    prov = prov if isinstance(prov, dict) else {}
    rows: list[tuple[str, Any]] = [(label, prov.get(key)) for key, label in PROVENANCE_KEYS]
    known = {k for k, _ in PROVENANCE_KEYS}
    rows += [(k, v) for k, v in sorted(prov.items()) if k not in known]
    return rows


def completion_banner(s: dict[str, Any]) -> str:
    if s.get("completed") is False:
        by = s.get("stopped_by") or "an unknown cause"
        at = s.get("stopped_at_s")
        err = f": {s['error']}" if s.get("error") else ""
        return (f'<p class="fail banner">stopped early by {html.escape(str(by))} at '
                f"{html.escape(_fmt(at))} s of simulated time{html.escape(err)}: the figures "
                "below cover the run up to then</p>")
    if s.get("completed") is True:
        return (f'<p class="pass">run completed: {html.escape(_fmt(s.get("duration_s")))} s '
                "of simulated time</p>")
    return ""


def _scenario_section(data: ReportData) -> list[str]:
    sc = data.scenario
    if not sc:
        name = data.summary.get("scenario", NA)
        return [f"<p>scenario <b>{html.escape(str(name))}</b>; its description and "
                "parameters were not recorded with this result</p>"]
    parts = [f"<p><b>{html.escape(str(sc.get('name', NA)))}</b></p>"]
    if sc.get("description"):
        parts.append(f"<p>{html.escape(str(sc['description']).strip())}</p>")
    rows: list[tuple[Any, ...]] = [("duration [s]", sc.get("duration_s")),
                                   ("seed", sc.get("seed"))]
    for group in ("track", "pod", "profile"):
        for k, v in (sc.get(group) or {}).items():
            rows.append((f"{group}.{k}", "none" if v is None and k == "launch_at_s" else v))
    parts.append(_table(rows, ("parameter", "value")))
    faults = [(f.get("at_s"), f.get("kind"), f.get("target"),
               {k: v for k, v in (f.get("params") or {}).items() if v is not None})
              for f in sc.get("faults") or []]
    parts.append(_table(faults, ("at [s]", "fault", "target", "params")) if faults
                 else "<p>the scenario injects no faults</p>")
    return parts


def _latency(f: dict[str, Any], key: str, limit: Any) -> tuple[Any, _Mark]:
    t, t0 = f.get(key), f.get("injected_t_s")
    if t is None or t0 is None:
        ok = None if limit is None else False
        why = "not injected" if f.get("injected") is False else "never"
        return None, _Mark(why if limit is not None else NA, ok)
    lat = round(float(t) - float(t0), 4)
    if limit is None:
        return lat, _Mark("no limit", None)
    return lat, _verdict(lat <= float(limit), f"≤ {limit} s", f"> {limit} s")


def fault_rows(data: ReportData) -> list[tuple[Any, ...]]:
    lim_det = data.expect.get("max_detection_latency_s")
    lim_brk = data.expect.get("max_brake_latency_s")
    rows = []
    for f in data.summary.get("faults", []):
        det, det_ok = _latency(f, "detected_t_s", lim_det)
        brk, brk_ok = _latency(f, "brake_cmd_t_s", lim_brk)
        rows.append((f.get("kind"), f.get("target"), f.get("injected_t_s"),
                     f.get("detected_t_s"), f.get("detected_by"), f.get("detected_reason"),
                     det, det_ok, f.get("brake_cmd_t_s"), brk, brk_ok))
    return rows


def sensor_rows(s: dict[str, Any]) -> list[tuple[Any, ...]]:
    rows = []
    for name, h in sorted((s.get("sensors") or {}).items()):
        bad = any(h.get(k) for k in ("errors", "stale", "resets"))
        rows.append((name, h.get("samples"), h.get("errors"), h.get("stale"), h.get("resets"),
                     _verdict(not bad, "healthy", "check")))
    return rows


#: environment rows: (label, telemetry column(s) measured, truth column, limit key, bound)
_ENV_ROWS = (
    ("cabin pressure [Pa] (front BMP280)", ("cabin_pressure_meas_pa",),
     "cabin_pressure_true_pa", "min_cabin_pressure_pa", "min"),
    ("rear internal pressure [Pa] (BMP280, SPTW)", ("rear_internal_bmp_pa",
                                                    "rear_internal_sptw_pa"),
     "rear_internal_pressure_true_pa", "min_internal_pressure_pa", "min"),
    ("tube pressure [Pa] (rear HSC)", ("tube_pressure_meas_pa",), "tube_pressure_true_pa",
     None, "min"),
    ("battery bay wall [°C] (front TMP007)", ("ir_object_temp_meas_c",),
     "ir_object_temp_true_c", "over_temp_c", "max"),
    ("hottest cell [°C] (BQ769x0 thermistors)", ("cell_temp_meas_max_c",),
     "cell_temp_true_max_c", "cell_over_temp_c", "max"),
    ("cabin temperature [°C] (front BMP280)", ("cabin_temp_meas_c",), "cabin_temp_true_c",
     None, "max"),
    ("power board [°C] (LM75A)", ("power_board_temp_meas_c",), "power_board_temp_true_c",
     None, "max"),
)


def _extreme(values: list[np.ndarray], bound: str) -> float | None:
    v = np.concatenate(values) if values else np.empty(0)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return float(v.min() if bound == "min" else v.max())


def environment_rows(data: ReportData) -> list[tuple[Any, ...]]:
    """(quantity, alarm limit, measured extreme, true extreme, within the limit) per
    pressure and temperature; the extreme is the minimum for pressures (an alarm below the
    limit) and the maximum for temperatures."""
    rows = []
    for label, meas, true, key, bound in _ENV_ROWS:
        m = _extreme([data.col(c) for c in meas], bound)
        tr = _extreme([data.col(true)], bound)
        limit = data.limits.get(key) if key else None
        side = "below" if bound == "min" else "above"
        lim_text = f"alarm {side} {limit:.6g}" if limit is not None else \
            "no firmware alarm" if key is None else NA
        if limit is None or m is None:
            ok = _Mark(NA, None)
        else:
            ok = _verdict(m >= limit if bound == "min" else m <= limit, "within", "BEYOND")
        rows.append((label, lim_text, m, tr, ok))
    return rows


def bms_rows(s: dict[str, Any]) -> list[tuple[str, Any]]:
    bms = s.get("bms") or {}
    soc = s.get("soc") or {}
    power = s.get("node_detail", {}).get("power", {})
    bits = power.get("fault_bits")
    flagged = power.get("flagged_cell")
    return [
        ("lowest / highest cell voltage [V]",
         f"{_fmt(bms.get('min_cell_v'))} / {_fmt(bms.get('max_cell_v'))}"),
        ("hottest cell [°C]", bms.get("max_temp_c")),
        ("most cells balancing at once", bms.get("balancing_cells_max")),
        ("SOC RMSE / max error [%]", f"{_fmt(soc.get('rmse_pct'))} / "
                                     f"{_fmt(soc.get('max_error_pct'))}"),
        ("SOC estimate at the end [%]", power.get("soc_pct_mean")),
        ("fault bits", _fault_bit_names(bits)),
        ("flagged cell", "none" if flagged in (None, 255) else flagged),
        ("ICC flag methods", power.get("flag_methods") or "none"),
        ("monitor CRC errors", power.get("crc_errors") or "none"),
        ("incoherent BMS cycles", power.get("incoherent_cycles")),
    ]


def _fault_bit_names(bits: Any) -> str:
    if not isinstance(bits, int):
        return NA
    if bits == 0:
        return "none"
    from firmware.nodes.power import FAULT_BIT

    names = [b for b, i in sorted(FAULT_BIT.items(), key=lambda kv: kv[1]) if bits >> i & 1]
    return f"{', '.join(names)} (0x{bits:x})"


#: the tick rate assumed for a node the run did not report one for (every node: 100 Hz)
DEFAULT_TICK_HZ = 100.0


def node_rows(data: ReportData) -> list[tuple[Any, ...]]:
    """(node, ticks, overruns, p50, p99, budget, p99 share, verdict): the budget of a tick
    is the node's tick period."""
    rows = []
    for name, n in data.summary.get("nodes", {}).items():
        hz = n.get("tick_hz") or data.tick_hz.get(name) or DEFAULT_TICK_HZ
        budget_us = 1e6 / float(hz)
        p99 = n.get("tick_cost_us_p99")
        share = None if not isinstance(p99, (int, float)) else round(100.0 * p99 / budget_us, 1)
        ok = None if share is None else share <= 100.0 and not n.get("overruns")
        rows.append((name, n.get("ticks"), n.get("overruns"), n.get("tick_cost_us_p50"), p99,
                     f"{budget_us:.0f} ({float(hz):g} Hz)", share,
                     _verdict(ok, "within", "OVER")))
    return rows


_CSS = """body{font-family:sans-serif;margin:2em;max-width:1250px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;
padding:3px 8px;text-align:left;font-size:90%;vertical-align:top}th{background:#f0f0f0}
.pass{color:#1a7f37;font-weight:bold}.fail{color:#c62828;font-weight:bold}.na{color:#777}
.banner{border:2px solid #c62828;padding:0.5em;background:#fdecea}
img{max-width:100%;border:1px solid #ddd}figure{margin:0 0 2em}figcaption{color:#555}"""


def _img(name: str, png: bytes) -> str:
    uri = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
    return (f'<figure id="{html.escape(name)}"><img src="{uri}" alt="{html.escape(name)}">'
            f"<figcaption>{html.escape(name)}: {html.escape(PLOTS.get(name, ''))}"
            "</figcaption></figure>")


def render_html(data: ReportData, images: dict[str, bytes]) -> str:
    """The page, every plot embedded (``images``: file name -> PNG bytes)."""
    s = data.summary
    title = f"hil-run report: {s.get('scenario', '?')} (seed {s.get('seed', '?')})"
    exp = expectation_rows(data)
    any_failed = bool(data.failed) or any(not ok for *_x, ok in exp)
    verdict = ('<p class="fail">EXPECTATIONS FAILED</p>' if any_failed
               else '<p class="pass">all expectations met</p>')
    exp_rows = [(k, expected, got, _verdict(ok)) for k, expected, got, ok in exp]
    fail_lines = "".join(f"<li>{html.escape(line)}</li>" for line in data.failed)
    faults = fault_rows(data)
    bms_faults = [(f.get("t_s"), f.get("reason"), f.get("detail"))
                  for f in (s.get("bms") or {}).get("faults", [])]
    transitions = state_transitions(data)
    sensors = sensor_rows(s)
    no_tm = "<p>no telemetry in this run (hybrid mode: the nodes run in their own " \
            "processes)</p>"
    lim = data.expect
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>", completion_banner(s), verdict,
        '<h2 id="provenance">Provenance</h2>', _table(provenance_rows(s), ("item", "value")),
        '<h2 id="scenario">Scenario</h2>', *_scenario_section(data),
        '<h2 id="key-figures">Key figures</h2>', _table(key_figures(s)),
        '<h2 id="expectations">Expectations</h2>',
        _table(exp_rows, ("expectation", "expected", "got", "result")) if exp_rows
        else "<p>the scenario sets no expectations</p>",
        f"<ul>{fail_lines}</ul>" if fail_lines else "",
        '<h2 id="faults">Faults</h2>',
        f"<p>limits: detection {html.escape(_fmt(lim.get('max_detection_latency_s')))} s, "
        f"brake command {html.escape(_fmt(lim.get('max_brake_latency_s')))} s after the "
        "injection (the scenario's expect.max_detection_latency_s / max_brake_latency_s)</p>"
        if faults else "",
        _table(faults, ("kind", "target", "injected [s]", "detected [s]", "by", "reason",
                        "detection latency [s]", "vs limit", "brake command [s]",
                        "brake latency [s]", "vs limit")) if faults
        else "<p>no faults injected</p>",
        _table(bms_faults, ("BMS fault [s]", "reason", "detail")) if bms_faults else "",
        '<h2 id="transitions">State transitions</h2>',
        _table(transitions, ("t [s]", "from", "to", "why")) if transitions
        else "<p>no state transitions recorded</p>",
        '<h2 id="sensors">Sensor health</h2>',
        _table(sensors, ("device", "samples", "errors", "stale", "resets", "status"))
        if sensors else "<p>no sensor statistics in this run</p>",
        '<h2 id="environment">Environment</h2>',
        _table(environment_rows(data), ("quantity", "firmware limit", "measured extreme",
                                        "true extreme", "result"))
        if data.fields else no_tm,
        '<h2 id="bms">BMS</h2>', _table(bms_rows(s)),
        '<h2 id="nodes">Nodes: tick cost against the tick period</h2>',
        _table(node_rows(data), ("node", "ticks", "overruns", "tick cost p50 [µs]",
                                 "tick cost p99 [µs]", "budget [µs]", "p99 of budget [%]",
                                 "result")),
        '<h2 id="plots">Plots</h2>',
    ]
    parts += [_img(name, png) for name, png in images.items()]
    parts += ['<h2 id="files">Files</h2>', "<p>summary.json (every figure of the run), "
              "scenario.yaml (the scenario as run), can.blf (the CAN log, python-can BLF; "
              "hil-run decode turns it into CSV), telemetry.csv (10 ms samples) and "
              "telemetry_legend.json (its units and codes), cells.npz (per-cell arrays), "
              "bus_load.csv (100 ms windows), the plots as PNG files; see "
              "docs/run_directory.md.</p>",
              "</body></html>"]
    return "\n".join(p for p in parts if p) + "\n"
