"""Every device model the simulator has, by the compatible string of the chip it mimics."""

from __future__ import annotations

import importlib
import pkgutil
from functools import cache

import sim_backend.models as models
from sim_backend.device_model import DeviceModel


@cache
def model_classes() -> dict[str, type[DeviceModel]]:
    found: dict[str, type[DeviceModel]] = {}
    for info in sorted(pkgutil.iter_modules(models.__path__), key=lambda i: i.name):
        if info.name == "registry" or info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"sim_backend.models.{info.name}")
        for obj in vars(mod).values():
            if (isinstance(obj, type) and issubclass(obj, DeviceModel) and obj.compatible
                    and obj.__module__ == mod.__name__):
                other = found.get(obj.compatible)
                if other is not None and other is not obj:
                    raise RuntimeError(f"{obj.compatible} claimed twice")
                found[obj.compatible] = obj
    return found
