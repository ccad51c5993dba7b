"""The run report: telemetry CSV columns, cells.npz, PNG plots, report.html (standalone:
the plots embedded, every section rendered), the progress bar, and a report failure that
must not cost the run directory its data."""

from __future__ import annotations

import base64
import csv
import io
import json
import logging
import re
import shutil
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from harness import report
from harness.progress import ProgressBar
from harness.run import RunResult, SimRun
from harness.rundir import write_npz, write_run_dir
from harness.scenario import load_scenario
from harness.telemetry import POSE_FIELDS, SLOW_FIELDS

#: long enough for the launch (2 s) and the first ICC windows (the ring fills at ~7 s)
DURATION_S = 9.0
DATA_FILES = ("summary.json", "can.blf", "telemetry.csv", "telemetry_legend.json", "cells.npz",
              "bus_load.csv")
DATA_URI = "data:image/png;base64,"
#: every section of the page, by its heading's id
SECTIONS = ("provenance", "scenario", "key-figures", "expectations", "faults", "transitions",
            "sensors", "environment", "bms", "nodes", "plots", "files")


@pytest.fixture(scope="module")
def result() -> RunResult:
    sc = load_scenario("nominal").model_copy(update={"duration_s": DURATION_S})
    return SimRun(sc).run()


@pytest.fixture(scope="module")
def run_dir(result: RunResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report") / "run"
    write_run_dir(out, result)
    return out


def _csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


class _Images(HTMLParser):
    """Every img src, every other attribute that could load a file, every element id."""

    def __init__(self) -> None:
        super().__init__()
        self.src: list[str] = []
        self.alt: list[str] = []
        self.links: list[str] = []
        self.ids: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "img":
            self.src.append(a.get("src") or "")
            self.alt.append(a.get("alt") or "")
        self.links += [v for k, v in attrs if k in ("href", "srcset", "data") and v]
        if tag != "img" and a.get("src"):
            self.links.append(a["src"] or "")
        if a.get("id"):
            self.ids.append(a["id"] or "")


def _parse(page: str) -> _Images:
    parser = _Images()
    parser.feed(page)
    return parser


def _text(page: str) -> str:
    """The page without its embedded images (their base64 could spell anything)."""
    return re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]*", "data:", page)


def _section(page: str, sid: str) -> str:
    """The html from one section's heading to the next heading."""
    start = page.index(f'<h2 id="{sid}">')
    nxt = page.find("<h2 ", start + 1)
    return page[start:nxt if nxt >= 0 else len(page)]


def test_run_dir_holds_data_and_report(run_dir: Path) -> None:
    names = {p.name for p in run_dir.iterdir()}
    assert set(DATA_FILES) | set(report.PLOTS) | {"report.html"} <= names
    assert not run_dir.with_name(run_dir.name + ".partial").exists()


@pytest.mark.parametrize("name", sorted(report.PLOTS))
def test_png_is_a_drawn_image_of_the_expected_size(run_dir: Path, name: str) -> None:
    from matplotlib.image import imread

    path = run_dir / name
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = imread(path)
    w_px, h_px = (int(round(d * report.DPI)) for d in report.FIG_SIZE_IN)
    assert img.shape[:2] == (h_px, w_px)
    # drawn, not blank: many distinct colours (lines, text, legend)
    rgb = (img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    assert len(np.unique(rgb, axis=0)) > 50


def test_report_html_embeds_every_plot_and_names_no_file(
        run_dir: Path, result: RunResult, tmp_path: Path) -> None:
    page = (run_dir / "report.html").read_text(encoding="utf-8")
    parser = _parse(page)
    assert sorted(parser.alt) == sorted(report.PLOTS)
    assert parser.links == []  # no href, srcset or object data: nothing outside the page
    for src, name in zip(parser.src, parser.alt, strict=True):
        assert src.startswith(DATA_URI), f"{name}: src points at a file"
        png = base64.b64decode(src[len(DATA_URI):], validate=True)
        assert png == (run_dir / name).read_bytes()  # the same image as the PNG beside it
    # the page alone, in an empty directory, still holds every image
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(run_dir / "report.html", alone)
    from matplotlib.image import imread

    w_px, h_px = (int(round(d * report.DPI)) for d in report.FIG_SIZE_IN)
    for src in _parse((alone / "report.html").read_text(encoding="utf-8")).src:
        img = imread(io.BytesIO(base64.b64decode(src[len(DATA_URI):])), format="png")
        assert img.shape[:2] == (h_px, w_px)
    text = _text(page)
    assert "<script" not in text and "http" not in text  # no scripts, nothing fetched
    assert 'src="' not in text.replace('src="data:', "")


def test_report_html_renders_every_section(run_dir: Path, result: RunResult) -> None:
    page = (run_dir / "report.html").read_text(encoding="utf-8")
    ids = _parse(page).ids
    for sid in SECTIONS:
        assert sid in ids, sid
    assert "nominal" in page
    assert result.expect, "the nominal scenario sets expectations"
    for key in result.expect:
        assert f"<td>{key}</td>" in page
    verdict = "EXPECTATIONS FAILED" if result.failed_expectations else "all expectations met"
    assert verdict in page
    text = _text(page)
    # values as a person reads them, never Python's spelling
    assert not re.search(r">(True|False|None)<", text)
    # the scenario's description and parameters
    sc = _section(text, "scenario")
    assert "profile.top_speed_mps" in sc and "track.length_m" in sc
    assert result.scenario is not None and result.scenario.description.split()[0] in sc
    # the nominal run's state transitions, with the state machine's reasons
    tr = _section(text, "transitions")
    for a, b in (("boot", "safe"), ("safe", "ready"), ("ready", "accelerating")):
        assert f"<td>{a}</td><td>{b}</td>" in tr, (a, b)
    assert "operator launch" in tr
    # sensor health per device
    sensors = _section(text, "sensors")
    for name in result.summary["sensors"]:
        assert f"<td>{name}</td>" in sensors
    # the environment against the firmware's alarm limits
    env = _section(text, "environment")
    assert "alarm below 70000" in env and "alarm above 70" in env and "alarm above 60" in env
    assert "no firmware alarm" in env  # tube pressure
    # each node's tick cost against its 10 ms tick period
    nodes = _section(text, "nodes")
    for name in result.summary["nodes"]:
        assert f"<td>{name}</td>" in nodes
    assert nodes.count("10000 (100 Hz)") == len(result.summary["nodes"])
    bms = _section(text, "bms")
    assert "SOC RMSE" in bms and "fault bits" in bms


def test_expectation_results_mark_a_failed_key() -> None:
    data = report.ReportData(summary={}, expect={"emergency": False, "final_state": "stopped"},
                             failed=["final_state: expected stopped, got coasting"])
    assert report.expectation_results(data) == [("emergency", False, True),
                                                ("final_state", "stopped", False)]


def test_telemetry_csv_has_the_new_columns_with_finite_values(
        run_dir: Path, result: RunResult) -> None:
    header, table = _csv(run_dir / "telemetry.csv")
    nodes = ("power", "rear", "front", "nav", "vehicle")
    per_node = [f"{n}_{k}" for n in nodes for k in ("status", "faults")]
    for col in (*POSE_FIELDS, *SLOW_FIELDS, *per_node, "bus_load_pct"):
        assert col in header, col
    c = {name: table[:, i] for i, name in enumerate(header)}
    t = c["t_s"]
    assert np.allclose(np.diff(t), 0.01, atol=1e-6)
    assert t[-1] == pytest.approx(DURATION_S - 0.01, abs=1e-6)
    # the first conversion comes 250-500 ms after the monitors are probed, and SOC starts
    # from the mean of four rest readings (docs/bms.md): 1.5 s holds every column
    after_first_bms_cycle = t >= 1.5
    for col in ("x_true_m", "v_est_mps", "soc_est_mean_pct", "soc_est_min_pct",
                "soc_est_max_pct", "soc_true_mean_pct", "cell_v_true_min_v",
                "cell_v_true_max_v", "pack_current_a", "bus_load_pct", *per_node):
        assert np.isfinite(c[col][after_first_bms_cycle]).all(), col
    # the paper's ICC is a reported statistic: it has no decision threshold any more
    # (internal shorts are the step test's, docs/cell_faults.md)
    assert np.isnan(c["icc_threshold"]).all()
    assert (c["soc_est_min_pct"] <= c["soc_est_mean_pct"] + 1e-9)[after_first_bms_cycle].all()
    assert (c["soc_true_mean_pct"][after_first_bms_cycle] > 0).all()
    assert (c["soc_true_mean_pct"] <= 100).all()
    assert (c["cell_v_true_min_v"] <= c["cell_v_true_max_v"])[after_first_bms_cycle].all()
    # the pod launches at 2 s and draws current
    assert c["v_true_mps"][-1] > 5.0 and c["pack_current_a"].max() > 10.0
    # ICC is in [-1, 1]
    icc = c["icc_min"][np.isfinite(c["icc_min"])]
    assert icc.size and ((icc >= -1) & (icc <= 1)).all()
    assert (c["icc_min_gate_open"][np.isfinite(c["icc_min_gate_open"])]
            >= c["icc_min"][np.isfinite(c["icc_min_gate_open"])] - 1e-9).all()
    # a clean run: every node running, no faults declared
    for n in nodes:
        assert (c[f"{n}_status"] == 0).all() and (c[f"{n}_faults"] == 0).all()
    # the bus-load column and bus_load.csv agree with summary.json's peak
    _, windows = _csv(run_dir / "bus_load.csv")
    summary = json.loads((run_dir / "summary.json").read_text())
    assert windows[:, 1].max() == pytest.approx(summary["can"]["bus_load_pct_max"], abs=1e-3)
    assert c["bus_load_pct"].max() == pytest.approx(windows[:, 1].max(), abs=1e-3)
    assert np.allclose(np.diff(windows[:, 0]), 0.1)


def test_cells_npz_holds_per_cell_arrays(run_dir: Path) -> None:
    with np.load(run_dir / "cells.npz") as z:
        t = z["t_s"]
        n = t.size
        assert np.allclose(np.diff(t), 0.1, atol=1e-6)
        for key in ("cell_v_true_v", "cell_v_measured_v", "soc_est", "soc_true", "balancing"):
            assert z[key].shape == (n, 108), key
        assert ((z["soc_true"] > 0) & (z["soc_true"] <= 1)).all()
        assert ((z["cell_v_true_v"] > 2.5) & (z["cell_v_true_v"] < 3.7)).all()
        m = z["icc_t_s"].size
        assert m > 10  # 1..4 Hz for 9 s
        assert z["icc"].shape == (m, 108) and z["icc_gate_open"].shape == (m, 108)
        assert z["icc_threshold"].shape == (m,)
        assert (np.diff(z["icc_t_s"]) > 0).all()


def test_npz_bytes_depend_only_on_the_arrays(tmp_path: Path) -> None:
    arrays = {"a": np.arange(12.0).reshape(3, 4), "b": np.array([True, False])}
    write_npz(tmp_path / "one.npz", arrays)
    write_npz(tmp_path / "two.npz", arrays)
    assert (tmp_path / "one.npz").read_bytes() == (tmp_path / "two.npz").read_bytes()
    with np.load(tmp_path / "one.npz") as z:
        assert np.array_equal(z["a"], arrays["a"]) and np.array_equal(z["b"], arrays["b"])


def _assert_data_kept_without_report(out: Path, caplog: pytest.LogCaptureFixture) -> None:
    names = {p.name for p in out.iterdir()}
    assert set(DATA_FILES) <= names
    assert not any(n.endswith(".png") for n in names) and "report.html" not in names
    assert any("run report not written" in r.getMessage() and r.levelno == logging.WARNING
               for r in caplog.records)
    json.loads((out / "summary.json").read_text())


def test_a_plot_failing_midway_keeps_the_data_and_leaves_no_half_report(
        result: RunResult, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        caplog: pytest.LogCaptureFixture) -> None:
    def broken(fig, data):
        raise RuntimeError("renderer broke")

    monkeypatch.setattr(report, "_plot_icc", broken)  # after pose.png and cells.png
    out = tmp_path / "run"
    with caplog.at_level(logging.WARNING):
        write_run_dir(out, result)
    _assert_data_kept_without_report(out, caplog)


def test_no_matplotlib_keeps_the_data(result: RunResult, tmp_path: Path,
                                      monkeypatch: pytest.MonkeyPatch,
                                      caplog: pytest.LogCaptureFixture) -> None:
    monkeypatch.setitem(sys.modules, "harness.report", None)  # import fails
    monkeypatch.delattr("harness.report", raising=False)
    out = tmp_path / "run"
    with caplog.at_level(logging.WARNING):
        write_run_dir(out, result)
    _assert_data_kept_without_report(out, caplog)


def test_report_without_telemetry_still_draws(result: RunResult, tmp_path: Path) -> None:
    """Hybrid mode: no telemetry, the summary only. Every section still renders."""
    bare = RunResult(result.summary, [], [], None)
    written = report.write_report(tmp_path, report.report_data(bare))
    assert written == [*report.PLOTS, "report.html"]
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert "no faults injected" in page
    ids = _parse(page).ids
    assert all(sid in ids for sid in SECTIONS)
    assert "no telemetry in this run" in _section(page, "environment")
    # the transitions come from the vehicle's own record in the summary
    assert "operator launch" in _section(page, "transitions")
    assert "scenario <b>nominal</b>" in _section(page, "scenario")


def _page(summary: dict, **kw) -> str:
    return report.render_html(report.ReportData(summary=summary, **kw), {})


def test_completion_banner_of_a_run_stopped_early() -> None:
    page = _page({"scenario": "nominal", "completed": False, "stopped_by": "SIGINT",
                  "stopped_at_s": 4.2})
    assert "stopped early by SIGINT at 4.2 s" in page
    page = _page({"completed": False, "stopped_by": "internal_error", "stopped_at_s": 1.5,
                  "error": "RuntimeError: boom"})
    assert "stopped early by internal_error at 1.5 s" in page and "boom" in page
    assert "run completed: 60 s" in _page({"completed": True, "duration_s": 60.0})
    assert "stopped early" not in _page({"scenario": "x"})  # an older summary: no banner


def test_provenance_shows_each_field_and_na_for_missing_ones() -> None:
    prov = {"git_commit": "0123abcd" * 5, "git_dirty": True, "package_version": "0.1.0",
            "command_line": "hil-run --scenario nominal", "started_utc": "2025-01-02T03:04:05Z",
            "host": {"name": "bench1", "machine": "x86_64"}, "python": "CPython 3.11.2",
            "libraries": {"numpy": "2.1.0", "cantools": None},
            "scenario_file": "scenario.yaml"}  # no scenario_sha256
    sec = _section(_page({"provenance": prov}), "provenance")
    assert "0123abcd" * 5 in sec and "hil-run --scenario nominal" in sec
    assert "<td>local changes (dirty)</td><td>yes</td>" in sec
    assert "name: bench1" in sec and "numpy: 2.1.0" in sec and "cantools: n/a" in sec
    assert "<td>scenario sha256</td><td>n/a</td>" in sec
    assert sec.count("n/a") == 2
    empty = _section(_page({}), "provenance")
    assert empty.count("<td>n/a</td>") == len(report.PROVENANCE_KEYS)


def test_fault_latencies_against_their_limits() -> None:
    faults = [
        {"kind": "pressure_loss", "target": "env:cabin_pressure_pa", "injected_t_s": 9.0,
         "detected_t_s": 10.8, "detected_by": "front", "detected_reason": "pressure_loss",
         "brake_cmd_t_s": 9.3},
        {"kind": "heartbeat_loss", "target": "nav", "injected_t_s": 5.0,
         "detected_t_s": 9.5, "detected_by": "vehicle", "detected_reason": "heartbeat_lost",
         "brake_cmd_t_s": None},
        {"kind": "node_hang", "target": "rear", "injected_t_s": 30.0, "injected": False,
         "detected_t_s": None, "brake_cmd_t_s": None},
    ]
    data = report.ReportData(summary={"faults": faults},
                             expect={"max_detection_latency_s": 3.0, "max_brake_latency_s": 0.5})
    rows = report.fault_rows(data)
    assert [r[6] for r in rows] == [1.8, 4.5, None]
    assert [(m.text, m.ok) for m in (r[7] for r in rows)] == [
        ("≤ 3.0 s", True), ("> 3.0 s", False), ("not injected", False)]
    assert [(m.text, m.ok) for m in (r[10] for r in rows)] == [
        ("≤ 0.5 s", True), ("never", False), ("not injected", False)]
    sec = _section(report.render_html(data, {}), "faults")
    assert 'class="fail">&gt; 3.0 s<' in sec and 'class="pass">≤ 3.0 s<' in sec
    assert "detection 3 s, brake command 0.5 s" in sec
    # no limits set: latencies shown, nothing judged
    free = report.fault_rows(report.ReportData(summary={"faults": faults[:1]}))
    assert free[0][6] == 1.8 and free[0][7].text == "no limit" and free[0][7].ok is None


def test_expectation_table_from_the_summary_shows_expected_and_got() -> None:
    exp = [{"key": "emergency", "expected": False, "got": False, "pass": True, "detail": ""},
           {"key": "final_state", "expected": "stopped", "got": "coasting", "pass": False,
            "detail": "final_state: expected stopped, got coasting"},
           {"key": "contactors_open", "expected": True, "got": False, "pass": False,
            "detail": "contactors_open: expected True, got False"}]
    page = _page({"expectations": exp})
    sec = _section(page, "expectations")
    assert "<td>emergency</td><td>no</td><td>no</td>" in sec
    assert "<td>final_state</td><td>stopped</td><td>coasting</td>" in sec
    assert "<td>contactors_open</td><td>yes</td><td>no</td>" in sec
    assert sec.count('class="fail"') == 2 and "EXPECTATIONS FAILED" in page
    # without the list: from the scenario's expectations and the failure lines
    data = report.ReportData(summary={}, expect={"emergency": False}, failed=[])
    assert report.expectation_rows(data) == [("emergency", False, None, True)]
    assert "all expectations met" in report.render_html(data, {})


def test_tick_cost_against_each_nodes_budget() -> None:
    nodes = {"nav": {"ticks": 100, "overruns": 0, "tick_cost_us_p50": 500.0,
                     "tick_cost_us_p99": 2000.0},
             "slow": {"ticks": 10, "overruns": 0, "tick_cost_us_p50": 900.0,
                      "tick_cost_us_p99": 30000.0, "tick_hz": 20}}
    rows = report.node_rows(report.ReportData(summary={"nodes": nodes}, tick_hz={"nav": 100}))
    assert rows[0][5] == "10000 (100 Hz)" and rows[0][6] == 20.0 and rows[0][7].ok
    assert rows[1][5] == "50000 (20 Hz)" and rows[1][6] == 60.0 and rows[1][7].ok
    nodes["nav"]["tick_cost_us_p99"] = 12000.0
    rows = report.node_rows(report.ReportData(summary={"nodes": nodes}))
    assert rows[0][6] == 120.0 and rows[0][7].text == "OVER"


def test_values_read_as_words() -> None:
    assert report._fmt(True) == "yes" and report._fmt(False) == "no"
    assert report._fmt(None) == "n/a" and report._fmt(float("nan")) == "n/a"
    assert report._fmt(101325.0) == "101325" and report._fmt(0.01234) == "0.01234"
    assert report._fmt([]) == "none" and report._fmt({"a": True}) == "a: yes"
    figures = dict(report.key_figures({"hv_contactor_closed": False}))
    assert figures["HV contactor at the end"] == "open"
    bms = dict(report.bms_rows({"node_detail": {"power": {"fault_bits": 0b100001,
                                                          "flagged_cell": 255}}}))
    assert bms["fault bits"] == "OV, ICC (0x21)" and bms["flagged cell"] == "none"


# ----------------------------------------------------------------- progress bar
class _FakeTty(io.StringIO):
    def isatty(self) -> bool:
        return True


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _drive(bar: ProgressBar, clock: _Clock, sim_s: float, wall_s: float) -> None:
    """10 ms ticks over ``sim_s`` of simulated time taking ``wall_s`` of wall time."""
    n = int(round(sim_s * 100))
    for k in range(1, n + 1):
        clock.t += wall_s / n
        bar.update(k * 10_000_000)


def test_progress_prints_nothing_off_a_terminal() -> None:
    stream = io.StringIO()
    bar = ProgressBar(80.0, stream)
    assert not bar.enabled
    _drive(bar, _Clock(), 2.0, 1.0)
    bar.close()
    assert stream.getvalue() == ""


def test_progress_prints_nothing_for_a_short_run_even_in_a_terminal() -> None:
    stream = _FakeTty()
    bar = ProgressBar(5.0, stream)
    assert not bar.enabled
    bar.update(1_000_000_000)
    bar.close()
    assert stream.getvalue() == ""


def test_progress_in_a_terminal_shows_time_share_and_realtime_factor() -> None:
    stream, clock = _FakeTty(), _Clock()
    bar = ProgressBar(40.0, stream, wall_clock=clock, min_interval_s=0.25)
    assert bar.enabled
    _drive(bar, clock, 10.0, 5.0)  # 10 s simulated in 5 s of wall time: x2
    out = stream.getvalue()
    assert out.startswith("\r[")
    last = out.rsplit("\r", 1)[-1]
    # the last redraw came up to one wall interval before the end, always at x2
    assert "x2.00 realtime" in last and "%" in last
    # throttled on wall time: 5 s at most every 0.25 s, not one line per tick
    assert 10 <= bar.redraws <= 21
    bar.close(10_000_000_000)
    final = stream.getvalue()
    assert final.endswith("\n")
    final_line = final.rsplit("\r", 1)[-1]
    assert "25.0 %" in final_line and "10.0/40.0 s" in final_line
    assert "x2.00 realtime" in final_line


def test_progress_can_be_forced_on_any_stream() -> None:
    stream, clock = io.StringIO(), _Clock()
    bar = ProgressBar(2.0, stream, enabled=True, wall_clock=clock)
    _drive(bar, clock, 1.0, 1.0)
    bar.close()
    assert "realtime" in stream.getvalue()
