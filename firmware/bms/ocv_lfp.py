"""The firmware's LiFePO4 OCV(SOC) curve and its derivative.

The firmware keeps its own table (it must never import the simulation): the default is the
one measured by the characterisation procedure on the HV sample cell
(``firmware.bms.cell_model.HV_CELL.ocv_points``: the relaxed voltages of an OCV test, at
the SOCs the test counted). Between the points a monotone cubic Hermite interpolant
(Fritsch-Carlson slopes) is used, so the plateau stays flat without overshoot and dOCV/dSOC
is continuous, which the EKF's measurement Jacobian needs. Beyond 0..1 the curve continues
along its end tangents. The table is injectable: pass any ascending (soc, volts) list.

Observability note: between 20 % and 90 % SOC the curve rises only ~90 mV, and around
45-55 % by under 1 mV per 5 % SOC; voltage tells the estimator little there and SOC is
carried by coulomb counting. The top knee (95-100 %) and the bottom (< 15 %) are steep.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from firmware.bms.cell_model import HV_CELL

#: the HV cell's OCV table: (state of charge as a fraction, volts), from its OCV test
LFP_OCV_POINTS: tuple[tuple[float, float], ...] = HV_CELL.ocv_points


def _knot_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Shape-preserving knot derivatives (Fritsch-Carlson, harmonic-mean form)."""
    n = len(x)
    h = np.diff(x)
    sec = np.diff(y) / h
    if n == 2:
        return np.array([sec[0], sec[0]])
    d = np.zeros(n)
    prod = sec[:-1] * sec[1:]
    w_left = 2.0 * h[1:] + h[:-1]
    w_right = h[1:] + 2.0 * h[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        inner = (w_left + w_right) / (w_left / sec[:-1] + w_right / sec[1:])
    d[1:-1] = np.where(prod > 0.0, inner, 0.0)
    ends = ((0, (h[0], h[1], sec[0], sec[1])), (n - 1, (h[-1], h[-2], sec[-1], sec[-2])))
    for end, (h0, h1, s0, s1) in ends:
        t = ((2.0 * h0 + h1) * s0 - h0 * s1) / (h0 + h1)
        if t * s0 <= 0.0:
            t = 0.0
        elif s0 * s1 < 0.0 and abs(t) > 3.0 * abs(s0):
            t = 3.0 * s0
        d[end] = t
    return d


class OcvCurve:
    """OCV(SOC), dOCV/dSOC and the inverse, vectorised over cells."""

    def __init__(self, points: Sequence[tuple[float, float]] = LFP_OCV_POINTS) -> None:
        table = np.array(sorted((float(s), float(v)) for s, v in points))
        if table.shape[0] < 2 or np.any(np.diff(table[:, 0]) <= 0.0):
            raise ValueError("an OCV table needs two or more distinct, ascending SOC points")
        if np.any(np.diff(table[:, 1]) < 0.0):
            raise ValueError("OCV must not decrease with SOC")
        x, y = table[:, 0], table[:, 1]
        d = _knot_slopes(x, y)
        h = np.diff(x)
        sec = np.diff(y) / h
        self.soc_points = x
        self.ocv_points_v = y
        # piece j (searchsorted index): j = 0 below the table, j = len(x) above it
        self._base = np.r_[x[0], x[:-1], x[-1]]
        self._a0 = np.r_[y[0], y[:-1], y[-1]]
        self._a1 = np.r_[d[0], d[:-1], d[-1]]
        self._a2 = np.r_[0.0, (3.0 * sec - 2.0 * d[:-1] - d[1:]) / h, 0.0]
        self._a3 = np.r_[0.0, (d[:-1] + d[1:] - 2.0 * sec) / h**2, 0.0]
        # (pieces, 4) coefficient rows and the piece origin, for a single gather
        self._coef = np.column_stack((self._a0, self._a1, self._a2, self._a3, self._base))

    def _piece(self, soc: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        s = np.asarray(soc, dtype=float)
        j = np.searchsorted(self.soc_points, s, side="right")
        return j, s - self._base[j]

    def ocv_v(self, soc: np.ndarray | float) -> np.ndarray:
        """Open-circuit voltage (V) at each SOC."""
        j, u = self._piece(soc)
        return self._a0[j] + u * (self._a1[j] + u * (self._a2[j] + u * self._a3[j]))

    def docv_dsoc(self, soc: np.ndarray | float) -> np.ndarray:
        """Slope dOCV/dSOC (V per unit SOC) at each SOC."""
        j, u = self._piece(soc)
        return self._a1[j] + u * (2.0 * self._a2[j] + 3.0 * self._a3[j] * u)

    def ocv_and_slope(self, soc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """OCV and slope at once, with a single table look-up (the EKF's hot path)."""
        c = self._coef[self.soc_points.searchsorted(soc, "right")].T
        u = soc - c[4]
        a3u = c[3] * u
        v = c[0] + u * (c[1] + u * (c[2] + a3u))
        g = c[1] + u * (2.0 * c[2] + 3.0 * a3u)
        return v, g

    def soc_from_ocv(self, ocv_v: np.ndarray | float, iterations: int = 48) -> np.ndarray:
        """Inverse by vectorised bisection over the table span (clipped to 0..1).

        In the plateau the inverse is ill-conditioned: use it only at rest and only
        with a covariance that reflects the local slope."""
        v = np.asarray(ocv_v, dtype=float)
        lo = np.full(v.shape, self.soc_points[0])
        hi = np.full(v.shape, self.soc_points[-1])
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            above = self.ocv_v(mid) > v
            hi = np.where(above, mid, hi)
            lo = np.where(above, lo, mid)
        return np.clip(0.5 * (lo + hi), 0.0, 1.0)


#: the default curve, built once
LFP_OCV = OcvCurve()
