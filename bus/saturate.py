"""Saturation of outgoing signal values to their DBC ranges.

A sender hands ``MessageDictionary.encode`` physical values; a value outside its signal's
DBC [minimum, maximum] is clamped to the nearer limit (the codec then rounds it to the
signal's scale, as it rounds every value) and counted, so a node never clamps by hand and
never duplicates a range the DBC already states. "Outside" is cantools' own test (the limit
plus a millionth of the scale): whatever cantools' strict encode accepts is never counted.

What is not saturated:

* NaN, and anything that is not an int or a float (None, a numpy integer, a string that is
  not one of the signal's choices, ...): ``SignalValueError``, since no frame can honestly
  carry it (cantools would raise on it, or encode it silently);
* a number outside the range of a signal with a value table (a mode, a state, a reason):
  ``SignalValueError`` too, since clamping a code would send another command, not a
  limited measurement;
* a missing or unknown signal name: the caller's bug, left to cantools' ``EncodeError``.

Only the values that fall back from the codec's compiled fast path come here (the fast
path declines anything out of range or not a plain int or float), so in-range frames cost
nothing extra.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

from cantools.database.can import Message
from cantools.database.namedsignalvalue import NamedSignalValue


class SignalValueError(ValueError):
    """A value no frame can carry (NaN, not a number, not a choice): the frame is not sent.

    ``message``, ``signal`` and ``value`` name the offending value."""

    def __init__(self, message: str, signal: str, value: Any, why: str) -> None:
        super().__init__(f"{message}.{signal}: {value!r} {why}")
        self.message = message
        self.signal = signal
        self.value = value


class Saturator:
    """The saturation table of one message: per signal its limits, cantools' tolerance and
    its choices, read once from the cantools ``Message``."""

    def __init__(self, message: Message) -> None:
        self.name = message.name
        #: signal -> (minimum, maximum, low bound, high bound, conversion, choice labels)
        self._limits: dict[str, tuple[Any, Any, Any, Any, Any, frozenset[str]]] = {}
        for s in message.signals:
            tol = abs(s.conversion.scale) * 1e-6  # cantools' tolerance for its range check
            lo = None if s.minimum is None else s.minimum - tol
            hi = None if s.maximum is None else s.maximum + tol
            labels = frozenset(str(v) for v in (s.conversion.choices or {}).values())
            self._limits[s.name] = (s.minimum, s.maximum, lo, hi, s.conversion, labels)

    def saturate(self, signals: dict[str, Any], saturations: Counter[str] | None = None
                 ) -> dict[str, Any]:
        """``signals`` with every out-of-range number replaced by its limit (each counted
        in ``saturations["MESSAGE.signal"]``); the same dict when nothing changed.

        Raises ``SignalValueError`` for a value no frame can carry."""
        out = signals
        for sig_name, v in signals.items():
            entry = self._limits.get(sig_name)
            if entry is None:
                continue  # unknown signal: cantools' EncodeError says so
            minimum, maximum, lo, hi, conv, labels = entry
            if isinstance(v, str | NamedSignalValue):
                if str(v) not in labels:
                    raise SignalValueError(
                        self.name, sig_name, v,
                        f"is not one of its choices {sorted(labels)}" if labels
                        else "is not a number")
                continue
            if not isinstance(v, int | float):  # what cantools encodes (bool is an int)
                raise SignalValueError(self.name, sig_name, v, "is not a number (int or float)")
            if v != v:
                raise SignalValueError(self.name, sig_name, v, "is NaN")
            if lo is not None and v < lo:
                limit = minimum
            elif hi is not None and v > hi:
                limit = maximum
            else:
                continue
            if labels:
                finite = not (isinstance(v, float) and math.isinf(v))
                if finite and conv.numeric_scaled_to_raw(v) in conv.choices:
                    continue  # a listed code outside the range: cantools takes it as it is
                raise SignalValueError(self.name, sig_name, v,
                                       f"is outside [{minimum}, {maximum}] (a code is never "
                                       f"saturated)")
            if out is signals:
                out = dict(signals)
            out[sig_name] = limit
            if saturations is not None:
                saturations[f"{self.name}.{sig_name}"] += 1
        return out
