"""A run that is interrupted, killed or fails keeps what it did; exit codes CI can trust.

Each signal test starts a real ``hil-run`` process, waits until its run directory shows the
run going, sends the signal and reads what it left."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from harness import cli
from harness.rundir import RunDir

ROOT = Path(__file__).resolve().parents[1]


def _start(out: Path, *extra: str) -> subprocess.Popen:
    # SIGINT must not be inherited as ignored (a background job in a script ignores it)
    return subprocess.Popen([sys.executable, "-m", "harness.cli", "--scenario", "nominal",
                             "--out", str(out), "--quiet", *extra], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _telemetry_t(csv: Path) -> float:
    """The simulated time of the last complete row on disk (-1 if none)."""
    if not csv.exists():
        return -1.0
    lines = csv.read_text().split("\n")[1:-1]  # a row on disk ends with its newline
    return float(lines[-1].split(",", 1)[0]) if lines else -1.0


def _wait_running(proc: subprocess.Popen, partial: Path, t_s: float) -> None:
    deadline = time.monotonic() + 300
    while _telemetry_t(partial / "telemetry.csv") < t_s:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run never got going"
        time.sleep(0.05)


def _blf_frames(path: Path) -> list[can.Message]:
    with can.BLFReader(str(path)) as r:
        return list(r)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_stops_at_a_tick_and_writes_everything(tmp_path: Path, sig: int,
                                                      code: int) -> None:
    out = tmp_path / "run"
    proc = _start(out)
    _wait_running(proc, out.with_name("run.partial"), 2.0)
    proc.send_signal(sig)
    _stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert f"stopped by {signal.Signals(sig).name}" in stderr and "Traceback" not in stderr
    assert out.is_dir() and not out.with_name("run.partial").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] is False and s["stopped_by"] == signal.Signals(sig).name
    assert 2.0 <= s["stopped_at_s"] < 80.0
    assert s["duration_s"] == s["stopped_at_s"]
    # everything up to the stop is in the files, frames and telemetry alike
    t_last = _telemetry_t(out / "telemetry.csv")
    assert abs(t_last - s["stopped_at_s"]) < 0.011
    msgs = _blf_frames(out / "can.blf")
    assert len(msgs) == s["can"]["frames"] > 1000
    with can.BLFReader(str(out / "can.blf")) as r:
        t0 = r.start_timestamp
    assert t0 > 1.6e9  # the header carries the real start (2020s), not 1970
    assert s["stopped_at_s"] - 0.05 < msgs[-1].timestamp - t0 <= s["stopped_at_s"] + 1e-3
    for name in ("scenario.yaml", "cells.npz", "telemetry_legend.json"):
        assert (out / name).exists(), name


def test_kill_9_leaves_a_readable_partial_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    partial = out.with_name("run.partial")
    proc = _start(out)
    _wait_running(proc, partial, 3.0)
    time.sleep(1.5)  # several wall-clock flushes go by
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not out.exists() and partial.is_dir()
    msgs = _blf_frames(partial / "can.blf")  # no final header: python-can still reads it
    assert len(msgs) > 1000
    ts = [m.timestamp for m in msgs]
    assert ts == sorted(ts)
    t_tel = _telemetry_t(partial / "telemetry.csv")
    assert t_tel >= 3.0
    # both streams are flushed together: the frames reach as far as the telemetry
    assert abs(ts[-1] - t_tel) < 1.0
    rows = (partial / "telemetry.csv").read_text().split("\n")
    width = len(rows[0].split(","))
    assert all(len(r.split(",")) == width for r in rows[1:-1])


class _FakeWall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_streams_are_flushed_on_wall_time_between_simulated_seconds(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A slow run (hybrid mode, a loaded machine) still reaches the disk every 0.5 s of
    wall time, not only every simulated second."""
    from harness import rundir

    wall = _FakeWall()
    monkeypatch.setattr(rundir.time, "monotonic", wall)
    rd = RunDir.create(tmp_path / "r")
    rd.open_streams(None)
    log = [can.Message(timestamp=0.001 * i, arbitration_id=0x40, data=b"\x01")
           for i in range(5)]
    rd.tick(10_000_000, log)  # 10 ms simulated, no wall time: nothing flushed yet
    assert len(log) == 5
    wall.t += 0.6
    rd.tick(20_000_000, log)
    assert log == []
    assert len(_blf_frames(rd.path / "can.blf")) == 5  # on disk while the run goes
    log.append(can.Message(timestamp=1.0, arbitration_id=0x41, data=b"\x02"))
    rd.tick(1_000_000_000, log)  # a simulated second: flushed with no wall time passing
    assert len(_blf_frames(rd.path / "can.blf")) == 6
    rd.discard()


def test_internal_error_exit_3_keeps_the_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from harness.telemetry import Telemetry

    real = Telemetry.sample

    def broken(self, t_ns: int) -> None:
        if t_ns >= 500_000_000:
            raise ZeroDivisionError("a bug in the tool")
        real(self, t_ns)

    monkeypatch.setattr(Telemetry, "sample", broken)
    out = tmp_path / "run"
    rc = cli.main(["--scenario", "smoke", "--duration", "2", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "internal error: ZeroDivisionError: a bug in the tool" in lines[0]
    assert str(out / "error.txt") in lines[0]
    assert "Traceback" in (out / "error.txt").read_text()
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] is False and s["stopped_by"] == "internal_error"
    assert len(_blf_frames(out / "can.blf")) > 0  # what ran before the failure is kept


def test_internal_error_before_the_run_dir_exit_3(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    import harness.run as run

    def broken(_args, _argv=None):
        raise KeyError("boom")

    monkeypatch.setattr(run, "run_from_args", broken)
    rc = cli.main(["--scenario", "smoke"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3 and len(err) == 1 and "KeyError" in err[0]
    saved = Path(err[0].rsplit("traceback in ", 1)[1].rstrip(")"))
    assert "Traceback" in saved.read_text()
    saved.unlink()


def test_expectations_verdict_provenance_and_junit(tmp_path: Path) -> None:
    import xml.etree.ElementTree as ET

    sc = tmp_path / "exp.yaml"
    sc.write_text("name: exp\nduration_s: 1\nprofile: {launch_at_s: null}\n"
                  "expect:\n  min_can_frames: 100000000\n  emergency: false\n")
    out, junit = tmp_path / "o", tmp_path / "ci" / "junit.xml"
    junit.parent.mkdir()
    r = subprocess.run([sys.executable, "-m", "harness.cli", "--scenario", str(sc), "--out",
                        str(out), "--quiet", "--junit", str(junit)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr
    s = json.loads((out / "summary.json").read_text())
    by_key = {e["key"]: e for e in s["expectations"]}
    assert by_key["min_can_frames"]["pass"] is False
    assert by_key["min_can_frames"]["expected"] == 100000000
    assert 0 < by_key["min_can_frames"]["got"] < 100000000
    assert by_key["emergency"] == {"key": "emergency", "expected": False, "got": False,
                                   "pass": True, "detail": ""}
    p = s["provenance"]
    for key in ("git_commit", "git_dirty", "package_version", "command_line", "started_utc",
                "host", "python", "libraries", "scenario_file", "scenario_sha256"):
        assert key in p, key
    assert p["command_line"].startswith("hil-run --scenario") and "--junit" in p["command_line"]
    assert len(p["git_commit"] or "x" * 40) == 40 and p["libraries"]["numpy"]
    import hashlib

    copied = (out / "scenario.yaml").read_bytes()
    assert hashlib.sha256(copied).hexdigest() == p["scenario_sha256"]
    from harness.scenario import load_scenario

    assert load_scenario(str(out / "scenario.yaml")) == load_scenario(str(sc))
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "1" and suite.get("errors") == "0"
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    assert cases["min_can_frames"].find("failure") is not None
    assert cases["emergency"].find("failure") is None
    assert "run_completed" in cases


def test_help_documents_the_exit_codes(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for code in ("0 ", "1 ", "2 ", "3 ", "130", "143"):
        assert f"\n  {code}" in text, code


def test_sigint_ignored_by_the_parent_stays_ignored() -> None:
    """``hil-run ... &`` in a script inherits SIGINT as ignored: the run does not take it
    over (POSIX shells rely on that)."""
    from harness.run import StopRequest

    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with StopRequest():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
        with StopRequest() as stop:
            os.kill(os.getpid(), signal.SIGTERM)
            assert stop.by == "SIGTERM"
    finally:
        signal.signal(signal.SIGINT, old)
