"""One bus package: the DBC, the dictionary and the codec live in ``bus/`` only. The old homes
(``hal/can_codec.py``, ``firmware/runtime/dictionary.py``, ``firmware/dbc/``) are gone and
nothing refers to them; no product module outside ``bus`` builds a codec or loads a DBC of
its own (log decoding, ``harness/decode.py``, loads a DBC file through ``bus``)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PRODUCT = ("hal", "chips", "drivers", "firmware", "sim_backend", "boards", "harness")
OLD = re.compile(r"hal[./]can_codec|firmware[./]runtime[./]dictionary|firmware[./]dbc")


def _sources(*tops: str) -> list[Path]:
    return [p for top in tops for p in (ROOT / top).rglob("*.py")]


def test_the_old_modules_are_gone() -> None:
    for mod in ("hal.can_codec", "firmware.runtime.dictionary"):
        assert importlib.util.find_spec(mod) is None, mod
    assert not (ROOT / "firmware" / "dbc").exists()
    dbcs = [p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*.dbc")
            if ".venv" not in p.parts]
    assert dbcs == ["bus/pod.dbc"]


def test_nothing_refers_to_the_old_homes() -> None:
    for p in _sources(*PRODUCT, "bus", "tests", "bench"):
        if p == Path(__file__).resolve():
            continue  # this file names them to look for them
        text = p.read_text(encoding="utf-8")
        assert not OLD.search(text), p.relative_to(ROOT)


def test_only_bus_builds_codecs_or_reads_a_dbc() -> None:
    for p in _sources(*PRODUCT):
        text = p.read_text(encoding="utf-8")
        rel = p.relative_to(ROOT).as_posix()
        assert "MessageCodec(" not in text, rel
        assert "cantools.database.load" not in text, rel
