"""Digest of a short seeded run: every CAN frame on the wire (time, identifier, flags,
payload) and every telemetry sample (truth, both estimators, states, SOC, cell arrays),
hashed. The performance work must leave it unchanged; ``test_golden_run.py`` asserts it.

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

    from firmware.cli.run import SimRun
    from firmware.scenario import load_scenario

    sc = load_scenario(scenario).model_copy(update={"duration_s": duration_s, "seed": seed})
    result = SimRun(sc).run()
    can_h = hashlib.sha256()
    for m in result.can_log:
        can_h.update(f"{m.timestamp.hex()} {m.arbitration_id:x} {int(m.is_extended_id)}"
                     f"{int(m.is_remote_frame)} {m.dlc} {bytes(m.data).hex()}\n".encode())
    tel = result.telemetry
    assert tel is not None
    tel_h = hashlib.sha256(np.ascontiguousarray(tel.table()).tobytes())
    for name, arr in sorted(tel.cell_arrays().items()):
        tel_h.update(name.encode())
        tel_h.update(np.ascontiguousarray(arr).tobytes())
    return {"scenario": scenario, "duration_s": duration_s, "seed": seed,
            "can_frames": len(result.can_log), "can_sha256": can_h.hexdigest(),
            "telemetry_rows": len(tel.rows), "telemetry_sha256": tel_h.hexdigest()}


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
