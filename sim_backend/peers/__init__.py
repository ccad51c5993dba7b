"""Simulated peers on the pod bus and the physics they drive.

``install_peers(pod, params)`` is the one call the integrator makes (from ``world_setup``,
before device models are mounted, so sensor models that register physics parts are stepped
after the dynamics). It creates and registers, in this stepping order:

1. ``motor_controller`` (CAN node ``mc``; brings the CAN wire up to each sub-step first), with
   its ``lim`` (``LinearInductionMotor``) and ``inverter`` (``AveragedInverter``);
2. ``brakes`` (``PneumaticBrakes``; the brake-valve GPIO model finds it as
   ``world.parts["brakes"]``);
3. ``dynamics`` (``PodDynamics``: thrust from the motor controller, friction from the brakes);
4. ``base_station`` (CAN node ``base``; arm at 0.5 s, launch at ``launch_at_s``).

Each is also put in ``pod.world.parts`` under its name. ``params`` (all optional; the
scenario-shaped dict ``sim_backend.setup.configure_world`` passes works as it is: its
``pod.mass_kg`` and ``profile.launch_at_s`` are read too)::

    {"mass_kg": 250.0,             # or {"pod": {"mass_kg": ..}}: dynamics.mass_kg
     "launch_at_s": 2.0,           # or {"profile": {"launch_at_s": ..}}: base station default
     "schedule": [(0.5, "arm"), (2.0, "launch")],   # base station schedule (overrides)
     "dynamics": {...}, "brakes": {...}, "motor_controller": {...},
     "lim": {...}, "inverter": {...}, "base_station": {...},
     "base_station_enabled": True}
"""

from __future__ import annotations

from typing import Any

from sim_backend.peers.base_station import BaseStation
from sim_backend.peers.inverter import AveragedInverter
from sim_backend.peers.lim import LinearInductionMotor
from sim_backend.peers.motor_controller import MotorController
from sim_backend.physics.brakes import PneumaticBrakes
from sim_backend.physics.pod_dynamics import PodDynamics

__all__ = ["install_peers"]


def install_peers(pod: Any, params: dict | None = None) -> dict[str, object]:
    """Create the peers and physics on ``pod`` (a ``SimPod``) and return them by name."""
    p = dict(params or {})
    world = pod.world
    inverter = AveragedInverter(p.get("inverter"))
    lim = LinearInductionMotor(p.get("lim"), inverter)
    mc = MotorController(world, pod.can, p.get("motor_controller"), lim=lim, inverter=inverter)
    brakes = PneumaticBrakes(world, p.get("brakes"))
    dyn_params = dict(p.get("dynamics") or {})
    mass = p.get("mass_kg", (p.get("pod") or {}).get("mass_kg"))
    if mass is not None:
        dyn_params.setdefault("mass_kg", float(mass))
    dynamics = PodDynamics(world, dyn_params, propulsion=mc, brakes=brakes)
    out: dict[str, object] = {"motor_controller": mc, "lim": lim, "inverter": inverter,
                              "brakes": brakes, "dynamics": dynamics}
    for part in (mc, brakes, dynamics):
        world.add_physics(part)
    if p.get("base_station_enabled", True):
        bs_params = dict(p.get("base_station") or {})
        launch = p.get("launch_at_s", (p.get("profile") or {}).get("launch_at_s"))
        if launch is not None:
            bs_params.setdefault("launch_at_s", float(launch))
        base = BaseStation(world, pod.can, p.get("schedule"), bs_params)
        world.add_physics(base)
        out["base_station"] = base
    for name, obj in out.items():
        world.parts[name] = obj
    return out
