"""Internal-short detection on one cell monitor: every conversion, each cell against the
other cells of its own monitor, a per-cell model of that difference, a windowed step test
and a slow drift test.

Why this shape (the physics, worked out on the pod's LFP cells, R0 about 1.3 mOhm):

* A short of R_s across a cell's electrodes shows at once as a step of about
  R0 * V / (R_s + R0) in the cell's terminal voltage: 83 mV at 0.05 ohm, 4.3 mV at 1 ohm,
  2.1 mV at 2 ohm; it then grows slowly as the short current polarises the cell's RC
  branches (under 10 % in a second). Temperature is useless this fast (a 1 ohm short heats
  its cell by about 0.02 K/s). So the test is a step test on the voltage, run at every
  conversion; its resolution is set by the ADC noise.
* The reference is the mean of the OTHER cells of the same monitor: it is linear in the
  cells (a median's rank switching under load is not), uses only cells converted by the same
  chip in the same cycle, and cancels what all cells share (the load's IR drop, the OCV
  moving with SOC). What remains of a healthy cell's difference is its own mismatch: an
  offset (SOC, channel trim) and resistance and RC-time differences. That is modelled per
  cell over the regressor phi = [1, I, LP_tau1(I), LP_tau2(I), tau dLP/dtau (both),
  I_slot - I] (a Kalman filter on random-walk coefficients, one covariance per cell).
* A BQ76940 converts each input of a group of five in its own 50 ms slot, so cells of one
  chip are read up to 200 ms apart: under a 600 A/s launch that is over 100 mV of IR drop
  between slots. The caller gives each cell the mean pack current over its own slot
  (aligned to the conversion by the chip's ALERT edge); each reading is first referred to
  the cycle's mean current with a nominal resistance (``skew_ohm``), and the model's last
  coefficient learns what the cell's own resistance leaves of the skew.
* No arming gate: at a cold start the model knows nothing, and that is in P. The step test
  compares the mean of the last m residuals (m = 1..4) with a line fitted to the
  ``pre_window`` before them, so an unknown offset cancels; its variance holds the noise,
  the line's leverage and u^T P u, u being how far the regressor moved between the two
  windows: an unlearnt resistance cannot fire on a current step, it only makes the test
  less sensitive until learnt.
* The noise is measured on line (the robust spread of the residuals' first differences,
  pooled over the monitor's cells, since they share one ADC), starting from a conservative
  prior. The cells of a group being balanced are converted over 12.5 ms instead of 50 ms
  (datasheet): their noise is taken ``balancing_noise_factor`` times higher.
* A candidate step that coincides with a current change larger than
  ``hold_current_change_a`` must persist one more conversion (m = 2) before it is
  flagged: the residue of the slot skew and an unlearnt resistance both live at current
  changes. A step at steady current or at rest is flagged at the first conversion.
* Soft shorts (tens of ohms) are below one conversion's noise; the drift test runs the same
  step test on block means of ``block`` conversions (2 s) against a line over 32 s.
* A cell far off its model (``gross_v``) or flagged enters its neighbours' reference with
  its model value, and does not learn; a flagged cell stays latched (the first one names
  the fault) and the rest of its monitor is no longer flagged (its reference is damaged).

Balancing starts (50-100 mA bleed, about 0.1 mV of IR) are far below the thresholds; the
only effect the test must survive is the noisier 12.5 ms window, which it is told about.
A resistance rise (a loosening tab) is proportional to the current and is learnt by the
load coefficients while current flows; ``resistance_rise_ohm`` reports it.

Pure computation: no clock (time comes in ``t_s``), no I/O, numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METHOD_STEP = "step"
METHOD_DRIFT = "drift"
#: not a short: the window's residual follows the current (a connection's resistance
#: rising) better than a step; reported, never an emergency
METHOD_CONNECTION = "connection"
K_PHI = 7  # regressor length


@dataclass(frozen=True)
class ShortDetectorConfig:
    """Settings. Voltages in V, currents in A, times in s."""

    #: one-sided threshold of the step statistic (the false-alarm budget: 108 cells at 4 Hz
    #: for 20 h is 3e7 tests; 6.5 sigma is 4e-11 per test)
    z_threshold: float = 6.5
    #: and the step itself must be at least this large (a statistic alone could fire on a
    #: tiny step when the noise estimate is optimistic)
    min_step_v: float = 1.0e-3
    #: conversions after the step that are averaged (m = 1..post_max)
    post_max: int = 4
    #: conversions before them the reference line is fitted to
    pre_window: int = 24
    #: the reference line's slope is clipped to this (a noisy slope must not extrapolate)
    slope_clip_v_per_s: float = 1.0e-3
    #: drift test: block means of ``block`` conversions, ``drift_post_blocks`` of them
    #: against a line over ``drift_pre_blocks`` before
    block: int = 8
    drift_post_blocks: int = 5
    drift_pre_blocks: int = 16
    drift_min_step_v: float = 0.4e-3
    drift_z_threshold: float = 6.5
    #: the noise of one reading before it has been measured (conservative), its floor, and
    #: how many conversions its estimate looks back
    noise_prior_v: float = 1.0e-3
    noise_floor_v: float = 0.2e-3
    noise_window: int = 96
    #: conversions whose current moved less than this (A, from the fast mean and across the
    #: slots) measure the noise
    steady_current_a: float = 5.0
    noise_prior_weight: float = 4.0
    noise_trim: float = 5.0
    balancing_noise_factor: float = 2.0
    # model of each cell's difference from its neighbours
    lp_tau_s: tuple[float, float] = (6.0, 90.0)
    current_scale_a: float = 100.0
    offset_prior_v: float = 0.03
    #: how well the load terms can predict a current change at best (V per
    #: current_scale_a), whatever P says: the model's shape error
    model_floor_v: float = 2.0e-3
    #: prior spread of a cell's load coefficients against its neighbours (V per
    #: current_scale_a): 0.5 mOhm, wide enough for an aged cell among new ones
    load_prior_v: float = 0.05
    #: random walk of the offset (cells drift apart in SOC) and of the load terms (V per
    #: current_scale_a; a connection that loosens, temperature)
    offset_walk_v_per_sqrt_s: float = 3.0e-6
    load_walk_v_per_sqrt_s: float = 2.0e-5
    #: nominal DC resistance of a cell over a slot (the firmware's cell model: R0 plus the
    #: fast part of the RC branch), used to refer each slot's reading to the cycle's mean
    #: current, and the cell-to-cell spread of it that the test must tolerate
    skew_ohm: float = 1.4e-3
    skew_spread_ohm: float = 2.5e-4
    #: a cell this far off its model (or gross_sigma times its noise) is not trusted
    gross_v: float = 5.0e-3
    gross_sigma: float = 8.0
    #: more than this many untrusted cells at once is a monitor-wide disturbance (a bad
    #: frame, a transient): nothing is learnt from that conversion
    max_untrusted: int = 3
    hold_current_change_a: float = 20.0
    #: a cell whose step statistic is below -z_learn stops learning until it recovers
    z_learn: float = 3.0
    #: currents below this (A) enter the model as zero: at rest the sensor's noise and
    #: offset would otherwise read as excitation, and the filter would "learn" the load
    #: terms from a voltage that never responded (errors in the regressor)
    current_deadband_a: float = 3.0
    #: the model is worst right after a current change (the RC shape, the current sensor's
    #: own lag, the slot-window edges): the test's variance gains (this * |I - LP(I)|)^2,
    #: LP with ``transient_tau_s``
    transient_ohm: float = 2.0e-5
    transient_tau_s: float = 2.0
    #: a current sample's time against the cell's slot window is known to one sample
    #: period (10 ms of a 50 ms slot): a change J between two samples leaves a slot mean
    #: uncertain by about J * this, seen through skew_ohm
    timing_share: float = 0.2 / 3.0**0.5
    #: the current sensor's sampling period (s): a jump between samples over it is a slew
    sample_period_s: float = 0.01
    #: a conversion gap longer than this restarts the test windows (the history is stale)
    max_gap_s: float = 1.0


@dataclass(frozen=True)
class ShortFlag:
    """A cell flagged: index inside the monitor, method, time (s), and the step (V) and
    statistic that flagged it."""

    cell: int
    method: str
    t_s: float
    step_v: float
    z: float


@dataclass(frozen=True)
class MonitorUpdate:
    """One conversion processed."""

    t_s: float
    #: most negative step statistic of each cell over m = 1..post_max (0 before history)
    z: np.ndarray
    #: the step (V) at that m
    step_v: np.ndarray
    #: each cell's model residual (V): its difference from its neighbours minus the model
    residual_v: np.ndarray
    #: the reading with the model's expected deviation removed (what the ICC statistic
    #: takes), V
    compensated_v: np.ndarray
    noise_v: float
    new_flags: tuple[ShortFlag, ...]
    #: cells whose step statistic is below -z_suspect: the balancer leaves them alone
    suspect: np.ndarray


class MonitorShortDetector:
    """The detector for the ``n_cells`` cells of one monitor (see the module docstring)."""

    def __init__(self, n_cells: int, config: ShortDetectorConfig | None = None,
                 z_suspect: float = 3.0) -> None:
        if n_cells < 3:
            raise ValueError("a monitor needs at least three cells to compare")
        self.cfg = cfg = config if config is not None else ShortDetectorConfig()
        self.n = n = int(n_cells)
        self.z_suspect = float(z_suspect)
        self.theta = np.zeros((n, K_PHI))
        p0 = np.full(K_PHI, cfg.load_prior_v**2)
        p0[0] = cfg.offset_prior_v**2
        p0[6] = (cfg.skew_spread_ohm * cfg.current_scale_a) ** 2
        # one covariance per cell (n, K, K): a cell that skips learning (far off its model,
        # a candidate, flagged) keeps its own, growing uncertainty
        self.P = np.repeat(np.diag(p0)[None, :, :], n, axis=0)
        q = np.full(K_PHI, cfg.load_walk_v_per_sqrt_s**2)
        q[0] = cfg.offset_walk_v_per_sqrt_s**2
        self._q = np.diag(q)
        self._taus = np.array(cfg.lp_tau_s, dtype=float)
        self._lp = np.zeros(2)
        self._lp_sens = np.zeros(2)
        self._i_fast = 0.0
        self._trans2 = np.zeros(cfg.pre_window + cfg.post_max)
        h = cfg.pre_window + cfg.post_max
        self._h = h
        self._d = np.zeros((h, n))
        self._phi = np.zeros((h, n, K_PHI))
        self._t = np.zeros(h)
        self._i = np.zeros(h)
        self._bal = np.zeros((h, n), dtype=bool)
        self._count = 0
        bl = cfg.drift_pre_blocks + cfg.drift_post_blocks
        self._bl = bl
        self._bd = np.zeros((bl, n))
        self._bphi = np.zeros((bl, n, K_PHI))
        self._bt = np.zeros(bl)
        self._bcount = 0
        self._acc_d = np.zeros(n)
        self._acc_phi = np.zeros((n, K_PHI))
        self._acc_t = 0.0
        self._acc_n = 0
        self._acc_unsteady = False
        self._bsteady = np.zeros(bl, dtype=bool)
        self._diffs = np.zeros((cfg.noise_window, n))
        self._diff_ok = np.zeros((cfg.noise_window, n), dtype=bool)
        self._diff_pos = 0
        self._diff_count = 0
        self._r_prev: np.ndarray | None = None
        self._trans_prev = 0.0
        self.noise_v = cfg.noise_prior_v
        self._t_prev: float | None = None
        self.flagged = np.zeros(n, dtype=bool)
        self.flags: list[ShortFlag] = []
        #: cells whose candidate steps the current explains (a connection), reported once
        self.connection = np.zeros(n, dtype=bool)
        self.connection_flags: list[ShortFlag] = []
        self._pending = np.zeros(n, dtype=bool)
        self.conversions = 0
        self.gaps = 0
        self.disturbed = 0
        self._res0 = np.zeros(n)  # resistance coefficient when first learnt (SOH reference)
        self._res0_set = False

    # ------------------------------------------------------------------ regressors
    def _regressors(self, i_a: float, skew_a: np.ndarray, dt_s: float) -> np.ndarray:
        a = np.exp(-dt_s / self._taus)
        b = a * (dt_s / self._taus)
        lp_old = self._lp
        self._lp = a * lp_old + (1.0 - a) * i_a
        self._lp_sens = a * self._lp_sens + b * (lp_old - i_a)
        s = 1.0 / self.cfg.current_scale_a
        phi = np.empty((self.n, K_PHI))
        phi[:, 0] = 1.0
        phi[:, 1] = i_a * s
        phi[:, 2:4] = self._lp * s
        phi[:, 4:6] = self._lp_sens * s
        phi[:, 6] = skew_a * s
        return phi

    # ------------------------------------------------------------------ the test
    def _step_stat(self, r: np.ndarray, phi: np.ndarray, t: np.ndarray, m: int,
                   sigma2: np.ndarray, trans2: np.ndarray,
                   min_pre: int) -> tuple[np.ndarray, np.ndarray]:
        """Step of the mean of the last ``m`` rows of ``r`` (rows, cells) against a line
        through the rows before them, and its statistic. ``phi`` is (rows, cells, K);
        ``sigma2`` (per cell) is one row's noise variance, ``trans2`` (per row) the
        transient model error's."""
        cfg = self.cfg
        post, pre = r[-m:], r[:-m]
        w = pre.shape[0]
        if w < min_pre:
            return np.zeros(self.n), np.zeros(self.n)
        t_post, t_pre = t[-m:], t[:-m]
        tp = float(t_pre.mean())
        dt_ext = float(t_post.mean()) - tp
        r_pre_mean = pre.mean(axis=0)
        lev = 1.0 / w
        stt = 0.0
        tc = t_pre - tp
        if w >= 3:
            stt = float(tc @ tc)
            if stt > 0.0:
                slope = np.clip((tc @ (pre - r_pre_mean)) / stt, -cfg.slope_clip_v_per_s,
                                cfg.slope_clip_v_per_s)
                r_pre_mean = r_pre_mean + slope * dt_ext
                lev += dt_ext * dt_ext / stt
        step = post.mean(axis=0) - r_pre_mean
        # how far the regressor moved between the two windows, through each cell's
        # coefficient uncertainty (deliberately not relative to the regressor's own trend:
        # the model's shape errors after a current change are curved, not linear)
        u = phi[-m:].mean(axis=0) - phi[:-m].mean(axis=0)  # (cells, K)
        model2 = np.einsum("nj,njk,nk->n", u, self.P, u)
        # the model's shape is not the cells' (one tau per branch, linearised spread): however
        # well P says the coefficients are known, a current change is predicted no better
        # than model_floor_v per current_scale_a
        model2 = model2 + self.cfg.model_floor_v**2 * np.einsum("nk,nk->n", u[:, 1:6],
                                                                 u[:, 1:6])
        var = sigma2 * (1.0 / m + lev) + model2 + float(trans2[-m:].mean())
        return step, step / np.sqrt(var)

    @staticmethod
    def _follows_current(r: np.ndarray, t: np.ndarray, i_a: np.ndarray) -> bool:
        """Whether a candidate's window of residuals is a resistance moving (residual
        proportional to the current: a step in R times the current, or R rising with time
        times the current) rather than a step in the voltage. Only decided where the
        current varied enough inside the window to tell; otherwise it is a short (safe)."""
        h = r.size
        tc = t - t.mean()
        i_n = i_a / 100.0
        if float(np.ptp(i_n)) < 0.2:  # under 20 A of excitation: cannot tell
            return False
        best_step = np.inf
        base = np.column_stack([np.ones(h), tc])
        for j in range(h - 4, h):  # the step's start among the last conversions
            x = np.column_stack([base, (np.arange(h) >= j).astype(float)])
            sse = float(np.linalg.lstsq(x, r, rcond=None)[1].sum()) if h > 3 else 0.0
            best_step = min(best_step, sse)
        x = np.column_stack([base, i_n, i_n * tc])
        sse_r = float(np.linalg.lstsq(x, r, rcond=None)[1].sum())
        return sse_r < 0.25 * best_step

    def _sigma2(self, bal: np.ndarray) -> np.ndarray:
        f = np.where(bal, self.cfg.balancing_noise_factor, 1.0)
        return (self.noise_v * f) ** 2

    # ------------------------------------------------------------------ main entry
    def update(self, cell_v: np.ndarray, slot_current_a: np.ndarray, cycle_current_a: float,
               t_s: float, balancing: np.ndarray | None = None,
               current_jump_a: float | None = None,
               timing_tol_s: float = 0.0) -> MonitorUpdate:
        """One conversion: the cells' voltages (V), each cell's mean pack current over its
        own conversion slot (A, + = discharge), the mean over the whole cycle, the
        conversion's time (s), which cells' groups were being balanced, and the largest
        change between consecutive current samples over the cycle (A; None: judged from
        the slot means), and how well the conversion's time is known (s: 0 from a
        timestamped ALERT edge; a bracket between polls is far wider)."""
        cfg = self.cfg
        n = self.n
        v = np.asarray(cell_v, dtype=float)
        i_slot = np.asarray(slot_current_a, dtype=float)
        i_cyc = float(cycle_current_a)
        bal = np.zeros(n, dtype=bool) if balancing is None else np.asarray(balancing, bool)
        dt = 0.25 if self._t_prev is None else t_s - self._t_prev
        if self._t_prev is not None and (dt <= 0.0 or dt > cfg.max_gap_s):
            # a lost conversion or several: the windows no longer describe the present
            self.gaps += 1
            self._count = 0
            self._bcount = 0
            self._acc_n = 0
            self._r_prev = None
            dt = min(max(dt, 0.0), cfg.max_gap_s)
        self._t_prev = t_s
        self.conversions += 1
        dead = float(np.abs(i_slot).max(initial=abs(i_cyc))) <= cfg.current_deadband_a
        i_reg = 0.0 if dead else i_cyc
        skew = i_slot - i_cyc
        phi = self._regressors(i_reg, np.zeros(n) if dead else skew, dt)
        vt = v + cfg.skew_ohm * skew
        a_f = float(np.exp(-dt / cfg.transient_tau_s))
        self._i_fast = a_f * self._i_fast + (1.0 - a_f) * i_cyc
        trans = max(abs(i_cyc - self._i_fast), float(np.abs(skew).max()))
        if current_jump_a is None:
            slots = np.unique(i_slot)
            jump = float(np.abs(np.diff(slots)).max()) if slots.size > 1 else 0.0
        else:
            jump = float(current_jump_a)
        # a jump J between two current samples happened somewhere between them: a slot
        # mean next to it is off by up to J * sample period / slot (uniform: / sqrt(3))
        timing = cfg.timing_share * jump
        # a conversion time known only to +-tol shifts every slot window by up to tol: the
        # slot means are then off by the current's slew times tol
        slew = jump / cfg.sample_period_s
        trans2 = ((cfg.transient_ohm * trans) ** 2 + (cfg.skew_ohm * timing) ** 2
                  + (cfg.skew_ohm * slew * max(timing_tol_s, 0.0)) ** 2)
        trans = max(trans, jump)
        # pass 1: raw reference; cells far off their model enter it with their model value
        total = vt.sum()
        d = vt - (total - vt) / (n - 1)
        pred = np.einsum("nk,nk->n", phi, self.theta)
        r1 = d - pred
        p_phi = np.einsum("njk,nk->nj", self.P, phi)
        phi_p_phi = np.einsum("nj,nj->n", p_phi, phi)
        # far off means far against what the model can know: at a cold start or on the
        # first launch its load terms are unknown and every cell must learn from it
        pred_sd = np.sqrt(phi_p_phi + self.noise_v**2)
        gross = np.maximum(cfg.gross_v, cfg.gross_sigma * pred_sd)
        untrusted = self.flagged | (np.abs(r1) > gross)
        disturbed = int(untrusted.sum() - self.flagged.sum()) > cfg.max_untrusted
        if disturbed:
            self.disturbed += 1
        elif untrusted.any():
            vref = vt.copy()
            vref[untrusted] -= r1[untrusted]
            total = vref.sum()
            d = vt - (total - vref) / (n - 1)
        r = d - pred
        # history
        k = self._h
        if self._count < k:
            self._count += 1
        for arr, val in ((self._d, d), (self._phi, phi), (self._t, t_s), (self._i, i_cyc),
                         (self._bal, bal), (self._trans2, trans2)):
            arr[:-1] = arr[1:]
            arr[-1] = val
        # step test, residuals recomputed with the present model
        c = self._count
        z_min = np.zeros(n)
        step_at = np.zeros(n)
        cand = np.zeros(n, dtype=bool)
        if c >= 2:
            rows = slice(k - c, k)
            ph, th = self._phi[rows], self._t[rows]
            rh = self._d[rows] - np.einsum("hnk,nk->hn", ph, self.theta)
            for m in range(1, min(cfg.post_max, c - 1) + 1):
                sig2 = self._sigma2(self._bal[rows][-m:].any(axis=0))
                step, z = self._step_stat(rh, ph, th, m, sig2, self._trans2[rows],
                                          min_pre=1)
                hit = (z < -cfg.z_threshold) & (step < -cfg.min_step_v)
                cand |= hit
                better = z < z_min
                z_min = np.where(better, z, z_min)
                step_at = np.where(better, step, step_at)
            # a step at a current change must persist one more conversion
            if c >= 3:
                di = float(np.abs(i_slot - float(self._i[-2])).max())
                if di > cfg.hold_current_change_a:
                    held = cand & ~self._pending
                    self._pending = held
                    cand &= ~held
                else:
                    self._pending[:] = False
        new: list[ShortFlag] = []
        monitor_flagged = bool(self.flagged.any())
        for cell in np.flatnonzero(cand & ~self.flagged):
            if monitor_flagged:
                break
            if c >= 8 and self._follows_current(rh[:, cell], th, self._i[k - c:k]):
                if not self.connection[cell]:
                    self.connection[cell] = True
                    self.connection_flags.append(ShortFlag(
                        int(cell), METHOD_CONNECTION, t_s, float(step_at[cell]),
                        float(z_min[cell])))
                continue
            new.append(ShortFlag(int(cell), METHOD_STEP, t_s, float(step_at[cell]),
                                 float(z_min[cell])))
        # drift test on block means
        self._acc_d += d
        self._acc_phi += phi
        self._acc_t += t_s
        self._acc_n += 1
        self._acc_unsteady = self._acc_unsteady or trans >= cfg.steady_current_a
        if self._acc_n == cfg.block:
            bl = self._bl
            if self._bcount < bl:
                self._bcount += 1
            for arr, val in ((self._bd, self._acc_d / cfg.block),
                             (self._bphi, self._acc_phi / cfg.block),
                             (self._bt, self._acc_t / cfg.block),
                             (self._bsteady, not self._acc_unsteady)):
                arr[:-1] = arr[1:]
                arr[-1] = val
            self._acc_d[:] = 0.0
            self._acc_phi[:] = 0.0
            self._acc_t = 0.0
            self._acc_n = 0
            self._acc_unsteady = False
            mb = cfg.drift_post_blocks
            # a slow test for slow faults: only over blocks of steady current (at a current
            # change the model's own error is larger than what this test looks for)
            steady = bool(self._bsteady[bl - min(self._bcount, bl):].all())
            if self._bcount >= mb + 4 and steady and not new and not monitor_flagged:
                rows = slice(bl - self._bcount, bl)
                bph = self._bphi[rows]
                rb = self._bd[rows] - np.einsum("hnk,nk->hn", bph, self.theta)
                sig2 = self._sigma2(self._bal[-cfg.block:].any(axis=0)) / cfg.block
                step, z = self._step_stat(rb, bph, self._bt[rows], mb, sig2,
                                          np.zeros(self._bcount), min_pre=4)
                hit = (z < -cfg.drift_z_threshold) & (step < -cfg.drift_min_step_v)
                for cell in np.flatnonzero(hit & ~self.flagged):
                    new.append(ShortFlag(int(cell), METHOD_DRIFT, t_s, float(step[cell]),
                                         float(z[cell])))
                    break
        if new:
            first = new[0]
            self.flagged[first.cell] = True
            self.flags.append(first)
            new = [first]
        # noise: robust spread of the differences' first differences, pooled over the cells
        # a cell already leaning towards a step does not learn: the model would absorb the
        # very step the test is accumulating evidence of
        # nor does anyone learn from a conversion a current jump went through: when, inside
        # which slot, is uncertain, and a confident wrong lesson is worse than none
        learn = ~(untrusted | cand | self._pending | (z_min < -cfg.z_learn)) & (not disturbed)
        if jump > cfg.hold_current_change_a:
            learn[:] = False
        if self._r_prev is not None:
            pos = self._diff_pos
            self._diffs[pos] = d - self._r_prev
            # only steady conversions measure the ADC: at a current change the model's
            # own error would read as noise (and blunt the test for seconds)
            steady = trans < cfg.steady_current_a and self._trans_prev < cfg.steady_current_a
            self._diff_ok[pos] = learn & ~bal & steady
            self._diff_pos = (pos + 1) % cfg.noise_window
            self._diff_count = min(self._diff_count + 1, cfg.noise_window)
            ok = self._diff_ok[: self._diff_count]
            vals = self._diffs[: self._diff_count][ok]
            # a trimmed mean square (a step or a glitch is one large difference), with the
            # prior worth ``noise_prior_weight`` differences: a median of quantised
            # readings jumps by tens of percent from one window to the next
            vals = vals[np.abs(vals) < cfg.noise_trim * self.noise_v * np.sqrt(2.0)]
            w0 = cfg.noise_prior_weight
            var = (w0 * cfg.noise_prior_v**2 + 0.5 * float(vals @ vals)) / (w0 + vals.size)
            self.noise_v = max(cfg.noise_floor_v, float(np.sqrt(var)))
        # (first differences of the cells' differences themselves, at steady current: the
        # model's own learning at a cold start must not read as noise)
        self._r_prev = d
        self._trans_prev = trans
        # learning: a Kalman filter on each cell's coefficients
        s = phi_p_phi + self._sigma2(bal)
        if learn.any():
            g = p_phi[learn] / s[learn, None]
            self.theta[learn] += g * r[learn][:, None]
            self.P[learn] -= g[:, :, None] * p_phi[learn, None, :]
        self.P += self._q * dt
        if not self._res0_set and float(np.median(self.P[:, 1, 1])) < (
                0.1 * cfg.load_prior_v) ** 2:
            self._res0 = self.theta[:, 1].copy()
            self._res0_set = True
        suspect = (z_min < -self.z_suspect) | self.flagged
        return MonitorUpdate(t_s, z_min, step_at, r, v - pred, self.noise_v, tuple(new),
                             suspect)

    # ------------------------------------------------------------------ reports
    def resistance_rise_ohm(self) -> np.ndarray:
        """Each cell's resistance relative to its neighbours now, minus what it was when the
        model first knew it (ohm; a loosening connection rises). Zero until learnt."""
        if not self._res0_set:
            return np.zeros(self.n)
        # the I coefficient is -dR * current_scale_a (V per current_scale_a amps)
        return -(self.theta[:, 1] - self._res0) / self.cfg.current_scale_a
