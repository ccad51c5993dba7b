"""Put the HV and LV packs into a simulated pod and expose one cell source per monitor."""

from __future__ import annotations

from typing import Any

from sim_backend.battery.pack import BatteryPack
from sim_backend.battery.pack_physics import PackPhysics, PackSlice


def install_packs(
    pod: Any,
    hv_cells: int = 108,
    cells_per_monitor: int = 12,
    lv_cells: int = 4,
    initial_soc: float = 0.9,
    lv_load_a: float = 3.0,
) -> dict[str, PackPhysics]:
    """HV pack split across ``hv_cells / cells_per_monitor`` BQ76940s (cell sources
    ``hv_slice_1..N`` in ``world.parts``), LV pack on one BQ76920 (``lv_slice``)."""
    world = pod.world
    if hv_cells % cells_per_monitor:
        raise ValueError(f"{hv_cells} HV cells do not split into monitors of {cells_per_monitor}")
    hv = PackPhysics(
        world,
        BatteryPack.hv(world.rng("pack:hv"), hv_cells, initial_soc=initial_soc),
        "hv_current_a",
        gated_by_contactor=True,
        name="hv",
    )
    lv = PackPhysics(
        world,
        BatteryPack.lv(world.rng("pack:lv"), lv_cells, initial_soc=initial_soc),
        "lv_current_a",
        name="lv",
    )
    world.elec.lv_current_a = lv_load_a
    world.add_physics(hv)
    world.add_physics(lv)
    for k in range(hv_cells // cells_per_monitor):
        world.parts[f"hv_slice_{k + 1}"] = PackSlice(
            hv, k * cells_per_monitor, cells_per_monitor, n_temps=3
        )
    world.parts["lv_slice"] = PackSlice(lv, 0, lv_cells, n_temps=1)
    world.parts["pack_hv"] = hv
    world.parts["pack_lv"] = lv
    world.elec.hv_bus_v = float(hv.voltages().sum())
    return {"hv": hv, "lv": lv}
