"""Rear sensor module (SAMA5D27): strips, wheel odometry, pressures, second IMU."""

from __future__ import annotations

from firmware.runtime.node import Node


class RearModule(Node):
    tick_hz = 100
    heartbeat_message = "HB_REAR"

    def setup(self) -> None:
        self.probe_devices()
        super().setup()
