"""The run report: telemetry CSV columns, cells.npz, PNG plots, report.html, the progress
bar, and a report failure that must not cost the run directory its data."""

from __future__ import annotations

import csv
import io
import json
import logging
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from firmware.cli import report
from firmware.cli.progress import ProgressBar
from firmware.cli.run import RunResult, SimRun
from firmware.cli.rundir import write_npz, write_run_dir
from firmware.cli.telemetry import POSE_FIELDS, SLOW_FIELDS
from firmware.scenario import load_scenario

#: long enough for the launch (2 s) and the first ICC windows (the ring fills at ~7 s)
DURATION_S = 9.0
DATA_FILES = ("summary.json", "can.blf", "telemetry.csv", "cells.npz", "bus_load.csv")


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
    def __init__(self) -> None:
        super().__init__()
        self.src: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "img":
            self.src += [v for k, v in attrs if k == "src" and v]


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


def test_report_html_references_every_plot_and_the_expectations(
        run_dir: Path, result: RunResult) -> None:
    page = (run_dir / "report.html").read_text()
    parser = _Images()
    parser.feed(page)
    assert sorted(parser.src) == sorted(report.PLOTS)
    for src in parser.src:  # relative paths that resolve inside the run directory
        assert (run_dir / src).is_file()
    assert "nominal" in page
    assert result.expect, "the nominal scenario sets expectations"
    for key in result.expect:
        assert f"<td>{key}</td>" in page
    verdict = "EXPECTATIONS FAILED" if result.failed_expectations else "all expectations met"
    assert verdict in page
    assert "<script" not in page and "http" not in page  # no scripts, nothing fetched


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
    after_first_bms_cycle = t >= 1.0
    for col in ("x_true_m", "v_est_mps", "soc_est_mean_pct", "soc_est_min_pct",
                "soc_est_max_pct", "soc_true_mean_pct", "cell_v_true_min_v",
                "cell_v_true_max_v", "pack_current_a", "icc_threshold", "bus_load_pct",
                *per_node):
        assert np.isfinite(c[col][after_first_bms_cycle]).all(), col
    assert (c["soc_est_min_pct"] <= c["soc_est_mean_pct"] + 1e-9)[after_first_bms_cycle].all()
    assert (c["soc_true_mean_pct"][after_first_bms_cycle] > 0).all()
    assert (c["soc_true_mean_pct"] <= 100).all()
    assert (c["cell_v_true_min_v"] <= c["cell_v_true_max_v"])[after_first_bms_cycle].all()
    # the pod launches at 2 s and draws current
    assert c["v_true_mps"][-1] > 5.0 and c["pack_current_a"].max() > 10.0
    # the detector's threshold lies between its rest and moving values; ICC is in [-1, 1]
    assert ((c["icc_threshold"] >= 0.3 - 1e-9) & (c["icc_threshold"] <= 0.6 + 1e-9))[
        after_first_bms_cycle].all()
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
    monkeypatch.setitem(sys.modules, "firmware.cli.report", None)  # import fails
    monkeypatch.delattr("firmware.cli.report", raising=False)
    out = tmp_path / "run"
    with caplog.at_level(logging.WARNING):
        write_run_dir(out, result)
    _assert_data_kept_without_report(out, caplog)


def test_report_without_telemetry_still_draws(result: RunResult, tmp_path: Path) -> None:
    bare = RunResult(result.summary, [], [], None)
    written = report.write_report(tmp_path, report.report_data(bare))
    assert written == [*report.PLOTS, "report.html"]
    assert "no faults injected" in (tmp_path / "report.html").read_text()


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
