"""Physics components of the simulated pod: longitudinal dynamics and pneumatic brakes."""

from sim_backend.physics.brakes import PneumaticBrakes
from sim_backend.physics.pod_dynamics import PodDynamics

__all__ = ["PneumaticBrakes", "PodDynamics"]
