"""NXP LM75A digital temperature sensor and thermal watchdog, over I2C.

Sources: the NXP LM75A datasheet rev 04, 2007 [LM75A-DS], the NXP LM75B datasheet rev 6.1
[LM75B-DS] and the TI LM75B/LM75C datasheet SNIS153B [TI-LM75B]; ``pN`` is a page. The
register facts and the variant table are in ``chips/lm75a.py``; this driver decodes (and
encodes only the limits it writes), the device model encodes on its own.

Registers are selected by a pointer byte whose 2 LSBs name the register [LM75A-DS p6]:
Temp (0, 16-bit, read-only), Conf (1, 8-bit), Thyst (2, 16-bit, POR 0x4B00 = 75 degC), Tos
(3, 16-bit, POR 0x5000 = 80 degC). Words are MSB first. ``RegisterMap`` numbers registers
by byte address, so the map keeps register ``p`` at ``p * POINTER_STRIDE`` and a
``PointerTransport`` divides it back (one pointer value per register, whatever its width).

Formats (variant table ``VARIANTS``, param ``variant``; configurable because TI's LM75B/LM75C
are 9-bit parts [TI-LM75B p11]):

* ``"lm75a"`` (NXP LM75A/LM75B): Temp is 11-bit two's complement in bits 15:5,
  value = signed16 >> 5 * 0.125 degC [LM75A-DS p8], [LM75B-DS p9].
* ``"lm75"`` (legacy 9-bit parts, e.g. TI LM75B/LM75C): bits 15:7,
  value = signed16 >> 7 * 0.5 degC [TI-LM75B p11].

Tos/Thyst are 9-bit two's complement in bits 15:7, 0.5 degC/LSB, on both variants [LM75A-DS p9].

Conf [LM75A-DS p9], [LM75B-DS p9]: B0 SHUTDOWN, B1 OS_COMP_INT (0 comparator, 1 interrupt),
B2 OS_POL (0 active low), B4:B3 fault queue 1/2/4/6 (the coding is TI's [TI-LM75B]; the same
coding on the NXP part is UNVERIFIED), B7:B5 reserved (written 0).

Params: ``tos_c`` (default 80), ``thyst_c`` (75), ``os_mode`` ("comparator" |
"interrupt"), ``os_active_high`` (False), ``fault_queue`` (default 2: one noisy conversion
above Tos does not trip OS, at the cost of one extra conversion period of latency),
``conversion_period_s`` (default 0.1, UNVERIFIED: the LM75A converts about every 100 ms).

The LM75A has no data-ready flag: the Temp register always holds the last finished
conversion. So that a sample is not the same conversion read twice, a poll reads Temp only
when ``conversion_period_s`` has passed since the last read, and returns None otherwise.
The first read after (re)configuration also waits one period, so the 0x0000 a chip holds
before its first conversion after power-on or a reset is never reported as 0 degC.

Config re-check: Conf, Tos and Thyst are read back and compared with what was written. The
default fault queue (2) makes Conf differ from its POR value 0x00, so a silent reset is
found with the default settings. A configuration equal to the POR values would make a
reset invisible, and also harmless, because nothing would have been lost.

Stuck value: a temperature that stops changing cannot be told from a steady board
temperature (0.125 degC steps, slow thermal mass), so there is no stuck detection.

Poll rate: ``default_rate_hz = 2``. A board temperature changes over seconds, and two reads
a second stay well under the conversion rate (about 10/s), so each read is a fresh
conversion.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from pydantic import Field, field_validator, model_validator

from chips.lm75a import (
    CONF_FAULT_QUEUE_SHIFT,
    CONF_OS_COMP_INT,
    CONF_OS_POL,
    CONF_RESERVED,
    CONF_SHUTDOWN,
    FAULT_QUEUE_CODE,
    LIMIT_BITS,
    LIMIT_LSB_C,
    LIMIT_SHIFT,
    LIMIT_UNUSED_MASK,
    PTR_CONF,
    PTR_TEMP,
    PTR_THYST,
    PTR_TOS,
    VARIANTS,
)
from drivers.base import Driver, DriverParams, Sample
from hal.errors import WrongDeviceError
from hal.regmap import (
    POINTER_STRIDE,
    PointerTransport,
    Reg,
    RegisterMap,
    register_transport,
)

REGS = (
    Reg("temp", PTR_TEMP * POINTER_STRIDE, 2, access="r", volatile=True, signed=True),
    Reg("conf", PTR_CONF * POINTER_STRIDE, 1),
    Reg("thyst", PTR_THYST * POINTER_STRIDE, 2),
    Reg("tos", PTR_TOS * POINTER_STRIDE, 2),
)


def _signed16(word: int) -> int:
    word &= 0xFFFF
    return word - 0x10000 if word >= 0x8000 else word


def decode_temperature(word: int, variant: str = "lm75a") -> float:
    """Temp register word -> degC for the variant's format [LM75A-DS p8], [TI-LM75B p11]."""
    v = VARIANTS[variant]
    return (_signed16(word) >> v.shift) * v.lsb_c


def decode_limit(word: int) -> float:
    """Tos / Thyst word -> degC (9-bit, 0.5 degC) [LM75A-DS p9]."""
    return (_signed16(word) >> LIMIT_SHIFT) * LIMIT_LSB_C


def encode_limit(temp_c: float) -> int:
    """degC -> Tos / Thyst word (9-bit two's complement in bits 15:7) [LM75A-DS p9]."""
    half = 1 << (LIMIT_BITS - 1)
    code = max(-half, min(half - 1, round(temp_c / LIMIT_LSB_C)))
    return (code << LIMIT_SHIFT) & 0xFFFF


@dataclass(frozen=True, slots=True)
class Lm75aSample(Sample):
    temperature_c: float


class Lm75a(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("nxp,lm75a",)
    #: board temperature; well under the ~10/s conversion rate
    default_rate_hz: ClassVar[float] = 2.0

    class Params(DriverParams):
        """Board-file params: the format variant and the OS (overtemperature) output."""

        #: temperature format (a key of ``VARIANTS``)
        variant: str = "lm75a"
        #: overtemperature shutdown threshold and its hysteresis (degC)
        tos_c: float = 80.0
        thyst_c: float = 75.0
        #: OS output as a thermostat (comparator) or as a latched interrupt
        os_mode: Literal["comparator", "interrupt"] = "comparator"
        #: OS output polarity
        os_active_high: bool = False
        #: consecutive faults before OS trips (``FAULT_QUEUE_CODE``)
        fault_queue: Literal[1, 2, 4, 6] = 2
        #: the chip's conversion period; reads closer together repeat a value (s)
        conversion_period_s: float = Field(0.1, ge=0)

        @field_validator("variant")
        @classmethod
        def _known_variant(cls, v: str) -> str:
            if v not in VARIANTS:
                raise ValueError(f"variant {v!r} not in {sorted(VARIANTS)}")
            return v

        @model_validator(mode="after")
        def _hysteresis_below_tos(self) -> Lm75a.Params:
            if self.thyst_c > self.tos_c:
                raise ValueError(f"thyst_c {self.thyst_c} above tos_c {self.tos_c}")
            return self

    def __init__(self, name: str, handle: Any,
                 params: Lm75a.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        p: Lm75a.Params = self.p
        self.variant = p.variant
        self.tos_c = p.tos_c
        self.thyst_c = p.thyst_c
        self.os_mode = p.os_mode
        self.os_active_high = p.os_active_high
        self.fault_queue = p.fault_queue
        self.min_interval_ns = int(p.conversion_period_s * 1e9)
        self.shutdown = False
        self.regmap = RegisterMap(PointerTransport(register_transport(handle)), REGS,
                                  byte_order="big", name=name)

    # identity and setup -------------------------------------------------------------------
    def _probe(self) -> None:
        """No ID register: check that the chip answers and that what it returns fits the
        format (reserved Conf bits 0, the 7 unused Tos/Thyst bits 0 [LM75A-DS p9]). A part with
        the same register layout at this address would pass; a missing one NACKs."""
        conf = self.regmap.read("conf")
        if conf & CONF_RESERVED:
            raise WrongDeviceError(self.name, "conf reserved bits", 0, conf & CONF_RESERVED)
        for reg in ("tos", "thyst"):
            word = self.regmap.read(reg)
            if word & LIMIT_UNUSED_MASK:
                raise WrongDeviceError(self.name, f"{reg} unused bits", 0,
                                       word & LIMIT_UNUSED_MASK)

    def conf_byte(self) -> int:
        conf = FAULT_QUEUE_CODE[self.fault_queue] << CONF_FAULT_QUEUE_SHIFT
        if self.os_mode == "interrupt":
            conf |= CONF_OS_COMP_INT
        if self.os_active_high:
            conf |= CONF_OS_POL
        if self.shutdown:
            conf |= CONF_SHUTDOWN
        return conf

    def _configure(self) -> None:
        self.regmap.write("tos", encode_limit(self.tos_c))
        self.regmap.write("thyst", encode_limit(self.thyst_c))
        self.regmap.write("conf", self.conf_byte())

    def _config_ok(self) -> bool:
        return (self.regmap.read("conf") == self.conf_byte()
                and self.regmap.read("tos") == encode_limit(self.tos_c)
                and self.regmap.read("thyst") == encode_limit(self.thyst_c))

    def set_shutdown(self, on: bool) -> None:
        """SHUTDOWN bit (Conf B0): the chip stops converting and holds Temp [LM75A-DS p9].
        While shut down, ``poll`` returns None without touching the bus."""
        self.shutdown = bool(on)
        self.regmap.write("conf", self.conf_byte())
        self._restart_cycle()

    def read_limits(self) -> tuple[float, float]:
        """(Tos, Thyst) in degC as the chip holds them."""
        return decode_limit(self.regmap.read("tos")), decode_limit(self.regmap.read("thyst"))

    # measure / collect ----------------------------------------------------------------------
    # The chip converts on its own and has no trigger: "measure" is waiting one conversion
    # period, from the first poll after (re)configuration and then from each read.
    def _step(self, t_ns: int) -> Lm75aSample | None:
        if self.shutdown:
            return None
        return super()._step(t_ns)

    def _measure(self, t_ns: int) -> int:
        # the first read comes one conversion after (re)configuration: Temp may still hold
        # the 0x0000 of a chip that has not finished its first conversion
        return t_ns + self.min_interval_ns

    def _collect(self, t_ns: int) -> Lm75aSample:
        word = self.regmap.read("temp")
        return Lm75aSample(t_ns=t_ns, temperature_c=decode_temperature(word, self.variant))

    def _next_ready(self, t_ns: int) -> int:
        return t_ns + self.min_interval_ns  # the next conversion, not the same one twice

    def _on_error(self, t_ns: int) -> None:
        """A failed read loses nothing: Temp still holds the last conversion, so the next
        poll reads again without a new wait."""

    def resolution(self, quantity: str) -> float:
        if quantity == "temperature_c":
            return VARIANTS[self.variant].lsb_c
        raise KeyError(quantity)
