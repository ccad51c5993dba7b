"""The simulation is bit-identical across the performance work: a short seeded run gives
the CAN log and telemetry recorded in ``golden_run.json`` (made by the code before it was
optimised), and two runs with one seed give the same bytes.

A failure after a *behaviour* change is expected: see ``golden_run.py`` for how to check
and regenerate the digest. After a pure optimisation it is a bug."""

from __future__ import annotations

import json

from tests.perf_equivalence.golden_run import GOLDEN, run_digest


def test_short_seeded_run_matches_the_golden_digest() -> None:
    want = json.loads(GOLDEN.read_text())
    got = run_digest(want["scenario"], want["duration_s"], want["seed"])
    assert got == want, (
        "the seeded run changed. An optimisation must not change it; if node logic, a model "
        "or the scenario changed on purpose, regenerate: "
        ".venv/bin/python tests/perf_equivalence/golden_run.py --update")


def test_same_seed_same_bytes() -> None:
    assert run_digest("short_run", 2.5, 11) == run_digest("short_run", 2.5, 11)
