"""Vehicle controller (BeagleBone Black): pod state machine and emergency braking."""

from __future__ import annotations

from typing import Any

from firmware.runtime.node import Node


class VehicleController(Node):
    tick_hz = 100
    heartbeat_message = "HB_VEHICLE"

    def setup(self) -> None:
        self.probe_devices()
        self.subscribe("FRONT_ENV", self._on_front_env)
        self.front_env_frames = 0
        super().setup()

    def _on_front_env(self, sig: dict[str, Any], t_ns: int) -> None:
        self.front_env_frames += 1
        self.topics.publish("cabin_pressure_pa", sig["cabin_pressure_pa"], t_ns)

    def summary(self) -> dict[str, Any]:
        return {"front_env_frames": self.front_env_frames,
                "cabin_pressure_pa": self.topics.get("cabin_pressure_pa")}
