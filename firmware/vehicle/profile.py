"""The planned run and the nominal braking trigger."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RunPlan:
    """Accelerate at ``accel_mps2`` to ``top_speed_mps``, coast, brake to stop at
    ``stop_target_m`` (track length minus a margin)."""

    accel_mps2: float = 4.0
    top_speed_mps: float = 25.0
    brake_decel_mps2: float = 8.0
    stop_target_m: float = 1150.0
    #: extra distance covered while the brakes build up (actuator lag), s
    brake_lag_s: float = 0.15

    def planned_speed(self, t_since_launch_s: float) -> float:
        return min(self.accel_mps2 * max(t_since_launch_s, 0.0), self.top_speed_mps)

    def planned_accel(self, t_since_launch_s: float, coasting: bool, braking: bool) -> float:
        if braking:
            return -self.brake_decel_mps2
        if coasting or self.planned_speed(t_since_launch_s) >= self.top_speed_mps:
            return 0.0
        return self.accel_mps2

    def braking_distance_m(self, v_mps: float) -> float:
        v = max(v_mps, 0.0)
        return v * v / (2.0 * self.brake_decel_mps2) + v * self.brake_lag_s

    def should_brake(self, x_m: float, v_mps: float) -> bool:
        """Nominal braking starts when position plus braking distance reaches the stop."""
        return x_m + self.braking_distance_m(v_mps) >= self.stop_target_m
