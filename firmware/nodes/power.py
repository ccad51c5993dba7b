"""Power node (SAMA5D27): battery management, SOC, cell-fault detection, contactors."""

from __future__ import annotations

from firmware.runtime.node import Node


class PowerNode(Node):
    tick_hz = 100
    heartbeat_message = "HB_POWER"

    def setup(self) -> None:
        self.probe_devices()
        super().setup()
