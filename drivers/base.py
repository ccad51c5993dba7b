"""What every driver shares: health accounting, the measure/collect contract, identity.

A driver is a non-blocking state machine driven by the node's scheduler: ``poll(t_ns)``
does at most one bus step (trigger a conversion, or collect a finished one) and returns a
new sample when one was collected. Waiting for a conversion is done by returning and
being polled again later: drivers never sleep, never spawn threads and never read a clock.
Bus errors are caught here, counted and turn the output stale; they never escape to the
node.

The cycle is PX4's measure/collect (``RunImpl``: collect if a conversion is pending, else
measure, then wait), run here by ``Driver._step`` with the node's poll rate as the pacing:

* ``_measure(t_ns)`` starts a conversion and returns the time it will be ready (the
  datasheet maximum plus a margin), or None when there is nothing to wait for (a device
  that streams or converts on its own: the sample is read in the same poll).
* The polls before that time return None without touching the bus.
* ``_collect(t_ns)`` reads the result; None means "not ready yet" (a status flag still
  says busy): the next poll collects again, without a new measure.
* After a sample the next poll measures again, unless the device runs free:
  ``_next_ready(t_ns)`` then gives the time of its next result (a conversion period, a
  recovery time) and the cycle stays in collect.
* A failed step calls ``_on_error``; by default the conversion is lost and the next poll
  measures again. A driver whose chip still holds the result overrides it.

Every sample derives from ``Sample``, which carries its time ``t_ns`` and the device's 2-bit
health code when it was taken (``Driver.poll`` fills that in).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, ValidationError

from hal.errors import HalError
from hal.regmap import RegisterAccessError


@dataclass
class Health:
    """Health record of one device, reported per device in CAN frames and summary.json."""

    present: bool = False
    samples: int = 0
    errors: int = 0
    stale: int = 0
    resets: int = 0
    consecutive_errors: int = 0
    last_error: str | None = None
    stuck: bool = False

    @property
    def code(self) -> int:
        """2-bit health field for CAN frames: 0 ok, 1 stale, 2 suspect (stuck), 3 missing."""
        if not self.present:
            return 3
        if self.stuck:
            return 2
        if self.consecutive_errors:
            return 1
        return 0

    def as_summary(self) -> dict[str, int]:
        return {"samples": self.samples, "errors": self.errors, "stale": self.stale,
                "resets": self.resets}


@dataclass(frozen=True, slots=True)
class Sample:
    """What every sample carries: ``t_ns``, when the value was true (each driver says which
    instant that is), and ``health``, the device's 2-bit health code when the sample was
    taken: 0 ok, 2 suspect (the output looks stuck). A sample is only returned by a step
    that succeeded, so 1 (stale) and 3 (missing) never occur in one.

    ``health`` is keyword-only with a default, so the subclasses keep their positional
    fields; ``Driver.poll`` writes it once, before the sample is published.
    """

    t_ns: int
    health: int = field(default=0, kw_only=True)

    def quantity_value(self, quantity: str) -> Any:
        """The value of one named quantity (the names of the device models' physical
        inputs, which the contract test sets and reads back); a field or property by
        default."""
        return getattr(self, quantity)


class DriverError(Exception):
    """A driver could not bring its device up (wrapped probe/config failure)."""


class DriverParamsError(DriverError, ValueError):
    """A driver's params are not valid: a bad value or an unknown key (the message names
    ``params.<field>`` and the value)."""


class DriverParams(BaseModel):
    """A driver's board-file ``params`` (one ``Params`` subclass per driver): an unknown key
    is refused, values are typed and range-checked, and a validated set is frozen. The
    board loader checks a board file against it before any hardware is opened."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


def validation_error_text(err: ValidationError, prefix: str) -> str:
    """One line for a params ValidationError: ``<prefix>.<field>: <why> (value <v>)`` per
    error, ``; `` between them (a cross-field check names ``<prefix>`` itself)."""
    parts = []
    for e in err.errors():
        loc = prefix + "".join(f"[{x}]" if isinstance(x, int) else f".{x}" for x in e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] in ("value_error", "assertion_error") and not e["loc"]:
            parts.append(f"{loc}: {msg}")
        else:
            parts.append(f"{loc}: {msg} (value {e.get('input')!r})")
    return "; ".join(parts)


class Driver:
    """Base class. Subclasses set ``compatible`` and ``Params``, and implement ``_probe``,
    ``_configure``, ``_collect`` and optionally ``_measure``, ``_next_ready``,
    ``_on_error`` and ``_config_ok`` (the cycle is in the module docstring).
    """

    compatible: ClassVar[tuple[str, ...]] = ()
    #: after this many consecutive failures the device is reported missing and re-probed
    lost_after: ClassVar[int] = 10
    #: how often the node should call ``check_config`` (datasheet config re-check)
    recheck_period_ns: ClassVar[int] = 1_000_000_000
    #: time from power-on until the chip answers (datasheet start-up / boot time); the node
    #: does not probe before it, and polls before the first probe are not "stale"
    startup_ns: ClassVar[int] = 0
    #: the board-file params this driver takes; ``self.p`` holds the validated set
    Params: ClassVar[type[DriverParams]] = DriverParams

    def __init__(self, name: str, handle: Any,
                 params: DriverParams | Mapping[str, Any] | None = None) -> None:
        self.name = name
        self.handle = handle
        try:
            self.p: Any = self.validate_params(params)
        except ValidationError as exc:
            raise DriverParamsError(f"{name}: {validation_error_text(exc, 'params')}") from None
        self.health = Health()
        self.latest: Any = None
        self._last_recheck_ns: int | None = None
        self.probed = False
        # the measure/collect cycle: a conversion in flight, when it can be collected (None:
        # at once), and when the wait for the next sample began (the ready timeout's start)
        self._in_flight = False
        self._ready_at_ns: int | None = None
        self._wait_start_ns: int | None = None

    @classmethod
    def validate_params(cls, params: DriverParams | Mapping[str, Any] | None) -> Any:
        """``params`` (a dict, or a ``Params`` instance, re-checked) as this driver's
        ``Params``; raises pydantic's ValidationError. The validators see this class as
        ``context["driver"]`` (for facts of the class, such as a chip variant)."""
        raw = params.model_dump() if isinstance(params, BaseModel) else dict(params or {})
        return cls.Params.model_validate(raw, context={"driver": cls})

    # lifecycle ------------------------------------------------------------------------------
    def probe(self) -> None:
        """Identify the chip (ID registers), then configure it. Raises typed errors."""
        self.probed = True
        self._probe()
        self._configure()
        self._restart_cycle(new_wait=True)
        self.health.present = True
        self.health.consecutive_errors = 0

    def try_probe(self, t_ns: int | None = None) -> bool:
        """Probe and swallow the error into the health record: the node reports the device
        missing and keeps running. With ``t_ns`` (the node's probe time) the next config
        re-check, or re-probe of a missing device, is due one ``recheck_period_ns`` later."""
        try:
            self.probe()
            ok = True
        except (HalError, DriverError) as exc:
            self._last_recheck_ns = None
            self.health.present = False
            self.health.errors += 1
            self.health.last_error = f"{type(exc).__name__}: {exc}"
            ok = False
        if t_ns is not None:
            self._last_recheck_ns = t_ns
        return ok

    def poll(self, t_ns: int) -> Any:
        """One scheduler step. Returns a new sample or None."""
        if not self.health.present:
            self.health.stale += 1
            return None
        try:
            sample = self._step(t_ns)
        except (HalError, DriverError) as exc:
            self._fail(exc, t_ns)
            return None
        except RegisterAccessError:
            raise  # a driver bug, not a device fault
        if sample is not None:
            h = self.health
            h.samples += 1
            h.consecutive_errors = 0
            if isinstance(sample, Sample):  # (a stand-in driver may return a bare value)
                # the one write to a frozen sample: the health it was taken with, before
                # anyone sees it (the driver that built it does not keep the health record)
                object.__setattr__(sample, "health", h.code)
            self.latest = sample
        return sample

    def _fail(self, exc: Exception, t_ns: int) -> None:
        h = self.health
        h.errors += 1
        h.stale += 1
        h.consecutive_errors += 1
        h.last_error = f"{type(exc).__name__}: {exc}"
        self._on_error(t_ns)
        if h.consecutive_errors >= self.lost_after:
            h.present = False

    def check_config(self, t_ns: int) -> bool:
        """Periodic config re-check. A silently reset chip is re-initialised and the reset
        counted. Returns False when the check itself could not be done."""
        self._last_recheck_ns = t_ns
        try:
            if not self.health.present:
                # a lost device is re-probed at the re-check rate
                self._probe()
                self._configure()
                self._restart_cycle(new_wait=True)
                self.health.present = True
                self.health.consecutive_errors = 0
                return True
            if not self._config_ok():
                self.health.resets += 1
                self._configure()
                self._restart_cycle(new_wait=True)
            return True
        except (HalError, DriverError) as exc:
            self._fail(exc, t_ns)
            return False

    def recheck_due(self, t_ns: int) -> bool:
        return (self._last_recheck_ns is None
                or t_ns - self._last_recheck_ns >= self.recheck_period_ns)

    # for subclasses ---------------------------------------------------------------------
    def _probe(self) -> None:
        raise NotImplementedError

    def _configure(self) -> None:
        raise NotImplementedError

    def _config_ok(self) -> bool:
        return True

    # the measure/collect cycle ------------------------------------------------------------
    def _step(self, t_ns: int) -> Sample | None:
        """One poll of the cycle: measure, wait until ready, collect (module docstring)."""
        if self._wait_start_ns is None:
            self._wait_start_ns = t_ns
        if not self._in_flight:
            ready = self._measure(t_ns)
            self._in_flight = True
            self._ready_at_ns = ready
            if ready is not None:
                return None  # a conversion was started: it is collected once ready
        elif self._ready_at_ns is not None and t_ns < self._ready_at_ns:
            return None
        sample = self._collect(t_ns)
        if sample is None:
            return None  # not ready yet (or the driver restarted the cycle): next poll
        self._wait_start_ns = t_ns
        following = self._next_ready(t_ns)
        if following is None:
            self._in_flight = False
            self._ready_at_ns = None
        else:
            self._ready_at_ns = following
        return sample

    def _measure(self, t_ns: int) -> int | None:
        """Start a conversion; return when it will be ready, or None when it can be read at
        once. The default starts nothing: a device that streams or converts on its own."""
        return None

    def _collect(self, t_ns: int) -> Sample | None:
        """Read the conversion; None when the device says it is not ready yet."""
        raise NotImplementedError

    def _next_ready(self, t_ns: int) -> int | None:
        """For a device that keeps converting on its own: when its next result can be
        collected after the collect at ``t_ns``. None (the default) measures again at the
        next poll."""
        return None

    def _on_error(self, t_ns: int) -> None:
        """A step (or a config re-check) failed at ``t_ns``: by default the conversion in
        flight is lost and the next poll measures again."""
        self._restart_cycle()

    @property
    def ready_ns(self) -> int | None:
        """When the conversion in flight can be collected (during ``_collect`` and
        ``_next_ready``: the one being collected); None when nothing is awaited."""
        return self._ready_at_ns if self._in_flight else None

    def _restart_cycle(self, *, new_wait: bool = False) -> None:
        """Start over: the next poll measures. ``new_wait`` also restarts the ready
        timeout (after a (re)configuration: the first poll starts the wait)."""
        self._in_flight = False
        self._ready_at_ns = None
        if new_wait:
            self._wait_start_ns = None

    def _collect_at(self, ready_ns: int) -> None:
        """Collect, without a new measure, once ``ready_ns`` is reached: a further wait inside
        a cycle (a recovery time, a bring-up step) or an earlier one (a data-ready line)."""
        self._in_flight = True
        self._ready_at_ns = ready_ns

    def _ready_timed_out(self, t_ns: int, timeout_ns: int) -> bool:
        """True when no sample has come for more than ``timeout_ns`` since the wait began
        (the first poll of the cycle, or the last sample); the wait then starts over at
        ``t_ns``, so a dead device is reported once per timeout."""
        assert self._wait_start_ns is not None
        if t_ns - self._wait_start_ns > timeout_ns:
            self._wait_start_ns = t_ns
            return True
        return False

    def resolution(self, quantity: str) -> float:
        """Smallest step the configured device resolves for ``quantity`` (contract test)."""
        raise NotImplementedError
