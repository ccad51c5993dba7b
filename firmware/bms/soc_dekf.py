"""State of charge by a dual extended Kalman filter, vectorised across the cells.

Formulation after Plett (2004), "EKF for BMS of LiPB-based HEV battery packs, Part 3: state
and parameter estimation": two EKFs run side by side for every cell, sharing one innovation.

* State filter, x = [SOC, V1, V2, b] (V2 dropped when ``n_rc = 1``, b when
  ``voltage_bias_std_v = 0``), on a Thevenin model with two RC branches (time constants
  fixed in the configuration) and a slowly wandering voltage bias b::

      SOC_k = SOC_{k-1} - eta * i_k * dt / (3600 * Q)           (i > 0: discharge)
      V1_k  = a1 * V1_{k-1} + R1 * (1 - a1) * i_k,   a1 = exp(-dt / tau1)
      V2_k  = a2 * V2_{k-1} + R2 * (1 - a2) * i_k,   a2 = exp(-dt / tau2)
      b_k   = b_{k-1} + w_b
      y_k   = OCV(SOC_k) - V1_k - V2_k - R0 * i_k + b_k

  The transition is linear in x, so F = A = diag(1, a1, a2, 1); the measurement Jacobian is
  H_x = [dOCV/dSOC, -1, -1, 1].
* Parameter filter, theta = [R0, R1, Q_ah], random walk theta_k = theta_{k-1} + w_k, with
  the measurement Jacobian taken as the *total* derivative of y with respect to theta,
  H_theta = dg/dtheta + H_x * dx_k^-/dtheta. The state sensitivities are propagated as
  dx_k^-/dtheta = df/dtheta + A * dx_{k-1}^+/dtheta and
  dx_k^+/dtheta = dx_k^-/dtheta - K_x * H_theta (the dK/dtheta term is neglected, as Plett
  does). A parameter with zero initial and process variance stays fixed.

Every cell's small filter is updated at once with numpy array operations on (nx, N) and
(nx, nx, N) arrays; there is no Python loop over cells. The measurement is a scalar per cell,
so the update is a rank-one correction.

Why the bias state b. Errors that do not average out -- the OCV table's error at this SOC
(the table is the sample cell's, not this cell's), the cell monitor's offset, and above all
the current sensor's zero error seen through the cell's resistance (a Hall sensor's
+/-0.5 A zero error is +/-1.4 mV on a 2.8 mOhm cell) -- are the same sample after sample. A
filter that calls them white noise averages them away and, on the LFP plateau where
1 mV is 3-10 % SOC, walks the SOC until the model explains them: the pod run read 3 % high
that way. With b in the state (prior ``voltage_bias_std_v``, combined with
``current_offset_std_a`` times the cell's resistance) such an error is explained by b as
well as by SOC, so the SOC moves on voltage only as far as the local OCV slope makes the
voltage tell SOC apart from a bias: on the plateau it is carried by coulomb counting and
its covariance stays as wide as the truth allows; at a knee the slope pins SOC and b.

Start-up (``init_from_rest_voltages``): a rested cell's voltage is its OCV minus the rest
current times its resistance. The rest current is not taken from the current sensor (whose
zero error is what must be kept out): a discharge load at rest only makes the voltage, and
so the SOC read from it, lower -- the start errs on the low side. The SOC's prior sigma is
the half-width of the SOC interval consistent with the voltage's uncertainty through the
OCV curve (not a local slope), and SOC and b start correlated as one voltage reading makes
them, so the next readings move SOC only as far as they say something new.

Reporting (``soc_lower`` / ``pack_soc_conservative``): a BMS reports what it can vouch for:
the pack SOC is the weakest cell's lower confidence bound (SOC minus ``report_sigmas``
times its sigma, combined with the OCV table's own SOC uncertainty), never the mean.

One robustness addition (``adaptive_soc``): after a first update in a steep region the SOC
variance can collapse around a wrong value sitting on the plateau (the gain there is ~0). A
slow moving average of the normalised innovation squared (NIS, ~1 for a consistent filter)
is kept per cell; while it stays above ``nis_gate`` extra SOC process noise is injected so
the filter can move again -- but not while the model is known to be poor (under load and in
the relaxation after it, ``model_error_ohm`` times the decaying current envelope above the
measurement noise): a residual there is the RC model's, not a wrong SOC's (against PyBaMM's
cell such residuals boosted SOC 3-5 % high after a pulse). Disable it, b, and the
current-offset and capacity-uncertainty terms to get the textbook DEKF (the filterpy
equivalence tests do).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from firmware.bms.cell_model import HV_CELL, CellModel
from firmware.bms.ocv_lfp import LFP_OCV, OcvCurve

#: parameter vector layout
R0, R1, CAPACITY = 0, 1, 2


@dataclass(frozen=True)
class DekfConfig:
    """Model, prior and noise settings (all per cell). The cell model defaults to the
    firmware's fitted HV cell (``firmware.bms.cell_model.HV_CELL``)."""

    capacity_ah: float = HV_CELL.capacity_ah
    r0_ohm: float = HV_CELL.r0_ohm
    r1_ohm: float = HV_CELL.r1_ohm
    r2_ohm: float = HV_CELL.r2_ohm
    tau1_s: float = HV_CELL.tau1_s
    tau2_s: float = HV_CELL.tau2_s
    n_rc: int = 2
    #: charge efficiency applied to charging current (discharge is 1)
    coulomb_efficiency: float = 1.0
    # -- initial state uncertainty (1 sigma)
    soc_std0: float = 0.05
    v_rc_std0_v: float = 1.0e-3
    # -- noise
    meas_noise_v: float = 2.0e-3
    #: systematic voltage error of a cell that does not average out: its OCV against the
    #: sample cell's table, the monitor's offset (1 sigma); the bias state's prior with
    #: the current sensor's zero error below. 0 (with ``current_offset_std_a`` 0): no b
    voltage_bias_std_v: float = 1.0e-3
    voltage_bias_random_walk_v_per_sqrt_s: float = 2.0e-5
    #: the current sensor's zero error (1 sigma): seen through the cell's resistance it is
    #: a voltage bias (R0 + R1 + R2) * this; through coulomb counting an SOC drift, taken as
    #: a random walk that reaches this error's drift after ``current_offset_horizon_s``
    current_offset_std_a: float = 0.5
    current_offset_horizon_s: float = 3600.0
    #: how well a cell's capacity is known (1 sigma, relative): coulomb counting with a wrong
    #: capacity drifts by this fraction of the charge counted, taken as SOC process noise
    #: rel^2 |i| dt / (3600 Q) (the drift's variance after a whole capacity's worth of
    #: charge). Off by default: injected during the pulses, where the RC model is worst, it
    #: let model residuals move SOC (measured: 5 % put PyBaMM's cell 3.9 % high after a
    #: pulse; 2 % cut the bench's knee convergence within 300 s from 99 % to 90 % of cells);
    #: the SOC's drift over hours is carried by the current-offset term, aging by the SOH
    capacity_uncertainty_rel: float = 0.0
    #: unmodelled resistance (a pack cell's R1, R2, taus against the sample cell's: 5 %
    #: of their ~2.8 mOhm, and the RC structure): adds (this * i_env)^2 to the state
    #: filter's measurement variance, i_env being |i| with a fast rise and an exponential
    #: decay as slow as the slow RC branch, so heavy current and the relaxation after it do
    #: not push SOC around
    model_error_ohm: float = 2.0e-4
    model_error_decay_s: float = 90.0
    #: also add the parameter uncertainty seen through the output, H_theta P_theta H_theta^T
    param_uncertainty_in_state: bool = True
    #: the parameter filter's measurement variance includes the model and transient terms
    param_sees_model_error: bool = True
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
    #: the reported (conservative) SOC is the estimate minus this many sigmas ...
    report_sigmas: float = 1.0
    #: ... of the filter's SOC sigma combined with the OCV table's own SOC uncertainty (the
    #: characterisation's SOC axis: its capacity and cut-offs, the curve between its points),
    #: which a filter pinned at a knee does not see: there the table's error is all there is
    table_soc_std: float = 0.01

    @property
    def bias_std_v(self) -> float:
        """The bias state's prior sigma: the cell's own systematic error and the current
        sensor's zero error through the cell's DC resistance."""
        r_dc = self.r0_ohm + self.r1_ohm + (self.r2_ohm if self.n_rc == 2 else 0.0)
        return float(np.hypot(self.voltage_bias_std_v, r_dc * self.current_offset_std_a))


def config_for(cell: CellModel, **overrides: object) -> DekfConfig:
    """A ``DekfConfig`` for another cell type than the HV cell: its fitted model, and the
    settings given in ohms scaled by its DC resistance and those given in amps by its
    capacity (relative to ``HV_CELL``), so the filter is as confident of a small cell's
    voltage as of the HV cell's. ``overrides`` are applied last."""
    base = DekfConfig()
    k_r = (cell.r0_ohm + cell.r1_ohm + cell.r2_ohm) / (
        HV_CELL.r0_ohm + HV_CELL.r1_ohm + HV_CELL.r2_ohm)
    k_i = cell.capacity_ah / HV_CELL.capacity_ah
    kw: dict[str, object] = {
        "capacity_ah": cell.capacity_ah, "r0_ohm": cell.r0_ohm, "r1_ohm": cell.r1_ohm,
        "r2_ohm": cell.r2_ohm, "tau1_s": cell.tau1_s, "tau2_s": cell.tau2_s,
        "current_noise_a": base.current_noise_a * k_i,
        "current_offset_std_a": base.current_offset_std_a * k_i,
        "param_update_min_current_a": base.param_update_min_current_a * k_i,
        "model_error_decay_s": cell.tau2_s,
    }
    for name in ("model_error_ohm", "transient_error_ohm", "r0_std0_ohm", "r1_std0_ohm",
                 "r0_random_walk_ohm_per_sqrt_s", "r1_random_walk_ohm_per_sqrt_s"):
        kw[name] = getattr(base, name) * k_r
    kw.update(overrides)
    return replace(base, **kw)  # type: ignore[arg-type]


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
        self.bias_std_v = cfg.bias_std_v
        self.has_bias = self.bias_std_v > 0.0
        self.nx = nx = 1 + cfg.n_rc + int(self.has_bias)
        #: index of the bias state (None without one)
        self.ib = nx - 1 if self.has_bias else None
        #: the constant part of H_x: -1 for each RC voltage, +1 for the bias
        self._hc = np.array([0.0] + [-1.0] * cfg.n_rc + ([1.0] if self.has_bias else []))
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
        q_x[1 : 1 + cfg.n_rc] = cfg.v_rc_random_walk_v_per_sqrt_s**2
        if self.has_bias:
            q_x[self.ib] = cfg.voltage_bias_random_walk_v_per_sqrt_s**2
        self._q_rc = np.diag(q_x)[:, :, None]
        # the current sensor's zero error as an SOC random walk (per s, before / Q^2)
        self._q_i0 = (cfg.current_offset_std_a / 3600.0) ** 2 * cfg.current_offset_horizon_s
        self._dt_cache = -1.0
        self._i_last = 0.0
        self._i_env = 0.0
        self.innovation_v = np.zeros(n)
        self.predicted_v = np.zeros(n)
        self.steps = 0
        #: steps whose current was high enough for a parameter measurement update
        self.param_updates = 0

    # ----------------------------------------------------------------- set-up
    def reset_soc(self, soc: float | np.ndarray, std: float | np.ndarray) -> None:
        """Restart the state filter at ``soc`` (fraction) with 1-sigma ``std``; the RC
        voltages restart at 0 with their configured prior (a pack that has rested), the bias
        at 0 with its prior, uncorrelated with SOC."""
        self._x[:] = 0.0
        self._x[0] = soc
        self._px[:] = 0.0
        self._px[0, 0] = np.asarray(std, dtype=float) ** 2
        for j in range(1, 1 + self.config.n_rc):
            self._px[j, j] = self.config.v_rc_std0_v**2
        if self.has_bias:
            self._px[self.ib, self.ib] = self.bias_std_v**2

    def init_from_rest_voltages(self, cell_voltages_v: np.ndarray, sigmas: float = 1.0,
                                readings: int = 1) -> None:
        """Initialise SOC from relaxed (rest) voltages through the inverse OCV
        (``cell_voltages_v`` the mean of ``readings`` readings).

        The voltage's uncertainty is the bias prior and the readings' noise, u; the SOC
        prior sigma is half the width of the SOC interval [OCV^-1(v - u), OCV^-1(v + u)]
        (``sigmas`` times u: 1 for one sigma), so a cell on the plateau starts as uncertain
        as the curve makes it, whatever the local slope at the centre. With a bias state SOC
        and b start with the correlation the one reading gives them (SOC error = -b / slope
        for the part of u that is bias): the following readings move SOC only by what they
        add to the first."""
        cfg = self.config
        v = np.asarray(cell_voltages_v, dtype=float)
        white = cfg.meas_noise_v / np.sqrt(max(1, int(readings)))
        u = np.hypot(self.bias_std_v, white) * sigmas
        soc = self.ocv.soc_from_ocv(v)
        lo = self.ocv.soc_from_ocv(v - u)
        hi = self.ocv.soc_from_ocv(v + u)
        std = np.clip(0.5 * (hi - lo) / sigmas, 0.005, cfg.soc_std_max)
        self.reset_soc(soc, std)
        if self.has_bias:
            # the share of the voltage uncertainty that is bias: cov(SOC, b) = -rho s_soc s_b
            rho = self.bias_std_v / np.hypot(self.bias_std_v, white)
            c = -rho * std * self.bias_std_v
            self._px[0, self.ib] = c
            self._px[self.ib, 0] = c

    def _transition(self, dt_s: float) -> np.ndarray:
        if dt_s != self._dt_cache:
            cfg = self.config
            taus = np.array((cfg.tau1_s, cfg.tau2_s)[: cfg.n_rc])
            a = np.ones(self.nx)
            a[1 : 1 + cfg.n_rc] = np.exp(-dt_s / taus)
            self._a = a
            self._aa = np.outer(a, a)[:, :, None]
            self._a_col = a[:, None, None]
            self._dt_cache = dt_s
        return self._a

    def _h_dot(self, slope: np.ndarray, m: np.ndarray) -> np.ndarray:
        """H_x m for m of shape (nx, ...) with H_x = [slope, hc...] (hc = -1 RC, +1 bias)."""
        out = slope * m[0]
        for j in range(1, self.nx):
            out = out + m[j] if self._hc[j] > 0 else out - m[j]
        return out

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
        n_rc = cfg.n_rc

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
        if n_rc == 2:
            x[2] = a[2] * x[2] + (1.0 - a[2]) * cfg.r2_ohm * i_prop
        px *= self._aa
        px += self._q_rc * dt_s
        q_soc = (cfg.current_noise_a * dt_s / 3600.0) ** 2 / (q_ah * q_ah)
        q_soc = q_soc + cfg.soc_random_walk_per_sqrt_s**2 * dt_s
        if self._q_i0:
            q_soc = q_soc + self._q_i0 * dt_s / (q_ah * q_ah)
        if cfg.capacity_uncertainty_rel:
            q_soc = q_soc + cfg.capacity_uncertainty_rel**2 * np.abs(i_prop) * dt_s / (
                3600.0 * q_ah)
        if cfg.adaptive_soc:
            # not while the model is known to be poor (under load and in the relaxation
            # after it): a residual there is the model's, not a wrong SOC's
            settled = (cfg.model_error_ohm * self._i_env) ** 2 < cfg.meas_noise_v**2
            boost = (self._nis_avg > cfg.nis_gate) & (px[0, 0] < cfg.soc_std_max**2) & settled
            q_soc = q_soc + boost * (cfg.soc_boost_per_s * dt_s)
        px[0, 0] += q_soc

        # --- sensitivities of the prior state: D- = df/dtheta + A D+
        if cfg.estimate_params:
            dxd *= self._a_col
            dxd[0, CAPACITY] -= b_soc * i_prop / q_ah
            dxd[1, R1] += (1.0 - a[1]) * i_prop

        # --- output and innovation at the prior
        ocv, slope = self.ocv.ocv_and_slope(x[0])
        ri = r0 * i
        y = ocv + self._h_dot(np.zeros(1), x) - ri  # OCV - V1 - V2 + b - R0 i
        if not all_valid:
            v_meas = np.where(valid, v_meas, y)
        e = v_meas - y
        r_meas = cfg.meas_noise_v**2
        self._i_env = max(abs(i_now), self._i_env * np.exp(-dt_s / cfg.model_error_decay_s))
        r_model = (
            r_meas + (cfg.model_error_ohm * self._i_env) ** 2 + (cfg.transient_error_ohm * di) ** 2
        )
        r_state = r_model
        if cfg.estimate_params:
            # total derivative of the output wrt theta: dg/dtheta + H_x D-
            h_th = self._h_dot(slope, dxd)
            h_th[R0] -= i
            pht = pth[:, 0] * h_th[0] + pth[:, 1] * h_th[1] + pth[:, 2] * h_th[2]
            var_th = h_th[0] * pht[0] + h_th[1] * pht[1] + h_th[2] * pht[2]
            if cfg.param_uncertainty_in_state:
                r_state = r_state + var_th
        if not all_valid:  # an infinite variance: no gain, no covariance reduction
            r_state = np.where(valid, r_state, np.inf)

        # --- state measurement update (scalar measurement: rank-one)
        p_rest = self._h_dot(np.zeros(1), np.moveaxis(px, 1, 0))  # P H_x minus its SOC part
        ph = px[:, 0] * slope + p_rest
        s = self._h_dot(slope, ph) + r_state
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
                y_it = ocv_it + self._h_dot(np.zeros(1), x_it) - ri
                e_it = v_meas - y_it - self._h_dot(slope_it, d)
                ph = px[:, 0] * slope_it + p_rest
                s = self._h_dot(slope_it, ph) + r_state
                x_it = x_prior + ph * (e_it / s)
            x[:] = x_it
        k = ph / s
        px -= (ph[:, None, :] * ph[None, :, :]) / s  # bitwise symmetric

        # --- parameter measurement update with the total derivative
        if cfg.estimate_params:
            if abs(i_now) >= cfg.param_update_min_current_a:
                self.param_updates += 1
                # the same measurement error as the state filter's (a voltage read earlier than
                # the current on a ramp is no evidence of a lower R0)
                s_th = var_th + (r_model if cfg.param_sees_model_error else r_meas)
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

    def soc_lower(self, sigmas: float | None = None) -> np.ndarray:
        """Lower confidence bound of every cell's SOC: estimate minus ``sigmas`` (default
        ``report_sigmas``) sigmas of the SOC sigma and the table's (``table_soc_std``),
        within 0..1."""
        z = self.config.report_sigmas if sigmas is None else sigmas
        std = np.sqrt(np.maximum(self._px[0, 0], 0.0) + self.config.table_soc_std**2)
        return np.clip(self._x[0] - z * std, 0.0, 1.0)

    def pack_soc_conservative(self, sigmas: float | None = None) -> float:
        """What the pack can be vouched for: the weakest cell's lower bound (fraction)."""
        return float(np.min(self.soc_lower(sigmas)))

    @property
    def voltage_bias_v(self) -> np.ndarray:
        """Estimated systematic voltage error of every cell (0 without a bias state)."""
        return self._x[self.ib].copy() if self.has_bias else np.zeros(self.n_cells)

    @property
    def state(self) -> np.ndarray:
        """(N, nx) array: SOC, V1 (, V2) (, b)."""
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
    def r0_std_ohm(self) -> np.ndarray:
        """1-sigma uncertainty of every cell's R0 estimate."""
        return np.sqrt(np.maximum(self._p_theta[R0, R0], 0.0))

    @property
    def capacity_std_ah(self) -> np.ndarray:
        """1-sigma uncertainty of every cell's capacity estimate (0 while it is fixed)."""
        return np.sqrt(np.maximum(self._p_theta[CAPACITY, CAPACITY], 0.0))

    @property
    def nis_average(self) -> np.ndarray:
        """Slow average of the normalised innovation squared (about 1 when consistent)."""
        return self._nis_avg.copy()
