"""Honeywell TruStability HSC (and SSC) digital pressure sensor, over I2C or SPI.

Sources: the Linux driver ``drivers/iio/pressure/hsc030pa.c`` [LNX-hsc], its device-tree
binding ``Documentation/devicetree/bindings/iio/pressure/honeywell,hsc030pa.yaml``
[LNX-hsc-dt] and Honeywell's technical note "I2C Communications with Honeywell Digital Output
Pressure Sensors" [HON-I2C-TN].

The part has no registers and takes no commands: a reading is a plain read of 2, 3 or 4
bytes [HON-I2C-TN]. On I2C that is a read message; on SPI, 4 bytes are clocked out and MOSI is
ignored (zeros are sent). The bus choice lives in ``FrameReader`` alone, which takes the
handle the board file gave and reads n bytes (``I2cDevice.read(n)`` or
``SpiDevice.transfer(bytes(n))``); the driver logic never branches on the bus. On SPI the
reader keeps the clock at or below 800 kHz [LNX-hsc-dt] by lowering ``speed_hz``.

Frame (big-endian) [HON-I2C-TN], [LNX-hsc]: byte 1 = S1 S0 B13..B8, byte 2 = B7..B0, byte 3 =
T10..T3, byte 4 = T2 T1 T0 and 5 don't-care bits. Status S1:S0:

* 00 normal, valid data: a sample.
* 10 stale (already read since the last conversion): not ready, retried at the next poll
  and counted in ``not_ready_polls``. It is not an error.
* 11 diagnostic condition: a device fault (``DriverError``, counted in ``health.errors``).
* 01 command mode ("factory programming" in Linux): the part should never be in it in
  service. It is treated as a device fault too.

Pressure: P = (counts - Omin) * (Pmax - Pmin) / (Omax - Omin) + Pmin, with Omin/Omax from the
transfer function (``transfer_function`` "A" 10-90 %, "B" 5-95 %, "C" 5-85 %, "F" 4-94 % of
2^14, table ``TRANSFER_FUNCTIONS``) and the range from ``pmin_pa``/``pmax_pa`` or a part-number
triplet in ``range`` (default "030PA" = 0..206843 Pa) [LNX-hsc]. Omax for A is 14746 as in
Linux (90 % of 16384 is 14745.6; some Honeywell text says 14745, UNVERIFIED).

Temperature (``read_temperature``, default True, 4-byte frames): T = counts11 * 200 / 2047 - 50
degC [LNX-hsc]. With ``read_temperature = False`` the driver reads 2 bytes and
``temperature_c`` is None.

Probe (no ID register): read one frame and check it is plausible. Status must be 00 or 10
(an all-ones bus, or a part in diagnostic or command mode, fails), and the bridge counts
must lie within the transfer function's output window widened by ``probe_margin_counts``
(default 328, 2 % of 2^14, so that a pressure slightly outside the range still probes). A
bus stuck low (counts 0) fails. A failure raises ``WrongDeviceError``.

Config re-check: the part has no configuration to lose, so ``check_config`` has nothing to
compare. A reset during operation only costs a few stale frames while the part restarts.

Stuck value: a bridge that stops changing cannot be told from a steady pressure by itself.
Off by default (``stuck_after = 0``). A board that knows its part's noise spans several
counts can set ``stuck_after = N``: N identical bridge counts in a row set ``health.stuck``.

Poll rate: ``default_rate_hz = 100``. That is fast enough for tube pressure alarms and well
under the part's update rate (about 1 kHz for the fast parts, UNVERIFIED per part), so each
poll sees a fresh conversion.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from pydantic import Field, field_validator, model_validator

from chips.honeywell_hsc import (
    BRIDGE_BITS,
    BRIDGE_MASK,
    RANGES,
    SPI_MAX_HZ,
    STATUS_NAMES,
    STATUS_NORMAL,
    STATUS_SHIFT,
    STATUS_STALE,
    TEMP_COUNTS_MAX,
    TEMP_SHIFT,
    TRANSFER_FUNCTION_LIMITS,
)
from chips.honeywell_hsc import TEMP_MIN_C as _CHIP_TEMP_MIN_C
from chips.honeywell_hsc import TEMP_SPAN_C as _CHIP_TEMP_SPAN_C
from drivers.base import Driver, DriverError, DriverParams, Sample
from hal.errors import WrongDeviceError
from hal.i2c import I2cDevice

#: transfer function -> (Omin, Omax) output counts, the decoder's own (the mutation test
#: flips them): the limits of [LNX-hsc] rounded to counts as Linux does (A: 1638, 14746)
TRANSFER_FUNCTIONS: dict[str, tuple[int, int]] = {
    k: (round(lo * (1 << BRIDGE_BITS)), round(hi * (1 << BRIDGE_BITS)))
    for k, (lo, hi) in TRANSFER_FUNCTION_LIMITS.items()
}
TEMP_MIN_C = _CHIP_TEMP_MIN_C
TEMP_SPAN_C = _CHIP_TEMP_SPAN_C


class FrameReader:
    """Reads n bytes from the sensor whatever the bus: the only place the bus is chosen.

    I2C: one read message (``I2cDevice.read``). SPI: ``transfer(bytes(n))``, clocking out
    zeros on MOSI, which the part ignores [LNX-hsc-dt]; the clock is capped at 800 kHz.
    """

    def __init__(self, handle: Any) -> None:
        self.handle = handle
        if isinstance(handle, I2cDevice):
            self._read = handle.read
        elif hasattr(handle, "transfer"):
            if getattr(handle, "speed_hz", 0) > SPI_MAX_HZ:
                handle.speed_hz = SPI_MAX_HZ
            self._read = lambda n: handle.transfer(bytes(n))
        else:
            raise TypeError(f"no HSC frame reader for {type(handle).__name__}")

    def read(self, length: int) -> bytes:
        data = bytes(self._read(length))
        if len(data) != length:
            raise DriverError(f"short read: {len(data)} of {length} bytes")
        return data


@dataclass(frozen=True, slots=True)
class HscFrame:
    status: int
    bridge_counts: int
    temperature_counts: int | None


def parse_frame(raw: bytes) -> HscFrame:
    """2..4 bytes as read -> status, 14-bit bridge counts, 11-bit temperature counts [LNX-hsc]."""
    if len(raw) < 2:
        raise ValueError("an HSC frame has at least 2 bytes")
    status = raw[0] >> STATUS_SHIFT
    bridge = ((raw[0] << 8) | raw[1]) & BRIDGE_MASK
    temp: int | None = None
    if len(raw) >= 4:
        temp = ((raw[2] << 8) | raw[3]) >> TEMP_SHIFT  # T10..T0 in bits 15:5
    return HscFrame(status, bridge, temp)


def counts_to_pressure(counts: int, omin: int, omax: int, pmin: float, pmax: float) -> float:
    """Transfer function [LNX-hsc]: output counts -> pressure in the units of pmin/pmax."""
    return (counts - omin) * (pmax - pmin) / (omax - omin) + pmin


def counts_to_temperature(counts11: int) -> float:
    """11-bit temperature counts -> degC [LNX-hsc]."""
    return counts11 * TEMP_SPAN_C / TEMP_COUNTS_MAX + TEMP_MIN_C


@dataclass(frozen=True, slots=True)
class HscSample(Sample):
    pressure_pa: float
    temperature_c: float | None


class HoneywellHsc(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("honeywell,hsc",)
    startup_ns: ClassVar[int] = 5_000_000  # power-on to first valid data, ~3 ms
    #: tube pressure alarms; well under the part's ~1 kHz update rate
    default_rate_hz: ClassVar[float] = 100.0

    class Params(DriverParams):
        """Board-file params: the part's transfer function and pressure range."""

        #: calibration letter of the part number (a key of ``TRANSFER_FUNCTIONS``)
        transfer_function: str = "A"
        #: pressure range code of the part number (a key of ``RANGES``), unless
        #: ``pmin_pa`` and ``pmax_pa`` give the range
        range: str = "030PA"
        pmin_pa: float | None = None
        pmax_pa: float | None = None
        #: read the 4-byte frame with the temperature (else the 2-byte one)
        read_temperature: bool = True
        #: bridge counts a probe reading may lie outside the output span
        probe_margin_counts: int = Field(328, ge=0)
        #: identical bridge counts in a row that mark the output stuck (0 = off)
        stuck_after: int = Field(0, ge=0)

        @field_validator("transfer_function")
        @classmethod
        def _known_transfer_function(cls, v: str) -> str:
            if v.upper() not in TRANSFER_FUNCTIONS:
                raise ValueError(f"transfer_function {v.upper()!r} not in "
                                 f"{sorted(TRANSFER_FUNCTIONS)}")
            return v.upper()

        @model_validator(mode="after")
        def _range_known(self) -> HoneywellHsc.Params:
            if self.range.upper() not in RANGES and (self.pmin_pa is None or self.pmax_pa is None):
                raise ValueError(f"range {self.range.upper()!r} unknown; give pmin_pa and pmax_pa")
            lo, hi = self.span_pa()
            if hi <= lo:
                raise ValueError("pmax_pa must exceed pmin_pa")
            return self

        def span_pa(self) -> tuple[float, float]:
            """(pmin, pmax) in Pa: the params' own, else the range code's."""
            pmin, pmax = RANGES.get(self.range.upper(), (0.0, 0.0))
            return (pmin if self.pmin_pa is None else self.pmin_pa,
                    pmax if self.pmax_pa is None else self.pmax_pa)

    def __init__(self, name: str, handle: Any,
                 params: HoneywellHsc.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: HoneywellHsc.Params = self.p
        self.transfer_function = p.transfer_function
        self.omin, self.omax = TRANSFER_FUNCTIONS[self.transfer_function]
        self.pmin_pa, self.pmax_pa = p.span_pa()
        self.read_temperature = p.read_temperature
        self.frame_len = 4 if self.read_temperature else 2
        self.probe_margin = p.probe_margin_counts
        self.stuck_after = p.stuck_after
        self.reader = FrameReader(handle)
        self.not_ready_polls = 0
        self.last_frame: HscFrame | None = None
        self._last_counts: int | None = None
        self._same_counts = 0

    # identity -------------------------------------------------------------------------------
    def _probe(self) -> None:
        frame = parse_frame(self.reader.read(self.frame_len))
        if frame.status not in (STATUS_NORMAL, STATUS_STALE):
            raise WrongDeviceError(self.name, "status bits", STATUS_NORMAL, frame.status)
        lo, hi = self.omin - self.probe_margin, self.omax + self.probe_margin
        if not lo <= frame.bridge_counts <= hi:
            expect = self.omin if frame.bridge_counts < lo else self.omax
            raise WrongDeviceError(self.name, "bridge counts", expect, frame.bridge_counts)

    def _configure(self) -> None:
        """Nothing to configure: the part takes no commands in normal mode [HON-I2C-TN]."""

    # measure ----------------------------------------------------------------------------------
    def _collect(self, t_ns: int) -> HscSample | None:
        frame = parse_frame(self.reader.read(self.frame_len))
        self.last_frame = frame
        if frame.status == STATUS_STALE:
            self.not_ready_polls += 1
            return None
        if frame.status != STATUS_NORMAL:
            raise DriverError(f"{self.name}: status {frame.status:02b} "
                              f"({STATUS_NAMES[frame.status]})")
        self._track_stuck(frame.bridge_counts)
        pressure = counts_to_pressure(frame.bridge_counts, self.omin, self.omax,
                                      self.pmin_pa, self.pmax_pa)
        temp = (counts_to_temperature(frame.temperature_counts)
                if frame.temperature_counts is not None else None)
        return HscSample(t_ns=t_ns, pressure_pa=pressure, temperature_c=temp)

    def _track_stuck(self, counts: int) -> None:
        if self.stuck_after <= 0:
            return
        if counts == self._last_counts:
            self._same_counts += 1
        else:
            self._same_counts = 1
            self._last_counts = counts
        self.health.stuck = self._same_counts >= self.stuck_after

    def resolution(self, quantity: str) -> float:
        if quantity == "pressure_pa":
            return (self.pmax_pa - self.pmin_pa) / (self.omax - self.omin)
        if quantity == "temperature_c":
            return TEMP_SPAN_C / TEMP_COUNTS_MAX
        raise KeyError(quantity)
