"""Battery pack models (simulation truth): LiFePO4 cells, OCV curve, faults."""

from sim_backend.battery.ocv import LFP_OCV_TABLE, OcvTable
from sim_backend.battery.pack import LV_CELL, BatteryPack, CellParams, CellSpread

__all__ = ["LFP_OCV_TABLE", "LV_CELL", "BatteryPack", "CellParams", "CellSpread", "OcvTable"]
