"""Emergency braking protocol of the vehicle controller.

On any emergency frame or local fault:
1. cut propulsion (motor controller off, this tick);
2. actuate the brakes on the primary valve path;
3. confirm pad travel from the front module's displacement frames within a deadline, else
   apply the secondary path too and record ``brake_confirm_timeout`` as a second reason;
4. once the pod stands still, open the HV contactors through the power node and wait for
   the power node to report them open;
5. latch the fault until an explicit operator clear (only at standstill).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Protocol


class Actuators(Protocol):
    def cut_propulsion(self, t_ns: int) -> None: ...

    def apply_brakes(self, path: str, t_ns: int) -> None: ...

    def open_contactors(self, t_ns: int) -> None: ...


class Phase(Enum):
    IDLE = "idle"
    CONFIRMING = "confirming"
    SECONDARY = "secondary"
    WAIT_STANDSTILL = "wait_standstill"
    OPENING_CONTACTORS = "opening_contactors"
    LATCHED = "latched"


@dataclass
class EbpConfig:
    confirm_deadline_ns: int = 300_000_000
    #: optoNCDT reading (mm from SMR) at or below which a pad counts as in contact
    pad_contact_mm: float = 18.0
    pads_needed: int = 3
    standstill_mps: float = 0.05
    standstill_hold_ns: int = 500_000_000
    contactor_timeout_ns: int = 1_000_000_000


@dataclass
class EbpRecord:
    reason: str
    sender: str
    detail: int
    t_trigger_ns: int
    t_brake_cmd_ns: int | None = None
    t_confirmed_ns: int | None = None
    t_secondary_ns: int | None = None
    t_standstill_ns: int | None = None
    t_contactors_cmd_ns: int | None = None
    t_contactors_open_ns: int | None = None
    secondary_reasons: list[str] = field(default_factory=list)


class EmergencyBrakingProtocol:
    def __init__(self, actuators: Actuators, config: EbpConfig | None = None) -> None:
        self.act = actuators
        self.cfg = config or EbpConfig()
        self.phase = Phase.IDLE
        self.record: EbpRecord | None = None
        self.later_triggers: list[tuple[int, str, str, int]] = []
        self._still_since: int | None = None

    @property
    def active(self) -> bool:
        return self.phase is not Phase.IDLE

    def trigger(self, t_ns: int, reason: str, sender: str, detail: int = 0) -> bool:
        """Start the protocol. Later triggers are recorded; the first reason stays."""
        if self.active:
            self.later_triggers.append((t_ns, reason, sender, detail))
            return False
        self.record = EbpRecord(reason=reason, sender=sender, detail=detail, t_trigger_ns=t_ns)
        self.act.cut_propulsion(t_ns)
        self.act.apply_brakes("primary", t_ns)
        self.record.t_brake_cmd_ns = t_ns
        self.phase = Phase.CONFIRMING
        return True

    def step(self, t_ns: int, pad_mm: list[float | None], speed_mps: float | None,
             contactors_closed: bool | None) -> None:
        r = self.record
        if r is None:
            return
        if self.phase in (Phase.CONFIRMING, Phase.SECONDARY):
            in_contact = sum(1 for g in pad_mm if g is not None and g <= self.cfg.pad_contact_mm)
            if in_contact >= self.cfg.pads_needed:
                r.t_confirmed_ns = t_ns
                self.phase = Phase.WAIT_STANDSTILL
            elif (self.phase is Phase.CONFIRMING
                  and t_ns - r.t_trigger_ns >= self.cfg.confirm_deadline_ns):
                self.act.apply_brakes("both", t_ns)
                r.t_secondary_ns = t_ns
                r.secondary_reasons.append("brake_confirm_timeout")
                self.phase = Phase.SECONDARY
        # standstill is watched in every phase: a pod that stopped is stopped, even if the
        # pad confirmation never came (the secondary path then stays applied)
        if self.phase in (Phase.CONFIRMING, Phase.SECONDARY, Phase.WAIT_STANDSTILL):
            if speed_mps is not None and abs(speed_mps) <= self.cfg.standstill_mps:
                if self._still_since is None:
                    self._still_since = t_ns
                elif t_ns - self._still_since >= self.cfg.standstill_hold_ns:
                    r.t_standstill_ns = t_ns
                    self.act.open_contactors(t_ns)
                    r.t_contactors_cmd_ns = t_ns
                    self.phase = Phase.OPENING_CONTACTORS
            else:
                self._still_since = None
        elif self.phase is Phase.OPENING_CONTACTORS:
            if contactors_closed is False:
                r.t_contactors_open_ns = t_ns
                self.phase = Phase.LATCHED
            elif t_ns - (r.t_contactors_cmd_ns or t_ns) >= self.cfg.contactor_timeout_ns:
                # keep asking; the latch does not wait for a power node that never answers
                r.secondary_reasons.append("contactor_open_timeout")
                self.act.open_contactors(t_ns)
                r.t_contactors_cmd_ns = t_ns

    def clear(self, t_ns: int, speed_mps: float | None) -> bool:
        """Operator clear: only from the latched phase and at standstill."""
        if self.phase is not Phase.LATCHED:
            return False
        if speed_mps is None or abs(speed_mps) > self.cfg.standstill_mps:
            return False
        self.phase = Phase.IDLE
        self._still_since = None
        return True
