"""Battery management algorithms of the power node: LFP OCV curve, dual-EKF SOC,
internal-short detection (with the paper's ICC as a statistic) and the passive balancing
policy. Pure computation: no I/O, no clock."""

from firmware.bms.balancing import BalancingConfig, BalancingPolicy, make_groups
from firmware.bms.icc import RingIcc, icc_direct
from firmware.bms.ocv_lfp import LFP_OCV, LFP_OCV_POINTS, OcvCurve
from firmware.bms.short_detector import MonitorShortDetector, ShortDetectorConfig, ShortFlag
from firmware.bms.soc_dekf import DekfConfig, SocDekf

__all__ = [
    "LFP_OCV",
    "LFP_OCV_POINTS",
    "BalancingConfig",
    "BalancingPolicy",
    "DekfConfig",
    "MonitorShortDetector",
    "OcvCurve",
    "RingIcc",
    "ShortDetectorConfig",
    "ShortFlag",
    "SocDekf",
    "icc_direct",
    "make_groups",
]
