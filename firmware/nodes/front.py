"""Front sensor module (SAMA5D27): brake-actuator displacement, cabin housekeeping.

Reads the four optoNCDT 1700-50 (brake actuators, 100 Hz), the TMP007 (IR temperature of the
battery bay wall, 10 Hz) and the BMP280 (cabin pressure, 25 Hz). Publishes FRONT_BRAKE_GAP at
100 Hz and FRONT_ENV at 10 Hz. Raises ``over_temperature`` when the IR temperature stays above
its limit and ``pressure_loss`` when the cabin pressure stays below its limit.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from firmware.runtime.node import Node, NodeConfig

GAP_DEVICES = ("ild1", "ild2", "ild3", "ild4")


class FrontModule(Node):
    tick_hz = 100
    heartbeat_message = "HB_FRONT"

    class Config(NodeConfig):
        #: IR temperature of the battery bay wall above which ``over_temperature`` is raised
        over_temp_c: float = Field(70.0, gt=-100.0, lt=200.0)
        #: cabin pressure below which ``pressure_loss`` is raised
        min_cabin_pressure_pa: float = Field(70_000.0, ge=0.0, le=200_000.0)
        #: consecutive alarm checks (10 Hz) beyond a limit before the emergency
        alarm_samples: int = Field(3, ge=1, le=100)

    cfg: Config
    #: poll order; the rates are the board file's (the BMP280's 50 Hz: in forced mode one poll
    #: triggers a conversion and the next, 20 ms later, collects it, so 25 samples a second)
    DEVICES = (*GAP_DEVICES, "bmp280", "tmp007")
    TASKS = (  # name, Hz, budget us, phase, method
        ("alarms", 10, 100, "logic", "_alarms"),
        ("send_gaps", 100, 200, "tx", "_send_gaps"),
        ("send_env", 10, 200, "tx", "_send_env"),
    )

    def setup(self) -> None:
        # the limits the run's telemetry draws (alarm_limits)
        self.over_temp_c = self.cfg.over_temp_c
        self.min_cabin_pa = self.cfg.min_cabin_pressure_pa
        self._hot = 0
        self._low = 0
        super().setup()

    def _alarms(self, t_ns: int) -> None:
        tmp = self._fresh("tmp007", t_ns, 2_000_000_000)
        if tmp is not None:
            self._hot = self._hot + 1 if tmp.object_temperature_c > self.over_temp_c else 0
            if self._hot >= self.cfg.alarm_samples:
                self.raise_emergency("over_temperature", int(tmp.object_temperature_c), t_ns)
        bmp = self._fresh("bmp280", t_ns, 500_000_000)
        if bmp is not None:
            self._low = self._low + 1 if bmp.pressure_pa < self.min_cabin_pa else 0
            if self._low >= self.cfg.alarm_samples:
                self.raise_emergency("pressure_loss", int(bmp.pressure_pa // 100), t_ns)

    def _send_gaps(self, t_ns: int) -> None:
        sig: dict[str, Any] = {"counter": self._count("gap")}
        for i, name in enumerate(GAP_DEVICES, start=1):
            s = self._fresh(name, t_ns, 50_000_000)
            value = getattr(s, "distance_mm", None) if s is not None else None
            sig[f"gap{i}_mm"] = 0.0 if value is None else value
            # a sample without a distance (out of range) is no measurement: stale
            sig[f"health{i}"] = self.sensor_code(name, s if value is not None else None)
        self.send("FRONT_BRAKE_GAP", sig)

    def _send_env(self, t_ns: int) -> None:
        bmp = self._fresh("bmp280", t_ns, 500_000_000)
        tmp = self._fresh("tmp007", t_ns, 2_000_000_000)
        self.send("FRONT_ENV", {
            "cabin_pressure_pa": bmp.pressure_pa if bmp else 0,
            "cabin_temp_c": bmp.temperature_c if bmp else 0.0,
            "ir_object_temp_c": tmp.object_temperature_c if tmp else 0.0,
            "ir_die_temp_c": tmp.die_temperature_c if tmp else 0.0,
            "bmp_health": self.sensor_code("bmp280", bmp),
            "tmp_health": self.sensor_code("tmp007", tmp),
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
