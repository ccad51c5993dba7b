"""Allegro ACS773 Hall-effect current sensor, analog output read through an ADC channel.

Sources ([ACS-FAM] below): the Allegro ACS756, ACS770 and ACS772 datasheets (sibling parts in
the same CB package: VCC/2 zero, ratiometric output, and the selection guides' sensitivities);
the ACS773 product summary (200 kHz bandwidth, 100 uOhm conductor) mirrored on hobbydocbox.com,
document 110621765; the ACS773 variant names from a public ACS773 Arduino library's README.
The ACS773's own datasheet selection guide was not retrieved.

Transfer function (family convention, [ACS-FAM]): the output is ratiometric with the supply,

    V_out = zero_frac * VCC + sens_5v * (VCC / 5 V) * I

with ``zero_frac`` = 0.5 for bidirectional "B" parts and ``sens_5v`` the sensitivity the factory
trims at VCC = 5 V. Only **LCB-100B: 20 mV/A at 5 V** is corroborated (13.2 mV/A at 3.3 V in a
third-party note agrees: 20 * 3.3 / 5). Every other row of ``VARIANTS`` is **UNVERIFIED**: the
bidirectional figures follow the ACS770/ACS772 sibling selection guides (a +-2 V swing) and the
unidirectional ECB-250U zero point of 10 % VCC with a 4 V span is inferred. They live in the table
so a board file can override ``sens_mv_per_a`` / ``zero_frac`` once checked against the ACS773
selection guide.

Signal chain: sensor output -> resistive divider (``divider_ratio`` = V_pin / V_out, a 5 V part
needs one on the 1.8 V BeagleBone ADC [BeagleBone ADC pin map, theduchy.ualr.edu/?p=962]) ->
ADC (``bits`` and ``volts_per_count`` from the handle, i.e. from the board file). ``vcc_v`` is
the sensor supply; a node that measures the rail can update it at run time with
``set_supply``.

Reading: one poll reads ``oversample`` raw conversions and averages them (the ADC has no
conversion wait we must schedule, so every poll returns a sample). ``zero_offset_v`` (a sensor
output voltage error) is subtracted; ``calibrate_zero(n)`` averages the next ``n`` polls while
the node knows the pod is at rest and sets it.

What "probe" means here: an analog part has no identity. The probe reads the channel and rejects
a reading at an ADC rail (a sensor that is unpowered, unplugged or shorted pulls the pin to 0 V or
full scale; a powered ACS773 at any current stays inside its output swing). The same check runs on
every poll: a rail reading, or an output beyond the part's swing (``out_min_frac`` ..
``out_max_frac`` of VCC, UNVERIFIED 2 % / 98 %: an output shorted to the supply), is a counted
error and no current is published.

Faults the physics lets us see: a rail reading (wiring), a stuck output (``stuck_after`` polls
whose oversampled raw sum is identical, while the sensor and ADC noise of several counts should
make it change; 0 disables). A silent reset of the sensor is invisible and harmless: the part has
no configuration, ``check_config`` only re-runs the rail check.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from pydantic import Field, field_validator

from chips.acs773 import TRIM_VCC_V as _CHIP_TRIM_VCC_V
from chips.acs773 import VARIANTS as _CHIP_VARIANTS
from chips.acs773 import Acs773Variant
from drivers.base import Driver, DriverError, DriverParams, Sample


class ImplausibleReadingError(DriverError):
    """The analog reading cannot come from a working, connected sensor (rail, open wire)."""


#: the decoder's own copy of the variant table and trim supply (the mutation test flips them)
VARIANTS: dict[str, Acs773Variant] = dict(_CHIP_VARIANTS)
TRIM_VCC_V = _CHIP_TRIM_VCC_V


def sensitivity_v_per_a(variant: Acs773Variant, vcc_v: float) -> float:
    """Ratiometric sensitivity at ``vcc_v`` [ACS-FAM]: 20 mV/A at 5 V -> 13.2 mV/A at 3.3 V."""
    return variant.sens_mv_per_a * 1e-3 * vcc_v / TRIM_VCC_V


def zero_output_v(variant: Acs773Variant, vcc_v: float) -> float:
    """Output at 0 A [ACS-FAM]: VCC/2 for bidirectional parts."""
    return variant.zero_frac * vcc_v


def output_v(variant: Acs773Variant, vcc_v: float, current_a: float) -> float:
    """Ideal (unsaturated) output voltage for ``current_a``."""
    return zero_output_v(variant, vcc_v) + sensitivity_v_per_a(variant, vcc_v) * current_a


def current_from_output(variant: Acs773Variant, vcc_v: float, v_out: float,
                        zero_offset_v: float = 0.0) -> float:
    """Invert the transfer function; ``zero_offset_v`` is the calibrated output error at 0 A."""
    return (v_out - zero_offset_v - zero_output_v(variant, vcc_v)) / sensitivity_v_per_a(
        variant, vcc_v)


@dataclass(frozen=True, slots=True)
class Acs773Sample(Sample):
    current_a: float  # + = the direction the part's arrow marks (discharge on the HV bus)
    output_v: float  # sensor output voltage, before the divider
    raw: float  # mean ADC counts of this poll
    saturated: bool  # outside the variant's rated range: the value is a bound, not a reading


class Acs773(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("allegro,acs773",)
    #: 100 Hz: the BMS current loop (coulomb counting, ICC window) needs ~10 ms steps; the part
    #: itself has 200 kHz bandwidth [ACS-FAM] and the AM335x ADC 200 ksps [BeagleBone ADC pin
    #: map, theduchy.ualr.edu/?p=962]
    default_rate_hz: ClassVar[float] = 100.0

    class Params(DriverParams):
        """Board-file params (see the module docstring for the signal chain)."""

        #: part name, ``LCB-100B`` or ``ACS773LCB-100B`` (a key of ``VARIANTS``)
        variant: str = "LCB-100B"
        #: override the variant's rated range (A), sensitivity at 5 V (mV/A), zero point
        range_a: float | None = Field(None, gt=0)
        sens_mv_per_a: float | None = Field(None, gt=0)
        zero_frac: float | None = Field(None, ge=0, lt=1)
        #: sensor supply (V)
        vcc_v: float = Field(5.0, gt=0)
        #: V_pin / V_out of the divider in front of the ADC
        divider_ratio: float = Field(1.0 / 3.0, gt=0, le=1)
        #: raw conversions averaged per poll
        oversample: int = Field(4, ge=1)
        #: sensor output voltage error subtracted before the conversion (V)
        zero_offset_v: float = 0.0
        #: a reading this close to an ADC rail (counts) is a wiring fault
        rail_margin_counts: int = Field(2, ge=0)
        #: outputs beyond the part's swing mean a short to a rail (UNVERIFIED swing limits)
        out_min_frac: float = Field(0.02, ge=0, le=1)
        out_max_frac: float = Field(0.98, ge=0, le=1)
        #: identical oversampled sums in a row that mark the output stuck (0 = off)
        stuck_after: int = Field(100, ge=0)
        #: a zero calibration that finds more than this (A) is refused (current, or a fault)
        max_zero_offset_a: float = Field(3.0, gt=0)

        @field_validator("variant")
        @classmethod
        def _known_variant(cls, v: str) -> str:
            key = v.upper().removeprefix("ACS773")
            if key not in VARIANTS:
                raise ValueError(f"variant {key!r} not in {sorted(VARIANTS)}")
            return key

    def __init__(self, name: str, handle: Any,
                 params: Acs773.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: Acs773.Params = self.p
        base = VARIANTS[p.variant]
        self.variant = Acs773Variant(
            base.part, base.range_a if p.range_a is None else p.range_a,
            base.sens_mv_per_a if p.sens_mv_per_a is None else p.sens_mv_per_a,
            base.zero_frac if p.zero_frac is None else p.zero_frac,
            base.bidirectional, base.verified)
        self.vcc_v = p.vcc_v
        self.divider_ratio = p.divider_ratio
        self.oversample = p.oversample
        self.zero_offset_v = p.zero_offset_v
        self.rail_margin_counts = p.rail_margin_counts
        self.out_min_frac = p.out_min_frac
        self.out_max_frac = p.out_max_frac
        self.stuck_after = p.stuck_after
        self.max_zero_offset_a = p.max_zero_offset_a
        self.bits = int(handle.bits)
        self.volts_per_count = float(handle.volts_per_count)
        self.full_counts = (1 << self.bits) - 1
        self._cal_n = 0
        self._cal_left = 0
        self._cal_sum = 0.0
        self.calibration_error: str | None = None
        self._last_raw_sum: int | None = None
        self._same_count = 0

    # configuration ----------------------------------------------------------------------
    def set_supply(self, vcc_v: float) -> None:
        """Measured sensor supply: the zero point and sensitivity follow it (ratiometric)."""
        self.vcc_v = float(vcc_v)

    def _probe(self) -> None:
        full_scale_v = self.full_counts * self.volts_per_count
        top = self.vcc_v * self.divider_ratio
        if top > full_scale_v * 1.001:
            raise DriverError(
                f"{self.name}: VCC {self.vcc_v} V x divider {self.divider_ratio:.3f} = {top:.3f} V "
                f"exceeds the ADC full scale {full_scale_v:.3f} V (an overvoltage on the pin)")
        self._read_output()  # rail and swing checks

    def _configure(self) -> None:
        self._last_raw_sum = None
        self._same_count = 0

    def _config_ok(self) -> bool:
        self._read_output()
        return True

    # measuring --------------------------------------------------------------------------
    def _read_counts(self) -> int:
        """Sum of ``oversample`` conversions; a conversion at an ADC rail is an error."""
        total = 0
        for _ in range(self.oversample):
            raw = int(self.handle.read_raw())
            if raw <= self.rail_margin_counts or raw >= self.full_counts - self.rail_margin_counts:
                raise ImplausibleReadingError(
                    f"{self.name}: ADC reads {raw} of {self.full_counts}, at the rail "
                    "(sensor unpowered, open wire or short)")
            total += raw
        return total

    def counts_to_current(self, mean_counts: float) -> tuple[float, float]:
        """(current in A, sensor output in V) for a mean raw reading."""
        v_out = mean_counts * self.volts_per_count / self.divider_ratio
        return current_from_output(self.variant, self.vcc_v, v_out, self.zero_offset_v), v_out

    def _read_output(self) -> tuple[int, float, float, float]:
        """(raw sum, mean counts, current A, output V) with the rail and swing checks."""
        total = self._read_counts()
        mean = total / self.oversample
        current, v_out = self.counts_to_current(mean)
        if not self.out_min_frac * self.vcc_v <= v_out <= self.out_max_frac * self.vcc_v:
            raise ImplausibleReadingError(
                f"{self.name}: output {v_out:.3f} V outside the sensor's swing "
                f"({self.out_min_frac:.0%}..{self.out_max_frac:.0%} of VCC): short to a rail?")
        return total, mean, current, v_out

    def _collect(self, t_ns: int) -> Acs773Sample:
        total, mean, current, v_out = self._read_output()
        self._check_stuck(total)
        if self._cal_left > 0:
            self._cal_sum += v_out
            self._cal_left -= 1
            if self._cal_left == 0:
                self._finish_calibration()
        lo = -self.variant.range_a if self.variant.bidirectional else 0.0
        saturated = not lo <= current <= self.variant.range_a
        return Acs773Sample(t_ns=t_ns, current_a=current, output_v=v_out, raw=mean,
                            saturated=saturated)

    def _check_stuck(self, total: int) -> None:
        if self.stuck_after <= 0:
            return
        if total == self._last_raw_sum:
            self._same_count += 1
        else:
            self._same_count = 0
        self._last_raw_sum = total
        self.health.stuck = self._same_count + 1 >= self.stuck_after

    # zero calibration ---------------------------------------------------------------------
    def calibrate_zero(self, n_samples: int = 64) -> None:
        """Average the next ``n_samples`` polls as the 0 A output (call only at rest)."""
        if n_samples < 1:
            raise ValueError("n_samples must be >= 1")
        self._cal_n = self._cal_left = int(n_samples)
        self._cal_sum = 0.0
        self.calibration_error = None

    @property
    def calibrating(self) -> bool:
        return self._cal_left > 0

    def _finish_calibration(self) -> None:
        mean_v = self._cal_sum / self._cal_n
        offset_v = mean_v - zero_output_v(self.variant, self.vcc_v)
        offset_a = offset_v / sensitivity_v_per_a(self.variant, self.vcc_v)
        if abs(offset_a) > self.max_zero_offset_a:
            self.calibration_error = (
                f"zero offset {offset_a:+.2f} A exceeds {self.max_zero_offset_a} A: not at rest?")
            return
        self.zero_offset_v = offset_v

    def resolution(self, quantity: str) -> float:
        if quantity == "current_a":
            # one ADC count at the pin, referred to the primary current
            return self.volts_per_count / self.divider_ratio / sensitivity_v_per_a(
                self.variant, self.vcc_v)
        raise KeyError(quantity)
