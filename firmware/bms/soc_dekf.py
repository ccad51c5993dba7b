"""State of charge by a dual extended Kalman filter, vectorised across the cells.

Formulation after Plett (2004), "EKF for BMS of LiPB-based HEV battery packs, Part 3: state
and parameter estimation": two EKFs run side by side for every cell, sharing one innovation.

* State filter, x = [SOC, V1, V2] (V2 dropped when ``n_rc = 1``), on a Thevenin model with
  two RC branches (time constants fixed in the configuration)::

      SOC_k = SOC_{k-1} - eta * i_k * dt / (3600 * Q)           (i > 0: discharge)
      V1_k  = a1 * V1_{k-1} + R1 * (1 - a1) * i_k,   a1 = exp(-dt / tau1)
      V2_k  = a2 * V2_{k-1} + R2 * (1 - a2) * i_k,   a2 = exp(-dt / tau2)
      y_k   = OCV(SOC_k) - V1_k - V2_k - R0 * i_k

  The transition is linear in x, so F = A = diag(1, a1, a2); the measurement Jacobian is
  H_x = [dOCV/dSOC, -1, -1].
* Parameter filter, theta = [R0, R1, Q_ah], random walk theta_k = theta_{k-1} + w_k, with
  the measurement Jacobian taken as the *total* derivative of y with respect to theta,
  H_theta = dg/dtheta + H_x * dx_k^-/dtheta. The state sensitivities are propagated as
  dx_k^-/dtheta = df/dtheta + A * dx_{k-1}^+/dtheta and
  dx_k^+/dtheta = dx_k^-/dtheta - K_x * H_theta (the dK/dtheta term is neglected, as Plett
  does). A parameter with zero initial and process variance stays fixed.

Every cell's small filter is updated at once with numpy array operations on (N, 3) and
(N, 3, 3) arrays; there is no Python loop over cells. The measurement is a scalar per cell,
so the update is a rank-one correction.

One robustness addition (``adaptive_soc``): on LFP the OCV curve is nearly flat over most of
the range, so after a first update in a steep region the SOC variance can collapse around a
wrong value sitting on the plateau (the gain there is ~0). A slow moving average of the
normalised innovation squared (NIS, ~1 for a consistent filter) is kept per cell; while it
stays above ``nis_gate`` extra SOC process noise is injected so the filter can move again.
Disable it to get the textbook DEKF (the filterpy equivalence tests do).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware.bms.ocv_lfp import LFP_OCV, OcvCurve

#: parameter vector layout
R0, R1, CAPACITY = 0, 1, 2


@dataclass(frozen=True)
class DekfConfig:
    """Model, prior and noise settings (all per cell; nominal values of the fleet cell)."""

    capacity_ah: float = 25.0
    r0_ohm: float = 1.3e-3
    r1_ohm: float = 0.7e-3
    r2_ohm: float = 0.8e-3
    tau1_s: float = 6.0
    tau2_s: float = 90.0
    n_rc: int = 2
    #: charge efficiency applied to charging current (discharge is 1)
    coulomb_efficiency: float = 1.0
    # -- initial state uncertainty (1 sigma)
    soc_std0: float = 0.05
    v_rc_std0_v: float = 1.0e-3
    # -- noise
    meas_noise_v: float = 5.0e-3
    #: unmodelled resistance (RC structure, tau spread): adds (this * i_env)^2 to the state
    #: filter's measurement variance, i_env being |i| with a fast rise and an exponential
    #: decay, so heavy current and the relaxation after it do not push SOC around
    model_error_ohm: float = 1.0e-4
    model_error_decay_s: float = 30.0
    #: also add the parameter uncertainty seen through the output, H_theta P_theta H_theta^T
    param_uncertainty_in_state: bool = True
    #: transients are modelled worst: adds (this * (i_k - i_{k-1}))^2 as well
    transient_error_ohm: float = 5.0e-4
    #: no parameter measurement update while |i| is below this: at rest the sensor noise
    #: alone would read as "voltage does not follow current" and drag R0 towards 0
    param_update_min_current_a: float = 2.0
    current_noise_a: float = 0.5
    soc_random_walk_per_sqrt_s: float = 2.0e-6
    v_rc_random_walk_v_per_sqrt_s: float = 2.0e-4
    # -- parameter filter: initial sigma and random-walk sigma per sqrt(s); 0 = fixed
    r0_std0_ohm: float = 3.0e-4
    r1_std0_ohm: float = 2.0e-4
    capacity_std0_ah: float = 0.0
    r0_random_walk_ohm_per_sqrt_s: float = 2.0e-6
    r1_random_walk_ohm_per_sqrt_s: float = 1.0e-6
    capacity_random_walk_ah_per_sqrt_s: float = 0.0
    estimate_params: bool = True
    #: parameters are clipped to [lo, hi] times their nominal value
    param_bounds_rel: tuple[float, float] = (0.3, 3.0)
    capacity_bounds_rel: tuple[float, float] = (0.7, 1.3)
    #: Gauss-Newton iterations of the state measurement update (1 = plain EKF)
    state_update_iterations: int = 3
    # -- innovation-driven SOC covariance recovery (see module docstring)
    adaptive_soc: bool = True
    nis_time_constant_s: float = 20.0
    nis_gate: float = 3.0
    soc_boost_per_s: float = 2.0e-4
    soc_std_max: float = 0.3


class SocDekf:
    """Dual EKF SOC estimator for ``n_cells`` cells.

    Internally every array keeps the cell index last (state ``(nx, N)``, covariances
    ``(nx, nx, N)``), so each line of the filter is one numpy operation over all cells.
    """

    def __init__(
        self,
        n_cells: int,
        config: DekfConfig | None = None,
        initial_soc: float | np.ndarray = 0.5,
        ocv: OcvCurve | None = None,
    ) -> None:
        cfg = config if config is not None else DekfConfig()
        if cfg.n_rc not in (1, 2):
            raise ValueError("n_rc must be 1 or 2")
        self.config = cfg
        self.n_cells = n = int(n_cells)
        self.ocv = ocv if ocv is not None else LFP_OCV
        self.nx = nx = 1 + cfg.n_rc
        self._x = np.zeros((nx, n))
        self._px = np.zeros((nx, nx, n))
        self.reset_soc(initial_soc, cfg.soc_std0)
        nominal = np.array([cfg.r0_ohm, cfg.r1_ohm, cfg.capacity_ah])
        self._theta = np.repeat(nominal[:, None], n, axis=1)
        p0 = np.array([cfg.r0_std0_ohm, cfg.r1_std0_ohm, cfg.capacity_std0_ah]) ** 2
        q_th = (
            np.array(
                [
                    cfg.r0_random_walk_ohm_per_sqrt_s,
                    cfg.r1_random_walk_ohm_per_sqrt_s,
                    cfg.capacity_random_walk_ah_per_sqrt_s,
                ]
            )
            ** 2
        )
        if not cfg.estimate_params:
            p0[:] = 0.0
            q_th[:] = 0.0
        self._p_theta = np.repeat(np.diag(p0)[:, :, None], n, axis=2)
        self._q_theta = np.diag(q_th)[:, :, None]
        lo_r, hi_r = cfg.param_bounds_rel
        lo_q, hi_q = cfg.capacity_bounds_rel
        self._theta_lo = (nominal * np.array([lo_r, lo_r, lo_q]))[:, None]
        self._theta_hi = (nominal * np.array([hi_r, hi_r, hi_q]))[:, None]
        # sensitivity of the posterior state to theta: (nx, 3, N)
        self._dxdth = np.zeros((nx, 3, n))
        self._nis_avg = np.ones(n)
        q_x = np.zeros(nx)
        q_x[1:] = cfg.v_rc_random_walk_v_per_sqrt_s**2
        self._q_rc = np.diag(q_x)[:, :, None]
        self._dt_cache = -1.0
        self._i_last = 0.0
        self._i_env = 0.0
        self.innovation_v = np.zeros(n)
        self.predicted_v = np.zeros(n)
        self.steps = 0

    # ----------------------------------------------------------------- set-up
    def reset_soc(self, soc: float | np.ndarray, std: float | np.ndarray) -> None:
        """Restart the state filter at ``soc`` (fraction) with 1-sigma ``std``; the RC
        voltages restart at 0 with their configured prior (a pack that has rested)."""
        self._x[:] = 0.0
        self._x[0] = soc
        self._px[:] = 0.0
        self._px[0, 0] = np.asarray(std, dtype=float) ** 2
        for j in range(1, self.nx):
            self._px[j, j] = self.config.v_rc_std0_v**2

    def init_from_rest_voltages(self, cell_voltages_v: np.ndarray) -> None:
        """Initialise SOC from relaxed (rest) voltages through the inverse OCV; the prior
        sigma follows the local slope, so a cell on the plateau starts very uncertain."""
        v = np.asarray(cell_voltages_v, dtype=float)
        soc = self.ocv.soc_from_ocv(v)
        slope = np.maximum(self.ocv.docv_dsoc(soc), 1e-4)
        std = np.clip(2.0 * self.config.meas_noise_v / slope, 0.01, self.config.soc_std_max)
        self.reset_soc(soc, std)

    def _transition(self, dt_s: float) -> np.ndarray:
        if dt_s != self._dt_cache:
            cfg = self.config
            taus = np.array((cfg.tau1_s, cfg.tau2_s)[: cfg.n_rc])
            a = np.ones(self.nx)
            a[1:] = np.exp(-dt_s / taus)
            self._a = a
            self._aa = np.outer(a, a)[:, :, None]
            self._a_col = a[:, None, None]
            self._dt_cache = dt_s
        return self._a

    # ----------------------------------------------------------------- the filter
    def step(
        self,
        cell_voltages_v: np.ndarray,
        current_a: float,
        dt_s: float,
        extra_current_a: np.ndarray | float = 0.0,
        mean_current_a: float | None = None,
    ) -> np.ndarray:
        """One predict + update of every cell's state and parameter filters.

        ``cell_voltages_v``: measured cell voltages (V); ``current_a``: pack current (A,
        + = discharge) at the sample; ``dt_s``: time since the previous step;
        ``extra_current_a``: per-cell extra drain the firmware knows of (balancing bleed);
        ``mean_current_a``: the mean pack current over the interval if known (a coulomb
        counter), used for the time update instead of ``current_a``.
        A cell whose voltage is not finite (missing reading) gets the time update only.
        Returns a view of the SOC array (copy it to keep it)."""
        cfg = self.config
        v_meas = np.asarray(cell_voltages_v, dtype=float)
        valid = np.isfinite(v_meas)
        all_valid = bool(valid.all())
        i_now = float(current_a)
        i = i_now + extra_current_a  # float or (N,)
        i_prop = i if mean_current_a is None else float(mean_current_a) + extra_current_a
        di = i_now - self._i_last
        self._i_last = i_now
        a = self._transition(dt_s)
        x, px, th, pth, dxd = self._x, self._px, self._theta, self._p_theta, self._dxdth
        r0, r1, q_ah = th[R0], th[R1], th[CAPACITY]

        # --- parameter time update (random walk)
        if cfg.estimate_params:
            pth += self._q_theta * dt_s

        # --- state time update: x = A x + B(theta) i, P = A P A' + Q
        if cfg.coulomb_efficiency == 1.0:
            b_soc = (-dt_s / 3600.0) / q_ah
        else:
            eta = np.where(np.asarray(i_prop) < 0.0, cfg.coulomb_efficiency, 1.0)
            b_soc = (-dt_s / 3600.0) * eta / q_ah
        x[0] += b_soc * i_prop
        x[1] = a[1] * x[1] + (1.0 - a[1]) * r1 * i_prop
        if self.nx == 3:
            x[2] = a[2] * x[2] + (1.0 - a[2]) * cfg.r2_ohm * i_prop
        px *= self._aa
        px += self._q_rc * dt_s
        q_soc = (cfg.current_noise_a * dt_s / 3600.0) ** 2 / (q_ah * q_ah)
        q_soc = q_soc + cfg.soc_random_walk_per_sqrt_s**2 * dt_s
        if cfg.adaptive_soc:
            boost = (self._nis_avg > cfg.nis_gate) & (px[0, 0] < cfg.soc_std_max**2)
            q_soc = q_soc + boost * (cfg.soc_boost_per_s * dt_s)
        px[0, 0] += q_soc

        # --- sensitivities of the prior state: D- = df/dtheta + A D+
        if cfg.estimate_params:
            dxd *= self._a_col
            dxd[0, CAPACITY] -= b_soc * i_prop / q_ah
            dxd[1, R1] += (1.0 - a[1]) * i_prop

        # --- output and innovation at the prior. H_x = [slope, -1, -1]: products with
        # H_x are written out (slope * a[0] - a[1] - a[2]) instead of general matmuls
        ocv, slope = self.ocv.ocv_and_slope(x[0])
        ri = r0 * i
        v_rc = x[1] + x[2] if self.nx == 3 else x[1]
        y = ocv - v_rc - ri
        if not all_valid:
            v_meas = np.where(valid, v_meas, y)
        e = v_meas - y
        r_meas = cfg.meas_noise_v**2
        self._i_env = max(abs(i_now), self._i_env * np.exp(-dt_s / cfg.model_error_decay_s))
        r_state = (
            r_meas + (cfg.model_error_ohm * self._i_env) ** 2 + (cfg.transient_error_ohm * di) ** 2
        )
        if cfg.estimate_params:
            # total derivative of the output wrt theta: dg/dtheta + H_x D-
            h_th = slope * dxd[0] - (dxd[1] + dxd[2] if self.nx == 3 else dxd[1])
            h_th[R0] -= i
            pht = pth[:, 0] * h_th[0] + pth[:, 1] * h_th[1] + pth[:, 2] * h_th[2]
            var_th = h_th[0] * pht[0] + h_th[1] * pht[1] + h_th[2] * pht[2]
            if cfg.param_uncertainty_in_state:
                r_state = r_state + var_th
        if not all_valid:  # an infinite variance: no gain, no covariance reduction
            r_state = np.where(valid, r_state, np.inf)

        # --- state measurement update (scalar measurement: rank-one)
        p_rc = px[:, 1] + px[:, 2] if self.nx == 3 else px[:, 1]  # P H_x minus its SOC part
        ph = px[:, 0] * slope - p_rc
        s = slope * ph[0] - (ph[1] + ph[2] if self.nx == 3 else ph[1]) + r_state
        if cfg.state_update_iterations <= 1:
            x += ph * (e / s)
        else:
            # iterated EKF: relinearise the OCV at the updated SOC (Gauss-Newton on the
            # measurement), so a jump across a knee does not leave a covariance sized
            # for the slope at the old, wrong SOC
            x_prior = x.copy()
            x_it = x_prior + ph * (e / s)
            for _ in range(cfg.state_update_iterations - 1):
                ocv_it, slope_it = self.ocv.ocv_and_slope(x_it[0])
                d = x_prior - x_it
                d_rc = d[1] + d[2] if self.nx == 3 else d[1]
                v_rc_it = x_it[1] + x_it[2] if self.nx == 3 else x_it[1]
                e_it = v_meas - (ocv_it - v_rc_it - ri) - (slope_it * d[0] - d_rc)
                ph = px[:, 0] * slope_it - p_rc
                s = slope_it * ph[0] - (ph[1] + ph[2] if self.nx == 3 else ph[1]) + r_state
                x_it = x_prior + ph * (e_it / s)
            x[:] = x_it
        k = ph / s
        px -= (ph[:, None, :] * ph[None, :, :]) / s  # bitwise symmetric

        # --- parameter measurement update with the total derivative
        if cfg.estimate_params:
            if abs(i_now) >= cfg.param_update_min_current_a:
                s_th = var_th + r_meas
                if not all_valid:
                    s_th = np.where(valid, s_th, np.inf)
                th += pht * (e / s_th)
                pth -= (pht[:, None, :] * pht[None, :, :]) / s_th
                np.clip(th, self._theta_lo, self._theta_hi, out=th)
            # D+ = D- - K_x H_theta
            dxd -= k[:, None, :] * h_th[None, :, :]

        if cfg.adaptive_soc:
            alpha = min(1.0, dt_s / cfg.nis_time_constant_s)
            self._nis_avg += alpha * (e * e / s - self._nis_avg) * valid
        np.clip(x[0], -0.1, 1.1, out=x[0])
        self.innovation_v = e
        self.predicted_v = y
        self.steps += 1
        return x[0]

    # ----------------------------------------------------------------- outputs
    @property
    def soc(self) -> np.ndarray:
        """Estimated SOC of every cell (fraction)."""
        return self._x[0].copy()

    @property
    def soc_std(self) -> np.ndarray:
        """1-sigma SOC uncertainty of every cell."""
        return np.sqrt(np.maximum(self._px[0, 0], 0.0))

    @property
    def state(self) -> np.ndarray:
        """(N, nx) array: SOC, V1 (, V2)."""
        return self._x.T.copy()

    @property
    def state_covariance(self) -> np.ndarray:
        """(N, nx, nx) posterior covariance of every cell's state filter."""
        return np.moveaxis(self._px, 2, 0).copy()

    @property
    def params(self) -> np.ndarray:
        """(N, 3) array: R0 (ohm), R1 (ohm), capacity (Ah)."""
        return self._theta.T.copy()

    @property
    def param_covariance(self) -> np.ndarray:
        """(N, 3, 3) covariance of every cell's parameter filter."""
        return np.moveaxis(self._p_theta, 2, 0).copy()

    @property
    def r0_ohm(self) -> np.ndarray:
        return self._theta[R0].copy()

    @property
    def capacity_ah(self) -> np.ndarray:
        return self._theta[CAPACITY].copy()

    @property
    def nis_average(self) -> np.ndarray:
        """Slow average of the normalised innovation squared (about 1 when consistent)."""
        return self._nis_avg.copy()
