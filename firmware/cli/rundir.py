"""The run directory: written to ``<out>.partial`` and renamed when complete."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import can

from firmware.cli.telemetry import Telemetry

if TYPE_CHECKING:
    from firmware.cli.run import RunResult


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
    if result.telemetry is not None:
        with (tmp / "telemetry.csv").open("w") as fh:  # truth against estimates, every 10 ms
            fh.write(",".join(Telemetry.FIELDS) + "\n")
            for row in result.telemetry.rows:
                fh.write(",".join(f"{v:.6g}" for v in row) + "\n")
    if out.exists():
        out.rmdir()
    os.replace(tmp, out)
