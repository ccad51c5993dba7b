"""Joint pose estimator ("ours"): one filter over all navigation sensors.

State, kept in the *encoder frame* (index: meaning, unit):

    0 xi     encoder-frame position (1 + s) x, m         (x: true position from the start)
    1 u      encoder-frame velocity (1 + s) v, m/s
    2 alpha  encoder-frame acceleration (1 + s) a, m/s^2
    3 b1     IMU1 bias, m/s^2
    4 b2     IMU2 bias, m/s^2
    5 s      encoder-wheel scale error (radius error of the encoder wheel)
    6 t      tach-wheel scale error

Why the encoder frame: the encoder resolves 0.15 mm while the true position is uncertain by s x
(decimetres before the first strip).  In true-frame coordinates its model (1 + s) x is bilinear
and a first-order EKF update becomes inconsistent (NEES of (x, s) grows without bound); in the
encoder frame the encoder is linear (z = xi) and the bilinear terms move to sensors whose noise
dwarfs the products of uncertainties (IMU: alpha / (1 + s); tach; strips).  Outputs and the
``state``/``covariance`` properties are converted back: x = xi / (1 + s), v = u / (1 + s),
a = alpha / (1 + s), covariances through the Jacobian of that map.

Process model: constant acceleration over a step with alpha driven by white jerk (``continuous``:
PSD ``accel_rw_sigma**2``; ``piecewise``: an increment of variance ``accel_rw_sigma**2 dt`` at the
start of the step, which matches a piecewise-constant truth); biases and scales are random walks.
On ticks without any IMU the jerk PSD is ``accel_rw_sigma_no_imu**2``: nothing then observes the
acceleration directly, so the model itself must cover brake onsets and thrust cut-offs.

Measurements (scalar EKF updates, in this order each tick):

    plan     z = alpha / (1 + s)           (``plan_mode``: always / only without IMU / off),
             R = sigma_plan^2 max(1, plan_corr_s / dt): the plan error is time-correlated
    IMUs     z_i = alpha / (1 + s) + b_i, R_i = sigma_i^2 + lsb^2/12.  Both in gate: their
             inverse-variance combination (every tick) and their difference b1 - b2 (every
             ``imu_diff_decimation`` ticks); the two are uncorrelated, so this equals the
             sequential update of z1 and z2.
    encoder  z = (counts + 1/2) 2 pi R / N = xi
    tach     z = omega = (1 + t) u / ((1 + s) R), R = (frac omega)^2 + abs^2, or
             (omega_min / 2)^2 for a zero reading (|v| below the pulse timer's range)
    strip j  z = s_j = x(t_edge) = (xi - u tau - alpha tau^2 / 2) / (1 + s), tau = t - t_edge

Robustness:

* chi-square gating of every update (``gate_chi2``, 1 dof; 9 = 3 sigma);
* manoeuvres: when the acceleration sources (IMUs, plan) agree with each other but all disagree
  with the prediction, the acceleration covariance is inflated (as a jump at an unknown time
  inside the step) instead of rejecting them; a single source must disagree
  ``maneuver_confirm_steps`` ticks in a row;
* wheel slip: when the EWMA of the tachometer's normalised innovation exceeds ``slip_enter``, or
  ``slip_reject_run`` samples in a row are gated, the tach is marked as slipping; it is not used
  until it has agreed again for ``slip_clear_steps`` ticks (zero readings, |v| below the pulse
  timer's range, only let the EWMA decay).  A tach "slipping" while the encoder is persistently
  gated too counts as divergence, not slip;
* dropouts: any sensor may be ``None``; the filter runs on what is left and reports in
  ``active_sources`` the sources that are present and healthy (not persistently gated, tach not
  slipping).  With ``tach_fusion="backup"`` the tach is fused only once the encoder has not been
  fused for ``tach_backup_after`` ticks (while the encoder works the tach carries < 0.1 % of its
  information) but it is checked every tick;
* strips: an edge is associated with the nearest strip index j not yet seen only if
  |x_pred - s_j| < k sqrt(var) and < ``strip_window_m``; each index is used once and indices only
  increase, so a strip may be missed but is never counted twice or invented;
* divergence: ``"innovation"`` when at least min(``divergence_min_sources``, sources reporting)
  sources have ``innovation_max_gated`` of their last ``innovation_window`` samples gated, or
  when the encoder has been reporting but rejected for ``position_source_timeout_s`` with no strip
  confirming the filter meanwhile (a lone disagreeing encoder is isolated, not trusted, but not
  ignored for ever);
  ``"no_position_source"`` when neither an accepted encoder sample nor a strip has fixed the
  position for ``position_source_timeout_s`` of moving time (|v| > ``still_speed_mps``).
  The flag follows the condition (it is not latched here; the safety chain latches).

The production path keeps the 28 distinct covariance entries in local floats and writes every
update out (no numpy), which is what makes it several times cheaper than a numpy/filterpy filter
of the same size.  Until the tach is first fused, the tach scale t is exactly uncorrelated with
the other states (no update or prediction couples it), so its row is skipped; this is exact.
With ``gate_chi2=None``, no manoeuvre or slip logic and both scale priors 0 it is exactly a linear
Kalman filter (tests check it against filterpy).
"""

from __future__ import annotations

import math

import numpy as np

from firmware.nav.types import (
    ALL_SOURCES,
    REASON_INNOVATION,
    REASON_NO_POSITION,
    NavInputs,
    PoseEstimate,
    PoseEstimatorConfig,
)

N_STATES = 7
STATE_NAMES = ("x", "v", "a", "b1", "b2", "s", "t")  # of the true-frame ``state`` property

_BIT = {name: 1 << i for i, name in enumerate(ALL_SOURCES)}
_SOURCE_SETS = tuple(
    frozenset(n for n in ALL_SOURCES if m & _BIT[n]) for m in range(1 << len(ALL_SOURCES))
)
_B_PLAN, _B_IMU1, _B_IMU2 = _BIT["plan"], _BIT["imu1"], _BIT["imu2"]
_B_TACH, _B_ENC, _B_STRIPS = _BIT["tach"], _BIT["encoder"], _BIT["strips"]

# measurement kinds: index into ``PoseEstimator.gated`` and the innovation windows
K_PLAN, K_IMU1, K_IMU2, K_TACH, K_ENC = 0, 1, 2, 3, 4

# flat upper-triangle index of P[i][j]
_UT = [[0] * N_STATES for _ in range(N_STATES)]
_k = 0
for _i in range(N_STATES):
    for _j in range(_i, N_STATES):
        _UT[_i][_j] = _UT[_j][_i] = _k
        _k += 1
del _k, _i, _j
_I_XX = _UT[0][0]
_I_VV = _UT[1][1]


class PoseEstimator:
    """Gated joint Kalman filter over [xi, u, alpha, b1, b2, s, t] (see module doc)."""

    def __init__(self, config: PoseEstimatorConfig | None = None) -> None:
        cfg = config if config is not None else PoseEstimatorConfig()
        self.config = cfg
        r = cfg.wheel_radius_m
        self._inv_r = 1.0 / r
        self._m_per_count = 2.0 * math.pi * r / cfg.encoder_counts_per_rev
        self._enc_half = 0.5 if cfg.encoder_half_count else 0.0
        self._r_enc = (cfg.encoder_sigma_counts * self._m_per_count) ** 2
        q_lsb = cfg.imu_lsb_mps2**2 / 12.0
        self._r_imu1 = cfg.imu_sigma_mps2[0] ** 2 + q_lsb
        self._r_imu2 = cfg.imu_sigma_mps2[1] ** 2 + q_lsb
        self._r_w = 1.0 / (1.0 / self._r_imu1 + 1.0 / self._r_imu2)
        self._w1 = self._r_w / self._r_imu1
        self._w2 = self._r_w / self._r_imu2
        self._decim = cfg.imu_diff_decimation
        self._r_plan = cfg.plan_sigma_mps2**2
        self._plan_corr = cfg.plan_corr_s
        self._tach_frac2 = cfg.tach_sigma_frac**2
        self._tach_abs2 = cfg.tach_sigma_abs_radps**2
        self._tach_zero2 = (0.5 * cfg.tach_min_omega_radps) ** 2
        self._tach_min = cfg.tach_min_omega_radps
        self._tach_always = cfg.tach_fusion == "always"
        self._gate = math.inf if cfg.gate_chi2 is None else float(cfg.gate_chi2)
        self._qj = cfg.accel_rw_sigma**2
        self._qj_no_imu = max(cfg.accel_rw_sigma, cfg.accel_rw_sigma_no_imu) ** 2
        self._qb = cfg.imu_bias_rw**2
        self._qs = cfg.encoder_scale_rw**2 if cfg.encoder_scale_sigma > 0.0 else 0.0
        self._qt = cfg.tach_scale_rw**2 if cfg.tach_scale_sigma > 0.0 else 0.0
        self._piecewise = cfg.accel_noise_model == "piecewise"
        self._first_strip = (
            cfg.first_strip_m if cfg.first_strip_m is not None else cfg.strip_spacing_m
        )
        self._last_strip_j = math.floor(
            (cfg.track_length_m - self._first_strip) / cfg.strip_spacing_m + 1e-9
        )
        self._strip_var0 = cfg.strip_sigma_m**2
        self._strip_tvar = cfg.strip_time_sigma_s**2
        self._strip_window = cfg.strip_window_m
        self._strip_active_m = 2.5 * cfg.strip_spacing_m
        self._mask = (1 << cfg.innovation_window) - 1
        self._max_gated = cfg.innovation_max_gated
        # constants of the hot path, unpacked once per tick
        self._k = (
            self._gate, self._r_imu1, self._r_imu2, self._r_plan, self._plan_corr,
            cfg.plan_mode == "always", cfg.plan_mode == "fallback", cfg.maneuver_detection,
            self._mask, self._max_gated, self._w1, self._w2, self._r_w, self._decim,
            self._enc_half, self._m_per_count, self._r_enc, self._inv_r, self._tach_min,
            self._tach_zero2, self._tach_frac2, self._tach_abs2, cfg.slip_detection,
            1.0 - cfg.slip_ewma_alpha, cfg.slip_ewma_alpha, cfg.slip_enter**2, cfg.slip_exit**2,
            cfg.slip_clear_steps, cfg.slip_reject_run, self._tach_always,
            cfg.tach_backup_after, self._strip_window, self._strip_active_m,
            cfg.still_speed_mps, cfg.position_source_timeout_s, cfg.divergence_min_sources,
        )
        self._q_cache: tuple[float, tuple[float, ...]] = (-1.0, ())
        self._q_cache_no_imu: tuple[float, tuple[float, ...]] = (-1.0, ())
        self._r_plan_tick = self._r_plan
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Return to the initial state (pod at ``x0_m`` with ``v0_mps``; biases, scales zero)."""
        cfg = self.config
        self._x = [cfg.x0_m, cfg.v0_mps, cfg.a0_mps2, 0.0, 0.0, 0.0, 0.0]
        diag = (
            cfg.x0_sigma_m**2,
            cfg.v0_sigma_mps**2,
            cfg.a0_sigma_mps2**2,
            cfg.imu_bias_sigma_mps2**2,
            cfg.imu_bias_sigma_mps2**2,
            cfg.encoder_scale_sigma**2,
            cfg.tach_scale_sigma**2,
        )
        # the prior is given in the true frame; map it to the encoder frame (s = 0):
        # d(xi, u, alpha) / d(x, v, a) = 1, d(xi, u, alpha) / ds = (x0, v0, a0)
        g = np.eye(N_STATES)
        g[0, 5], g[1, 5], g[2, 5] = cfg.x0_m, cfg.v0_mps, cfg.a0_mps2
        full = g @ np.diag(diag) @ g.T
        self._p = [float(full[i, j]) for i in range(N_STATES) for j in range(i, N_STATES)]
        self._t_ns: int | None = None
        self._win = [0, 0, 0, 0, 0]
        self._dsum = 0.0
        self._enc_gap = 0
        self._dn = 0
        self._acc_run = 0
        self._man_ticks = 1
        self._enc_bad_s = 0.0
        self._slipping = False
        self._t_coupled = False
        self._slip_ewma = 0.0
        self._slip_rej_run = 0
        self._slip_ok_run = 0
        self._set_next_strip(0)  # lowest strip index that may still be associated
        self._strips_seen = 0
        self._strips_missed = 0
        self._last_strip_x = -math.inf  # "strips" is active once a strip has been used
        self._no_pos_s = 0.0
        self.strip_log: list[tuple[int, int]] = []  # (edge t_ns, strip index) associated
        self.rejected_strip_edges = 0
        self.maneuvers = 0
        self.slip_events = 0
        self.gated = [0, 0, 0, 0, 0]  # gated-sample count per measurement kind (K_*)

    # ------------------------------------------------------------------ helpers
    def tach_variance(self, omega_radps: float) -> float:
        """Measurement variance (rad/s)^2 the filter assigns to a tach reading."""
        if -self._tach_min < omega_radps < self._tach_min:
            return self._tach_zero2
        return self._tach_frac2 * omega_radps * omega_radps + self._tach_abs2

    def encoder_position_m(self, counts: int) -> float:
        """Encoder position (m) the filter uses for a reading of ``counts``."""
        return (counts + self._enc_half) * self._m_per_count

    @property
    def imu_variances(self) -> tuple[float, float]:
        """Measurement variances (m/s^2)^2 of IMU1 and IMU2."""
        return self._r_imu1, self._r_imu2

    @property
    def encoder_variance(self) -> float:
        """Measurement variance (m^2) of an encoder position."""
        return self._r_enc

    def _process_noise(self, dt: float, no_imu: bool = False) -> tuple[float, ...]:
        qj = self._qj_no_imu if no_imu else self._qj
        if self._piecewise:
            h = 0.5 * dt * dt
            qd = qj * dt
            q = (qd * h * h, qd * h * dt, qd * h, qd * dt * dt, qd * dt, qd)
        else:
            dt2 = dt * dt
            dt3 = dt2 * dt
            q = (qj * dt3 * dt2 / 20.0, qj * dt2 * dt2 / 8.0, qj * dt3 / 6.0,
                 qj * dt3 / 3.0, qj * dt2 / 2.0, qj * dt)
        q = (*q, self._qb * dt, self._qs * dt, self._qt * dt)
        if no_imu:
            self._q_cache_no_imu = (dt, q)
        else:
            self._q_cache = (dt, q)
        return q

    # ------------------------------------------------------------------ step
    def step(self, inputs: NavInputs) -> PoseEstimate:  # noqa: C901 - one hot path, on purpose
        """Predict to ``inputs.t_ns``, fuse every available measurement, return the pose."""
        t_ns = inputs.t_ns
        dt = 0.0 if self._t_ns is None else (t_ns - self._t_ns) * 1e-9
        if dt < 0.0:
            dt = 0.0
        self._t_ns = t_ns
        (gate, r1, r2, rp, plan_corr, plan_always, plan_fallback, man_on, mask, max_g, w1, w2, rw,
         decim, enc_half, m_per_count, r_enc, inv_r, tach_min, tach_zero2, tach_frac2, tach_abs2,
         slip_on, slip_keep, slip_alpha, slip_enter2, slip_exit2, slip_clear, slip_run,
         tach_always, tach_backup_after, strip_window, strip_active_m, still, timeout,
         min_src) = self._k
        z1, z2 = inputs.imu_accel_mps2
        no_imu = z1 is None and z2 is None
        t_on = self._t_coupled  # False while the tach scale is uncorrelated with the rest
        x0, x1, x2, x3, x4, x5, x6 = self._x
        (
            p00, p01, p02, p03, p04, p05, p06, p11, p12, p13, p14, p15, p16, p22, p23, p24, p25,
            p26, p33, p34, p35, p36, p44, p45, p46, p55, p56, p66
        ) = self._p
        # ---------------- predict (a larger jerk noise when no IMU observes the acceleration)
        if dt > 0.0:
            h = 0.5 * dt * dt
            qc = self._q_cache_no_imu if no_imu else self._q_cache
            q00, q01, q02, q11, q12, q22, qb, qs, qt = (
                qc[1] if qc[0] == dt else self._process_noise(dt, no_imu)
            )
            x0 += dt * x1 + h * x2
            x1 += dt * x2
            m01 = p01 + dt * p11 + h * p12
            m02 = p02 + dt * p12 + h * p22
            m12 = p12 + dt * p22
            p00 = p00 + dt * p01 + h * p02 + dt * m01 + h * m02 + q00
            p11 = p11 + dt * p12 + dt * m12 + q11
            p01 = m01 + dt * m02 + q01
            p02 = m02 + q02
            p12 = m12 + q12
            p22 += q22
            p03 += dt * p13 + h * p23
            p04 += dt * p14 + h * p24
            p05 += dt * p15 + h * p25
            p13 += dt * p23
            p14 += dt * p24
            p15 += dt * p25
            p33 += qb
            p44 += qb
            p55 += qs
            p66 += qt
            if t_on:
                p06 += dt * p16 + h * p26
                p16 += dt * p26
        # ---------------- acceleration sources: IMU innovations against the prior
        ia = 1.0 / (1.0 + x5)  # encoder frame -> true frame
        zp = inputs.planned_accel_mps2
        use_plan = plan_always or (plan_fallback and no_imu)
        if use_plan:
            if dt > 0.0 and plan_corr > dt:
                rp *= plan_corr / dt
            self._r_plan_tick = rp
        has1 = z1 is not None
        has2 = z2 is not None
        hs = -x2 * ia * ia
        sa = ia * ia * p22 + hs * hs * p55 + 2.0 * ia * hs * p25  # common to both IMUs
        if has1:
            nu1 = z1 - x2 * ia - x3
            out1 = nu1 * nu1 > gate * (sa + p33 + 2.0 * (ia * p23 + hs * p35) + r1)
        else:
            nu1 = 0.0
            out1 = True
        if has2:
            nu2 = z2 - x2 * ia - x4
            out2 = nu2 * nu2 > gate * (sa + p44 + 2.0 * (ia * p24 + hs * p45) + r2)
        else:
            nu2 = 0.0
            out2 = True
        counts = inputs.encoder_counts
        # manoeuvre: sources agree with each other but not with the prediction
        if man_on and dt > 0.0:
            nup = zp - x2 * ia if use_plan else 0.0
            if (
                (has1 and out1)
                or (has2 and out2)
                or (use_plan and nup * nup > gate * (p22 + rp))
            ):
                # the encoder corroborates a single IMU when it disagrees with the prediction too
                if counts is not None:
                    y = (counts + enc_half) * m_per_count - x0
                    enc_out = y * y > gate * (p00 + r_enc)
                else:
                    enc_out = False
                qm = self._maneuver(
                    use_plan, has1, has2, nup, nu1, nu2, p22, p33, p34, p44, enc_out
                )
                if qm > 0.0:
                    # an acceleration jump of variance qm during the last n undetected steps
                    # (T = n dt), shaped like the process noise: at the start of T (piecewise
                    # model) or at an unknown uniform time tau in T (continuous model:
                    # E[tau] = T/2, E[tau^2] = T^2/3, ...)
                    tt = self._man_ticks * dt
                    t2 = tt * tt
                    if self._piecewise:
                        h = 0.5 * t2
                        p00 += h * h * qm
                        p01 += h * tt * qm
                        p02 += h * qm
                        p11 += t2 * qm
                        p12 += tt * qm
                    else:
                        p00 += t2 * t2 / 20.0 * qm
                        p01 += t2 * tt / 8.0 * qm
                        p02 += t2 / 6.0 * qm
                        p11 += t2 / 3.0 * qm
                        p12 += 0.5 * tt * qm
                    p22 += qm
                    sa = ia * ia * p22 + hs * hs * p55 + 2.0 * ia * hs * p25
                    if has1:
                        out1 = nu1 * nu1 > gate * (sa + p33 + 2.0 * (ia * p23 + hs * p35) + r1)
                    if has2:
                        out2 = nu2 * nu2 > gate * (sa + p44 + 2.0 * (ia * p24 + hs * p45) + r2)
            else:
                self._acc_run = 0

        # ---------------- measurements, fixed order: plan, IMUs, encoder, tach
        win = self._win
        bits = 0
        reporting = 0
        persistent = 0
        pos_fix = False
        if use_plan:
            hs = -x2 * ia * ia
            g0 = ia * p02 + hs * p05
            g1 = ia * p12 + hs * p15
            g2 = ia * p22 + hs * p25
            g3 = ia * p23 + hs * p35
            g4 = ia * p24 + hs * p45
            g5 = ia * p25 + hs * p55
            if t_on:
                g6 = ia * p26 + hs * p56
            s = ia * g2 + hs * g5 + rp
            y = zp - x2 * ia
            out = y * y > gate * s
            reporting += 1
            if out or win[0]:
                w = ((win[0] << 1) | out) & mask
                win[0] = w
                if w.bit_count() >= max_g:
                    persistent += 1
                else:
                    bits |= _B_PLAN
            else:
                bits |= _B_PLAN
            if out:
                self.gated[0] += 1
            else:
                inv = 1.0 / s
                ky = y * inv
                x0 += g0 * ky
                x1 += g1 * ky
                x2 += g2 * ky
                x3 += g3 * ky
                x4 += g4 * ky
                x5 += g5 * ky
                k0 = g0 * inv
                k1 = g1 * inv
                k2 = g2 * inv
                k3 = g3 * inv
                k4 = g4 * inv
                k5 = g5 * inv
                p00 -= k0 * g0
                p01 -= k0 * g1
                p02 -= k0 * g2
                p03 -= k0 * g3
                p04 -= k0 * g4
                p05 -= k0 * g5
                p11 -= k1 * g1
                p12 -= k1 * g2
                p13 -= k1 * g3
                p14 -= k1 * g4
                p15 -= k1 * g5
                p22 -= k2 * g2
                p23 -= k2 * g3
                p24 -= k2 * g4
                p25 -= k2 * g5
                p33 -= k3 * g3
                p34 -= k3 * g4
                p35 -= k3 * g5
                p44 -= k4 * g4
                p45 -= k4 * g5
                p55 -= k5 * g5
                if t_on:
                    x6 += g6 * ky
                    k6 = g6 * inv
                    p06 -= k0 * g6
                    p16 -= k1 * g6
                    p26 -= k2 * g6
                    p36 -= k3 * g6
                    p46 -= k4 * g6
                    p56 -= k5 * g6
                    p66 -= k6 * g6
            # the IMU innovations moved with the plan update
            ia = 1.0 / (1.0 + x5)
            hs = -x2 * ia * ia
            sa = ia * ia * p22 + hs * hs * p55 + 2.0 * ia * hs * p25
            if has1:
                nu1 = z1 - x2 * ia - x3
                out1 = nu1 * nu1 > gate * (sa + p33 + 2.0 * (ia * p23 + hs * p35) + r1)
            if has2:
                nu2 = z2 - x2 * ia - x4
                out2 = nu2 * nu2 > gate * (sa + p44 + 2.0 * (ia * p24 + hs * p45) + r2)
        # IMUs: each gated against the current state; if both pass, fuse their inverse-variance
        # combination every tick and their difference (which only sees b1 - b2) every
        # ``imu_diff_decimation`` ticks; the two are uncorrelated, so with decimation 1 this is
        # exactly the sequential update of z1 and z2.
        if has1:
            out = out1
            reporting += 1
            if out or win[1]:
                w = ((win[1] << 1) | out) & mask
                win[1] = w
                if w.bit_count() >= max_g:
                    persistent += 1
                else:
                    bits |= _B_IMU1
            else:
                bits |= _B_IMU1
            if out:
                self.gated[1] += 1
        if has2:
            out = out2
            reporting += 1
            if out or win[2]:
                w = ((win[2] << 1) | out) & mask
                win[2] = w
                if w.bit_count() >= max_g:
                    persistent += 1
                else:
                    bits |= _B_IMU2
            else:
                bits |= _B_IMU2
            if out:
                self.gated[2] += 1
        if not (out1 or out2):
            hs = -x2 * ia * ia
            g0 = ia * p02 + w1 * p03 + w2 * p04 + hs * p05
            g1 = ia * p12 + w1 * p13 + w2 * p14 + hs * p15
            g2 = ia * p22 + w1 * p23 + w2 * p24 + hs * p25
            g3 = ia * p23 + w1 * p33 + w2 * p34 + hs * p35
            g4 = ia * p24 + w1 * p34 + w2 * p44 + hs * p45
            g5 = ia * p25 + w1 * p35 + w2 * p45 + hs * p55
            if t_on:
                g6 = ia * p26 + w1 * p36 + w2 * p46 + hs * p56
            s = ia * g2 + w1 * g3 + w2 * g4 + hs * g5 + rw
            y = w1 * nu1 + w2 * nu2
            inv = 1.0 / s
            ky = y * inv
            x0 += g0 * ky
            x1 += g1 * ky
            x2 += g2 * ky
            x3 += g3 * ky
            x4 += g4 * ky
            x5 += g5 * ky
            k0 = g0 * inv
            k1 = g1 * inv
            k2 = g2 * inv
            k3 = g3 * inv
            k4 = g4 * inv
            k5 = g5 * inv
            p00 -= k0 * g0
            p01 -= k0 * g1
            p02 -= k0 * g2
            p03 -= k0 * g3
            p04 -= k0 * g4
            p05 -= k0 * g5
            p11 -= k1 * g1
            p12 -= k1 * g2
            p13 -= k1 * g3
            p14 -= k1 * g4
            p15 -= k1 * g5
            p22 -= k2 * g2
            p23 -= k2 * g3
            p24 -= k2 * g4
            p25 -= k2 * g5
            p33 -= k3 * g3
            p34 -= k3 * g4
            p35 -= k3 * g5
            p44 -= k4 * g4
            p45 -= k4 * g5
            p55 -= k5 * g5
            if t_on:
                x6 += g6 * ky
                k6 = g6 * inv
                p06 -= k0 * g6
                p16 -= k1 * g6
                p26 -= k2 * g6
                p36 -= k3 * g6
                p46 -= k4 * g6
                p56 -= k5 * g6
                p66 -= k6 * g6
            dsum = self._dsum + z1 - z2
            dn = self._dn + 1
            if dn >= decim:
                g0 = p03 - p04
                g1 = p13 - p14
                g2 = p23 - p24
                g3 = p33 - p34
                g4 = p34 - p44
                g5 = p35 - p45
                if t_on:
                    g6 = p36 - p46
                s = g3 - g4 + (r1 + r2) / dn
                y = dsum / dn - x3 + x4
                inv = 1.0 / s
                ky = y * inv
                x0 += g0 * ky
                x1 += g1 * ky
                x2 += g2 * ky
                x3 += g3 * ky
                x4 += g4 * ky
                x5 += g5 * ky
                k0 = g0 * inv
                k1 = g1 * inv
                k2 = g2 * inv
                k3 = g3 * inv
                k4 = g4 * inv
                k5 = g5 * inv
                p00 -= k0 * g0
                p01 -= k0 * g1
                p02 -= k0 * g2
                p03 -= k0 * g3
                p04 -= k0 * g4
                p05 -= k0 * g5
                p11 -= k1 * g1
                p12 -= k1 * g2
                p13 -= k1 * g3
                p14 -= k1 * g4
                p15 -= k1 * g5
                p22 -= k2 * g2
                p23 -= k2 * g3
                p24 -= k2 * g4
                p25 -= k2 * g5
                p33 -= k3 * g3
                p34 -= k3 * g4
                p35 -= k3 * g5
                p44 -= k4 * g4
                p45 -= k4 * g5
                p55 -= k5 * g5
                if t_on:
                    x6 += g6 * ky
                    k6 = g6 * inv
                    p06 -= k0 * g6
                    p16 -= k1 * g6
                    p26 -= k2 * g6
                    p36 -= k3 * g6
                    p46 -= k4 * g6
                    p56 -= k5 * g6
                    p66 -= k6 * g6
                dsum = 0.0
                dn = 0
            self._dsum = dsum
            self._dn = dn
        elif not out1:
            hs = -x2 * ia * ia
            g0 = ia * p02 + p03 + hs * p05
            g1 = ia * p12 + p13 + hs * p15
            g2 = ia * p22 + p23 + hs * p25
            g3 = ia * p23 + p33 + hs * p35
            g4 = ia * p24 + p34 + hs * p45
            g5 = ia * p25 + p35 + hs * p55
            if t_on:
                g6 = ia * p26 + p36 + hs * p56
            s = ia * g2 + g3 + hs * g5 + r1
            y = nu1
            inv = 1.0 / s
            ky = y * inv
            x0 += g0 * ky
            x1 += g1 * ky
            x2 += g2 * ky
            x3 += g3 * ky
            x4 += g4 * ky
            x5 += g5 * ky
            k0 = g0 * inv
            k1 = g1 * inv
            k2 = g2 * inv
            k3 = g3 * inv
            k4 = g4 * inv
            k5 = g5 * inv
            p00 -= k0 * g0
            p01 -= k0 * g1
            p02 -= k0 * g2
            p03 -= k0 * g3
            p04 -= k0 * g4
            p05 -= k0 * g5
            p11 -= k1 * g1
            p12 -= k1 * g2
            p13 -= k1 * g3
            p14 -= k1 * g4
            p15 -= k1 * g5
            p22 -= k2 * g2
            p23 -= k2 * g3
            p24 -= k2 * g4
            p25 -= k2 * g5
            p33 -= k3 * g3
            p34 -= k3 * g4
            p35 -= k3 * g5
            p44 -= k4 * g4
            p45 -= k4 * g5
            p55 -= k5 * g5
            if t_on:
                x6 += g6 * ky
                k6 = g6 * inv
                p06 -= k0 * g6
                p16 -= k1 * g6
                p26 -= k2 * g6
                p36 -= k3 * g6
                p46 -= k4 * g6
                p56 -= k5 * g6
                p66 -= k6 * g6
        elif not out2:
            hs = -x2 * ia * ia
            g0 = ia * p02 + p04 + hs * p05
            g1 = ia * p12 + p14 + hs * p15
            g2 = ia * p22 + p24 + hs * p25
            g3 = ia * p23 + p34 + hs * p35
            g4 = ia * p24 + p44 + hs * p45
            g5 = ia * p25 + p45 + hs * p55
            if t_on:
                g6 = ia * p26 + p46 + hs * p56
            s = ia * g2 + g4 + hs * g5 + r2
            y = nu2
            inv = 1.0 / s
            ky = y * inv
            x0 += g0 * ky
            x1 += g1 * ky
            x2 += g2 * ky
            x3 += g3 * ky
            x4 += g4 * ky
            x5 += g5 * ky
            k0 = g0 * inv
            k1 = g1 * inv
            k2 = g2 * inv
            k3 = g3 * inv
            k4 = g4 * inv
            k5 = g5 * inv
            p00 -= k0 * g0
            p01 -= k0 * g1
            p02 -= k0 * g2
            p03 -= k0 * g3
            p04 -= k0 * g4
            p05 -= k0 * g5
            p11 -= k1 * g1
            p12 -= k1 * g2
            p13 -= k1 * g3
            p14 -= k1 * g4
            p15 -= k1 * g5
            p22 -= k2 * g2
            p23 -= k2 * g3
            p24 -= k2 * g4
            p25 -= k2 * g5
            p33 -= k3 * g3
            p34 -= k3 * g4
            p35 -= k3 * g5
            p44 -= k4 * g4
            p45 -= k4 * g5
            p55 -= k5 * g5
            if t_on:
                x6 += g6 * ky
                k6 = g6 * inv
                p06 -= k0 * g6
                p16 -= k1 * g6
                p26 -= k2 * g6
                p36 -= k3 * g6
                p46 -= k4 * g6
                p56 -= k5 * g6
                p66 -= k6 * g6
        # absolute encoder: h = xi, linear in the encoder frame
        enc_gap = self._enc_gap + 1  # ticks since the last fused encoder sample
        if counts is not None:
            g0 = p00
            g1 = p01
            g2 = p02
            g3 = p03
            g4 = p04
            g5 = p05
            if t_on:
                g6 = p06
            s = g0 + r_enc
            y = (counts + enc_half) * m_per_count - x0
            out = y * y > gate * s
            reporting += 1
            if out or win[4]:
                w = ((win[4] << 1) | out) & mask
                win[4] = w
                if w.bit_count() >= max_g:
                    persistent += 1
                else:
                    bits |= _B_ENC
            else:
                bits |= _B_ENC
            if out:
                self.gated[4] += 1
                self._enc_bad_s += dt
            else:
                pos_fix = True
                enc_gap = 0
                if self._enc_bad_s:
                    self._enc_bad_s = 0.0
                inv = 1.0 / s
                ky = y * inv
                x0 += g0 * ky
                x1 += g1 * ky
                x2 += g2 * ky
                x3 += g3 * ky
                x4 += g4 * ky
                x5 += g5 * ky
                k0 = g0 * inv
                k1 = g1 * inv
                k2 = g2 * inv
                k3 = g3 * inv
                k4 = g4 * inv
                k5 = g5 * inv
                p00 -= k0 * g0
                p01 -= k0 * g1
                p02 -= k0 * g2
                p03 -= k0 * g3
                p04 -= k0 * g4
                p05 -= k0 * g5
                p11 -= k1 * g1
                p12 -= k1 * g2
                p13 -= k1 * g3
                p14 -= k1 * g4
                p15 -= k1 * g5
                p22 -= k2 * g2
                p23 -= k2 * g3
                p24 -= k2 * g4
                p25 -= k2 * g5
                p33 -= k3 * g3
                p34 -= k3 * g4
                p35 -= k3 * g5
                p44 -= k4 * g4
                p45 -= k4 * g5
                p55 -= k5 * g5
                if t_on:
                    x6 += g6 * ky
                    k6 = g6 * inv
                    p06 -= k0 * g6
                    p16 -= k1 * g6
                    p26 -= k2 * g6
                    p36 -= k3 * g6
                    p46 -= k4 * g6
                    p56 -= k5 * g6
                    p66 -= k6 * g6
        # tachometer, h = (1 + t) u / ((1 + s) R); checked every tick, fused per ``tach_fusion``
        omega = inputs.wheel_omega_radps
        if omega is not None:
            ia = 1.0 / (1.0 + x5)
            d = x1 * ia * inv_r
            c = (1.0 + x6) * ia * inv_r
            e = -c * x1 * ia
            zero = -tach_min < omega < tach_min  # pulse timer timed out: |v| < v_min
            if zero:
                r = tach_zero2
            else:
                r = tach_frac2 * omega * omega + tach_abs2
            s = c * c * p11 + 2.0 * c * e * p15 + e * e * p55 + d * d * p66 + r
            if t_on:
                s += 2.0 * d * (c * p16 + e * p56)
            y = omega - c * x1
            out = y * y > gate * s
            count_it = True
            if slip_on:
                # EWMA of the normalised innovation; zero readings (|v| below the timer's range)
                # carry no slip information and only let it decay
                if zero:
                    ew = slip_keep * self._slip_ewma
                else:
                    ew = slip_keep * self._slip_ewma + slip_alpha * y / math.sqrt(s)
                self._slip_ewma = ew
                if self._slipping:
                    count_it = False
                    self._slip_ok_run = 0 if out else self._slip_ok_run + 1
                    if self._slip_ok_run >= slip_clear and ew * ew < slip_exit2:
                        self._slipping = False
                        self._slip_rej_run = 0
                    out = True
                else:
                    if out:
                        self._slip_rej_run += 1
                    elif self._slip_rej_run:
                        self._slip_rej_run = 0
                    if ew * ew > slip_enter2 or self._slip_rej_run >= slip_run:
                        self._slipping = True
                        self.slip_events += 1
                        self._slip_ok_run = 0
                        count_it = False
                        out = True
            if count_it:
                reporting += 1
                if out or win[3]:
                    w = ((win[3] << 1) | out) & mask
                    win[3] = w
                    if w.bit_count() >= max_g:
                        persistent += 1
                    else:
                        bits |= _B_TACH
                else:
                    bits |= _B_TACH
            elif win[4].bit_count() >= max_g:
                # "slipping" while the encoder is rejected too: both wheels disagree with the
                # filter, which is divergence rather than slip
                reporting += 1
                persistent += 1
            if out:
                self.gated[3] += 1
            elif tach_always or enc_gap >= tach_backup_after:
                t_on = self._t_coupled = True
                g0 = c * p01 + e * p05 + d * p06
                g1 = c * p11 + e * p15 + d * p16
                g2 = c * p12 + e * p25 + d * p26
                g3 = c * p13 + e * p35 + d * p36
                g4 = c * p14 + e * p45 + d * p46
                g5 = c * p15 + e * p55 + d * p56
                g6 = c * p16 + e * p56 + d * p66
                inv = 1.0 / s
                ky = y * inv
                x0 += g0 * ky
                x1 += g1 * ky
                x2 += g2 * ky
                x3 += g3 * ky
                x4 += g4 * ky
                x5 += g5 * ky
                x6 += g6 * ky
                k0 = g0 * inv
                k1 = g1 * inv
                k2 = g2 * inv
                k3 = g3 * inv
                k4 = g4 * inv
                k5 = g5 * inv
                k6 = g6 * inv
                p00 -= k0 * g0
                p01 -= k0 * g1
                p02 -= k0 * g2
                p03 -= k0 * g3
                p04 -= k0 * g4
                p05 -= k0 * g5
                p06 -= k0 * g6
                p11 -= k1 * g1
                p12 -= k1 * g2
                p13 -= k1 * g3
                p14 -= k1 * g4
                p15 -= k1 * g5
                p16 -= k1 * g6
                p22 -= k2 * g2
                p23 -= k2 * g3
                p24 -= k2 * g4
                p25 -= k2 * g5
                p26 -= k2 * g6
                p33 -= k3 * g3
                p34 -= k3 * g4
                p35 -= k3 * g5
                p36 -= k3 * g6
                p44 -= k4 * g4
                p45 -= k4 * g5
                p46 -= k4 * g6
                p55 -= k5 * g5
                p56 -= k5 * g6
                p66 -= k6 * g6
        self._enc_gap = enc_gap
        self._x = [x0, x1, x2, x3, x4, x5, x6]
        self._p = [
            p00, p01, p02, p03, p04, p05, p06, p11, p12, p13, p14, p15, p16, p22, p23, p24, p25,
            p26, p33, p34, p35, p36, p44, p45, p46, p55, p56, p66
        ]
        # ---------------- strips (rare: generic path on the stored lists)
        if inputs.strip_t_ns:
            if self._strips(t_ns, inputs.strip_t_ns):
                pos_fix = True
            x0, x1, x2, x3, x4, x5, x6 = self._x
            p = self._p
            p00, p05, p11, p15, p55 = p[0], p[5], p[_I_VV], p[_UT[1][5]], p[_UT[5][5]]
        # true frame: x = xi / (1 + s), v = u / (1 + s), a = alpha / (1 + s)
        ia = 1.0 / (1.0 + x5)
        pos = x0 * ia
        vel = x1 * ia
        if pos - self._next_strip_x > strip_window:
            self._declare_missed(pos, vel)
        if pos - self._last_strip_x < strip_active_m:
            bits |= _B_STRIPS

        # ---------------- divergence
        if pos_fix:
            self._no_pos_s = 0.0
            reason = None
        else:
            if vel > still or vel < -still:
                self._no_pos_s += dt
            reason = REASON_NO_POSITION if self._no_pos_s > timeout else None
        if reason is None and (
            (persistent and persistent >= min(min_src, reporting)) or self._enc_bad_s > timeout
        ):
            reason = REASON_INNOVATION
        if self._slipping:
            bits &= ~_B_TACH
        ia2 = ia * ia
        return PoseEstimate(
            t_ns,
            pos,
            vel,
            x2 * ia,
            ia2 * (p00 - 2.0 * pos * p05 + pos * pos * p55),
            ia2 * (p11 - 2.0 * vel * p15 + vel * vel * p55),
            self._strips_seen,
            self._strips_missed,
            reason is not None,
            reason,
            _SOURCE_SETS[bits],
        )

    # ------------------------------------------------------------------ manoeuvres
    def _maneuver(
        self,
        has_plan: bool,
        has1: bool,
        has2: bool,
        nup: float,
        nu1: float,
        nu2: float,
        p22: float,
        p33: float,
        p34: float,
        p44: float,
        enc_out: bool,
    ) -> float:
        """Decide whether out-of-gate acceleration innovations are a real manoeuvre.

        Returns the variance (m/s^2)^2 to add to the acceleration (0 = no manoeuvre): the
        inverse-variance combination of the sources must be outside the gate and, with two or more
        sources, the sources must agree with each other; a single IMU must persist for
        ``maneuver_confirm_steps`` ticks unless the encoder disagrees with the prediction too
        (``enc_out``); the plan alone never triggers one.  ``self._man_ticks`` is set to the
        number of ticks the disagreement lasted (the inflation spans them).
        """
        gate = self._gate
        r1, r2, rp = self._r_imu1, self._r_imu2, self._r_plan_tick
        wsum = nsum = 0.0
        n_src = 0
        consistent = True
        if has_plan:
            wsum += 1.0 / rp
            nsum += nup / rp
            n_src += 1
        if has1:
            wsum += 1.0 / r1
            nsum += nu1 / r1
            n_src += 1
            if has_plan:
                d = nu1 - nup
                consistent = d * d <= gate * (p33 + r1 + rp)
        if has2:
            wsum += 1.0 / r2
            nsum += nu2 / r2
            n_src += 1
            if has1:
                d = nu1 - nu2
                consistent = consistent and d * d <= gate * (p33 + p44 - 2.0 * p34 + r1 + r2)
            elif has_plan:
                d = nu2 - nup
                consistent = consistent and d * d <= gate * (p44 + r2 + rp)
        nuc = nsum / wsum
        if nuc * nuc <= gate * (p22 + 1.0 / wsum):
            self._acc_run = 0
            return 0.0
        self._acc_run += 1
        n = self._acc_run
        if n_src >= 2:
            if not consistent:
                return 0.0
        else:
            if has_plan:  # the plan alone is a weak prior, not evidence of a manoeuvre
                return 0.0
            if n < self.config.maneuver_confirm_steps and not enc_out:
                return 0.0
        self._acc_run = 0
        self._man_ticks = n
        self.maneuvers += 1
        return nuc * nuc

    # ------------------------------------------------------------------ strips
    def _declare_missed(self, x: float, v: float) -> None:
        """Count strips the pod has clearly passed without an associated edge."""
        cfg = self.config
        lim = cfg.strip_window_m + abs(v) * cfg.strip_latency_s
        j = self._next_j
        while j <= self._last_strip_j and x - (self._first_strip + j * cfg.strip_spacing_m) > lim:
            j += 1
            self._strips_missed += 1
        self._set_next_strip(j)

    def _set_next_strip(self, j: int) -> None:
        self._next_j = j
        self._next_strip_x = (
            self._first_strip + j * self.config.strip_spacing_m
            if j <= self._last_strip_j
            else math.inf
        )

    def _strips(self, t_ns: int, edges: tuple[int, ...]) -> bool:
        """Associate and fuse strip edges; returns True when at least one was used."""
        cfg = self.config
        used = False
        spacing = cfg.strip_spacing_m
        k2 = cfg.strip_gate_sigma**2
        for ts in sorted(edges):
            xs = self._x
            tau = (t_ns - ts) * 1e-9
            ia = 1.0 / (1.0 + xs[5])
            xi_edge = xs[0] - tau * xs[1] - 0.5 * tau * tau * xs[2]
            x_edge = xi_edge * ia
            h = {0: ia, 1: -tau * ia, 2: -0.5 * tau * tau * ia, 5: -x_edge * ia}
            var = self._quad(h)
            v = xs[1] * ia
            r = self._strip_var0 + v * v * self._strip_tvar
            j = round((x_edge - self._first_strip) / spacing)
            if j < self._next_j or j > self._last_strip_j:
                self.rejected_strip_edges += 1  # already seen (duplicate edge) or off the track
                continue
            s_j = self._first_strip + j * spacing
            d = x_edge - s_j
            if abs(d) >= cfg.strip_window_m or d * d >= k2 * (var + r):
                self.rejected_strip_edges += 1
                continue
            self._update_generic(h, s_j - x_edge, r)
            self._strips_missed += j - self._next_j
            self._set_next_strip(j + 1)
            self._strips_seen += 1
            self._last_strip_x = s_j
            self.strip_log.append((ts, j))
            self._enc_bad_s = 0.0  # a strip vindicates the filter against a disagreeing encoder
            used = True
        self._t_coupled = self._t_coupled or any(
            self._p[_UT[6][i]] != 0.0 for i in range(N_STATES - 1)
        )
        return used

    def _quad(self, h: dict[int, float]) -> float:
        """H P H^T for a sparse row H {index: coefficient}."""
        p = self._p
        return sum(ci * cj * p[_UT[i][j]] for i, ci in h.items() for j, cj in h.items())

    def _update_generic(self, h: dict[int, float], y: float, r: float) -> None:
        """Scalar Kalman update with a sparse H {index: coefficient} and innovation ``y``."""
        p = self._p
        g = [sum(p[_UT[i][j]] * c for j, c in h.items()) for i in range(N_STATES)]
        s = sum(g[j] * c for j, c in h.items()) + r
        ky = y / s
        xs = self._x
        for i in range(N_STATES):
            xs[i] += g[i] * ky
        for i in range(N_STATES):
            ki = g[i] / s
            for j in range(i, N_STATES):
                p[_UT[i][j]] -= ki * g[j]

    # ------------------------------------------------------------------ introspection
    @property
    def slipping(self) -> bool:
        """True while the tachometer is considered to be slipping (and is not used)."""
        return self._slipping

    @property
    def state(self) -> np.ndarray:
        """True-frame state [x, v, a, b1, b2, s, t] (copy)."""
        xs = self._x
        ia = 1.0 / (1.0 + xs[5])
        return np.array([xs[0] * ia, xs[1] * ia, xs[2] * ia, *xs[3:]])

    @property
    def covariance(self) -> np.ndarray:
        """True-frame 7x7 covariance of ``state`` (first-order map from the encoder frame)."""
        xs = self._x
        ia = 1.0 / (1.0 + xs[5])
        j = np.eye(N_STATES)
        for i in range(3):
            j[i, i] = ia
            j[i, 5] = -xs[i] * ia * ia
        return j @ self.raw_covariance @ j.T

    @property
    def raw_state(self) -> np.ndarray:
        """Encoder-frame state [xi, u, alpha, b1, b2, s, t] as filtered (copy)."""
        return np.array(self._x)

    @property
    def raw_covariance(self) -> np.ndarray:
        """Encoder-frame 7x7 covariance as filtered (copy)."""
        p = self._p
        return np.array([[p[_UT[i][j]] for j in range(N_STATES)] for i in range(N_STATES)])

    def process_matrices(
        self, dt_s: float, no_imu: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """F and Q (7x7) of a prediction over ``dt_s`` seconds (``no_imu``: no IMU this tick)."""
        h = 0.5 * dt_s * dt_s
        f = np.eye(N_STATES)
        f[0, 1] = dt_s
        f[0, 2] = h
        f[1, 2] = dt_s
        q00, q01, q02, q11, q12, q22, qb, qs, qt = self._process_noise(dt_s, no_imu)
        q = np.zeros((N_STATES, N_STATES))
        q[0, 0], q[0, 1], q[0, 2], q[1, 1], q[1, 2], q[2, 2] = q00, q01, q02, q11, q12, q22
        q[1, 0], q[2, 0], q[2, 1] = q01, q02, q12
        q[3, 3] = q[4, 4] = qb
        q[5, 5] = qs
        q[6, 6] = qt
        return f, q
