"""Navigation controller (BeagleBone Black): pose estimation, publishes the pose."""

from __future__ import annotations

from firmware.runtime.node import Node


class NavigationController(Node):
    tick_hz = 100
    heartbeat_message = "HB_NAV"

    def setup(self) -> None:
        self.probe_devices()
        super().setup()
