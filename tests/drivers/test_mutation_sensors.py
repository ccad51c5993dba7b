"""Mutation test of the BMP280, LM75A, TMP007 and SSI encoder drivers against their models.

Each case flips one conversion constant of a driver (a shift, a scale factor, an offset, a
sign extension, a table entry the driver binds, the Gray decode or the bit count) and runs
the generic driver-against-model contract check of ``test_contract.py``: it must fail for
every flip, and pass without one. This only works because the models are independent
oracles: they take their facts from ``chips/`` and encode with their own transcription of
the datasheet, importing nothing from ``drivers``. When the models still imported the
drivers' conversion code, flips of the shared code (BMP280 ``P7 << 4``, the LM75A or TMP007
LSB, the SSI parity sense) went through the contract unnoticed.

A flip is made on the driver side only: a module constant the driver binds is replaced
with ``monkeypatch``, or one function or method of the driver is recompiled from its own
source with one token changed (``mutate``). The chip facts in ``chips/`` are shared on
purpose; they are pinned by the datasheet-vector tests of each chip instead.
"""

from __future__ import annotations

import ast
import inspect
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

import drivers.bmp280 as bmp
import drivers.lm75a as lm
import drivers.ssi_encoder as ssi
import drivers.tmp007 as tmp
from chips.lm75a import VARIANTS, Variant
from chips.ssi_encoder import SsiWordLayout
from tests.drivers.test_contract import contract_failures

#: 8 points put the sweep off the round values (multiples of 0.5 degC, say) where a coarser
#: or truncating decode happens to agree with the right one
N_VALUES = 8


def mutate(monkeypatch: pytest.MonkeyPatch, owner: object, name: str, old: str, new: str,
           nth: int = 0) -> None:
    """Recompile ``owner.name`` from its source with the ``nth`` occurrence of ``old``
    replaced by ``new``, in the driver module's globals, and patch it in.

    A property is recompiled from its getter and patched in as a property; a method that
    calls ``super()`` gets the explicit two-argument form (the recompiled function has no
    ``__class__`` cell)."""
    fn = inspect.getattr_static(owner, name)
    is_property = isinstance(fn, property)
    target = fn.fget if is_property else fn.__func__ if isinstance(fn, staticmethod) else fn
    src = textwrap.dedent(inspect.getsource(target))
    at = -1
    for _ in range(nth + 1):
        at = src.find(old, at + 1)
        assert at >= 0, f"{name}: {old!r} (occurrence {nth}) not in the source"
    src = src[:at] + new + src[at + len(old):]
    if is_property:
        src = src.replace("@property\n", "", 1)
    if isinstance(owner, type):
        src = src.replace("super()", f"super({owner.__name__}, self)")
    ns: dict[str, object] = {}
    exec(compile(src, f"<mutant of {name}>", "exec"), target.__globals__, ns)
    monkeypatch.setattr(owner, name, property(ns[name]) if is_property else ns[name])


def mutate_where(monkeypatch: pytest.MonkeyPatch, owner: object, old: str, new: str) -> None:
    """``mutate`` the one function, method or property of ``owner`` (a class, or a module's
    own functions) whose source holds ``old``: the flip names the token, not the method, so
    it survives a method being renamed or split."""
    if isinstance(owner, type):
        members = vars(owner).items()
    else:
        members = ((n, v) for n, v in vars(owner).items()
                   if inspect.isfunction(v) and v.__module__ == owner.__name__)  # type: ignore[attr-defined]
    hits = []
    for name, member in members:
        fn = member.fget if isinstance(member, property) else getattr(member, "__func__", member)
        try:
            source = inspect.getsource(fn) if inspect.isfunction(fn) else ""
        except OSError:  # generated (a dataclass __init__): no source, nothing to flip
            source = ""
        if old in source:
            hits.append(name)
    assert len(hits) == 1, f"{owner}: {old!r} in {hits or 'no member'}, want exactly one"
    mutate(monkeypatch, owner, hits[0], old, new)


@dataclass(frozen=True)
class Flip:
    compatible: str
    name: str
    apply: Callable[[pytest.MonkeyPatch], None]


def src(owner: object, name: str, old: str, new: str, nth: int = 0):
    return lambda mp: mutate(mp, owner, name, old, new, nth)


def const(module: object, name: str, value: object):
    return lambda mp: mp.setattr(module, name, value)


B, L, T, S = "bosch,bmp280", "nxp,lm75a", "ti,tmp007", "generic,ssi_encoder"
CT, CP = "compensate_temperature", "compensate_pressure_q24_8"
BC = bmp.Bmp280

FLIPS = [
    # BMP280 temperature, datasheet 32-bit formula
    Flip(B, "T adc_T >> 3 -> >> 2", src(bmp, CT, "adc_T >> 3", "adc_T >> 2")),
    Flip(B, "T T1 << 1 -> << 2", src(bmp, CT, "c.T1 << 1", "c.T1 << 2")),
    Flip(B, "T var1 >> 11 -> >> 12", src(bmp, CT, ">> 11", ">> 12")),
    Flip(B, "T adc_T >> 4 -> >> 5", src(bmp, CT, "(adc_T >> 4)", "(adc_T >> 5)")),
    Flip(B, "T square >> 12 -> >> 11", src(bmp, CT, ">> 12", ">> 11")),
    Flip(B, "T var2 >> 14 -> >> 13", src(bmp, CT, ">> 14", ">> 13")),
    Flip(B, "T t_fine * 5 -> * 4", src(bmp, CT, "t_fine * 5", "t_fine * 4")),
    Flip(B, "T output >> 8 -> >> 9", src(bmp, CT, "+ 128) >> 8", "+ 128) >> 9")),
    # BMP280 pressure, datasheet 64-bit formula
    Flip(B, "P t_fine - 128000 -> 127000", src(bmp, CP, "128000", "127000")),
    Flip(B, "P P5 << 17 -> << 16", src(bmp, CP, "<< 17", "<< 16")),
    Flip(B, "P P4 << 35 -> << 34", src(bmp, CP, "<< 35", "<< 34")),
    Flip(B, "P P3 >> 8 -> >> 7", src(bmp, CP, "c.P3) >> 8", "c.P3) >> 7")),
    Flip(B, "P P2 << 12 -> << 11", src(bmp, CP, "<< 12", "<< 11")),
    Flip(B, "P 1 << 47 -> 1 << 46", src(bmp, CP, "1 << 47", "1 << 46")),
    Flip(B, "P P1 >> 33 -> >> 32", src(bmp, CP, ">> 33", ">> 32")),
    Flip(B, "P 1048576 -> 524288", src(bmp, CP, "1048576", "524288")),
    Flip(B, "P p << 31 -> << 30", src(bmp, CP, "<< 31", "<< 30")),
    Flip(B, "P * 3125 -> * 3126", src(bmp, CP, "3125", "3126")),
    Flip(B, "P p >> 13 -> >> 12", src(bmp, CP, "(p >> 13)", "(p >> 12)")),
    Flip(B, "P P9 >> 25 -> >> 24", src(bmp, CP, ">> 25", ">> 24")),
    Flip(B, "P P8 >> 19 -> >> 18", src(bmp, CP, ">> 19", ">> 18")),
    Flip(B, "P sum >> 8 -> >> 7", src(bmp, CP, "v2) >> 8)", "v2) >> 7)")),
    Flip(B, "P P7 << 4 -> << 3", src(bmp, CP, "c.P7 << 4", "c.P7 << 3")),
    # BMP280 raw assembly, output scaling and calibration layout
    Flip(B, "adc_P msb << 12 -> << 11", src(BC, "_collect", "raw[0] << 12", "raw[0] << 11")),
    Flip(B, "adc_P lsb << 4 -> << 3", src(BC, "_collect", "raw[1] << 4", "raw[1] << 3")),
    Flip(B, "adc_P xlsb >> 4 -> >> 3", src(BC, "_collect", "raw[2] >> 4", "raw[2] >> 3")),
    Flip(B, "adc_T msb << 12 -> << 11", src(BC, "_collect", "raw[3] << 12", "raw[3] << 11")),
    Flip(B, "adc_T lsb << 4 -> << 3", src(BC, "_collect", "raw[4] << 4", "raw[4] << 3")),
    Flip(B, "adc_T xlsb >> 4 -> >> 3", src(BC, "_collect", "raw[5] >> 4", "raw[5] >> 3")),
    Flip(B, "pressure / 256 -> / 128", src(BC, "_collect", "p_q / 256.0", "p_q / 128.0")),
    Flip(B, "temperature / 100 -> / 10",
         src(BC, "_collect", "t_centi / 100.0", "t_centi / 10.0")),
    Flip(B, "calibration big-endian", src(bmp.Calibration, "from_bytes", '"little"', '"big"')),
    Flip(B, "calibration T3 unsigned", const(bmp, "CALIB_UNSIGNED", frozenset({"T1", "P1", "T3"}))),
    Flip(B, "calibration P1 signed", const(bmp, "CALIB_UNSIGNED", frozenset({"T1"}))),
    # LM75A: the variant table the driver binds, and the decode arithmetic
    Flip(L, "LSB doubled", const(lm, "VARIANTS", {**VARIANTS, "lm75a": Variant(11, 5, 0.25)})),
    Flip(L, "LSB halved", const(lm, "VARIANTS", {**VARIANTS, "lm75a": Variant(11, 5, 0.0625)})),
    Flip(L, "shift 5 -> 4", const(lm, "VARIANTS", {**VARIANTS, "lm75a": Variant(11, 4, 0.125)})),
    Flip(L, "shift 5 -> 6", const(lm, "VARIANTS", {**VARIANTS, "lm75a": Variant(11, 6, 0.125)})),
    Flip(L, "9-bit variant table", const(lm, "VARIANTS", {**VARIANTS, "lm75a": VARIANTS["lm75"]})),
    Flip(L, "decode * lsb * 2", src(lm, "decode_temperature", "* v.lsb_c", "* v.lsb_c * 2")),
    Flip(L, "no sign extension", src(lm, "_signed16", "word >= 0x8000", "word >= 0x10000")),
    Flip(L, "sign offset 0x10000 -> 0x8000", src(lm, "_signed16", "0x10000", "0x8000")),
    # TMP007
    Flip(T, "LSB doubled", const(tmp, "TEMP_LSB_C", 0.0625)),
    Flip(T, "LSB halved", const(tmp, "TEMP_LSB_C", 0.015625)),
    Flip(T, "shift 2 -> 3", const(tmp, "TEMP_SHIFT", 3)),
    Flip(T, "shift 2 -> 1", const(tmp, "TEMP_SHIFT", 1)),
    # (the sign extension in tmp007.decode_temperature is not flipped: the register map
    # already reads TOBJ / TDIE as signed, so that branch never runs on the driver's path)
    # SSI encoder
    Flip(S, "no Gray decode", const(ssi, "gray_to_binary", lambda g: g)),
    Flip(S, "Gray decoded one step only", const(ssi, "gray_to_binary", lambda g: g ^ (g >> 1))),
    Flip(S, "one single-turn bit fewer",
         const(ssi, "SsiWordLayout", lambda st_bits, **kw: SsiWordLayout(st_bits - 1, **kw))),
    Flip(S, "one single-turn bit more",
         const(ssi, "SsiWordLayout", lambda st_bits, **kw: SsiWordLayout(st_bits + 1, **kw))),
    Flip(S, "word starts at bit 2",
         src(ssi.SsiEncoder, "read_frame", "field(1, n)", "field(2, n)")),
    Flip(S, "single-turn mask one bit short", src(ssi.SsiEncoder, "decode_word",
                                                  "(1 << lay.st_bits) - 1",
                                                  "(1 << (lay.st_bits - 1)) - 1")),
    Flip(S, "parity sense", src(ssi.SsiEncoder, "decode_word",
                                'lay.parity == "even"', 'lay.parity != "even"')),
    Flip(S, "error bit polarity", src(ssi.SsiEncoder, "decode_word",
                                      "bool(err) == self.error_active_high",
                                      "bool(err) != self.error_active_high")),
    Flip(S, "parity_bit sense", src(ssi, "parity_bit", "ones if even else ones ^ 1",
                                    "ones ^ 1 if even else ones")),
    Flip(S, "angle 2 pi -> pi", src(ssi.SsiEncoder, "_collect", "st * 2 * math.pi",
                                    "st * math.pi")),
]


@pytest.mark.parametrize("compatible", sorted({f.compatible for f in FLIPS}))
def test_contract_passes_without_a_flip(compatible: str) -> None:
    assert contract_failures(compatible, N_VALUES) == []


@pytest.mark.parametrize("flip", FLIPS, ids=[f"{f.compatible}:{f.name}" for f in FLIPS])
def test_every_flip_fails_the_contract(flip: Flip, monkeypatch: pytest.MonkeyPatch) -> None:
    flip.apply(monkeypatch)
    failures = contract_failures(flip.compatible, N_VALUES, first_only=True)
    assert failures, f"{flip.compatible}: flip {flip.name!r} went through the contract"


@pytest.mark.parametrize("chip", ["bmp280", "lm75a", "tmp007", "ssi_encoder", "bno055",
                                  "festo_sptw", "tachometer", "strip_sensor", "brake_valve",
                                  "contactor"])
def test_models_import_nothing_from_drivers(chip: str) -> None:
    """An oracle that asks the code under test how to encode checks nothing."""
    path = Path(__file__).resolve().parents[2] / "sim_backend" / "models" / f"{chip}.py"
    for node in ast.walk(ast.parse(path.read_text())):
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
        for name in names:
            assert name.split(".")[0] != "drivers", f"models/{chip}.py imports {name}"
