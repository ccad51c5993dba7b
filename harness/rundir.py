"""The run directory: opened as ``<out>.partial`` before the first tick, streamed into while
the run goes, renamed to ``<out>`` when the run ends (completed, stopped by a signal, or an
internal error). docs/run_directory.md describes every file.

Nothing is lost: the CAN log (python-can's ``BLFWriter``) and ``telemetry.csv`` are written
as the run goes and flushed by :meth:`RunDir.tick` at least every simulated second and every
0.5 s of wall time, so after a ``kill -9`` everything older than a second of wall time reads
back (``can.BLFReader`` reads a BLF whose header was never finalised). ``summary.json``, the
per-cell arrays and the report are written when the run ends.

The BLF file's objects carry simulated time (ns from 0); its header, rewritten at the end,
carries the run's real wall-clock start and stop, so Vector tools show the true date and a
reader's ``msg.timestamp - reader.start_timestamp`` is the simulated time. The frames are
also hashed as they are written (``can_sha256`` in summary.json): one value to compare two
runs of a seed on any machine.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
import zipfile
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
import numpy as np

if TYPE_CHECKING:
    from harness.scenario import Scenario
    from harness.telemetry import Telemetry
    from harness.types import RunResult

log = logging.getLogger(__name__)

#: a fixed member time keeps cells.npz byte-identical between runs of one seed
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
#: the streams reach the disk at least this often, in simulated and in wall time
FLUSH_SIM_NS = 1_000_000_000
FLUSH_WALL_S = 0.5


class RunDirError(Exception):
    """The run directory cannot be made: bad input (exit 2), reported before the run."""


def frame_digest_line(m: can.Message) -> bytes:
    """One frame as hashed into ``can_sha256``: its time (exact, as a float's hex), id,
    flags, length and payload."""
    return (f"{float(m.timestamp).hex()} {m.arbitration_id:x} {int(m.is_extended_id)}"
            f"{int(m.is_remote_frame)} {m.dlc} {bytes(m.data).hex()}\n").encode()


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """An ``np.load``-able .npz whose bytes depend only on the arrays (``np.savez`` stamps
    each member with the wall-clock time)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w") as fh:
                np.lib.format.write_array(fh, np.asarray(arr), allow_pickle=False)


def _write_csv(path: Path, header: tuple[str, ...], table: np.ndarray) -> None:
    np.savetxt(path, table, fmt="%.6g", delimiter=",", header=",".join(header), comments="")


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class RunDir:
    """One run's directory, from ``create`` (before the first tick) to ``finish``."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.path = out.with_name(out.name + ".partial")
        self.frames = 0
        self.frame_ids: Counter[int] = Counter()
        self._sha = hashlib.sha256()
        self._blf: can.BLFWriter | None = None
        self._telemetry: Telemetry | None = None
        self._next_flush_ns = FLUSH_SIM_NS
        self._last_flush_wall = time.monotonic()
        self.started_epoch = time.time()
        self.finished = False

    # ------------------------------------------------------------------ opening
    @classmethod
    def create(cls, out: Path) -> RunDir:
        """Check ``out`` and make ``<out>.partial``; this also proves the place writable.
        An existing ``.partial`` (another run, or one that was killed) is refused, never
        deleted."""
        rd = cls(out)
        if out.exists() and not out.is_dir():
            raise RunDirError(f"--out {out}: exists and is not a directory")
        if out.is_dir() and any(out.iterdir()):
            raise RunDirError(f"--out {out}: directory exists and is not empty")
        if rd.path.exists() or rd.path.is_symlink():
            raise RunDirError(f"--out {out}: {rd.path} exists (a run that is going on or was "
                              "killed); move it away or choose another --out")
        try:
            rd.path.mkdir(parents=True)
            probe = rd.path / ".write-probe"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            raise RunDirError(f"--out {out}: cannot create {rd.path}: "
                              f"{exc.strerror or exc}") from None
        return rd

    def discard(self) -> None:
        """Remove the ``.partial`` this process made (input refused before the first tick)."""
        self._close_blf()
        if self._telemetry is not None:
            self._telemetry.close()
        shutil.rmtree(self.path, ignore_errors=True)

    def write_scenario(self, scenario: Scenario) -> str:
        """The resolved scenario as ``scenario.yaml``; returns its sha256."""
        text = scenario.to_yaml()
        (self.path / "scenario.yaml").write_text(text)
        return hashlib.sha256(text.encode()).hexdigest()

    def open_streams(self, telemetry: Telemetry | None) -> None:
        """Start ``can.blf`` and ``telemetry.csv`` (and its legend)."""
        self._blf = can.BLFWriter(str(self.path / "can.blf"))
        # objects carry simulated time from 0; the header gets the wall clock at the end
        self._blf.start_timestamp = 0.0
        self._telemetry = telemetry
        if telemetry is not None:
            from harness.telemetry import write_legend

            telemetry.open_stream(self.path / "telemetry.csv")
            write_legend(self.path / "telemetry_legend.json")

    # ------------------------------------------------------------------ streaming
    def add_frames(self, frames: list[can.Message]) -> None:
        blf = self._blf
        sha = self._sha
        ids = self.frame_ids
        for m in frames:
            sha.update(frame_digest_line(m))
            ids[m.arbitration_id] += 1
            if blf is not None:
                blf.on_message_received(m)
        self.frames += len(frames)

    def drain(self, wire_log: list[can.Message]) -> None:
        """Move every frame the simulated wire logged so far to the file (the wire's list
        is emptied in place, so memory stays bounded on long runs)."""
        if wire_log:
            batch = wire_log[:]
            del wire_log[:]
            self.add_frames(batch)

    def flush(self) -> None:
        if self._blf is not None and not self._blf.file.closed:
            # python-can writes a container when 128 KiB are buffered; its _flush is the
            # one way to put the buffered frames on disk now (stop() would end the file)
            self._blf._flush()
            self._blf.file.flush()
        if self._telemetry is not None:
            self._telemetry.flush()
        self._last_flush_wall = time.monotonic()

    def tick(self, t_ns: int, wire_log: list[can.Message]) -> None:
        """Called after every scheduler tick: drain and flush when a simulated second or
        half a wall second has passed since the last flush."""
        if t_ns >= self._next_flush_ns or time.monotonic() - self._last_flush_wall >= FLUSH_WALL_S:
            self._next_flush_ns = (t_ns // FLUSH_SIM_NS + 1) * FLUSH_SIM_NS
            self.drain(wire_log)
            self.flush()

    @property
    def can_sha256(self) -> str:
        return self._sha.hexdigest()

    def _close_blf(self) -> None:
        if self._blf is None or self._blf.file.closed:
            return
        # the header's start and stop: the run's wall clock (frames stay simulated time)
        self._blf.start_timestamp = self.started_epoch
        self._blf.stop_timestamp = max(time.time(), self.started_epoch)
        self._blf.stop()

    # ------------------------------------------------------------------ closing
    def write_error(self, text: str) -> Path:
        path = self.path / "error.txt"
        path.write_text(text)
        return self.out / "error.txt"

    def finish(self, summary: dict[str, Any], result: RunResult | None,
               best_effort: bool = False) -> None:
        """Everything that is written at the end, then the rename to ``<out>``. With
        ``best_effort`` (after an internal error) a step that fails is noted in error.txt
        and the others still run: what the run produced is kept whatever broke."""
        steps = [("can.blf", self._close_blf), ("telemetry", self._finish_telemetry),
                 ("summary.json", lambda: _write_atomic(
                     self.path / "summary.json",
                     json.dumps(summary, indent=2, sort_keys=True, default=str) + "\n"))]
        if result is not None:
            steps.append(("report", lambda: _write_report(self.path, result, self._table)))
        for name, step in steps:
            if not best_effort:
                step()
                continue
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - keep whatever can be kept
                with (self.path / "error.txt").open("a") as fh:
                    fh.write(f"\nwhile writing {name}: {type(exc).__name__}: {exc}\n")
        if self.out.exists():
            self.out.rmdir()  # checked empty at create
        os.replace(self.path, self.out)
        self.finished = True

    _table: np.ndarray | None = None

    def _finish_telemetry(self) -> None:
        tm = self._telemetry
        if tm is None:
            return
        tm.close()
        self._table = tm.table()
        write_npz(self.path / "cells.npz", tm.cell_arrays())  # per cell, every 100 ms
        bus_t, bus_load = tm.bus_load_series()
        _write_csv(self.path / "bus_load.csv", ("t_s", "bus_load_pct"),
                   np.column_stack([bus_t, bus_load]))


def _write_report(run_dir: Path, result: RunResult, table: np.ndarray | None) -> None:
    """Plots and report.html; on any failure, a warning and no half-drawn report."""
    try:
        from harness import report  # matplotlib is the optional ``report`` extra

        report.write_report(run_dir, report.report_data(result, table))
    except Exception as exc:  # noqa: BLE001 - the report must never cost the run its data
        log.warning("run report not written (%s: %s); summary.json, can.blf and "
                    "telemetry.csv are complete", type(exc).__name__, exc)
        for partial in (*run_dir.glob("*.png"), run_dir / "report.html"):
            partial.unlink(missing_ok=True)  # only the report writes these


def write_run_dir(out: Path, result: RunResult) -> None:
    """A whole run directory from a finished in-memory result (hybrid mode, tests): the
    same files as a streamed run."""
    rd = RunDir.create(out)
    rd.open_streams(result.telemetry)
    rd.add_frames(result.can_log)
    rd.finish(result.summary, result)
