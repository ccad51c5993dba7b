"""Joint pose estimator ("ours"): one filter over all navigation sensors.

State (index: meaning, unit):

    0 x   position from the start, m
    1 v   velocity, m/s
    2 a   acceleration, m/s^2
    3 b1  IMU1 bias, m/s^2
    4 b2  IMU2 bias, m/s^2
    5 s   encoder scale error (the encoder wheel's radius error), encoder position = (1 + s) x

Process model: constant acceleration over a step, a driven by white jerk (``continuous``: PSD
``accel_rw_sigma**2``; ``piecewise``: an increment of variance ``accel_rw_sigma**2 dt`` at the
start of the step, which matches piecewise-constant truth), biases and s are random walks.

Measurements (each a scalar update, processed in this order):

    plan     z = a                         (``plan_mode``: always / only without IMU / off)
    imu1     z = a + b1                    R = sigma1^2 + lsb^2/12
    imu2     z = a + b2
    tach     z = omega = v / R_wheel       R = (frac * omega)^2 + abs^2; (omega_min / 2)^2 at 0
    encoder  z = (counts + 1/2) 2 pi R / N = (1 + s) x     (EKF: H = [1 + s, 0, 0, 0, 0, x])
    strip j  z = s_j = x(t_edge) = x - v tau - a tau^2 / 2, tau = t - t_edge

Robustness:

* chi-square gating of every update (``gate_chi2``, 1 dof; 9 = 3 sigma);
* manoeuvres: when the acceleration sources (IMUs, plan) agree with each other but all disagree
  with the prediction, the acceleration covariance is inflated instead of rejecting them (a single
  acceleration source must disagree ``maneuver_confirm_steps`` ticks in a row);
* wheel slip: an EWMA of the tachometer's normalised innovation (and runs of gated samples) marks
  the tach as slipping; it is not used until it has agreed again for ``slip_clear_steps`` ticks;
* dropouts: any sensor may be ``None``; the filter runs on what is left and reports the sources it
  used in ``active_sources``;
* strips: an edge is associated with the nearest strip index j not yet seen only if
  |x_pred - s_j| < k sqrt(var) and < ``strip_window_m``; each index is used once and indices only
  increase, so a strip may be missed but is never counted twice or invented;
* divergence: ``"innovation"`` when at least min(``divergence_min_sources``, sources reporting)
  sources have ``innovation_max_gated`` of their last ``innovation_window`` samples gated;
  ``"no_position_source"`` when neither an accepted encoder sample nor a strip has fixed the
  position for ``position_source_timeout_s`` of moving time (|v| > ``still_speed_mps``).

The production path keeps the 21 distinct covariance entries in local floats and writes every
update out by hand (no numpy), which is what makes it several times cheaper than a numpy/filterpy
filter of the same size.  With ``gate_chi2=None``, no manoeuvre or slip logic and
``encoder_scale_sigma=0`` it is exactly a linear Kalman filter (checked against filterpy).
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

N_STATES = 6
STATE_NAMES = ("x", "v", "a", "b1", "b2", "s")

_BIT = {name: 1 << i for i, name in enumerate(ALL_SOURCES)}
_SOURCE_SETS = tuple(
    frozenset(n for n in ALL_SOURCES if m & _BIT[n]) for m in range(1 << len(ALL_SOURCES))
)
_B_PLAN, _B_IMU1, _B_IMU2 = _BIT["plan"], _BIT["imu1"], _BIT["imu2"]
_B_TACH, _B_ENC, _B_STRIPS = _BIT["tach"], _BIT["encoder"], _BIT["strips"]

# measurement kinds (also the index of their innovation window)
K_PLAN, K_IMU1, K_IMU2, K_TACH, K_ENC = 0, 1, 2, 3, 4

# flat upper-triangle index of P[i][j]
_UT = [[0] * N_STATES for _ in range(N_STATES)]
_k = 0
for _i in range(N_STATES):
    for _j in range(_i, N_STATES):
        _UT[_i][_j] = _UT[_j][_i] = _k
        _k += 1
del _k, _i, _j


class PoseEstimator:
    """Gated joint Kalman filter over [x, v, a, b1, b2, s] (see module doc)."""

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
        self._r_plan = cfg.plan_sigma_mps2**2
        self._tach_frac2 = cfg.tach_sigma_frac**2
        self._tach_abs2 = cfg.tach_sigma_abs_radps**2
        self._tach_zero2 = (0.5 * cfg.tach_min_omega_radps) ** 2
        self._tach_min = cfg.tach_min_omega_radps
        self._tach_always = cfg.tach_fusion == "always"
        self._gate = math.inf if cfg.gate_chi2 is None else float(cfg.gate_chi2)
        self._qj = cfg.accel_rw_sigma**2
        self._qb = cfg.imu_bias_rw**2
        self._scale_on = cfg.encoder_scale_sigma > 0.0
        self._qs = cfg.encoder_scale_rw**2 if self._scale_on else 0.0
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
        self._q_cache: tuple[float, tuple[float, ...]] = (-1.0, ())
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Return to the initial state (pod at ``x0_m`` with ``v0_mps``, biases and s zero)."""
        cfg = self.config
        self._x = [cfg.x0_m, cfg.v0_mps, cfg.a0_mps2, 0.0, 0.0, 0.0]
        diag = (
            cfg.x0_sigma_m**2,
            cfg.v0_sigma_mps**2,
            cfg.a0_sigma_mps2**2,
            cfg.imu_bias_sigma_mps2**2,
            cfg.imu_bias_sigma_mps2**2,
            cfg.encoder_scale_sigma**2 if self._scale_on else 0.0,
        )
        p = [0.0] * 21
        for i in range(N_STATES):
            p[_UT[i][i]] = diag[i]
        self._p = p
        self._t_ns: int | None = None
        self._win = [0, 0, 0, 0, 0]
        self._acc_run = 0
        self._slipping = False
        self._slip_ewma = 0.0
        self._slip_rej_run = 0
        self._slip_ok_run = 0
        self._set_next_strip(0)  # lowest strip index that may still be associated
        self._strips_seen = 0
        self._strips_missed = 0
        self._last_strip_x = cfg.x0_m
        self._no_pos_s = 0.0
        self.strip_log: list[tuple[int, int]] = []  # (edge t_ns, strip index) associated
        self.rejected_strip_edges = 0
        self.maneuvers = 0
        self.gated = [0, 0, 0, 0, 0]  # gated-sample count per measurement kind

    # ------------------------------------------------------------------ helpers
    def tach_variance(self, omega_radps: float) -> float:
        """Measurement variance (rad/s)^2 the filter assigns to a tach reading."""
        if abs(omega_radps) < self._tach_min:
            return self._tach_zero2
        return self._tach_frac2 * omega_radps * omega_radps + self._tach_abs2

    def encoder_position_m(self, counts: int) -> float:
        """Encoder position (m) the filter uses for a reading of ``counts``."""
        return (counts + self._enc_half) * self._m_per_count

    def _process_noise(self, dt: float) -> tuple[float, ...]:
        cached_dt, q = self._q_cache
        if cached_dt == dt:
            return q
        qj = self._qj
        if self._piecewise:
            h = 0.5 * dt * dt
            qd = qj * dt
            q = (qd * h * h, qd * h * dt, qd * h, qd * dt * dt, qd * dt, qd)
        else:
            dt2 = dt * dt
            dt3 = dt2 * dt
            q = (qj * dt3 * dt2 / 20.0, qj * dt2 * dt2 / 8.0, qj * dt3 / 6.0,
                 qj * dt3 / 3.0, qj * dt2 / 2.0, qj * dt)
        q = (*q, self._qb * dt, self._qs * dt)
        self._q_cache = (dt, q)
        return q

    # ------------------------------------------------------------------ step
    def step(self, inputs: NavInputs) -> PoseEstimate:  # noqa: C901 - one hot loop, on purpose
        """Predict to ``inputs.t_ns``, fuse every available measurement, return the pose."""
        t_ns = inputs.t_ns
        dt = 0.0 if self._t_ns is None else (t_ns - self._t_ns) * 1e-9
        if dt < 0.0:
            dt = 0.0
        self._t_ns = t_ns
        gate = self._gate
        x0, x1, x2, x3, x4, x5 = self._x
        (p00, p01, p02, p03, p04, p05, p11, p12, p13, p14, p15,
         p22, p23, p24, p25, p33, p34, p35, p44, p45, p55) = self._p

        # ---------------- predict
        if dt > 0.0:
            h = 0.5 * dt * dt
            qc = self._q_cache
            q00, q01, q02, q11, q12, q22, qb, qs = (
                qc[1] if qc[0] == dt else self._process_noise(dt)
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

        # ---------------- acceleration sources and manoeuvre check
        cfg = self.config
        z1, z2 = inputs.imu_accel_mps2
        r1 = self._r_imu1
        r2 = self._r_imu2
        rp = self._r_plan
        zp = inputs.planned_accel_mps2
        mode = cfg.plan_mode
        use_plan = mode == "always" or (mode == "fallback" and z1 is None and z2 is None)
        if cfg.maneuver_detection and dt > 0.0:
            # cheap pre-check: is any acceleration source outside its gate against the prior?
            nup = zp - x2 if use_plan else 0.0
            nu1 = z1 - x2 - x3 if z1 is not None else 0.0
            nu2 = z2 - x2 - x4 if z2 is not None else 0.0
            if (
                (use_plan and nup * nup > gate * (p22 + rp))
                or (z1 is not None and nu1 * nu1 > gate * (p22 + 2.0 * p23 + p33 + r1))
                or (z2 is not None and nu2 * nu2 > gate * (p22 + 2.0 * p24 + p44 + r2))
            ):
                qm = self._maneuver(
                    use_plan, z1 is not None, z2 is not None, nup, nu1, nu2,
                    p22, p33, p34, p44,
                )
                if qm > 0.0:
                    # a jump of variance qm at an unknown (uniform) time inside the last step:
                    # E[tau] = dt/2, E[tau^2] = dt^2/3 ... (the continuous white-jerk shape)
                    dt2 = dt * dt
                    p00 += dt2 * dt2 / 20.0 * qm
                    p01 += dt2 * dt / 8.0 * qm
                    p02 += dt2 / 6.0 * qm
                    p11 += dt2 / 3.0 * qm
                    p12 += 0.5 * dt * qm
                    p22 += qm
            else:
                self._acc_run = 0

        # ---------------- measurements, fixed order: plan, imu1, imu2, encoder, tach
        win0, win1, win2, win3, win4 = self._win
        gated = self.gated
        mask = self._mask
        max_g = self._max_gated
        bits = 0
        reporting = 0
        persistent = 0
        pos_fix = False
        if use_plan:
            g0 = p02
            g1 = p12
            g2 = p22
            g3 = p23
            g4 = p24
            g5 = p25
            s = g2 + rp
            y = zp - x2
            out = y * y > gate * s
            reporting += 1
            if out or win0:
                win0 = ((win0 << 1) | out) & mask
                if win0.bit_count() >= max_g:
                    persistent += 1
                else:
                    bits |= _B_PLAN
            else:
                bits |= _B_PLAN
            if out:
                gated[0] += 1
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
        if z1 is not None:
            g0 = p02 + p03
            g1 = p12 + p13
            g2 = p22 + p23
            g3 = p23 + p33
            g4 = p24 + p34
            g5 = p25 + p35
            s = g2 + g3 + r1
            y = z1 - x2 - x3
            out = y * y > gate * s
            reporting += 1
            if out or win1:
                win1 = ((win1 << 1) | out) & mask
                if win1.bit_count() >= max_g:
                    persistent += 1
                else:
                    bits |= _B_IMU1
            else:
                bits |= _B_IMU1
            if out:
                gated[1] += 1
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
        if z2 is not None:
            g0 = p02 + p04
            g1 = p12 + p14
            g2 = p22 + p24
            g3 = p23 + p34
            g4 = p24 + p44
            g5 = p25 + p45
            s = g2 + g4 + r2
            y = z2 - x2 - x4
            out = y * y > gate * s
            reporting += 1
            if out or win2:
                win2 = ((win2 << 1) | out) & mask
                if win2.bit_count() >= max_g:
                    persistent += 1
                else:
                    bits |= _B_IMU2
            else:
                bits |= _B_IMU2
            if out:
                gated[2] += 1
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
        counts = inputs.encoder_counts
        enc_fused = False
        if counts is not None:
            c = 1.0 + x5
            d = x0
            g0 = c * p00 + d * p05
            g1 = c * p01 + d * p15
            g2 = c * p02 + d * p25
            g3 = c * p03 + d * p35
            g4 = c * p04 + d * p45
            g5 = c * p05 + d * p55
            # second-order terms of the bilinear h = (1 + s) x: E[ds dx] = P_xs and
            # Var(ds dx) = P_xx P_ss + P_xs^2 (exact for a Gaussian prior)
            s = c * g0 + d * g5 + self._r_enc + p00 * p55 + p05 * p05
            y = (counts + self._enc_half) * self._m_per_count - c * x0 - p05
            out = y * y > gate * s
            reporting += 1
            if out or win4:
                win4 = ((win4 << 1) | out) & mask
                if win4.bit_count() >= max_g:
                    persistent += 1
                else:
                    bits |= _B_ENC
            else:
                bits |= _B_ENC
            if out:
                gated[4] += 1
            else:
                pos_fix = enc_fused = True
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
        omega = inputs.wheel_omega_radps
        if omega is not None:
            c = self._inv_r
            g0 = c * p01
            g1 = c * p11
            g2 = c * p12
            g3 = c * p13
            g4 = c * p14
            g5 = c * p15
            if -self._tach_min < omega < self._tach_min:
                r = self._tach_zero2
            else:
                r = self._tach_frac2 * omega * omega + self._tach_abs2
            s = c * g1 + r
            y = omega - c * x1
            out = y * y > gate * s
            count_it = True
            if cfg.slip_detection:
                alpha = cfg.slip_ewma_alpha
                ew = (1.0 - alpha) * self._slip_ewma + alpha * y / math.sqrt(s)
                self._slip_ewma = ew
                if self._slipping:
                    count_it = False
                    self._slip_ok_run = 0 if out else self._slip_ok_run + 1
                    if self._slip_ok_run >= cfg.slip_clear_steps and abs(ew) < cfg.slip_exit:
                        self._slipping = False
                        self._slip_rej_run = 0
                    out = True
                else:
                    self._slip_rej_run = self._slip_rej_run + 1 if out else 0
                    if abs(ew) > cfg.slip_enter or self._slip_rej_run >= cfg.slip_reject_run:
                        self._slipping = True
                        self._slip_ok_run = 0
                        count_it = False
                        out = True
            if count_it:
                reporting += 1
                if out or win3:
                    win3 = ((win3 << 1) | out) & mask
                    if win3.bit_count() >= max_g:
                        persistent += 1
                    else:
                        bits |= _B_TACH
                else:
                    bits |= _B_TACH
            if out:
                gated[3] += 1
            elif self._tach_always or not enc_fused:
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

        self._win = [win0, win1, win2, win3, win4]
        self._x = [x0, x1, x2, x3, x4, x5]
        self._p = [p00, p01, p02, p03, p04, p05, p11, p12, p13, p14, p15,
                   p22, p23, p24, p25, p33, p34, p35, p44, p45, p55]

        # ---------------- strips (rare: generic path on the stored lists)
        if inputs.strip_t_ns:
            if self._strips(t_ns, inputs.strip_t_ns):
                pos_fix = True
            x0, x1 = self._x[0], self._x[1]
        if x0 - self._next_strip_x > self._strip_window:
            self._declare_missed(x0, x1)
        if x0 - self._last_strip_x < self._strip_active_m:
            bits |= _B_STRIPS

        # ---------------- divergence
        if pos_fix:
            self._no_pos_s = 0.0
        elif abs(x1) > cfg.still_speed_mps:
            self._no_pos_s += dt
        reason = None
        if self._no_pos_s > cfg.position_source_timeout_s:
            reason = REASON_NO_POSITION
        elif persistent and persistent >= min(cfg.divergence_min_sources, reporting):
            reason = REASON_INNOVATION
        if self._slipping:
            bits &= ~_B_TACH
        p = self._p
        return PoseEstimate(
            t_ns,
            x0,
            x1,
            self._x[2],
            p[0],
            p[6],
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
    ) -> float:
        """Decide whether out-of-gate acceleration innovations are a real manoeuvre.

        Returns the variance (m/s^2)^2 to add to the acceleration (0 = no manoeuvre): the
        inverse-variance combination of the sources must be outside the gate and, with two or more
        sources, the sources must agree with each other; a single source must persist for
        ``maneuver_confirm_steps`` ticks.
        """
        gate = self._gate
        r1, r2, rp = self._r_imu1, self._r_imu2, self._r_plan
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
        if n_src >= 2:
            if not consistent:
                return 0.0
        else:
            self._acc_run += 1
            if self._acc_run < self.config.maneuver_confirm_steps:
                return 0.0
        self._acc_run = 0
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
        for ts in sorted(edges):
            xs = self._x
            p = self._p
            tau = (t_ns - ts) * 1e-9
            hv = -tau
            ha = -0.5 * tau * tau
            x_edge = xs[0] + hv * xs[1] + ha * xs[2]
            var = (p[0] + hv * hv * p[6] + ha * ha * p[11]
                   + 2.0 * (hv * p[1] + ha * p[2] + hv * ha * p[7]))
            r = self._strip_var0 + xs[1] * xs[1] * self._strip_tvar
            j = round((x_edge - self._first_strip) / spacing)
            if j < self._next_j or j > self._last_strip_j:
                self.rejected_strip_edges += 1  # already seen (duplicate edge) or off the track
                continue
            s_j = self._first_strip + j * spacing
            d = x_edge - s_j
            if abs(d) >= cfg.strip_window_m or d * d >= cfg.strip_gate_sigma**2 * (var + r):
                self.rejected_strip_edges += 1
                continue
            self._update_generic({0: 1.0, 1: hv, 2: ha}, s_j - x_edge, r)
            self._strips_missed += j - self._next_j
            self._set_next_strip(j + 1)
            self._strips_seen += 1
            self._last_strip_x = s_j
            self.strip_log.append((ts, j))
            used = True
        return used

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
        """Copy of the state vector [x, v, a, b1, b2, s]."""
        return np.array(self._x)

    @property
    def covariance(self) -> np.ndarray:
        """Copy of the 6x6 state covariance."""
        p = self._p
        return np.array([[p[_UT[i][j]] for j in range(N_STATES)] for i in range(N_STATES)])

    def process_matrices(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """F and Q (6x6) of a prediction over ``dt_s`` seconds."""
        h = 0.5 * dt_s * dt_s
        f = np.eye(N_STATES)
        f[0, 1] = dt_s
        f[0, 2] = h
        f[1, 2] = dt_s
        q00, q01, q02, q11, q12, q22, qb, qs = self._process_noise(dt_s)
        q = np.zeros((N_STATES, N_STATES))
        q[0, 0], q[0, 1], q[0, 2], q[1, 1], q[1, 2], q[2, 2] = q00, q01, q02, q11, q12, q22
        q[1, 0], q[2, 0], q[2, 1] = q01, q02, q12
        q[3, 3] = q[4, 4] = qb
        q[5, 5] = qs
        return f, q
