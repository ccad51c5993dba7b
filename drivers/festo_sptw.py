"""FESTO SPTW pressure transmitter, analog output read through an ADC channel.

Facts: none from a Festo source. **Everything about this part is UNVERIFIED**: no
Festo data sheet was found. What this driver assumes, all of it board-file params:

- output type ``output``: ``"current"`` (4-20 mA, read as the voltage across a shunt of
  ``shunt_ohm`` to ground) or ``"voltage"`` (0-10 V, read through a divider of ``divider_ratio``
  = V_pin / V_out);
- pressure range ``pmin_pa`` .. ``pmax_pa`` (default 0 .. 2 bar, one of the likely SPTW ranges,
  guessed from memory, not from a data sheet); the scaling is the generic linear one of 4-20 mA and
  0-10 V transmitters:
  P = Pmin + (I - 4 mA)/16 mA * span, or P = Pmin + U/10 V * span;
- fault thresholds in the style of NAMUR recommendation NE 43: a loop current below
  ``open_loop_a`` (3.6 mA) is an open loop or a failed transmitter; below ``under_range_a``
  (3.8 mA) or above ``over_range_a`` (20.5 mA) the reading is outside the measuring range; above
  ``failure_high_a`` (21 mA) the loop is shorted or the transmitter signals failure. Each of these
  is a FAULT: a counted error, no pressure published (``last_fault`` names which).
- 0-10 V output has no live zero: an open wire reads 0 V, i.e. Pmin, and cannot be told from a
  real Pmin; only over-range (> ``over_range_v``, 10.5 V) and a shorted output (ADC rail) are
  detectable. The 4-20 mA output is the one to wire when the pressure matters.

Which pressure it measures (gauge vs. absolute, and what the reference port sees) is a wiring
fact the board file documents; the driver publishes the transmitter's pressure as ``pressure_pa``.

What "probe" means here: the part has no identity; the probe takes one reading and applies the
fault thresholds (a missing transmitter is an open loop at 0 mA). A silent reset of the
transmitter is invisible (no configuration): ``check_config`` only repeats that reading. Stuck
output: ``stuck_after`` polls with an identical oversampled raw sum (0 disables).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from pydantic import Field, model_validator

from drivers.base import Driver, DriverError, DriverParams, Sample


class LoopFaultError(DriverError):
    """The transmitter's signal is a fault indication, not a pressure."""

    def __init__(self, device: str, kind: str, detail: str) -> None:
        super().__init__(f"{device}: {kind}: {detail}")
        self.kind = kind


@dataclass(frozen=True, slots=True)
class SptwSample(Sample):
    pressure_pa: float
    signal: float  # loop current in A (current output) or output voltage in V (voltage output)
    raw: float  # mean ADC counts of this poll


class FestoSptw(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("festo,sptw",)
    #: 20 Hz: a housekeeping pressure for leak alarms; the transmitter's response time is not
    #: known (UNVERIFIED) and pressure in the module changes over seconds
    default_rate_hz: ClassVar[float] = 20.0

    class Params(DriverParams):
        """Board-file params, every one UNVERIFIED (see the module docstring)."""

        #: ``current``: 4-20 mA across a shunt; ``voltage``: 0-10 V through a divider
        output: Literal["current", "voltage"] = "current"
        #: the 4-20 mA loop's shunt to ground (ohm)
        shunt_ohm: float = Field(75.0, gt=0)
        #: V_pin / V_out of the 0-10 V output's divider
        divider_ratio: float = Field(0.15, gt=0, le=1)
        #: the transmitter's pressure range (Pa)
        pmin_pa: float = 0.0
        pmax_pa: float = 200_000.0
        #: NE 43 style loop current thresholds (A)
        open_loop_a: float = 3.6e-3
        under_range_a: float = 3.8e-3
        over_range_a: float = 20.5e-3
        failure_high_a: float = 21.0e-3
        #: the 0-10 V output's over-range threshold (V)
        over_range_v: float = 10.5
        #: raw conversions averaged per poll
        oversample: int = Field(4, ge=1)
        #: a reading this close to an ADC rail (counts) is a wiring fault
        rail_margin_counts: int = Field(2, ge=0)
        #: identical oversampled sums in a row that mark the output stuck (0 = off)
        stuck_after: int = Field(100, ge=0)

        @model_validator(mode="after")
        def _range(self) -> FestoSptw.Params:
            if self.pmax_pa <= self.pmin_pa:
                raise ValueError("pmax_pa must exceed pmin_pa")
            return self

    def __init__(self, name: str, handle: Any,
                 params: FestoSptw.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: FestoSptw.Params = self.p
        self.output = p.output
        self.shunt_ohm = p.shunt_ohm
        self.divider_ratio = p.divider_ratio
        self.pmin_pa = p.pmin_pa
        self.pmax_pa = p.pmax_pa
        self.open_loop_a = p.open_loop_a
        self.under_range_a = p.under_range_a
        self.over_range_a = p.over_range_a
        self.failure_high_a = p.failure_high_a
        self.over_range_v = p.over_range_v
        self.oversample = p.oversample
        self.rail_margin_counts = p.rail_margin_counts
        self.stuck_after = p.stuck_after
        self.bits = int(handle.bits)
        self.volts_per_count = float(handle.volts_per_count)
        self.full_counts = (1 << self.bits) - 1
        self.last_fault: str | None = None
        self.faults_seen: dict[str, int] = {}
        self._last_raw_sum: int | None = None
        self._same_count = 0

    # conversions --------------------------------------------------------------------------
    def signal_from_counts(self, mean_counts: float) -> float:
        """Loop current (A) or transmitter output (V) for a mean raw reading."""
        v_pin = mean_counts * self.volts_per_count
        if self.output == "current":
            return v_pin / self.shunt_ohm
        return v_pin / self.divider_ratio

    def pressure_from_signal(self, signal: float) -> float:
        span = self.pmax_pa - self.pmin_pa
        if self.output == "current":
            return self.pmin_pa + (signal - 4e-3) / 16e-3 * span  # generic 4-20 mA scaling
        return self.pmin_pa + signal / 10.0 * span  # generic 0-10 V scaling

    def classify(self, mean_counts: float) -> str | None:
        """The fault a reading indicates, or None for a valid pressure."""
        at_top = mean_counts >= self.full_counts - self.rail_margin_counts
        signal = self.signal_from_counts(mean_counts)
        if self.output == "current":
            if signal < self.open_loop_a:
                return "open_loop"
            if signal < self.under_range_a:
                return "under_range"
            if at_top or signal > self.failure_high_a:
                return "short"
            if signal > self.over_range_a:
                return "over_range"
            return None
        if at_top:
            return "short"
        if signal > self.over_range_v:
            return "over_range"
        return None

    # driver -------------------------------------------------------------------------------
    def _read_signal(self) -> tuple[int, float, float]:
        total = sum(int(self.handle.read_raw()) for _ in range(self.oversample))
        mean = total / self.oversample
        signal = self.signal_from_counts(mean)
        fault = self.classify(mean)
        if fault is not None:
            self.last_fault = fault
            self.faults_seen[fault] = self.faults_seen.get(fault, 0) + 1
            unit = "mA" if self.output == "current" else "V"
            shown = signal * 1e3 if self.output == "current" else signal
            raise LoopFaultError(self.name, fault, f"signal {shown:.3f} {unit}")
        return total, mean, signal

    def _probe(self) -> None:
        full_scale_v = self.full_counts * self.volts_per_count
        top = (self.failure_high_a * self.shunt_ohm if self.output == "current"
               else self.over_range_v * self.divider_ratio)
        if top > full_scale_v:
            raise DriverError(
                f"{self.name}: the fault threshold maps to {top:.3f} V, above the ADC full scale "
                f"{full_scale_v:.3f} V: shunt or divider too large to see a fault")
        self._read_signal()

    def _configure(self) -> None:
        self._last_raw_sum = None
        self._same_count = 0

    def _config_ok(self) -> bool:
        self._read_signal()
        return True

    def _collect(self, t_ns: int) -> SptwSample:
        total, mean, signal = self._read_signal()
        if self.stuck_after > 0:
            self._same_count = self._same_count + 1 if total == self._last_raw_sum else 0
            self._last_raw_sum = total
            self.health.stuck = self._same_count + 1 >= self.stuck_after
        self.last_fault = None
        return SptwSample(t_ns=t_ns, pressure_pa=self.pressure_from_signal(signal), signal=signal,
                          raw=mean)

    def resolution(self, quantity: str) -> float:
        if quantity == "pressure_pa":
            span = self.pmax_pa - self.pmin_pa
            if self.output == "current":
                return self.volts_per_count / self.shunt_ohm / 16e-3 * span
            return self.volts_per_count / self.divider_ratio / 10.0 * span
        raise KeyError(quantity)
