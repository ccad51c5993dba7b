"""The planned run profile as node configuration: the vehicle controller drives it and the
navigation controller's prediction follows it, so both nodes take the same three fields
(the run plan states them for a run)."""

from __future__ import annotations

from pydantic import Field

from firmware.runtime.node import NodeConfig


class PlannedProfileConfig(NodeConfig):
    """``accel_mps2`` up to ``top_speed_mps``, then braking at ``brake_decel_mps2``."""

    accel_mps2: float = Field(4.0, gt=0.0, le=30.0)
    top_speed_mps: float = Field(25.0, gt=0.0, le=200.0)
    brake_decel_mps2: float = Field(8.0, gt=0.0, le=30.0)
