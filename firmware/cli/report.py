"""The run report: PNG plots drawn with matplotlib (Agg canvas: no screen, no pyplot global
state) and a ``report.html`` beside them that a person opens in any browser.

``report_data`` turns a run's result into plain arrays; ``write_report`` draws the plots
and the page from those alone, so a failing plot can never touch the run itself (the run
directory writer catches any error and keeps summary.json, can.blf and telemetry.csv).
The page has no scripts and no external resources: inline CSS, images by relative path.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from firmware.cli.telemetry import NODE_STATUS_NAMES
from firmware.vehicle.state_machine import PodState

if TYPE_CHECKING:
    from firmware.cli.run import RunResult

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
    data = ReportData(summary=result.summary, expect=dict(getattr(result, "expect", {}) or {}),
                      failed=list(result.failed_expectations))
    if tm is None:
        return data
    data.fields = tm.fields
    data.table = tm.table() if table is None else table
    data.cells = tm.cell_arrays()
    data.events = tm.events()
    data.bus_t_s, data.bus_load_pct = tm.bus_load_series()
    return data


def write_report(out_dir: Path, data: ReportData) -> list[str]:
    """Draw every plot and report.html into ``out_dir``; returns the file names written."""
    out_dir = Path(out_dir)
    written = []
    for name, draw in (("pose.png", _plot_pose), ("cells.png", _plot_cells),
                       ("icc.png", _plot_icc), ("timeline.png", _plot_timeline),
                       ("bus_load.png", _plot_bus_load)):
        fig = Figure(figsize=FIG_SIZE_IN, dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        draw(fig, data)
        fig.savefig(out_dir / name, dpi=DPI)
        written.append(name)
    (out_dir / "report.html").write_text(render_html(data, written))
    written.append("report.html")
    return written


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


# ------------------------------------------------------------------------- page
def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True)
    return str(v)


def _table(rows: list[tuple[Any, ...]], head: tuple[str, ...] | None = None) -> str:
    out = ["<table>"]
    if head:
        out.append("<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>")
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def expectation_results(data: ReportData) -> list[tuple[str, Any, bool]]:
    """(expectation, expected value, met) for every expectation the scenario set; a failure
    line names its expectation first (``check_expectations``)."""
    failed_keys = {line.split(":", 1)[0] for line in data.failed}
    return [(k, v, k not in failed_keys) for k, v in sorted(data.expect.items())]


def key_figures(s: dict[str, Any]) -> list[tuple[str, Any]]:
    est = s.get("estimation", {})
    paper = est.get("paper_method", {})
    can = s.get("can", {})
    em = s.get("emergency", {}) or {}
    return [
        ("final state", s.get("final_state")),
        ("emergency", f"{em.get('reason')} at {em.get('t_s')} s by {em.get('sender')}"
         if em.get("triggered") else "none"),
        ("stop position [m]", s.get("stop_position_m")),
        ("margin to the track end [m]", s.get("track_end_margin_m")),
        ("max speed [m/s]", s.get("max_speed_mps")),
        ("HV contactor closed at the end", s.get("hv_contactor_closed")),
        ("position RMSE ours / paper [m]",
         f"{_fmt(est.get('position_rmse_m'))} / {_fmt(paper.get('position_rmse_m'))}"),
        ("velocity RMSE ours / paper [m/s]",
         f"{_fmt(est.get('velocity_rmse_mps'))} / {_fmt(paper.get('velocity_rmse_mps'))}"),
        ("acceleration RMSE ours / paper [m/s²]",
         f"{_fmt(est.get('acceleration_rmse_mps2'))} / "
         f"{_fmt(paper.get('acceleration_rmse_mps2'))}"),
        ("strips seen / missed", f"{est.get('strips_seen', '–')} / "
                                 f"{est.get('strips_missed', '–')}"),
        ("SOC RMSE / max error [%]", f"{_fmt(s.get('soc', {}).get('rmse_pct'))} / "
                                     f"{_fmt(s.get('soc', {}).get('max_error_pct'))}"),
        ("CAN frames", can.get("frames")),
        ("CAN bus load max [%]", can.get("bus_load_pct_max")),
        ("CAN errors", can.get("errors")),
        ("crashed nodes", s.get("crashed") or "none"),
        ("simulated / wall time [s]", f"{_fmt(s.get('duration_s'))} / {_fmt(s.get('wall_s'))}"),
        ("realtime factor", s.get("realtime_factor")),
    ]


_CSS = """body{font-family:sans-serif;margin:2em;max-width:1250px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;
padding:3px 8px;text-align:left;font-size:90%}th{background:#f0f0f0}
.pass{color:#1a7f37;font-weight:bold}.fail{color:#c62828;font-weight:bold}
img{max-width:100%;border:1px solid #ddd}figure{margin:0 0 2em}figcaption{color:#555}"""


def render_html(data: ReportData, images: list[str]) -> str:
    """The report page: key figures, expectations, faults, nodes, then every plot."""
    s = data.summary
    title = f"hil-run report: {s.get('scenario', '?')} (seed {s.get('seed', '?')})"
    verdict = ('<p class="fail">EXPECTATIONS FAILED</p>' if data.failed
               else '<p class="pass">all expectations met</p>')
    exp_rows = "".join(
        f"<tr><td>{html.escape(k)}</td><td>{html.escape(_fmt(v))}</td>"
        f"<td class=\"{'pass' if ok else 'fail'}\">{'pass' if ok else 'FAIL'}</td></tr>"
        for k, v, ok in expectation_results(data))
    fail_lines = "".join(f"<li>{html.escape(line)}</li>" for line in data.failed)
    faults = [(f.get("kind"), f.get("target"), f.get("injected_t_s"), f.get("detected_t_s"),
               f.get("detected_by"), f.get("detected_reason"),
               round(f["detected_t_s"] - f["injected_t_s"], 4)
               if f.get("detected_t_s") is not None else None, f.get("brake_cmd_t_s"))
              for f in s.get("faults", [])]
    nodes = [(name, n.get("ticks"), n.get("overruns"), n.get("tick_cost_us_p50"),
              n.get("tick_cost_us_p99")) for name, n in s.get("nodes", {}).items()]
    bms_faults = [(f.get("t_s"), f.get("reason"), f.get("detail"))
                  for f in s.get("bms", {}).get("faults", [])]
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>", verdict,
        "<h2>Key figures</h2>", _table(key_figures(s)),
        "<h2>Expectations</h2>",
        "<table><tr><th>expectation</th><th>expected</th><th>result</th></tr>"
        f"{exp_rows}</table>" if exp_rows else "<p>the scenario sets no expectations</p>",
        f"<ul>{fail_lines}</ul>" if fail_lines else "",
        "<h2>Faults</h2>",
        _table(faults, ("kind", "target", "injected [s]", "detected [s]", "by", "reason",
                        "latency [s]", "brake command [s]")) if faults
        else "<p>no faults injected</p>",
        _table(bms_faults, ("BMS fault [s]", "reason", "detail")) if bms_faults else "",
        "<h2>Nodes</h2>",
        _table(nodes, ("node", "ticks", "overruns", "tick cost p50 [µs]",
                       "tick cost p99 [µs]")),
        "<h2>Plots</h2>",
    ]
    for name in images:
        cap = PLOTS.get(name, "")
        parts.append(f'<figure><img src="{html.escape(name)}" alt="{html.escape(name)}">'
                     f"<figcaption>{html.escape(name)}: {html.escape(cap)}</figcaption>"
                     "</figure>")
    parts += ["<h2>Files</h2>", "<p>summary.json (every figure of the run), can.blf (the CAN "
              "log, python-can BLF), telemetry.csv (10 ms samples), cells.npz (per-cell "
              "arrays), bus_load.csv (100 ms windows); see docs/run_directory.md.</p>",
              "</body></html>"]
    return "\n".join(p for p in parts if p) + "\n"
