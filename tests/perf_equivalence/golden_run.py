"""Digest of a short seeded run: every CAN frame on the wire (time, identifier, flags,
payload) and every telemetry sample (truth, both estimators, states, SOC, cell arrays),
hashed. The performance work must leave it unchanged; ``test_golden_run.py`` asserts it.

Only quantities that are the same on every machine of the kind are hashed, so the digest
holds on any CPU (docs/run_directory.md, "What is deterministic"): the CAN frames are
bytes (the DBC quantises every signal) with exact simulated times, and telemetry and the
per-cell arrays are hashed as telemetry.csv writes them, rounded to 6 significant digits.
The float64 values behind them may differ in their last bits between CPUs (numpy picks
SIMD kernels for exp, log, sin by the CPU's vector extensions; BLAS picks its kernels too);
``test_cross_machine.py`` shows that such differences do not reach the digest.

A change of behaviour (node logic, a model, the scenario, the DBC) changes the digest on
purpose: check that the change is meant, then regenerate from the repository root with::

    .venv/bin/python tests/perf_equivalence/golden_run.py --update

which rewrites ``golden_run.json`` next to this file (commit it with the change, saying
why). Never regenerate to hide a difference made by an optimisation: that difference is the
bug this digest is here to catch.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

GOLDEN = Path(__file__).with_name("golden_run.json")
SCENARIO = "short_run"  # launch, accelerate, coast: every node and most models busy
DURATION_S = 6.0
SEED = 3


def run_digest(scenario: str = SCENARIO, duration_s: float = DURATION_S,
               seed: int = SEED) -> dict[str, Any]:
    import numpy as np

    from harness.run import SimRun
    from harness.rundir import frame_digest_line
    from harness.scenario import load_scenario

    sc = load_scenario(scenario).model_copy(update={"duration_s": duration_s, "seed": seed})
    result = SimRun(sc).run()
    can_h = hashlib.sha256()
    for m in result.can_log:
        can_h.update(frame_digest_line(m))
    tel = result.telemetry
    assert tel is not None
    tel_h = hashlib.sha256(quantised(tel.table()))
    for name, arr in sorted(tel.cell_arrays().items()):
        tel_h.update(name.encode())
        tel_h.update(quantised(np.asarray(arr, dtype=float)))
    return {"scenario": scenario, "duration_s": duration_s, "seed": seed,
            "can_frames": len(result.can_log), "can_sha256": can_h.hexdigest(),
            "telemetry_rows": len(tel.rows), "telemetry_sha256": tel_h.hexdigest()}


def quantised(values: Any) -> bytes:
    """Values as telemetry.csv writes them: ``%.6g`` each, comma-separated rows."""
    import numpy as np

    a = np.atleast_2d(np.asarray(values, dtype=float))
    if a.ndim > 2:
        a = a.reshape(a.shape[0], -1)
    return "".join(",".join(f"{v:.6g}" for v in row) + "\n" for row in a).encode()


def main(argv: list[str]) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run as a script
    got = run_digest()
    if "--update" in argv:
        GOLDEN.write_text(json.dumps(got, indent=2) + "\n")
        print(f"written {GOLDEN}")
    else:
        print(json.dumps(got, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
