"""The declared topics: what each node publishes for whoever observes it (the harness's
telemetry, the run summary, the hybrid run's host), one frozen dataclass per topic name.

A device sample is published under its device's name (``bno055``, ``bq1``: the driver's
own sample type). The names here hold a dot (``<node>.<what>``) and are declared:
``Topics(check=True)`` refuses a value of another type, or a dotted name that is not
declared. A topic declared with ``keep`` is a log as well as a value: every ``append``
is kept in a bounded queue (the newest ``keep``) that a reader drains with
``Topics.log_since``, so several updates between two reads are all seen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware.nav.types import PoseEstimate


@dataclass(frozen=True, slots=True)
class StripUsed:
    """One strip crossing our estimator associated with a strip: the edge time (ns) and the
    strip's index along the track."""

    t_edge_ns: int
    strip_index: int


@dataclass(frozen=True, slots=True)
class EmergencyInfo:
    """The vehicle's emergency braking record: why, who, when triggered, when the brake
    command went out (None until it has)."""

    reason: str
    sender: str
    t_trigger_ns: int
    t_brake_cmd_ns: int | None


@dataclass(frozen=True, slots=True)
class VehicleState:
    """The vehicle controller after a tick: pod state (``PodState`` value and name), what it
    commands (brakes, HV contactor, motor), its emergency record and every state transition
    so far ``(t_ns, from, to, why)``."""

    state: int
    state_name: str
    brake_cmd: int
    brake_path: int
    contactors_close: bool
    motor_enabled: bool
    torque_cmd_nm: float
    emergency: EmergencyInfo | None
    transitions: tuple[tuple[int, int, int, str], ...]


@dataclass(frozen=True, slots=True)
class SocState:
    """The power node's HV SOC estimate per cell (fraction, a copy) and whether the filter
    has been started from the rest voltages (before that ``soc`` is its initial guess)."""

    soc: np.ndarray
    initialised: bool


@dataclass(frozen=True, slots=True)
class SocReport:
    """What the power node reports of the HV SOC after a BMS cycle: every cell's lower
    confidence bound and 1-sigma uncertainty (fractions, copies) and the pack SOC it sends,
    the weakest cell's lower bound (fraction)."""

    soc_low: np.ndarray
    soc_std: np.ndarray
    pack_soc: float


@dataclass(frozen=True, slots=True)
class SohState:
    """The HV cells' state of health (``firmware.bms.soh``; arrays per cell, NaN before a
    value settles): R0 (ohm), R0 over the pack median, capacity (Ah) and capacity over
    nominal, and the flagged cells as (cell, kind)."""

    r0_ohm: np.ndarray
    resistance_rel: np.ndarray
    capacity_ah: np.ndarray
    capacity_rel: np.ndarray
    flags: tuple[tuple[int, str], ...]


@dataclass(frozen=True, slots=True)
class IccUpdate:
    """One ICC detector update: its time (ns), the ICC per adjacent pair (pair i is cells i
    and i+1 mod N; NaN until the window is full), which pairs' gates were open, and the
    adaptive threshold."""

    t_ns: int
    icc: np.ndarray
    gate_open: np.ndarray
    threshold: float


@dataclass(frozen=True, slots=True)
class CellState:
    """The power node's HV cells after a BMS cycle (copies): measured voltages (V, NaN until
    a monitor reported), thermistor temperatures (degC, NaN until reported), the balancing
    mask, and the pack current it used (A, + = discharge)."""

    cell_v: np.ndarray
    cell_temps_c: np.ndarray
    balancing: np.ndarray
    current_a: float


@dataclass(frozen=True, slots=True)
class PowerStatus:
    """The power node after a tick: the HV contactor coil it drives and its latched fault
    bits (``firmware.nodes.power.FAULT_BIT``)."""

    contactor_cmd: bool
    fault_bits: int


@dataclass(frozen=True, slots=True)
class TopicSpec:
    """A declared topic: the type of its value and, for a log topic, how many of its newest
    appended values are kept (0: a plain topic, its newest value only)."""

    type: type
    keep: int = 0
    doc: str = ""


#: every declared topic: name -> its spec
TOPICS: dict[str, TopicSpec] = {
    "nav.pose": TopicSpec(PoseEstimate, doc="our pose estimate, every nav tick"),
    "nav.pose_paper": TopicSpec(PoseEstimate, doc="the paper's hierarchical KF, every nav tick"),
    "nav.strip_used": TopicSpec(StripUsed, keep=32,
                                doc="each strip our estimator associated"),
    "vehicle.state": TopicSpec(VehicleState, doc="state and commands, every vehicle tick"),
    "power.soc": TopicSpec(SocState, doc="SOC per cell, every BMS cycle"),
    "power.soc_report": TopicSpec(SocReport, doc="reported SOC: lower bounds, every BMS cycle"),
    "power.soh": TopicSpec(SohState, doc="cell health and connections, every BMS cycle"),
    "power.icc": TopicSpec(IccUpdate, keep=16, doc="every ICC detector update"),
    "power.cells": TopicSpec(CellState, doc="cells, balancing and current, every BMS cycle"),
    "power.status": TopicSpec(PowerStatus, doc="contactor coil and fault bits, every tick"),
}


class TopicTypeError(TypeError):
    """A value published under a declared topic is not of its declared type, or a dotted
    topic name is not declared (``Topics(check=True)``)."""


def check_topic(name: str, value: object) -> None:
    """Raise ``TopicTypeError`` unless ``value`` may be published as ``name``: a declared
    name needs its declared type; an undeclared name must not hold a dot (device samples)."""
    spec = TOPICS.get(name)
    if spec is None:
        if "." in name:
            raise TopicTypeError(f"topic {name!r} is not declared (firmware.runtime."
                                 "topic_types.TOPICS)")
        return
    if not isinstance(value, spec.type):
        raise TopicTypeError(f"topic {name!r} takes {spec.type.__name__}, got "
                             f"{type(value).__name__}")
