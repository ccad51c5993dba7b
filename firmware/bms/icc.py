"""Cell-fault detection: ICC between adjacent cells, with a load-compensated residual and
absolute / differential fallbacks.

ICC (after Li & Wang, Measurement 116 (2018) 402-411, and the system paper): every cell is
paired with its neighbour and the last cell with the first (a ring), so each cell sits in two
pairs. For a pair (x1, x2) over a moving window of n samples, Fisher's pooled-mean ICC is

    m = (1/2n) sum(x1 + x2),  R1 = x1 - m,  R2 = x2 - m
    ICC = 2 sum(R1 R2) / (sum(R1^2) + sum(R2^2))                       in [-1, 1]

Kept O(1) per sample with five running sums per pair (S1, S2, Q11, Q22, Q12; with T = S1+S2:
ICC = (2 Q12 - T^2/2n) / (Q11 + Q22 - T^2/2n)), on voltages minus a fixed reference (3.3 V)
to avoid cancellation, with an exact recompute from the window every ``recompute_every``
samples. The pooled mean makes the ICC fall when one cell of a pair develops a persistent
offset that is large against the window's common-mode excitation; a cell is flagged by ICC
only when BOTH of its pairs stay below the threshold for ``icc_sustain_samples`` samples.

What that means physically, and how this module copes:

* ICC = (Su - Sw) / (Su + Sw) with Su the energy of the pair sum around its mean and Sw the
  raw energy of the pair difference. With no excitation (rest) Su is only noise and any
  normal cell-to-cell offset drives ICC negative: each pair's ICC is gated (suspended)
  unless its window's common-mode variance is well above the noise floor, and at rest the
  detector falls back to absolute limits (under/over-voltage, always on) and a differential
  limit (deviation from the pack median beyond ``differential_limit_v``, sustained).
* Under load a cell's resistance mismatch alone makes a pair difference proportional to the
  current, and cells that drift apart in SOC differ by an OCV offset. The ICC is therefore
  fed compensated voltages: each cell's voltage minus its learnt deviation from the pack
  median (offset and load terms, see below). A healthy pair then differs by noise only;
  a fault dip stays in the compensated voltage until the slow model absorbs it (minutes),
  which is the ICC's "fault memory".
* A soft internal short of R_s drains ~3.3/R_s A; its instant signature is only
  R0 * 3.3/R_s (~4 mV at 1 ohm on a 1.3 mOhm cell), far below the tens of mV of
  common-mode excitation a pod run produces, so the ICC by itself catches only hard shorts
  and large dips. Soft shorts are caught by the ``residual`` method: per cell, the deviation
  from the pack median minus a recursive model of that deviation over a regressor shared by
  all cells, phi = [1, I, LP1(I), LP2(I), dLP1/dtau, dLP2/dtau] (so one covariance serves
  every cell; theta is a random walk), relative to the cross-cell median residual,
  high-passed against a slow baseline (drifts cancel, a step does not) and tested with a
  one-sided CUSUM for a downward shift. It arms only once the load terms are learnt.

Adaptation to the motion context received over CAN (``update_context``): a dynamics level
D in [0, 1] from motor RPM, velocity and acceleration sets the requested sampling rate
(``sample_period_s``, faster when moving) and the ICC threshold (closer to 1, i.e. tighter,
when moving). The gate never falls as the threshold tightens (it is sized so a healthy
pair still scores above the threshold), so a tighter threshold does not fire on a window
whose excitation is too small to support it.

Everything is vectorised over cells/pairs. The module reads no clock: time advances by the
``dt_s`` handed to ``update``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METHOD_ICC = "icc"
METHOD_RESIDUAL = "residual"
METHOD_DIFFERENTIAL = "differential"
METHOD_ABSOLUTE = "absolute"


# ----------------------------------------------------------------------------- ICC maths
def _median(x: np.ndarray) -> float:
    """Median of a 1-D array by partial sort (np.median's overhead is ~20x this)."""
    n = x.size
    h = n // 2
    if n % 2:
        return float(np.partition(x, h)[h])
    part = np.partition(x, (h - 1, h))
    return 0.5 * float(part[h - 1] + part[h])


def icc_direct(x1: np.ndarray, x2: np.ndarray) -> float:
    """Fisher's pooled-mean ICC of two equally long series, straight from the definition."""
    a = np.asarray(x1, dtype=float)
    b = np.asarray(x2, dtype=float)
    n = a.size
    m = (a.sum() + b.sum()) / (2.0 * n)
    r1 = a - m
    r2 = b - m
    den = float(np.sum(r1 * r1) + np.sum(r2 * r2))
    return float("nan") if den <= 0.0 else 2.0 * float(np.sum(r1 * r2)) / den


class RingIcc:
    """Moving-window ICC of every ring pair (i, i+1 mod N), O(1) per sample.

    The five sums of pair p are ``s[p], s[p+1], q[p], q[p+1], c[p]`` (the per-cell sums are
    shared by the two pairs a cell belongs to)."""

    def __init__(
        self, n_cells: int, window: int, v_ref_v: float = 3.3, recompute_every: int = 0
    ) -> None:
        if n_cells < 2:
            raise ValueError("ICC needs at least two cells")
        if window < 2:
            raise ValueError("window must hold at least two samples")
        self.n_cells = int(n_cells)
        self.window = int(window)
        self.v_ref_v = float(v_ref_v)
        self.recompute_every = int(recompute_every) if recompute_every > 0 else self.window
        self._next = (np.arange(self.n_cells) + 1) % self.n_cells
        self._buf = np.zeros((self.window, self.n_cells))
        self._s = np.zeros(self.n_cells)
        self._q = np.zeros(self.n_cells)
        self._c = np.zeros(self.n_cells)
        self._pos = 0
        self.count = 0
        self._since_recompute = 0
        self.recomputes = 0

    def reset(self) -> None:
        self._buf[:] = 0.0
        self._s[:] = 0.0
        self._q[:] = 0.0
        self._c[:] = 0.0
        self._pos = 0
        self.count = 0
        self._since_recompute = 0

    @property
    def ready(self) -> bool:
        return self.count >= self.window

    def push(self, x_v: np.ndarray) -> None:
        """Add one sample of every cell (volts)."""
        y = np.asarray(x_v, dtype=float) - self.v_ref_v
        if self.count == self.window:
            old = self._buf[self._pos]
            self._s -= old
            self._q -= old * old
            self._c -= old * old[self._next]
        else:
            self.count += 1
        self._s += y
        self._q += y * y
        self._c += y * y[self._next]
        self._buf[self._pos] = y
        self._pos = (self._pos + 1) % self.window
        self._since_recompute += 1
        if self._since_recompute >= self.recompute_every:
            self.recompute()

    def recompute(self) -> None:
        """Exact sums from the window contents (stops floating-point drift)."""
        w = self._buf[: self.count] if self.count < self.window else self._buf
        self._s = w.sum(axis=0)
        self._q = (w * w).sum(axis=0)
        self._c = (w * w[:, self._next]).sum(axis=0)
        self._since_recompute = 0
        self.recomputes += 1

    def values(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(icc, common-mode variance, differential mean square) of every pair.

        The common-mode variance is that of the pair mean (x1+x2)/2 over the window; the
        differential term is mean((x1-x2)^2) (offset included)."""
        n = float(max(self.count, 1))
        nx = self._next
        t = self._s + self._s[nx]
        qq = self._q + self._q[nx]
        t2 = t * t / (2.0 * n)
        num = 2.0 * self._c - t2
        den = qq - t2
        icc = num / np.where(den > 1e-18, den, np.nan)  # NaN where undefined, no warning
        cm_var = np.maximum((qq + 2.0 * self._c - 2.0 * t2) / (4.0 * n), 0.0)
        diff_ms = np.maximum((qq - 2.0 * self._c) / n, 0.0)
        return icc, cm_var, diff_ms


# ----------------------------------------------------------------------------- detector
@dataclass(frozen=True)
class IccConfig:
    """Detector settings. Rates in Hz, limits in V, times in s."""

    # ICC window (samples) and numerics
    window: int = 20
    recompute_every: int = 0  # 0: every ``window`` samples
    v_ref_v: float = 3.3
    # adaptation to the motion context
    rate_rest_hz: float = 1.0
    #: a BQ76940 refreshes its cell ADC every 250 ms, so 4 Hz is the realistic ceiling
    rate_max_hz: float = 4.0
    rpm_ref: float = 4000.0
    velocity_ref_mps: float = 40.0
    accel_ref_mps2: float = 4.0
    icc_threshold_rest: float = 0.3
    icc_threshold_dynamic: float = 0.6
    icc_sustain_samples: int = 3
    #: white noise of one cell reading and the largest healthy (compensated) pair offset
    noise_floor_v: float = 2.0e-3
    healthy_mismatch_v: float = 8.0e-3
    gate_min_snr: float = 25.0
    # current-normalised residual (soft-short detector)
    residual_enabled: bool = True
    #: random walk of each cell's offset from the median and of its load coefficients
    offset_walk_v_per_sqrt_s: float = 2.0e-5
    load_term_walk_v_per_sqrt_s: float = 1.0e-5
    current_scale_a: float = 100.0
    lp_tau_s: tuple[float, float] = (6.0, 90.0)
    rls_prior_v: float = 0.02
    sigma_memory_s: float = 600.0
    #: the residual is high-passed against a slow baseline (an EWMA with this time
    #: constant) so drifts (cells crossing an OCV feature at slightly different SOC,
    #: relaxation mismatch) cancel while a step (a short's instant R0 * i_short) passes;
    #: then a one-sided CUSUM for a downward shift, in units of the residual sigma
    baseline_tau_s: float = 5.0
    baseline_max_alpha: float = 0.05
    #: residual sigma widening after current steps (see _cusum_step)
    transient_error_ohm: float = 1.0e-5
    transient_tau_s: float = 1.0
    cusum_k: float = 1.0
    cusum_h: float = 10.0
    #: a sample whose current moved more than this since the previous one does not
    #: advance the CUSUM (voltage/current skew at a current step)
    slew_guard_a: float = 60.0
    warmup_samples: int = 20
    #: the residual CUSUM arms once the fast load terms (I, LP1, dLP1/dtau1) are known to
    #: this 1-sigma (V per current_scale_a); before that (typically the first one or two
    #: runs after power-up) only ICC and the absolute/differential limits protect
    arm_load_std_v: float = 1.0e-3
    # fallbacks
    rest_current_a: float = 5.0
    uv_limit_v: float = 2.3
    ov_limit_v: float = 3.75
    absolute_sustain_s: float = 1.0
    differential_limit_v: float = 0.1
    differential_sustain_s: float = 2.0


@dataclass(frozen=True)
class FlaggedCell:
    """A cell flagged as faulty: 0-based index, the method, and the detector time."""

    cell: int
    method: str
    t_s: float


@dataclass(frozen=True)
class IccResult:
    """One detector update."""

    t_s: float
    icc: np.ndarray  # per pair (i, i+1 mod N); NaN until the window is full
    threshold: float
    gated: bool  # True: no pair's gate open, ICC decisions suspended
    pair_gate_open: np.ndarray
    flagged: tuple[FlaggedCell, ...]  # latched since the last clear
    new_flags: tuple[FlaggedCell, ...]  # raised by this update
    residual_z: np.ndarray  # high-passed residual / its sigma, per cell
    cusum: np.ndarray  # downward-shift CUSUM of residual_z, per cell (flag above cusum_h)
    dynamics_level: float
    sample_period_s: float

    @property
    def flagged_cells(self) -> list[int]:
        return sorted({f.cell for f in self.flagged})


class IccDetector:
    """ICC + residual + fallback cell-fault detector over ``n_cells`` series cells."""

    def __init__(self, n_cells: int, config: IccConfig | None = None) -> None:
        self.config = cfg = config if config is not None else IccConfig()
        self.n_cells = n = int(n_cells)
        self.ring = RingIcc(n, cfg.window, cfg.v_ref_v, cfg.recompute_every)
        self._prev_pair = (np.arange(n) - 1) % n  # pair index (i-1, i) of cell i
        self.t_s = 0.0
        self._dyn = 0.0
        self._icc_count = np.zeros(n, dtype=int)
        self._abs_time = np.zeros(n)
        self._diff_time = np.zeros(n)
        self._latched: dict[tuple[int, str], FlaggedCell] = {}
        # residual model: theta (6, N) over the shared regressor phi (see _regressors);
        # P is in units of the noise floor squared, shared by all cells
        self._theta = np.zeros((6, n))
        p0 = (cfg.rls_prior_v / cfg.noise_floor_v) ** 2
        self._p = np.eye(6) * p0
        sn = cfg.noise_floor_v
        q = np.full(6, (cfg.load_term_walk_v_per_sqrt_s / sn) ** 2)
        q[0] = (cfg.offset_walk_v_per_sqrt_s / sn) ** 2
        self._q_theta = np.diag(q)
        self._lp = np.zeros(2)
        self._lp_sens = np.zeros(2)
        self._phi = np.ones(6)
        self._inv_scale = 1.0 / cfg.current_scale_a
        self._reg_dt = -1.0
        self._sigma2 = np.full(n, cfg.noise_floor_v**2)
        self._baseline = np.zeros(n)
        self._i_fast = 0.0
        # the baseline's own noise: var(r - baseline) = var(r) (1 + a / (2 - a))
        a_max = cfg.baseline_max_alpha
        self._hp_scale = float(np.sqrt(1.0 + a_max / (2.0 - a_max)))
        self._arm_p = (cfg.arm_load_std_v / cfg.noise_floor_v) ** 2
        self.residual_armed = False
        self._hp = np.zeros(n)
        self._cusum = np.zeros(n)
        self._z = np.zeros(n)
        self._i_prev = 0.0
        self.samples = 0
        self.missing_samples = 0
        self._pending_dt_s = 0.0

    # ------------------------------------------------------------------ context
    def update_context(self, rpm: float, velocity_mps: float, accel_mps2: float) -> None:
        """Motion context from the CAN bus (motor controller, pose estimator)."""
        cfg = self.config
        level = max(
            abs(rpm) / cfg.rpm_ref,
            abs(velocity_mps) / cfg.velocity_ref_mps,
            abs(accel_mps2) / cfg.accel_ref_mps2,
        )
        self._dyn = float(min(1.0, max(0.0, level)))

    @property
    def dynamics_level(self) -> float:
        return self._dyn

    @property
    def sample_period_s(self) -> float:
        """The sampling period the detector asks for in the present context."""
        cfg = self.config
        return 1.0 / (cfg.rate_rest_hz + self._dyn * (cfg.rate_max_hz - cfg.rate_rest_hz))

    @property
    def threshold(self) -> float:
        cfg = self.config
        return cfg.icc_threshold_rest + self._dyn * (
            cfg.icc_threshold_dynamic - cfg.icc_threshold_rest
        )

    def gate_variance_v2(self, threshold: float) -> float:
        """Common-mode variance a pair window needs before its ICC is trusted: enough that
        a healthy pair offset of ``healthy_mismatch_v`` still scores above ``threshold``
        (from ICC = (4s^2 - d^2) / (4s^2 + d^2 + 4 sn^2)), and at least gate_min_snr * sn^2."""
        cfg = self.config
        d2 = cfg.healthy_mismatch_v**2
        sn2 = cfg.noise_floor_v**2
        need = ((1.0 + threshold) * d2 + 4.0 * threshold * sn2) / (4.0 * (1.0 - threshold))
        return max(cfg.gate_min_snr * sn2, need)

    def clear_latched(self) -> None:
        """Operator clear: forget latched flags and restart the sustain counters."""
        self._latched.clear()
        self._icc_count[:] = 0
        self._abs_time[:] = 0.0
        self._diff_time[:] = 0.0
        self._cusum[:] = 0.0

    # ------------------------------------------------------------------ residual model
    def _regressors(self, current_a: float, dt_s: float) -> np.ndarray:
        """phi = [1, I, LP1(I), LP2(I), tau1 dLP1/dtau1, tau2 dLP2/dtau2] / scale: the
        current and first-order responses at the two RC time constants, plus their
        sensitivities to the time constant (cells differ in tau as well as in R)."""
        if dt_s != self._reg_dt:
            taus = np.array(self.config.lp_tau_s)
            self._reg_a = np.exp(-dt_s / taus)
            self._reg_b = self._reg_a * (dt_s / taus)
            self._reg_dt = dt_s
        a, b = self._reg_a, self._reg_b
        lp_old = self._lp
        self._lp = a * lp_old + (1.0 - a) * current_a
        self._lp_sens = a * self._lp_sens + b * (lp_old - current_a)
        phi = self._phi
        phi[1] = current_a
        phi[2:4] = self._lp
        phi[4:6] = self._lp_sens
        phi[1:] *= self._inv_scale
        return phi

    def _cusum_step(
        self, r: np.ndarray, sigma: np.ndarray, dt_s: float, current_a: float, slew: bool
    ) -> None:
        """High-pass the residual against its slow baseline and run the CUSUM on it.

        Right after a current step the per-cell RC response is modelled worst, so the
        residual sigma is widened by transient_error_ohm * |I - LP_fast(I)|."""
        cfg = self.config
        a = float(np.exp(-dt_s / cfg.transient_tau_s))
        self._i_fast = a * self._i_fast + (1.0 - a) * current_a
        extra = (cfg.transient_error_ohm * (current_a - self._i_fast)) ** 2
        sig = np.sqrt(sigma * sigma + extra) * self._hp_scale
        hp = (r - self._baseline) / sig
        armed = self.samples >= cfg.warmup_samples
        if not self.residual_armed:
            self._cusum[:] = 0.0
        elif armed and not slew:
            self._cusum = np.maximum(0.0, self._cusum - hp - cfg.cusum_k)
        self._hp = hp
        # the baseline averages at least ~2/baseline_max_alpha samples, so at the slow
        # rest rate a few noisy samples cannot shift it
        alpha = min(1.0 - float(np.exp(-dt_s / cfg.baseline_tau_s)), cfg.baseline_max_alpha)
        if armed:
            lim = 3.0 * sigma
            self._baseline += alpha * np.minimum(np.maximum(r - self._baseline, -lim), lim)
        else:
            self._baseline = r.copy()

    def _residual_step(self, dev: np.ndarray, current_a: float, dt_s: float) -> np.ndarray:
        """Advance the recursive model of each cell's deviation from the pack median and
        the CUSUM on its a-priori residual; returns each cell's expected deviation (what
        the ICC input has removed)."""
        cfg = self.config
        phi = self._regressors(current_a, dt_s)
        p = self._p
        p_phi = p @ phi
        gain_den = float(phi @ p_phi)
        r = dev - phi @ self._theta  # a-priori residual per cell
        sigma = np.sqrt(self._sigma2 * (1.0 + gain_den))
        self._z = r / sigma
        # the test uses the residual relative to the cross-cell median residual: what all
        # cells share (the median reference itself moving when the spread of the cells
        # changes at a current step) is not a cell fault
        r_cell = r - _median(r)
        slew = abs(current_a - self._i_prev) > cfg.slew_guard_a
        self._cusum_step(r_cell, sigma, dt_s, current_a, slew)
        # learning: a Kalman filter over theta with a random-walk model (the intercept
        # may wander as cells' SOC drift apart, the load terms barely), fed a clipped
        # (Huber) residual so one outlier cannot drag the model. Unlike exponential
        # forgetting this does not forget the load terms during a long rest. A fault step
        # is absorbed only slowly (the intercept gain is small once learnt).
        k = p_phi / (1.0 + gain_den)
        lim = 3.0 * sigma
        self._theta += k[:, None] * np.minimum(np.maximum(r, -lim), lim)[None, :]
        # symmetric by construction (outer product of one vector with itself)
        self._p = p - (p_phi[:, None] * p_phi[None, :]) / (1.0 + gain_den) + self._q_theta * dt_s
        if not self.residual_armed:
            fast = np.diag(self._p)[[1, 2, 4]]
            self.residual_armed = bool(np.all(fast < self._arm_p))
        if self.samples >= cfg.warmup_samples:
            alpha = min(1.0, dt_s / cfg.sigma_memory_s)
            r2 = np.minimum(r * r / (1.0 + gain_den), 9.0 * self._sigma2)
            self._sigma2 += alpha * (r2 - self._sigma2)
            np.maximum(self._sigma2, (0.5 * cfg.noise_floor_v) ** 2, out=self._sigma2)
        return phi @ self._theta

    # ------------------------------------------------------------------ main entry
    def update(self, cell_voltages_v: np.ndarray, current_a: float, dt_s: float) -> IccResult:
        """Process one set of cell voltages (V) with the pack current (A, + = discharge);
        ``dt_s`` is the time since the previous update. A sample with any non-finite cell
        voltage (a monitor that did not answer) changes no state: it is counted in
        ``missing_samples`` and reported as gated."""
        cfg = self.config
        v = np.asarray(cell_voltages_v, dtype=float)
        i_a = float(current_a)
        self.t_s += dt_s
        new: list[FlaggedCell] = []
        if not (np.all(np.isfinite(v)) and np.isfinite(i_a)):
            self.missing_samples += 1
            self._pending_dt_s += dt_s
            return self._result(np.full(self.n_cells, np.nan), np.zeros(self.n_cells, bool), [])
        dt_s += self._pending_dt_s  # the filters see the whole gap
        self._pending_dt_s = 0.0

        def flag(cells: np.ndarray, method: str) -> None:
            for c in np.flatnonzero(cells):
                key = (int(c), method)
                if key not in self._latched:
                    f = FlaggedCell(int(c), method, self.t_s)
                    self._latched[key] = f
                    new.append(f)

        median = _median(v)
        dev = v - median

        # --- absolute limits: always on
        out = (v < cfg.uv_limit_v) | (v > cfg.ov_limit_v)
        self._abs_time = np.where(out, self._abs_time + dt_s, 0.0)
        flag(self._abs_time >= cfg.absolute_sustain_s, METHOD_ABSOLUTE)

        # --- residual model / soft-short detector
        if cfg.residual_enabled:
            expected_dev = self._residual_step(dev, i_a, dt_s)
            flag(self._cusum > cfg.cusum_h, METHOD_RESIDUAL)
            x_icc = v - expected_dev
        else:
            x_icc = v

        # --- ICC on (load-compensated) voltages
        self.ring.push(x_icc)
        icc, cm_var, _ = self.ring.values()
        thr = self.threshold
        at_rest = abs(i_a) < cfg.rest_current_a and self._dyn == 0.0
        gate_open = (cm_var >= self.gate_variance_v2(thr)) & self.ring.ready & (not at_rest)
        pair_low = gate_open & (icc < thr)
        cell_low = pair_low & pair_low[self._prev_pair]
        self._icc_count = np.where(cell_low, self._icc_count + 1, 0)
        flag(self._icc_count >= cfg.icc_sustain_samples, METHOD_ICC)

        # --- differential limit while the pack rests (ICC is ill-conditioned there)
        if abs(i_a) < cfg.rest_current_a:
            far = np.abs(dev) > cfg.differential_limit_v
            self._diff_time = np.where(far, self._diff_time + dt_s, 0.0)
            flag(self._diff_time >= cfg.differential_sustain_s, METHOD_DIFFERENTIAL)
        else:
            self._diff_time[:] = 0.0

        self._i_prev = i_a
        self.samples += 1
        return self._result(icc if self.ring.ready else np.full_like(icc, np.nan), gate_open, new)

    def _result(self, icc: np.ndarray, gate_open: np.ndarray, new: list[FlaggedCell]) -> IccResult:
        return IccResult(
            t_s=self.t_s,
            icc=icc,
            threshold=self.threshold,
            gated=not bool(np.any(gate_open)),
            pair_gate_open=gate_open,
            flagged=tuple(sorted(self._latched.values(), key=lambda f: (f.t_s, f.cell))),
            new_flags=tuple(new),
            residual_z=self._hp.copy(),
            cusum=self._cusum.copy(),
            dynamics_level=self._dyn,
            sample_period_s=self.sample_period_s,
        )
