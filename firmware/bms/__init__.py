"""Battery management algorithms of the power node: LFP OCV curve, dual-EKF SOC, ICC cell
fault detection and the passive balancing policy. Pure computation: no I/O, no clock."""

from firmware.bms.balancing import BalancingConfig, BalancingPolicy, make_groups
from firmware.bms.icc import (
    METHOD_ABSOLUTE,
    METHOD_DIFFERENTIAL,
    METHOD_ICC,
    METHOD_RESIDUAL,
    FlaggedCell,
    IccConfig,
    IccDetector,
    IccResult,
    RingIcc,
    icc_direct,
)
from firmware.bms.ocv_lfp import LFP_OCV, LFP_OCV_POINTS, OcvCurve
from firmware.bms.soc_dekf import DekfConfig, SocDekf

__all__ = [
    "LFP_OCV",
    "LFP_OCV_POINTS",
    "METHOD_ABSOLUTE",
    "METHOD_DIFFERENTIAL",
    "METHOD_ICC",
    "METHOD_RESIDUAL",
    "BalancingConfig",
    "BalancingPolicy",
    "DekfConfig",
    "FlaggedCell",
    "IccConfig",
    "IccDetector",
    "IccResult",
    "OcvCurve",
    "RingIcc",
    "SocDekf",
    "icc_direct",
    "make_groups",
]
