"""HV contactor with an auxiliary (mirror) contact, on two GPIO lines.

Line 0 drives the coil through a low-side driver (high = energised = closed); line 1 reads
the auxiliary contact that mirrors the main contacts. Opening is confirmed only by the
auxiliary contact: a welded contactor reports ``closed`` after the coil was released, and
that mismatch is a fault the power node reports. Contactor make/break times (a few tens of
ms for typical EV contactors) are a parameter: ``settle_ms``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from pydantic import Field

from drivers.base import Driver, DriverError, DriverParams, Sample


@dataclass(frozen=True, slots=True)
class ContactorSample(Sample):
    commanded_closed: bool
    closed: float  # auxiliary contact: 1.0 closed, 0.0 open
    mismatch: bool  # the auxiliary contact disagrees with the coil past the settle time


class Contactor(Driver):
    compatible: ClassVar[tuple[str, ...]] = ("generic,contactor",)
    default_rate_hz = 50
    recheck_period_ns: ClassVar[int] = 10**12  # nothing to re-check: no configuration

    class Params(DriverParams):
        """Board-file params."""

        #: the auxiliary contact must follow the coil within this (ms)
        settle_ms: float = Field(50.0, ge=0)
        #: the coil state commanded at start
        initially_closed: bool = True

    def __init__(self, name: str, handle: Any,
                 params: Contactor.Params | dict[str, Any] | None = None) -> None:
        super().__init__(name, handle, params)
        if not isinstance(handle, list | tuple) or len(handle) != 2:
            raise DriverError(f"{name}: needs two GPIO lines (coil, auxiliary contact)")
        self.coil, self.aux = handle
        p: Contactor.Params = self.p
        self.settle_ns = int(p.settle_ms * 1e6)
        self.initially_closed = p.initially_closed
        self.commanded = self.initially_closed
        self._changed_ns: int | None = None
        self.mismatches = 0

    def _probe(self) -> None:
        # no identity to read: a contactor is present if its aux contact matches the coil
        self.commanded = bool(self.coil.get())

    def _configure(self) -> None:
        pass

    def command(self, closed: bool, t_ns: int) -> None:
        if bool(closed) != self.commanded:
            self.commanded = bool(closed)
            self._changed_ns = t_ns
        self.coil.set(self.commanded)

    def _collect(self, t_ns: int) -> ContactorSample:
        aux = bool(self.aux.get())
        settled = self._changed_ns is None or t_ns - self._changed_ns >= self.settle_ns
        mismatch = settled and aux != self.commanded
        if mismatch:
            self.mismatches += 1
        return ContactorSample(t_ns, self.commanded, 1.0 if aux else 0.0, mismatch)

    def resolution(self, quantity: str) -> float:
        if quantity == "closed":
            return 0.5
        raise KeyError(quantity)
