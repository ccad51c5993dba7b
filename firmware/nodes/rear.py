"""Rear sensor module (SAMA5D27): strips, wheel odometry, pressures, second IMU.

Publishes REAR_ODOMETRY, REAR_IMU and REAR_IMU_QUAT at 100 Hz, REAR_STRIP on every strip
crossing, REAR_PRESSURE at 10 Hz. The internal pressure is measured twice (BMP280 and FESTO
SPTW): ``pressure_loss`` is raised when the sensors that are alive agree it is below the limit;
one failed sensor leaves the other in charge (degraded, reported in the health field).
"""

from __future__ import annotations

from typing import Any

from firmware.nodes.health_watch import HealthWatch, watch_task
from firmware.runtime.node import Node, Task


class RearModule(Node):
    tick_hz = 100
    heartbeat_message = "HB_REAR"

    def setup(self) -> None:
        c = self.config
        self.min_internal_pa = float(c.get("min_internal_pressure_pa", 70_000.0))
        self.alarm_samples = int(c.get("alarm_samples", 3))
        self._low = 0
        self.strip_events_sent = 0
        self.probe_devices()
        self.health_watch = HealthWatch(self.devices)
        super().setup()

    def rate_table(self) -> list[Task]:
        tasks = []
        for name, rate in (("strips", 100), ("tachometer", 100), ("encoder", 100),
                           ("bno055", 100), ("hsc", 50), ("bmp280", 50), ("sptw", 20)):
            if name in self.devices:
                tasks.append(self.device_task(name, rate))
        tasks += [
            Task("alarms", 10, 100, self._alarms, "logic"),
            Task("send_odometry", 100, 200, self._send_odometry, "tx"),
            Task("send_strips", 100, 100, self._send_strips, "tx"),
            Task("send_imu", 100, 200, self._send_imu, "tx"),
            Task("send_pressure", 10, 200, self._send_pressure, "tx"),
        ]
        tasks.append(watch_task(self.health_watch))
        return tasks

    def _health(self, name: str, fresh: Any) -> int:
        h = self.device_health(name)
        return max(h, 1) if fresh is None else h

    def _alarms(self, t_ns: int) -> None:
        readings = [getattr(self._fresh(n, t_ns, 500_000_000), "pressure_pa", None)
                    for n in ("bmp280", "sptw")]
        alive = [p for p in readings if p is not None]
        if alive and all(p < self.min_internal_pa for p in alive):
            self._low += 1
        else:
            self._low = 0
        if self._low >= self.alarm_samples:
            self.raise_emergency("pressure_loss", int(min(alive) // 100), t_ns)

    def _send_odometry(self, t_ns: int) -> None:
        tach = self._fresh("tachometer", t_ns)
        drv = self.devices.get("tachometer")
        if tach is None and drv is not None and drv.health.code == 0 and \
                drv.latest is not None and drv.latest.omega_radps == 0.0 and \
                getattr(drv, "pulses", None) == drv.latest.pulses:
            # the wheel stands still: no pulse is the measurement, and it stays valid until
            # the next pulse (the driver reports the standstill once, after its timeout);
            # from the first new pulse on, the speed is unknown until a period is measured
            tach = drv.latest
        enc = self._fresh("encoder", t_ns)
        omega = getattr(tach, "omega_radps", 0.0) if tach is not None else 0.0
        counts = getattr(enc, "total_counts", 0) if enc is not None else 0
        tach_health = self._health("tachometer", tach)
        if tach is not None and getattr(tach, "bound", False) and omega > 0.0 and \
                tach_health == 0:
            # no pulse since the last poll: the driver's value is an upper bound on a falling
            # speed, not a measurement; say so instead of handing the estimator a number
            # (a standstill after the timeout is a measurement: 0)
            tach_health = 1
        self.send("REAR_ODOMETRY", {
            "wheel_omega_radps": min(max(round(omega, 2), 0.0), 655.35),
            "encoder_counts": int(max(min(counts, 2**31 - 1), -(2**31))),
            "tach_health": tach_health,
            "encoder_health": self._health("encoder", enc),
            "counter": self._count("odo")})

    def _send_strips(self, t_ns: int) -> None:
        drv = self.devices.get("strips")
        if drv is None:
            return
        events = self.topics.get("strips")
        if events is None or self.topics.stamp("strips") != t_ns:
            return
        for ev in events if isinstance(events, list | tuple) else [events]:
            self.strip_events_sent += 1
            self.send("REAR_STRIP", {
                "strip_count": int(ev.count) & 0xFFFF,
                "t_us": (int(ev.t_ns) // 1000) & 0xFFFFFFFF,
                "sensors": min(int(getattr(ev, "sensors", 2)), 3),
                "health": self.device_health("strips"),
                "counter": self._count("strip")})

    def _send_imu(self, t_ns: int) -> None:
        s = self._fresh("bno055", t_ns)
        health = self._health("bno055", s)
        if s is not None and s.suspect:
            health = max(health, 2)
        la = s.linear_accel_mps2 if s is not None else (0.0, 0.0, 0.0)
        q = s.quaternion if s is not None else (1.0, 0.0, 0.0, 0.0)

        def c(v: float) -> float:
            return min(max(round(v, 2), -327.68), 327.67)

        self.send("REAR_IMU", {"lin_accel_x_mps2": c(la[0]), "lin_accel_y_mps2": c(la[1]),
                               "lin_accel_z_mps2": c(la[2]),
                               "calib_sys": int(s.calib[0]) if s is not None else 0,
                               "health": health, "counter": self._count("imu")})
        qs = [min(max(round(v * 16384) / 16384, -2.0), 1.99993896484375) for v in q]
        self.send("REAR_IMU_QUAT", {"qw": qs[0], "qx": qs[1], "qy": qs[2], "qz": qs[3]})

    def _send_pressure(self, t_ns: int) -> None:
        hsc = self._fresh("hsc", t_ns, 500_000_000)
        bmp = self._fresh("bmp280", t_ns, 500_000_000)
        sptw = self._fresh("sptw", t_ns, 500_000_000)

        def pa(s: Any, hi: int) -> int:
            return 0 if s is None else int(min(max(round(s.pressure_pa), 0), hi))

        self.send("REAR_PRESSURE", {
            "tube_pressure_pa": pa(hsc, 262143), "internal_bmp_pa": pa(bmp, 131071),
            "internal_sptw_pa": pa(sptw, 262143),
            "hsc_health": self._health("hsc", hsc), "bmp_health": self._health("bmp280", bmp),
            "sptw_health": self._health("sptw", sptw), "counter": self._count("p", 32)})

    def summary(self) -> dict[str, Any]:
        return {"health_events": self.health_watch.summary()}

    def health_bits(self) -> int:
        bits = 0
        for i, name in enumerate(("strips", "tachometer", "encoder", "bno055", "hsc", "bmp280",
                                  "sptw")):
            if self.device_health(name) >= 1:
                bits |= 1 << i
        return bits
