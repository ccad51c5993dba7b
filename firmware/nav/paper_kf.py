"""The system paper's hierarchical Kalman filter, implemented as the paper describes it.

Three scalar filters run in sequence each tick (section "Pose Estimation" of the paper):

1. Acceleration.  Prediction: the planned acceleration-time curve, a_u = a_plan(t), with the
   prior covariance equal to the process noise (the paper's ``A_cov = R_t``; there is no memory of
   the previous estimate, i.e. F = 0, B = 1).  Update: the IMU longitudinal acceleration, H = 1
   (we use the mean of the IMUs that reported, with R / n when ``imu_average_reduces_variance``).
2. Velocity.  Prediction: v_u = v_prev + dt a_est (F = 1, B = dt, u = a_est), P += Q.  Update: the
   tachometer, z = omega = v / R, i.e. H = 1 / R.
3. Position.  Prediction: x_u = x_prev + v_prev dt + a_est dt^2 / 2 (F = 1, B = [dt, dt^2/2],
   u = [v_prev, a_est]), P += Q.  Update: the absolute encoder, z = N x / (2 pi R), H = N / (2 pi R)
   with N counts per revolution and total (multi-turn) counts.

Notes on the paper's text.  Its equations use the probabilistic-robotics naming (R_t process,
Q_t measurement covariance).  The printed gains ``K = P I (I P I + Q)^-1`` drop H although the
innovations use 1/R and N/(2 pi R); with H != 1 that is dimensionally inconsistent, so we use the
standard gain K = P H / (H P H + R_meas).  The filter is then exactly a textbook Kalman filter
(tests compare it with filterpy to 1e-9).

Fiducial strips ("updates for position as well as re-calibration markers for Kalman gains"): the
paper associates a strip by *counting*: the k-th edge is the k-th strip.  At an edge the position
is re-calibrated to the strip position (propagated from the edge time with the current velocity),
the position covariance is reset to the strip variance, and the encoder is re-referenced so that
it agrees with the re-calibrated position.  Counting cannot notice a missed strip (strips_missed
stays 0) and takes a spurious edge for the next strip; see ``PoseEstimator`` for the gated version.

Divergence monitoring (not in the paper): each update's normalised innovation squared is compared
with ``gate_chi2`` (the measurement is still used; the paper filter does not gate).  A source is
"persistently outside" when ``innovation_max_outside`` of its last ``innovation_window`` samples
were outside.  ``diverged`` with reason ``"innovation"`` when at least
min(``divergence_min_sources``, sources reporting) are persistently outside, and with reason
``"no_position_source"`` when neither the encoder nor a strip has given a position for longer than
``position_source_timeout_s`` of moving time (|v| > ``still_speed_mps``).
"""

from __future__ import annotations

import math

from firmware.nav.types import (
    ALL_SOURCES,
    REASON_INNOVATION,
    REASON_NO_POSITION,
    NavInputs,
    PaperKFConfig,
    PoseEstimate,
)

_BIT = {name: 1 << i for i, name in enumerate(ALL_SOURCES)}
_SOURCE_SETS = tuple(
    frozenset(n for n in ALL_SOURCES if m & _BIT[n]) for m in range(1 << len(ALL_SOURCES))
)


class PaperHierarchicalKF:
    """Acceleration -> velocity -> position cascade of scalar Kalman filters (see module doc)."""

    def __init__(self, config: PaperKFConfig | None = None) -> None:
        cfg = config if config is not None else PaperKFConfig()
        self.config = cfg
        r = cfg.wheel_radius_m
        self._h_v = 1.0 / r  # rad/s per m/s
        self._h_x = cfg.encoder_counts_per_rev / (2.0 * math.pi * r)  # counts per m
        self._qa = cfg.accel_process_sigma_mps2**2
        self._ra = cfg.accel_meas_sigma_mps2**2
        self._qv = cfg.vel_process_sigma_mps**2
        self._rv = (cfg.vel_meas_sigma_mps * self._h_v) ** 2  # (rad/s)^2
        self._qx = cfg.pos_process_sigma_m**2
        self._rx = (cfg.pos_meas_sigma_m * self._h_x) ** 2  # counts^2
        self._first_strip = (
            cfg.first_strip_m if cfg.first_strip_m is not None else cfg.strip_spacing_m
        )
        self._gate = cfg.gate_chi2
        self._mask = (1 << cfg.innovation_window) - 1
        self._max_out = cfg.innovation_max_outside
        self.reset()

    def reset(self) -> None:
        """Return to the initial state (pod at ``x0_m`` with ``v0_mps``)."""
        cfg = self.config
        self.a = 0.0
        self.pa = self._qa
        self.v = cfg.v0_mps
        self.pv = cfg.v0_sigma_mps**2
        self.x = cfg.x0_m
        self.px = cfg.x0_sigma_m**2
        self._t_ns: int | None = None
        self._enc_offset = -self._h_x * cfg.x0_m  # counts at x = 0
        self._reref_pending = False
        self._strip_count = 0
        self._last_strip_x = -math.inf  # "strips" is active once a strip has been used
        self._no_pos_s = 0.0
        self._win = {"accel": 0, "vel": 0, "pos": 0}

    # ------------------------------------------------------------------ step
    def step(self, inputs: NavInputs) -> PoseEstimate:
        """Run the three filters for one tick and return the pose at ``inputs.t_ns``."""
        t_ns = inputs.t_ns
        first = self._t_ns is None
        dt = 0.0 if first else max(0.0, (t_ns - self._t_ns) * 1e-9)
        self._t_ns = t_ns
        gate = self._gate
        bits = _BIT["plan"]
        reporting = 0
        outside = 0

        # (1) acceleration: prior from the plan, update with the IMU mean
        a = inputs.planned_accel_mps2
        pa = self._qa
        z1, z2 = inputs.imu_accel_mps2
        n = 0
        zs = 0.0
        if z1 is not None:
            n += 1
            zs += z1
            bits |= _BIT["imu1"]
        if z2 is not None:
            n += 1
            zs += z2
            bits |= _BIT["imu2"]
        if n:
            ra = self._ra / n if self.config.imu_average_reduces_variance else self._ra
            y = zs / n - a
            s = pa + ra
            k = pa / s
            a += k * y
            pa -= k * pa
            reporting += 1
            outside += self._watch("accel", y * y / s > gate)
        self.a, self.pa = a, pa

        # (2) velocity: v = v_prev + dt a, tach z = v / R
        v_prev = self.v
        v, pv = v_prev, self.pv
        if not first:
            v = v_prev + dt * a
            pv += self._qv
        omega = inputs.wheel_omega_radps
        if omega is not None:
            h = self._h_v
            y = omega - h * v
            s = h * h * pv + self._rv
            k = pv * h / s
            v += k * y
            pv -= k * h * pv
            bits |= _BIT["tach"]
            reporting += 1
            outside += self._watch("vel", y * y / s > gate)
        self.v, self.pv = v, pv

        # (3) position: kinematic prediction, encoder z = N x / (2 pi R)
        x, px = self.x, self.px
        if not first:
            x = x + v_prev * dt + 0.5 * a * dt * dt
            px += self._qx
        counts = inputs.encoder_counts
        pos_fix = False
        if counts is not None:
            bits |= _BIT["encoder"]
            if self._reref_pending:
                self._enc_offset = counts - self._h_x * x
                self._reref_pending = False
            else:
                h = self._h_x
                y = (counts - self._enc_offset) - h * x
                s = h * h * px + self._rx
                k = px * h / s
                x += k * y
                px -= k * h * px
                reporting += 1
                outside += self._watch("pos", y * y / s > gate)
            pos_fix = True
        self.x, self.px = x, px

        # strips: k-th edge = k-th strip; re-calibrate x, P_x and the encoder reference
        if inputs.strip_t_ns:
            cfg = self.config
            for ts in sorted(inputs.strip_t_ns):
                self._strip_count += 1
                s_pos = self._first_strip + (self._strip_count - 1) * cfg.strip_spacing_m
                self.x = s_pos + self.v * (t_ns - ts) * 1e-9
                self.px = cfg.strip_sigma_m**2
                self._last_strip_x = s_pos
            if counts is not None:
                self._enc_offset = counts - self._h_x * self.x
            else:
                self._reref_pending = True
            pos_fix = True
        if self.x - self._last_strip_x < 2.5 * self.config.strip_spacing_m:
            bits |= _BIT["strips"]

        # divergence
        if pos_fix:
            self._no_pos_s = 0.0
        elif abs(self.v) > self.config.still_speed_mps:
            self._no_pos_s += dt
        reason = None
        if self._no_pos_s > self.config.position_source_timeout_s:
            reason = REASON_NO_POSITION
        elif reporting and outside >= min(self.config.divergence_min_sources, reporting):
            reason = REASON_INNOVATION
        return PoseEstimate(
            t_ns,
            self.x,
            self.v,
            self.a,
            self.px,
            self.pv,
            self._strip_count,
            0,
            reason is not None,
            reason,
            _SOURCE_SETS[bits],
        )

    def _watch(self, key: str, out: bool) -> int:
        w = ((self._win[key] << 1) | out) & self._mask
        self._win[key] = w
        return 1 if w.bit_count() >= self._max_out else 0

    # ------------------------------------------------------------------ introspection
    @property
    def encoder_offset_counts(self) -> float:
        """Encoder reading (counts) that corresponds to x = 0 after the last re-calibration."""
        return self._enc_offset

    def matrices(self, dt_s: float) -> dict[str, dict[str, float]]:
        """Scalar F, B, H, Q, R of the three filters for a step of ``dt_s`` seconds."""
        return {
            "accel": {"F": 0.0, "B": 1.0, "H": 1.0, "Q": self._qa, "R": self._ra},
            "vel": {"F": 1.0, "B": dt_s, "H": self._h_v, "Q": self._qv, "R": self._rv},
            "pos": {
                "F": 1.0,
                "B_v": dt_s,
                "B_a": 0.5 * dt_s * dt_s,
                "H": self._h_x,
                "Q": self._qx,
                "R": self._rx,
            },
        }
