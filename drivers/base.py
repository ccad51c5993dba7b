"""What every driver shares: health accounting, the measure/collect contract, identity.

A driver is a non-blocking state machine driven by the node's scheduler: ``poll(t_ns)``
does at most one bus step (trigger a conversion, or collect a finished one) and returns a
new sample when one was collected. Waiting for a conversion is done by returning and
being polled again later: drivers never sleep, never spawn threads and never read a clock.
Bus errors are caught here, counted and turn the output stale; they never escape to the
node.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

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


class DriverError(Exception):
    """A driver could not bring its device up (wrapped probe/config failure)."""


class Driver:
    """Base class. Subclasses set ``compatible`` and implement ``_probe``, ``_configure``,
    ``_step`` and optionally ``_config_ok``.
    """

    compatible: ClassVar[tuple[str, ...]] = ()
    #: after this many consecutive failures the device is reported missing and re-probed
    lost_after: ClassVar[int] = 10
    #: how often the node should call ``check_config`` (datasheet config re-check)
    recheck_period_ns: ClassVar[int] = 1_000_000_000
    #: time from power-on until the chip answers (datasheet start-up / boot time); the node
    #: does not probe before it, and polls before the first probe are not "stale"
    startup_ns: ClassVar[int] = 0

    def __init__(self, name: str, handle: Any, params: dict[str, Any] | None = None) -> None:
        self.name = name
        self.handle = handle
        self.params = dict(params or {})
        self.health = Health()
        self.latest: Any = None
        self._last_recheck_ns: int | None = None
        self.probed = False

    # lifecycle ------------------------------------------------------------------------------
    def probe(self) -> None:
        """Identify the chip (ID registers), then configure it. Raises typed errors."""
        self.probed = True
        self._probe()
        self._configure()
        self.health.present = True
        self.health.consecutive_errors = 0

    def try_probe(self) -> bool:
        """Probe and swallow the error into the health record: the node reports the device
        missing and keeps running."""
        try:
            self.probe()
            return True
        except (HalError, DriverError) as exc:
            self._last_recheck_ns = None
            self.health.present = False
            self.health.errors += 1
            self.health.last_error = f"{type(exc).__name__}: {exc}"
            return False

    def poll(self, t_ns: int) -> Any:
        """One scheduler step. Returns a new sample or None."""
        if not self.health.present:
            self.health.stale += 1
            return None
        try:
            sample = self._step(t_ns)
        except (HalError, DriverError) as exc:
            self._fail(exc)
            return None
        except RegisterAccessError:
            raise  # a driver bug, not a device fault
        if sample is not None:
            self.latest = sample
            self.health.samples += 1
            self.health.consecutive_errors = 0
        return sample

    def _fail(self, exc: Exception) -> None:
        h = self.health
        h.errors += 1
        h.stale += 1
        h.consecutive_errors += 1
        h.last_error = f"{type(exc).__name__}: {exc}"
        self._on_error()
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
                self.health.present = True
                self.health.consecutive_errors = 0
                return True
            if not self._config_ok():
                self.health.resets += 1
                self._configure()
            return True
        except (HalError, DriverError) as exc:
            self._fail(exc)
            return False

    def recheck_due(self, t_ns: int) -> bool:
        return (self._last_recheck_ns is None
                or t_ns - self._last_recheck_ns >= self.recheck_period_ns)

    # for subclasses ---------------------------------------------------------------------
    def _probe(self) -> None:
        raise NotImplementedError

    def _configure(self) -> None:
        raise NotImplementedError

    def _step(self, t_ns: int) -> Any:
        raise NotImplementedError

    def _config_ok(self) -> bool:
        return True

    def _on_error(self) -> None:
        """Reset the state machine after a failed step (next poll starts over)."""

    def resolution(self, quantity: str) -> float:
        """Smallest step the configured device resolves for ``quantity`` (contract test)."""
        raise NotImplementedError
