"""The imperfections of the simulated world: one table of terms, seeded draws per unit.

Every sensor a real pod carries is imperfect in ways its datasheet states: an IMU has a
turn-on bias, a bias that wanders, a scale-factor error and a misalignment; a wheel is not
exactly its nominal radius and wears; a strip sensor fires late, twice, or at nothing. The
simulator applies these by default in every scenario, so an estimator or detector is tested
against the world it will meet, not an ideal one.

A term is a named magnitude (``TERMS``: 1-sigma of a per-unit draw, or a rate), with its unit
and the source it comes from. A scenario scales terms (``imperfections: {imu.scale_factor: 2,
strip.false_trigger_rate_hz: 0}``) or turns them all off (``imperfections: off``); a scale of 0
removes a term. Draws are seeded per (run seed, unit, term) with ``sim_backend.rng.stream``, so
adding a term or a device never shifts another one's draw.

Consumers: the device models (register level, ``sim_backend/models``) and the synthetic
navigation run (``harness/nav/synthetic_run.py``) read the same table, so both worlds are
equally rough.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_backend.rng import stream


@dataclass(frozen=True, slots=True)
class Term:
    """One imperfection: ``sigma`` is the 1-sigma of a per-unit draw (``kind="draw"``) or a
    rate or deterministic magnitude used as is (``kind="rate"``), in ``unit``."""

    name: str
    sigma: float
    unit: str
    kind: str
    source: str


def _t(name: str, sigma: float, unit: str, source: str, kind: str = "draw") -> Term:
    return Term(name, sigma, unit, kind, source)


#: Sources (docs/imperfections.md has the full list and how each figure became a 1-sigma):
#: [BNO-DS pNN] Bosch BNO055 datasheet BST-BNO055-DS000-14 rev 1.4, page NN; [BMP-DS] Bosch
#: BMP280 datasheet BST-BMP280-DS001-11 rev 1.14, p2 "Key parameters"; [HSC-DS] Honeywell
#: TruStability HSC Series datasheet, p1; [TMP007-DS] TI TMP007 datasheet SBOS685C, section 1
#: "Features"; [LM75-DS] NXP LM75A product data sheet rev 04 (the +/-2 degC accuracy as the
#: distributors list it; National's LM75 states the same: +/-2 degC max, -25..100 degC);
#: [ILD-DS] optoNCDT 1700 technical data as quoted in Hindawi ISRN 2012/746865, Table 1;
#: [ML100-DS] Pepperl+Fuchs ML100-8-H-350-RT/95/103 datasheet; [KTM-DS] SICK KTM-WP11181P
#: datasheet; [POSITAL-SSI] POSITAL's SSI interface note; [NI-SSI] NI knowledge base
#: "What is SSI"; [BQ-DS] TI SLUSBK2I (BQ76920/30/40); [BQ7690x-DS] TI SLUSE97 (BQ76905),
#: ADC table; [BQ7694x-DS] TI BQ76942 datasheet, ADC table; [BQ76952-DS] TI SLUSE13B, ADC
#: table; [E2E-975509] TI E2E thread 975509. A datasheet "typ" figure is taken as 1 sigma,
#: a "max" figure as 3 sigma.
#: UNVERIFIED marks a value no stored source confirms (kept as the repo does elsewhere).

#: every term the simulated world knows, with its default magnitude and where it comes from
TERMS: dict[str, Term] = {t.name: t for t in (
    # ---- IMU (BNO055 fusion linear-acceleration output)
    _t("imu.bias_mps2", 0.03, "m/s^2",
       "residual offset of the fusion output: fusion-mode data are 'offset compensated' "
       "[BNO-DS p33 s3.6.5.1], the residual is not stated: UNVERIFIED. The raw accelerometer "
       "zero-g offset (typ +/-80 mg [BNO-DS p14 Table 0-2], as recalled: UNVERIFIED) is the "
       "uncalibrated bound (scale 26)"),
    _t("imu.bias_instability_mps2_per_sqrt_s", 2e-4, "m/s^2/sqrt(s)",
       "random walk of the offset; the datasheet gives only its temperature drift "
       "(+/-1 mg/K [BNO-DS p14], as recalled): UNVERIFIED", kind="rate"),
    _t("imu.scale_factor", 0.01, "fraction",
       "accelerometer sensitivity tolerance typ +/-1 % [BNO-DS p14 Table 0-2], as recalled: "
       "UNVERIFIED"),
    _t("imu.misalignment_rad", 0.01, "rad",
       "cross-axis sensitivity typ +/-1 % [BNO-DS p14 Table 0-2, as recalled: UNVERIFIED] "
       "taken as an equivalent rotation per axis (a machined mount adds little)"),
    _t("imu.latency_s", 0.01, "s",
       "one fusion cycle: fusion data at 100 Hz in IMU/NDOF modes [BNO-DS p31 Table 3-14]; "
       "the datasheet states no output latency, one cycle is UNVERIFIED", kind="rate"),
    # ---- wheels (tachometer and encoder)
    _t("wheel.radius_error", 0.002, "fraction",
       "wheel diameter tolerance and tyre compression (0.2 mm on a 100 mm radius): no "
       "source, UNVERIFIED"),
    _t("wheel.wear_per_km", 1e-4, "fraction/km",
       "radius loss with distance: no source, UNVERIFIED", kind="rate"),
    _t("tach.pulse_jitter_s", 2e-5, "s",
       "edge timing jitter of the tachometer's proximity sensor (no part named in the board "
       "file): UNVERIFIED", kind="rate"),
    _t("encoder.latency_s", 5e-5, "s",
       "SSI position age: latched at the first falling clock edge [POSITAL-SSI], refreshed "
       "in the >= 25 us dwell between frames [NI-SSI]; a 32-clock frame at 500 kHz "
       "(boards/sama5d27_rear.toml) lasts 64 us; 50 us in all is UNVERIFIED", kind="rate"),
    # ---- strip sensors
    _t("strip.jitter_s", 1e-4, "s",
       "photoelectric response-time jitter: ML100 response time 1 ms [ML100-DS]; jitter is not "
       "stated (SICK's KTM: 15 us on a 32 us response [KTM-DS]); half the response time as a "
       "peak-to-peak spread, uniform, is 144 us 1-sigma, rounded down: UNVERIFIED",
       kind="rate"),
    _t("strip.double_trigger_prob", 0.02, "per crossing",
       "a second short pulse at the strip's trailing border (edge reflection): UNVERIFIED",
       kind="rate"),
    _t("strip.false_trigger_rate_hz", 0.01, "1/s",
       "a pulse with no strip (reflections, ambient light), per sensor: UNVERIFIED",
       kind="rate"),
    # ---- housekeeping sensors
    _t("pressure.offset_frac_fs", 0.0033, "fraction of full scale",
       "Honeywell HSC: total error band +/-1 %FSS (max, 0..50 degC; the figure for the 30 psi "
       "part is UNVERIFIED) as 3 sigma, all of it taken as an offset; the BFSL accuracy "
       "+/-0.25 %FSS [HSC-DS p1] is part of it"),
    _t("pressure.sptw_zero_frac_fs", 0.001, "fraction of full scale",
       "Festo SPTW zero error, 0.1 % of the span (the model's former zero_error_frac): no "
       "datasheet found, UNVERIFIED"),
    _t("pressure.offset_pa", 100.0, "Pa",
       "BMP280 absolute accuracy typ +/-1 hPa, 950..1050 hPa, 0..40 degC [BMP-DS p2]"),
    _t("temperature.offset_c", 0.5, "degC",
       "BMP280 temperature absolute accuracy typ +/-0.5 degC at 25 degC (datasheet Table 1, "
       "as recalled): UNVERIFIED"),
    _t("temperature.tmp007_offset_c", 1.0 / 3.0, "degC",
       "TMP007 local (die) sensor +/-1 degC max, 0..60 degC [TMP007-DS s1] as 3 sigma; the "
       "object temperature is computed against the die, so it carries the same offset"),
    _t("temperature.lm75a_offset_c", 2.0 / 3.0, "degC",
       "LM75A accuracy +/-2 degC max, -25..100 degC [LM75-DS] as 3 sigma"),
    # ---- BQ769x0 cell monitors (sim_backend/models/bq769x0.py)
    _t("bq769x0.cell_offset_v", 1.0e-3, "V",
       "per-input static offset left after the factory trim (each input is trimmed, the "
       "chip reports one GAIN and one OFFSET [BQ-DS s8.3.1.1.2]); no stored source splits "
       "the ADC error into a shared and a per-input part: UNVERIFIED. A bound: the 14 cells "
       "of one chip on a charged pack read 4.072..4.083 V, their own spread included "
       "[E2E-975509]"),
    _t("bq769x0.cell_offset_drift_v_per_c", 16e-6, "V/degC",
       "per-input offset drift with the die temperature (from 25 degC, UNVERIFIED): the "
       "BQ76940 states none; the sibling BQ76905 gives +/-0.26 LSB/degC max (16-bit, "
       "-20..65 degC) [BQ7690x-DS], taken as 3 sigma at ~185 uV per 16-bit LSB (the "
       "BQ76942's cell gain, 5406 LSB/V typ [BQ7694x-DS]): UNVERIFIED for this part. The "
       "BQ76952's post-calibration 0.004..0.07 LSB/degC [BQ76952-DS] is the smaller bound"),
    _t("gap.noise_mm", 0.00375, "mm",
       "optoNCDT 1700 resolution: 1.5 um on the ILD1700-20 at 2.5 kHz without averaging "
       "[ILD-DS], 0.0075 % FSO, applied to the ILD1700-50's 50 mm (its own figure, 3 um as "
       "recalled, is UNVERIFIED)", kind="rate"),
)}

OFF = "off"


def unknown_term(name: object) -> str:
    """The one-line complaint about a term that is not in ``TERMS`` (with the nearest names)."""
    close = difflib.get_close_matches(str(name), TERMS, n=2, cutoff=0.6)
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    return (f"unknown imperfection {name!r}{hint} (the terms: docs/imperfections.md, "
            "sim_backend/imperfections.py TERMS)")


class ImperfectionsError(ValueError):
    """A scenario named an unknown term or gave a scale that is not a number >= 0."""


class Imperfections:
    """The terms of one run: their scales and the seeded per-unit draws.

    ``scales`` maps term names to a factor (default 1 for every term); ``enabled=False`` is the
    ideal world (every magnitude 0). ``sigma(term)`` is the magnitude the world applies;
    ``draw(unit, term)`` a value N(0, sigma) for one unit (a device, a wheel), the same for the
    same (seed, unit, term) whatever else the run contains.
    """

    def __init__(self, seed: int, scales: Mapping[str, float] | None = None,
                 enabled: bool = True) -> None:
        self.seed = int(seed)
        self.enabled = bool(enabled)
        self.scales: dict[str, float] = {}
        for name, value in (scales or {}).items():
            if name not in TERMS:
                raise ImperfectionsError(unknown_term(name))
            try:
                factor = float(value)
            except (TypeError, ValueError):
                raise ImperfectionsError(f"imperfection {name}: {value!r} is not a number") \
                    from None
            if not factor >= 0.0 or factor == float("inf"):
                raise ImperfectionsError(f"imperfection {name}: scale {value!r} must be >= 0")
            self.scales[name] = factor

    @classmethod
    def from_config(cls, seed: int, cfg: Any) -> Imperfections:
        """From a scenario's ``imperfections`` value: ``None`` (all on), ``"off"`` (or
        ``False``, what YAML makes of a bare ``off``), or a mapping of term -> scale."""
        if cfg is None:
            return cls(seed)
        if isinstance(cfg, bool):  # YAML reads a bare ``off`` / ``on`` as a boolean
            return cls(seed, enabled=cfg)
        if isinstance(cfg, str):
            if cfg.strip().lower() == OFF:
                return cls(seed, enabled=False)
            raise ImperfectionsError(f"imperfections: {cfg!r} (use 'off' or a mapping)")
        if isinstance(cfg, Mapping):
            return cls(seed, cfg)
        raise ImperfectionsError(f"imperfections: {cfg!r} (use 'off' or a mapping)")

    def scale(self, term: str) -> float:
        if term not in TERMS:
            raise ImperfectionsError(unknown_term(term))
        return self.scales.get(term, 1.0) if self.enabled else 0.0

    def sigma(self, term: str) -> float:
        return TERMS[term].sigma * self.scale(term)

    def rng(self, unit: str, term: str) -> np.random.Generator:
        """The seeded stream of one unit's term (for terms drawn over time)."""
        return stream(self.seed, f"imperfection:{unit}:{term}")

    def draw(self, unit: str, term: str, size: int | None = None) -> Any:
        """N(0, sigma(term)) for ``unit`` (``size`` values for a per-axis term); 0 when off."""
        s = self.sigma(term)
        if size is None:
            return float(self.rng(unit, term).normal(0.0, 1.0)) * s
        return self.rng(unit, term).normal(0.0, 1.0, size) * s

    def describe(self) -> dict[str, float]:
        """Term -> applied magnitude, for the run's summary."""
        return {name: self.sigma(name) for name in TERMS}
