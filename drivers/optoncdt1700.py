"""Micro-Epsilon optoNCDT 1700 (ILD1700-50) laser triangulation sensor, RS422 binary stream.

Facts: the Micro-Epsilon optoNCDT 1700 operating manual ([ILD-MAN pNN], NN the page; mirror
at easymanua.ls/micro-epsilon/ild1700-2/manual?p=NN).

- RS422 8N1, 115.2 kBaud factory default; up to 2.5 kHz measuring rate [ILD-MAN p60, p56]. The
  sensor streams continuously; this driver only listens (it never writes to the port).
- Binary output: 2 bytes per value, 14-bit value [ILD-MAN p60, p61]. The MSB of each byte is a
  flag: H = ``1 D13..D7``, L = ``0 D6..D0``; value = ((H & 0x7F) << 7) | (L & 0x7F). 2099 is sent
  as 0x90 0x33 [ILD-MAN p61].
- Resynchronisation uses the flag bit: an L byte without a preceding H byte, or two H bytes in a
  row, means a byte was lost or had its flag bit corrupted; the orphan is dropped and counted in
  ``stats.resyncs``. A corrupted *data* bit cannot be detected (the frame has no checksum).
- Digital -> mm [ILD-MAN p58]: x = (digital * 1.02/16368 - 0.01) * MR, MR = ``measuring_range_mm``
  (50 for the ILD1700-50), x measured from the start of the measuring range (SMR). Valid values
  are 0..16368 (-1 % .. +101 % of MR).
- Values 16370..16383 are error codes [ILD-MAN p58] (16370 no object, 16372 too close, 16374 too
  far, 16376 cannot be evaluated, 16378 external laser off, 16380 trigger too fast). They become
  the typed ``status`` of a sample whose ``distance_mm`` is NaN, never a distance. 16369 and the
  unlisted codes are ``INVALID``.

Poll: read everything available, parse, count frames/resyncs/error codes, and return the latest
value (``report = "latest"``) or the mean of the valid values since the last poll (``"mean"``).
The stamp is the poll time minus the wire time of the last frame (20 bit times); the measuring
delay inside the sensor is not known here (UNVERIFIED) and not subtracted.

What "probe" means: the sensor has no identity we can query without its command protocol, so the
probe reads the stream and requires at least one complete binary frame: no bytes at all -> the
sensor is missing (``SensorSilentError``); bytes that never form a frame (e.g. the sensor was left
in ASCII mode [ILD-MAN p61], or the baud rate is wrong) -> ``WrongStreamError``.

Faults: no bytes for ``timeout_ns`` (20 ms) -> one counted error for the silence, every later
silent poll stale; no bytes for ``lost_timeout_ns`` (1 s) -> the sensor is reported missing and
re-probed by ``check_config`` until it streams again. A gap of at least
``restart_gap_ns`` followed by a resumed stream is reported by ``check_config`` as a silent reset
(the sensor rebooted, e.g. a power glitch; a cable dropout looks the same), counted in
``health.resets`` and the parser re-initialised. Stuck: ``stuck_after_frames`` identical valid
values in a row -> ``health.stuck`` (the ILD1700-50's noise at 2.5 kHz is about one LSB, 3 um,
UNVERIFIED, so a live sensor changes its value; 0 disables). Four of these run on the front
module: every bit of state is per instance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, ClassVar, Literal

from pydantic import Field

from chips.optoncdt1700 import (
    BITS_PER_BYTE,
    DIGITAL_MAX_VALID,
    ERROR_CODES,
    FACTORY_BAUD,
    FACTORY_RATE_HZ,
    SPAN_FRACTION,
    START_FRACTION,
)
from drivers.base import Driver, DriverError, DriverParams, Sample

# the decoder's own scaling (module globals the mutation test flips) [ILD-MAN p58]
SCALE = SPAN_FRACTION / DIGITAL_MAX_VALID  # 1.02 / 16368 of MR per digit
START = START_FRACTION  # -0.01 of MR at digital 0


class Ild1700Status(IntEnum):
    OK = 0
    NO_OBJECT = ERROR_CODES["NO_OBJECT"]
    TOO_CLOSE = ERROR_CODES["TOO_CLOSE"]
    TOO_FAR = ERROR_CODES["TOO_FAR"]
    NOT_EVALUABLE = ERROR_CODES["NOT_EVALUABLE"]
    LASER_OFF = ERROR_CODES["LASER_OFF"]
    TRIGGER_TOO_FAST = ERROR_CODES["TRIGGER_TOO_FAST"]
    INVALID = 1  # 16369 or an unlisted code >= 16370


class SensorSilentError(DriverError):
    """No bytes from the sensor at all."""


class WrongStreamError(DriverError):
    """Bytes arrive but never form the binary frame (ASCII mode, wrong baud rate, other device)."""


def digital_to_mm(digital: int, measuring_range_mm: float) -> float:
    """x = (digital * 1.02/16368 - 0.01) * MR, from SMR [ILD-MAN p58]."""
    return (digital * SCALE + START) * measuring_range_mm


def status_of(digital: int) -> Ild1700Status:
    if digital <= DIGITAL_MAX_VALID:
        return Ild1700Status.OK
    try:
        return Ild1700Status(digital)
    except ValueError:
        return Ild1700Status.INVALID


@dataclass
class Ild1700Stats:
    bytes: int = 0
    frames: int = 0
    resyncs: int = 0
    error_codes: dict[str, int] = field(default_factory=dict)
    restarts: int = 0


class FrameParser:
    """Byte-stream to 14-bit values, resynchronising on the flag bit [ILD-MAN p61]."""

    def __init__(self, stats: Ild1700Stats) -> None:
        self.stats = stats
        self._high: int | None = None
        self._aligned = False  # the first orphan after (re)start is not a resync

    def reset(self) -> None:
        self._high = None
        self._aligned = False

    def feed(self, data: bytes) -> list[int]:
        n = len(data)
        if (self._high is None and n and not n & 1 and min(data[0::2]) >= 0x80
                and max(data[1::2]) < 0x80):
            # every frame whole and in order (the normal stream): H, L, H, L, ... gives
            # exactly what the byte loop below gives, with no resync to count
            out = [((h & 0x7F) << 7) | lo for h, lo in zip(data[0::2], data[1::2], strict=True)]
            self._aligned = True
            stats = self.stats
            stats.bytes += n
            stats.frames += len(out)
            return out
        out = []
        high = self._high
        aligned = self._aligned
        resyncs = 0
        for b in data:
            if b & 0x80:
                if high is not None:
                    resyncs += 1  # H after H: the L byte was lost
                high = b
            elif high is None:
                if aligned:
                    resyncs += 1  # L without H: the H byte was lost
            else:
                out.append(((high & 0x7F) << 7) | b)
                high = None
                aligned = True
        self._high = high
        self._aligned = aligned
        stats = self.stats
        stats.bytes += len(data)
        stats.resyncs += resyncs
        stats.frames += len(out)
        return out


@dataclass(frozen=True, slots=True)
class Ild1700Sample(Sample):
    """``t_ns`` is the poll time minus the wire time of the latest frame."""

    distance_mm: float  # from SMR; NaN when status is not OK
    status: Ild1700Status
    digital: int  # the raw 14-bit value of the latest frame
    n_values: int  # frames received since the last sample

    @property
    def valid(self) -> bool:
        return self.status is Ild1700Status.OK


class OptoNcdt1700(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("microepsilon,ild1700",)
    #: 100 Hz: brake-pad travel feedback; each poll drains ~25 values of the 2.5 kHz stream
    startup_ns: ClassVar[int] = 250_000_000  # the sensor boots ~200 ms before streaming
    default_rate_hz: ClassVar[float] = 100.0

    class Params(DriverParams):
        """Board-file params: the sensor's range and output rate, what a sample reports,
        and the stream timeouts."""

        #: the sensor's measuring range (mm; the 0..16368 digital span covers it)
        measuring_range_mm: float = Field(50.0, gt=0)
        #: values per second the sensor is set to stream
        output_rate_hz: float = Field(FACTORY_RATE_HZ, gt=0)
        #: a sample holds the latest value of the poll's frames, or their mean
        report: Literal["latest", "mean"] = "latest"
        #: the line's baud rate when the handle does not state one
        baudrate: int = Field(FACTORY_BAUD, gt=0)
        #: no bytes this long is one counted error, later silent polls stale (ns)
        timeout_ns: int = Field(20_000_000, gt=0)
        #: a gap this long in the stream marks a sensor restart (ns)
        restart_gap_ns: int = Field(50_000_000, gt=0)
        #: silence after which the sensor is reported lost (ns)
        lost_timeout_ns: int = Field(1_000_000_000, gt=0)
        #: identical valid frames in a row that mark the output stuck (0 = off)
        stuck_after_frames: int = Field(250, ge=0)

    def __init__(self, name: str, handle: Any,
                 params: OptoNcdt1700.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: OptoNcdt1700.Params = self.p
        self.measuring_range_mm = p.measuring_range_mm
        self.output_rate_hz = p.output_rate_hz
        self.report = p.report
        baud = int(getattr(handle, "baudrate", p.baudrate))
        self.baudrate = baud
        max_rate = baud / BITS_PER_BYTE / 2
        if self.output_rate_hz > max_rate:
            raise DriverError(f"{name}: {self.output_rate_hz} values/s do not fit {baud} baud "
                              f"(at most {max_rate:.0f}/s with 2-byte frames)")
        self.frame_wire_ns = int(2 * BITS_PER_BYTE * 1e9 / baud)
        self.timeout_ns = p.timeout_ns
        self.restart_gap_ns = p.restart_gap_ns
        self.lost_timeout_ns = p.lost_timeout_ns
        self.stuck_after_frames = p.stuck_after_frames
        self.stats = Ild1700Stats()
        self.parser = FrameParser(self.stats)
        self._last_data_ns: int | None = None
        self._silence_reported = False
        self._restart_seen = False
        self._last_valid: int | None = None
        self._same = 0

    # bring-up ---------------------------------------------------------------------------
    def _probe(self) -> None:
        data = self.handle.read_available()
        if not data:
            raise SensorSilentError(f"{self.name}: no bytes on {self.handle.name}")
        self.parser.reset()
        if not self.parser.feed(data):
            raise WrongStreamError(
                f"{self.name}: {len(data)} bytes but no binary frame (ASCII mode or wrong baud?)")

    def _configure(self) -> None:
        # the parser keeps its alignment: the probe (or the resumed stream) has just set it
        self._last_data_ns = None
        self._silence_reported = False
        self._restart_seen = False
        self._last_valid = None
        self._same = 0
        self.health.stuck = False

    def _config_ok(self) -> bool:
        if self._restart_seen:
            self.stats.restarts += 1
            return False
        return True

    # streaming --------------------------------------------------------------------------
    def _collect(self, t_ns: int) -> Ild1700Sample | None:
        data = self.handle.read_available()
        if not data:
            if self._last_data_ns is None:
                self._last_data_ns = t_ns
                return None
            silent_ns = t_ns - self._last_data_ns
            if silent_ns > self.lost_timeout_ns:
                self.health.present = False  # re-probed at the check_config rate
                raise SensorSilentError(f"{self.name}: no data for {silent_ns / 1e6:.0f} ms")
            if silent_ns > self.timeout_ns:
                if not self._silence_reported:
                    self._silence_reported = True
                    raise SensorSilentError(f"{self.name}: no data for {silent_ns / 1e6:.0f} ms")
                self.health.stale += 1
            return None
        self._silence_reported = False
        if self._last_data_ns is not None and t_ns - self._last_data_ns >= self.restart_gap_ns:
            self._restart_seen = True
            self.parser.reset()  # a restart cuts the frame in flight
        self._last_data_ns = t_ns
        values = self.parser.feed(data)
        if not values:
            return None
        if max(values) <= DIGITAL_MAX_VALID:
            valid = values  # all OK (the normal case)
        else:
            valid = []
            for v in values:
                if v <= DIGITAL_MAX_VALID:  # status_of(v) is OK
                    valid.append(v)
                else:
                    st = status_of(v)
                    self.stats.error_codes[st.name] = self.stats.error_codes.get(st.name, 0) + 1
        if valid and self.stuck_after_frames > 0:
            # ``_track_stuck`` over the valid values: the run of equal values at the end,
            # continued from the previous poll when every value equals the last one seen
            n = len(valid)
            j = n - 1
            while j > 0 and valid[j - 1] == valid[j]:
                j -= 1
            same = self._same + n if j == 0 and valid[0] == self._last_valid else n - 1 - j
            self._same, self._last_valid = same, valid[-1]
            self.health.stuck = same + 1 >= self.stuck_after_frames
        latest = values[-1]
        status = status_of(latest)
        if self.report == "mean" and valid:
            distance = digital_to_mm(0, self.measuring_range_mm) + (
                sum(valid) / len(valid)) * SCALE * self.measuring_range_mm
            status = Ild1700Status.OK
        elif status is Ild1700Status.OK:
            distance = digital_to_mm(latest, self.measuring_range_mm)
        else:
            distance = math.nan
        return Ild1700Sample(t_ns=t_ns - self.frame_wire_ns, distance_mm=distance, status=status,
                             digital=latest, n_values=len(values))

    def _track_stuck(self, v: int) -> None:
        if self.stuck_after_frames <= 0:
            return
        self._same = self._same + 1 if v == self._last_valid else 0
        self._last_valid = v
        self.health.stuck = self._same + 1 >= self.stuck_after_frames

    def resolution(self, quantity: str) -> float:
        if quantity == "distance_mm":
            return SCALE * self.measuring_range_mm  # one digital step, 3.1 um at MR = 50 mm
        raise KeyError(quantity)
