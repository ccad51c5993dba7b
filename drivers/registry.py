"""Every driver the tree has, found by compatible string (Linux-style ``compatible``)."""

from __future__ import annotations

import importlib
import pkgutil
from functools import cache

import drivers
from drivers.base import Driver


@cache
def driver_classes() -> dict[str, type[Driver]]:
    found: dict[str, type[Driver]] = {}
    for info in sorted(pkgutil.iter_modules(drivers.__path__), key=lambda i: i.name):
        if info.name in ("base", "registry") or info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"drivers.{info.name}")
        for obj in vars(mod).values():
            if isinstance(obj, type) and issubclass(obj, Driver) and obj.compatible:
                for comp in obj.compatible:
                    other = found.get(comp)
                    if other is not None and other is not obj:
                        raise RuntimeError(f"{comp} claimed by {other.__name__} and {obj.__name__}")
                    found[comp] = obj
    return found
