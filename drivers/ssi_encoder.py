"""Absolute optical encoder with an SSI interface, read as an SPI transfer.

Sources: [POSITAL-SSI] POSITAL's SSI interface page (posital.com, Absolute Encoders >
Technology > Interfaces > SSI); [NI-SSI] NI knowledge article kA00Z0000019MgLSAU
(knowledge.ni.com); [CALT-SSI] caltsensor.com/ssi-absolute-encoders/.

SSI on an SPI controller, bit alignment (this is exactly what the model produces):
- Clock and data idle high. The first falling clock edge latches the position; the MSB appears
  after the first rising edge, then one bit per rising edge; n bits need n + 1 clocks; after the
  LSB the data line goes low until the monoflop time t_m expires [POSITAL-SSI], [NI-SSI],
  [CALT-SSI].
- The controller runs SPI mode 2 (CPOL = 1: clock idles high; CPHA = 0: sample on the leading,
  falling, edge). The bit sampled on the first falling edge is therefore the idle-high line: a
  leading 1 that carries no data. Received bit 0 = 1 (start), bits 1..n = the word MSB first,
  bit n+1 = 0 (monoflop low), and the rest of the last byte 0. One transfer clocks
  ceil((n + 2) / 8) bytes, MSB first. With ``double_transmission`` the encoder repeats the word
  straight after the LSB (2n + 1 clocks, [POSITAL-SSI]) and the two copies must agree.
- The word is [multi-turn bits | single-turn bits | error bit (optional) | parity bit (optional)];
  the position field (multi-turn and single-turn together) is Gray or binary coded (``code``);
  the parity bit (``parity`` even/odd/none) covers every word bit before it; the error bit
  (``error_bit``, active high unless ``error_active_high`` is False) is the optional trailing
  error / power-fail flag some encoders send [KEB COMBIVERT F6 manual p247]. This
  layout and the bit polarities are vendor specific (UNVERIFIED): they are params.
- Gray -> binary is the prefix XOR b = g ^ (g >> 1) ^ (g >> 2) ... (standard Gray code).
- The interface facts (frame layout, word layout, defaults) are in ``chips/ssi_encoder.py``;
  this driver decodes, the device model encodes on its own.
- Reads must be at least t_m apart (``monoflop_ns``, 25 us per [NI-SSI]): the probe read is
  followed by one idle poll, and polls closer than t_m return None.

Counting: ``counts_per_rev`` (default 2**st_bits) single-turn counts, ``mt_bits`` multi-turn bits.
``total_counts`` is unwrapped across polls modulo counts_per_rev * 2**mt_bits: each reading is
placed nearest to the count predicted from the last speed estimate, so it stays right at any speed
as long as the speed changes by less than half a revolution per poll interval (for a single-turn
encoder without that aid it would need less than half a revolution per poll).

Frame checks, each a counted error with the sample stale: start bit not 1 or monoflop bit not 0
(``FrameError``), parity or double-transmission mismatch (``CrcError``), error bit set
(``EncoderFaultError``), a single-turn value >= counts_per_rev (``FrameError``).

What "probe" means: SSI has no identity. The probe clocks one frame and requires the frame checks
to pass; a data line that stays high for the whole frame (RS-422 receiver fail-safe with nothing
connected) raises ``EncoderMissingError``. A stuck encoder (same frame every read) cannot be told
from a standstill; a silent reset has no configuration to lose (``check_config`` is a no-op).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from pydantic import Field, model_validator

from chips.ssi_encoder import (
    MONOFLOP_BITS,
    MONOFLOP_NS,
    SPI_MODE,
    START_BITS,
    SsiWordLayout,
)
from drivers.base import Driver, DriverError, DriverParams, Sample
from hal.errors import CrcError


class FrameError(DriverError):
    """The SSI frame is not framed as expected (start / monoflop bits, value range)."""


class EncoderMissingError(DriverError):
    """The data line never leaves its idle level: no encoder on the line."""


class EncoderFaultError(DriverError):
    """The encoder's own error bit is set."""


def gray_to_binary(g: int) -> int:
    """Prefix XOR (standard Gray code): b = g ^ (g >> 1) ^ (g >> 2) ..."""
    b = g
    shift = g >> 1
    while shift:
        b ^= shift
        shift >>= 1
    return b


def parity_bit(bits: int, even: bool = True) -> int:
    """The bit that makes the count of ones even (or odd)."""
    ones = bin(bits).count("1") & 1
    return ones if even else ones ^ 1


@dataclass(frozen=True, slots=True)
class SsiEncoderSample(Sample):
    """``t_ns`` is the poll time: the position is latched by the transfer's first clock
    edge."""

    angle_rad: float  # single-turn angle, 0 .. 2 pi
    total_counts: int  # unwrapped multi-turn count since power-up / from the multi-turn bits
    revolutions: int  # floor(total_counts / counts_per_rev)
    omega_radps: float  # from the change of total_counts between polls
    raw: int  # the decoded position field (binary)


class SsiEncoder(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("generic,ssi_encoder",)
    #: 200 Hz: position updates for the pose filter; a 25-bit frame at 1 MHz takes ~30 us plus
    #: the monoflop time, so far faster reads are possible if needed
    default_rate_hz: ClassVar[float] = 200.0

    class Params(DriverParams):
        """Board-file params: the vendor-specific word layout and polarities (UNVERIFIED,
        see the module docstring)."""

        #: single-turn bits (position within a revolution)
        st_bits: int = Field(13, ge=1)
        #: multi-turn bits (revolution counter; 0 = single-turn encoder)
        mt_bits: int = Field(0, ge=0)
        #: the word ends with an error bit (after the position, before parity)
        error_bit: bool = False
        #: a parity bit ends the word (none: no parity bit)
        parity: Literal["none", "even", "odd"] = "none"
        #: counts per revolution when not a power of two (default ``1 << st_bits``)
        counts_per_rev: int | None = None
        #: the position field's code
        code: Literal["gray", "binary"] = "gray"
        #: the error bit reads 1 on an error (else 0)
        error_active_high: bool = True
        #: the encoder sends the word twice; the driver compares the copies
        double_transmission: bool = False
        #: check the line is low after the word (monoflop still running)
        check_monoflop_bit: bool = True
        #: the SPI mode the SSI word is clocked in (default 2: CPOL 1, CPHA 0)
        spi_mode: int = Field(SPI_MODE, ge=0, le=3)
        #: the encoder's monoflop time: the gap needed between two reads (ns)
        monoflop_ns: int = Field(MONOFLOP_NS, ge=0)

        @model_validator(mode="after")
        def _counts_fit(self) -> SsiEncoder.Params:
            cpr = self.counts_per_rev
            if cpr is not None and not 2 <= cpr <= 1 << self.st_bits:
                raise ValueError(f"counts_per_rev must fit in {self.st_bits} bits")
            return self

    def __init__(self, name: str, handle: Any,
                 params: SsiEncoder.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: SsiEncoder.Params = self.p
        self.layout = SsiWordLayout(st_bits=p.st_bits, mt_bits=p.mt_bits,
                                    error_bit=p.error_bit, parity=p.parity)
        self.counts_per_rev = (1 << p.st_bits) if p.counts_per_rev is None else p.counts_per_rev
        self.code = p.code
        self.error_active_high = p.error_active_high
        self.double_transmission = p.double_transmission
        self.check_monoflop_bit = p.check_monoflop_bit
        self.spi_mode = p.spi_mode
        self.monoflop_ns = p.monoflop_ns
        n = self.layout.n_bits
        self.frame_bits = START_BITS + n * (2 if self.double_transmission else 1) + (
            MONOFLOP_BITS if self.check_monoflop_bit else 0)
        self.frame_bytes = (self.frame_bits + 7) // 8
        self.modulus = self.counts_per_rev << self.layout.mt_bits
        self.frames = 0
        self._total: int | None = None
        self._total_t_ns: int | None = None
        self._counts_per_ns = 0.0

    # frame decoding ---------------------------------------------------------------------
    def read_frame(self) -> int:
        """One SSI transfer; returns the absolute count (0 .. modulus-1) after every check."""
        rx = self.handle.transfer(bytes(self.frame_bytes))
        bits = int.from_bytes(rx, "big")
        total_bits = 8 * self.frame_bytes
        if bits == (1 << total_bits) - 1:
            raise EncoderMissingError(f"{self.name}: data line high for the whole frame")

        def field(start: int, width: int) -> int:
            return (bits >> (total_bits - start - width)) & ((1 << width) - 1)

        if field(0, 1) != 1:
            detail = ("data line low" if bits == 0
                      else "start bit 0 (read inside the monoflop time?)")
            raise FrameError(f"{self.name}: {detail}")
        n = self.layout.n_bits
        word = field(1, n)
        pos_next = 1 + n
        if self.double_transmission:
            again = field(1 + n, n)
            if again != word:
                raise CrcError(f"{self.name}: double transmission {word:#x} != {again:#x}")
            pos_next += n
        if self.check_monoflop_bit and field(pos_next, 1) != 0:
            raise FrameError(f"{self.name}: no monoflop low after the LSB (bit count wrong?)")
        return self.decode_word(word)

    def decode_word(self, word: int) -> int:
        lay = self.layout
        rest = word
        if lay.parity != "none":
            par = rest & 1
            rest >>= 1
            if parity_bit(rest, even=lay.parity == "even") != par:
                raise CrcError(f"{self.name}: SSI parity error in word {word:#x}")
        if lay.error_bit:
            err = rest & 1
            rest >>= 1
            if bool(err) == self.error_active_high:
                raise EncoderFaultError(f"{self.name}: encoder error bit set")
        pos = gray_to_binary(rest) if self.code == "gray" else rest
        st = pos & ((1 << lay.st_bits) - 1)
        mt = pos >> lay.st_bits
        if st >= self.counts_per_rev:
            raise FrameError(f"{self.name}: single-turn {st} >= {self.counts_per_rev} counts")
        self.frames += 1
        return mt * self.counts_per_rev + st

    # driver ---------------------------------------------------------------------------------
    def _probe(self) -> None:
        self.handle.mode = self.spi_mode
        self._total = None
        count = self.read_frame()
        self._accept(count, None)

    def _configure(self) -> None:
        """Nothing to configure. The cycle starts over, so the first poll waits out the
        probe read's monoflop time."""

    def _accept(self, count: int, t_ns: int | None) -> int:
        if self._total is None or t_ns is None or self._total_t_ns is None:
            total = count if self._total is None else self._nearest(count, self._total)
        else:
            predicted = self._total + self._counts_per_ns * (t_ns - self._total_t_ns)
            total = self._nearest(count, predicted)
            dt = t_ns - self._total_t_ns
            if dt > 0:
                self._counts_per_ns = (total - self._total) / dt
        self._total, self._total_t_ns = total, t_ns
        return total

    def _nearest(self, count: int, predicted: float) -> int:
        m = self.modulus
        return count + m * round((predicted - count) / m)

    # measure / collect: the transfer latches and reads in one go; each transfer, good or
    # bad, starts the encoder's monoflop time, which must pass before the next one
    def _measure(self, t_ns: int) -> int:
        return t_ns + self.monoflop_ns  # the last transfer (the probe's) may be this recent

    def _next_ready(self, t_ns: int) -> int:
        return t_ns + self.monoflop_ns

    def _on_error(self, t_ns: int) -> None:
        self._collect_at(t_ns + self.monoflop_ns)  # the failed transfer clocked it too

    def _collect(self, t_ns: int) -> SsiEncoderSample:
        count = self.read_frame()
        total = self._accept(count, t_ns)
        st = count % self.counts_per_rev
        return SsiEncoderSample(
            t_ns=t_ns, angle_rad=st * 2 * math.pi / self.counts_per_rev, total_counts=total,
            revolutions=total // self.counts_per_rev,
            omega_radps=self._counts_per_ns * 1e9 * 2 * math.pi / self.counts_per_rev,
            raw=count)

    def resolution(self, quantity: str) -> float:
        if quantity == "angle_rad":
            return 2 * math.pi / self.counts_per_rev
        raise KeyError(quantity)
