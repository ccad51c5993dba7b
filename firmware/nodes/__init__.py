"""The five node applications, by node name."""

from firmware.nodes.front import FrontModule
from firmware.nodes.nav import NavigationController
from firmware.nodes.power import PowerNode
from firmware.nodes.rear import RearModule
from firmware.nodes.vehicle import VehicleController

NODE_CLASSES = {
    "nav": NavigationController,
    "front": FrontModule,
    "rear": RearModule,
    "vehicle": VehicleController,
    "power": PowerNode,
}

__all__ = ["NODE_CLASSES", "FrontModule", "NavigationController", "PowerNode", "RearModule",
           "VehicleController"]
