"""Front sensor module (SAMA5D27): brake-actuator displacement, cabin housekeeping."""

from __future__ import annotations

from firmware.runtime.node import Node, Task


class FrontModule(Node):
    tick_hz = 100
    heartbeat_message = "HB_FRONT"

    def setup(self) -> None:
        self.probe_devices()
        self._env_counter = 0
        super().setup()

    def rate_table(self) -> list[Task]:
        tasks = []
        if "bmp280" in self.devices:
            # forced mode: one poll triggers, the next (20 ms later) collects -> 25 Hz
            tasks.append(self.device_task("bmp280", 50))
        tasks.append(Task("send_env", 10, 300, self._send_env, "tx"))
        return tasks

    def _send_env(self, t_ns: int) -> None:
        bmp = self.topics.get("bmp280")
        self._env_counter = (self._env_counter + 1) & 0xFF
        self.send("FRONT_ENV", {
            "cabin_pressure_pa": round(bmp.pressure_pa) if bmp else 0,
            "cabin_temp_c": round(bmp.temperature_c, 1) if bmp else 0.0,
            "ir_object_temp_c": 0.0,
            "ir_die_temp_c": 0.0,
            "bmp_health": self.device_health("bmp280"),
            "tmp_health": self.device_health("tmp007"),
            "counter": self._env_counter,
        })

    def health_bits(self) -> int:
        bits = 0
        for i, name in enumerate(sorted(self.devices)):
            if self.device_health(name) >= 1:
                bits |= 1 << min(i, 15)
        return bits
