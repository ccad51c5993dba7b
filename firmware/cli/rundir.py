"""The run directory: written to ``<out>.partial`` and renamed when complete.

Contents (docs/run_directory.md): summary.json, can.blf, telemetry.csv, cells.npz,
bus_load.csv, then the report (PNG plots and report.html). The report is drawn last and
may fail (matplotlib missing or broken) without losing anything else: a warning is logged
and the run directory holds everything but the report.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import can
import numpy as np

if TYPE_CHECKING:
    from firmware.cli.run import RunResult

log = logging.getLogger(__name__)

#: a fixed member time keeps cells.npz byte-identical between runs of one seed
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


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


def write_run_dir(out: Path, result: RunResult) -> None:
    """Write into ``<out>.partial`` and rename at the end: never a half-written run dir."""
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    with can.BLFWriter(str(tmp / "can.blf")) as w:
        for m in result.can_log:
            w.on_message_received(m)
    (tmp / "summary.json").write_text(json.dumps(result.summary, indent=2, sort_keys=True) + "\n")
    tm = result.telemetry
    table = None
    if tm is not None:
        table = tm.table()
        _write_csv(tmp / "telemetry.csv", tm.fields, table)  # every 10 ms
        write_npz(tmp / "cells.npz", tm.cell_arrays())  # per cell, every 1 s; every ICC update
        bus_t, bus_load = tm.bus_load_series()
        _write_csv(tmp / "bus_load.csv", ("t_s", "bus_load_pct"),
                   np.column_stack([bus_t, bus_load]))
    _write_report(tmp, result, table)
    if out.exists():
        out.rmdir()
    os.replace(tmp, out)


def _write_report(run_dir: Path, result: RunResult, table: np.ndarray | None) -> None:
    """Plots and report.html; on any failure, a warning and no half-drawn report."""
    try:
        from firmware.cli import report  # matplotlib is the optional ``report`` extra

        report.write_report(run_dir, report.report_data(result, table))
    except Exception as exc:  # noqa: BLE001 - the report must never cost the run its data
        log.warning("run report not written (%s: %s); summary.json, can.blf and "
                    "telemetry.csv are complete", type(exc).__name__, exc)
        for partial in (*run_dir.glob("*.png"), run_dir / "report.html"):
            partial.unlink(missing_ok=True)  # only the report writes these
