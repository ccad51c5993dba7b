"""Front sensor module (SAMA5D27): brake-actuator displacement, cabin housekeeping.

Reads the four optoNCDT 1700-50 (brake actuators, 100 Hz), the TMP007 (IR temperature of the
battery bay wall, 10 Hz) and the BMP280 (cabin pressure, 25 Hz). Publishes FRONT_BRAKE_GAP at
100 Hz and FRONT_ENV at 10 Hz. Raises ``over_temperature`` when the IR temperature stays above
its limit and ``pressure_loss`` when the cabin pressure stays below its limit.
"""

from __future__ import annotations

from typing import Any

from firmware.nodes.health_watch import HealthWatch, watch_task
from firmware.runtime.node import Node, Task

GAP_DEVICES = ("ild1", "ild2", "ild3", "ild4")


class FrontModule(Node):
    tick_hz = 100
    heartbeat_message = "HB_FRONT"

    def setup(self) -> None:
        c = self.config
        self.over_temp_c = float(c.get("over_temp_c", 70.0))
        self.min_cabin_pa = float(c.get("min_cabin_pressure_pa", 70_000.0))
        self.alarm_samples = int(c.get("alarm_samples", 3))
        self._hot = 0
        self._low = 0
        self.probe_devices()
        self.health_watch = HealthWatch(self.devices)
        super().setup()

    def rate_table(self) -> list[Task]:
        tasks = []
        for name in GAP_DEVICES:
            if name in self.devices:
                tasks.append(self.device_task(name, 100))
        if "bmp280" in self.devices:
            # forced mode: one poll triggers, the next (20 ms later) collects -> 25 Hz
            tasks.append(self.device_task("bmp280", 50))
        if "tmp007" in self.devices:
            tasks.append(self.device_task("tmp007", 10))
        tasks += [
            Task("alarms", 10, 100, self._alarms, "logic"),
            Task("send_gaps", 100, 200, self._send_gaps, "tx"),
            Task("send_env", 10, 200, self._send_env, "tx"),
        ]
        tasks.append(watch_task(self.health_watch))
        return tasks

    def _alarms(self, t_ns: int) -> None:
        tmp = self._fresh("tmp007", t_ns, 2_000_000_000)
        if tmp is not None:
            self._hot = self._hot + 1 if tmp.object_temperature_c > self.over_temp_c else 0
            if self._hot >= self.alarm_samples:
                self.raise_emergency("over_temperature", int(tmp.object_temperature_c), t_ns)
        bmp = self._fresh("bmp280", t_ns, 500_000_000)
        if bmp is not None:
            self._low = self._low + 1 if bmp.pressure_pa < self.min_cabin_pa else 0
            if self._low >= self.alarm_samples:
                self.raise_emergency("pressure_loss", int(bmp.pressure_pa // 100), t_ns)

    def _send_gaps(self, t_ns: int) -> None:
        sig: dict[str, Any] = {"counter": self._count("gap")}
        for i, name in enumerate(GAP_DEVICES, start=1):
            s = self._fresh(name, t_ns, 50_000_000)
            health = self.device_health(name)
            if s is None and health == 0:
                health = 1  # no fresh value: stale
            value = getattr(s, "distance_mm", None) if s is not None else None
            if value is None:
                health = max(health, 1)
            sig[f"gap{i}_mm"] = 0.0 if value is None else min(max(round(value / 0.02) * 0.02,
                                                                    0.0), 81.9)
            sig[f"health{i}"] = health
        self.send("FRONT_BRAKE_GAP", sig)

    def _send_env(self, t_ns: int) -> None:
        bmp = self._fresh("bmp280", t_ns, 500_000_000)
        tmp = self._fresh("tmp007", t_ns, 2_000_000_000)

        def clamp(v: float, lo: float, hi: float) -> float:
            return min(max(v, lo), hi)

        self.send("FRONT_ENV", {
            "cabin_pressure_pa": int(clamp(round(bmp.pressure_pa), 0, 131071)) if bmp else 0,
            "cabin_temp_c": round(clamp(bmp.temperature_c, -102.4, 102.3), 1) if bmp else 0.0,
            "ir_object_temp_c": round(clamp(tmp.object_temperature_c, -102.4, 102.35) / 0.05)
            * 0.05 if tmp else 0.0,
            "ir_die_temp_c": round(clamp(tmp.die_temperature_c, -102.4, 102.35) / 0.05) * 0.05
            if tmp else 0.0,
            "bmp_health": self.device_health("bmp280") if bmp else 3,
            "tmp_health": self.device_health("tmp007") if tmp else 3,
            "counter": self._count("env"),
        })

    def summary(self) -> dict[str, Any]:
        return {"health_events": self.health_watch.summary()}

    def health_bits(self) -> int:
        bits = 0
        for i, name in enumerate(("bmp280", "tmp007", *GAP_DEVICES)):
            if self.device_health(name) >= 1:
                bits |= 1 << i
        return bits
