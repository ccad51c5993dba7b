"""Seeded synthetic full run: truth plus sensor streams, until the full simulator lands.

Truth: a 1250 m track; the pod holds, accelerates at about 10 m/s^2 to about 60 m/s, coasts with a
little drag, brakes at about 9 m/s^2 when its braking distance reaches the stop target near the end
of the track, and stops.  The acceleration is rate-limited (``jerk_ramp_s`` to reach the full
value), so the profile is a rounded trapezoid.  The actual thrust and brake gains differ from the
nominal ones by a seeded few per cent, and braking is triggered by position, so the *planned* A-t
curve (the same logic run with nominal gains, indexed by time) drifts away from the truth.

Sensors, all sampled at ``rate_hz`` (100 Hz) on the tick grid t_k = k / rate_hz:

* IMU1, IMU2 (BNO055 linear acceleration): truth + seeded constant bias + white noise, quantised to
  0.01 m/s^2 (1 m/s^2 = 100 LSB).  Orientation quaternions: small true roll/pitch wobble, per-IMU
  white noise, quantised to 1/16384.
* Tachometer on wheel A: period method; the period 2 pi / (PPR omega) gets 1 % noise and is
  quantised to the capture timer; a period longer than ``tach_timeout_s`` reads 0 rad/s.
* Absolute encoder on wheel B: floor(N theta / 2 pi) total counts (multi-turn).
  Both wheels have a seeded radius error, N(0, ``radius_error_sigma``) each, or the fixed
  ``tach_radius_error`` / ``encoder_radius_error`` (the firmware only knows the nominal radius).
  The tach and the encoder sit on different wheels, so a tach-wheel slip shows as a tach/encoder
  mismatch.
* Strips every 30.48 m (each placed with a seeded +-1 cm error the firmware does not know): one
  edge time stamp (with jitter) per crossing, delivered at the first tick at or after it;
  optional miss probability and spurious edges (Poisson in time).
* ``slip``: while |a| > ``slip_accel_threshold_mps2`` (launch and braking) the tach wheel
  over-speeds by ``slip_fraction`` (first-order onset and recovery).
* ``drop``: sensors absent for the whole run; ``dropouts``: (sensor, start_s, end_s) windows.
  Sensor names: imu1, imu2, tach, encoder, strips.

Everything is drawn from one ``numpy.random.Generator(PCG64(seed))``; no clock is read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware.nav.attitude import euler_to_quat
from firmware.nav.types import NavInputs, PaperKFConfig, PoseEstimatorConfig

SENSORS = ("imu1", "imu2", "tach", "encoder", "strips")


@dataclass(frozen=True, slots=True)
class SyntheticRunConfig:
    """Parameters of :func:`generate_run` (SI units; ``*_s`` are seconds)."""

    seed: int = 0
    track_length_m: float = 1250.0
    stop_target_m: float = 1200.0
    accel_mps2: float = 10.0
    top_speed_mps: float = 60.0
    brake_decel_mps2: float = 9.0
    coast_drag_mps2: float = 0.15
    jerk_ramp_s: float = 0.2
    hold_start_s: float = 0.5
    hold_end_s: float = 1.0
    thrust_error_sigma: float = 0.03
    brake_error_sigma: float = 0.03
    rate_hz: float = 100.0
    substeps: int = 10
    imu_noise_mps2: tuple[float, float] = (0.06, 0.08)
    imu_bias_sigma_mps2: float = 0.05
    imu_lsb_mps2: float = 0.01
    quat_noise_rad: float = 0.005
    attitude_wobble_rad: float = 0.003
    wheel_radius_m: float = 0.1
    radius_error_sigma: float = 0.002
    encoder_radius_error: float | None = None  # fixed value instead of a seeded draw
    tach_radius_error: float | None = None
    tach_noise_frac: float = 0.01
    tach_ppr: int = 20
    tach_timer_hz: float = 1e6
    tach_timeout_s: float = 0.1
    encoder_counts_per_rev: int = 4096
    strip_spacing_m: float = 30.48
    strip_time_jitter_s: float = 2e-4
    strip_placement_sigma_m: float = 0.01
    strip_miss_prob: float = 0.0
    spurious_strip_rate_hz: float = 0.0
    drop: frozenset[str] = frozenset()
    dropouts: tuple[tuple[str, float, float], ...] = ()
    slip: bool = False
    slip_fraction: float = 0.15
    slip_accel_threshold_mps2: float = 5.0
    slip_tau_s: float = 0.1

    def __post_init__(self) -> None:
        for name in self.drop:
            if name not in SENSORS:
                raise ValueError(f"unknown sensor in drop: {name!r}")
        for name, t0, t1 in self.dropouts:
            if name not in SENSORS or t1 < t0:
                raise ValueError(f"bad dropout window: {(name, t0, t1)!r}")


@dataclass(slots=True)
class SyntheticRun:
    """Truth at every tick plus the firmware inputs of every tick."""

    config: SyntheticRunConfig
    t_ns: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    plan: np.ndarray
    quat_true: np.ndarray
    slip: np.ndarray
    inputs: list[NavInputs]
    strip_cross_t_ns: np.ndarray  # true crossing times (all strips the pod passed)
    strip_delivered_t_ns: np.ndarray  # real edges that were delivered (after misses)
    spurious_t_ns: np.ndarray
    imu_bias: tuple[float, float]
    radius_error: dict[str, float] = field(default_factory=dict)

    @property
    def strip_positions_m(self) -> np.ndarray:
        """Positions of all strips on the track."""
        c = self.config
        n = int(math.floor(c.track_length_m / c.strip_spacing_m + 1e-9))
        return c.strip_spacing_m * np.arange(1, n + 1)


def _profile(cfg: SyntheticRunConfig, thrust_gain: float, brake_gain: float) -> tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray
]:
    """Integrate the longitudinal profile at the substep rate; returns t, x, v, a arrays."""
    dt = 1.0 / (cfg.rate_hz * cfg.substeps)
    jmax = cfg.accel_mps2 / cfg.jerk_ramp_s
    ts, xs, vs, as_ = [0.0], [0.0], [0.0], [0.0]
    t = x = v = a = 0.0
    phase = "hold"
    t_stop = None
    decel_nom = cfg.brake_decel_mps2
    while True:
        if phase == "hold":
            target = 0.0
            if t >= cfg.hold_start_s:
                phase = "accel"
        if phase == "accel":
            target = cfg.accel_mps2 * thrust_gain
            if v >= cfg.top_speed_mps - 0.5 * a * cfg.jerk_ramp_s:
                phase = "coast"
        if phase == "coast":
            target = -cfg.coast_drag_mps2
            if x + v * v / (2.0 * decel_nom) + 0.5 * v * cfg.jerk_ramp_s >= cfg.stop_target_m:
                phase = "brake"
        if phase == "brake":
            target = -(decel_nom * brake_gain + cfg.coast_drag_mps2)
        if phase == "stopped":
            target = 0.0
        step = jmax * dt
        if phase == "stopped":
            a = 0.0
        else:
            a += max(-step, min(step, target - a))
        v_new = v + a * dt
        if phase == "brake" and v_new <= 0.0:
            tau = v / -a if a < 0.0 else 0.0
            x += v * tau + 0.5 * a * tau * tau
            v = 0.0
            a = 0.0
            phase = "stopped"
            t_stop = t + tau
        else:
            x += v * dt + 0.5 * a * dt * dt
            v = v_new
        t += dt
        ts.append(t)
        xs.append(x)
        vs.append(v)
        as_.append(a)
        if t_stop is not None and t >= t_stop + cfg.hold_end_s:
            break
        if t > 600.0:
            raise RuntimeError("profile did not stop")
    return np.array(ts), np.array(xs), np.array(vs), np.array(as_)


def _active_mask(cfg: SyntheticRunConfig, name: str, t_s: np.ndarray) -> np.ndarray:
    ok = np.ones(t_s.shape, dtype=bool)
    if name in cfg.drop:
        ok[:] = False
    for n, t0, t1 in cfg.dropouts:
        if n == name:
            ok &= ~((t_s >= t0) & (t_s < t1))
    return ok


def generate_run(cfg: SyntheticRunConfig | None = None) -> SyntheticRun:
    """Generate truth and sensor inputs for one seeded run."""
    cfg = cfg if cfg is not None else SyntheticRunConfig()
    rng = np.random.Generator(np.random.PCG64(cfg.seed))
    thrust_gain = 1.0 + cfg.thrust_error_sigma * rng.standard_normal()
    brake_gain = 1.0 + cfg.brake_error_sigma * rng.standard_normal()
    bias = cfg.imu_bias_sigma_mps2 * rng.standard_normal(2)
    e_tach = cfg.radius_error_sigma * rng.standard_normal()
    e_enc = cfg.radius_error_sigma * rng.standard_normal()
    if cfg.tach_radius_error is not None:
        e_tach = cfg.tach_radius_error
    if cfg.encoder_radius_error is not None:
        e_enc = cfg.encoder_radius_error
    r_tach = cfg.wheel_radius_m * (1.0 + e_tach)
    r_enc = cfg.wheel_radius_m * (1.0 + e_enc)

    ts, xs, vs, as_ = _profile(cfg, thrust_gain, brake_gain)
    tp, _, _, ap = _profile(cfg, 1.0, 1.0)
    sub = cfg.substeps
    idx = np.arange(0, len(ts), sub)
    t_s = ts[idx]
    n = len(idx)
    dt_tick = 1.0 / cfg.rate_hz
    t_ns = np.round(np.arange(n) * dt_tick * 1e9).astype(np.int64)
    x, v, a = xs[idx], vs[idx], as_[idx]
    plan = np.interp(t_s, tp, ap, right=0.0)

    # IMUs
    imu = np.empty((2, n))
    for i in range(2):
        raw = a + bias[i] + cfg.imu_noise_mps2[i] * rng.standard_normal(n)
        imu[i] = np.round(raw / cfg.imu_lsb_mps2) * cfg.imu_lsb_mps2
    w = cfg.attitude_wobble_rad
    roll_t = w * np.sin(2.0 * math.pi * 0.7 * t_s)
    pitch_t = 0.5 * w * np.sin(2.0 * math.pi * 0.3 * t_s + 1.0)
    quat_true = np.array([euler_to_quat(r, p, 0.0) for r, p in zip(roll_t, pitch_t, strict=True)])
    quats = []
    for _ in range(2):
        e = cfg.quat_noise_rad * rng.standard_normal((n, 3))
        q = np.array([euler_to_quat(roll_t[k] + e[k, 0], pitch_t[k] + e[k, 1], e[k, 2])
                      for k in range(n)])
        quats.append(np.round(q * 16384.0) / 16384.0)

    # tachometer on wheel A (with optional slip)
    slip = np.zeros(n)
    if cfg.slip:
        s = 0.0
        k_slip = 1.0 - math.exp(-dt_tick / cfg.slip_tau_s)
        for k in range(n):
            target = cfg.slip_fraction if abs(a[k]) > cfg.slip_accel_threshold_mps2 else 0.0
            s += k_slip * (target - s)
            slip[k] = s
    omega_true = v * (1.0 + slip) / r_tach
    omega = np.zeros(n)
    pos = omega_true > 0.0
    period = 2.0 * math.pi / (cfg.tach_ppr * np.where(pos, omega_true, 1.0))
    period = period * (1.0 + cfg.tach_noise_frac * rng.standard_normal(n))
    ticks = np.maximum(1.0, np.round(period * cfg.tach_timer_hz))
    period_q = ticks / cfg.tach_timer_hz
    ok = pos & (period_q <= cfg.tach_timeout_s)
    omega[ok] = 2.0 * math.pi / (cfg.tach_ppr * period_q[ok])

    # absolute encoder on wheel B
    counts = np.floor(cfg.encoder_counts_per_rev * x / (2.0 * math.pi * r_enc)).astype(np.int64)

    # strips
    n_strips = int(math.floor(cfg.track_length_m / cfg.strip_spacing_m + 1e-9))
    s_pos = cfg.strip_spacing_m * np.arange(1, n_strips + 1)
    s_pos = s_pos + cfg.strip_placement_sigma_m * rng.standard_normal(n_strips)
    cross = []
    for sj in s_pos:
        kk = int(np.searchsorted(xs, sj))
        if kk >= len(xs) or xs[kk] < sj:
            break
        # linear interpolation inside the substep that crosses s_j
        x_a, x_b = xs[kk - 1], xs[kk]
        frac = (sj - x_a) / (x_b - x_a) if x_b > x_a else 0.0
        cross.append(ts[kk - 1] + frac * (ts[kk] - ts[kk - 1]))
    cross_t = np.array(cross)
    edges = cross_t + cfg.strip_time_jitter_s * rng.standard_normal(len(cross_t))
    keep = rng.random(len(edges)) >= cfg.strip_miss_prob
    delivered = edges[keep]
    t_end = t_s[-1]
    n_spur = rng.poisson(cfg.spurious_strip_rate_hz * t_end) if cfg.spurious_strip_rate_hz else 0
    spurious = np.sort(rng.uniform(0.0, t_end, n_spur)) if n_spur else np.zeros(0)
    all_edges = np.sort(np.concatenate([delivered, spurious]))
    strip_ok = _active_mask(cfg, "strips", all_edges)
    all_edges = all_edges[strip_ok]
    edge_tick = np.ceil(all_edges / dt_tick - 1e-9).astype(np.int64)
    per_tick: dict[int, list[int]] = {}
    for te, k in zip(all_edges, edge_tick, strict=True):
        if k < n:
            per_tick.setdefault(int(k), []).append(int(round(te * 1e9)))

    m_imu1 = _active_mask(cfg, "imu1", t_s)
    m_imu2 = _active_mask(cfg, "imu2", t_s)
    m_tach = _active_mask(cfg, "tach", t_s)
    m_enc = _active_mask(cfg, "encoder", t_s)
    inputs = []
    for k in range(n):
        q1 = tuple(float(c) for c in quats[0][k]) if m_imu1[k] else None
        q2 = tuple(float(c) for c in quats[1][k]) if m_imu2[k] else None
        inputs.append(
            NavInputs(
                t_ns=int(t_ns[k]),
                imu_accel_mps2=(
                    float(imu[0, k]) if m_imu1[k] else None,
                    float(imu[1, k]) if m_imu2[k] else None,
                ),
                imu_quat=(q1, q2),
                wheel_omega_radps=float(omega[k]) if m_tach[k] else None,
                encoder_counts=int(counts[k]) if m_enc[k] else None,
                strip_t_ns=tuple(per_tick.get(k, ())),
                planned_accel_mps2=float(plan[k]),
            )
        )
    return SyntheticRun(
        config=cfg,
        t_ns=t_ns,
        x=x,
        v=v,
        a=a,
        plan=plan,
        quat_true=quat_true,
        slip=slip,
        inputs=inputs,
        strip_cross_t_ns=np.round(cross_t * 1e9).astype(np.int64),
        strip_delivered_t_ns=np.round(delivered * 1e9).astype(np.int64),
        spurious_t_ns=np.round(spurious * 1e9).astype(np.int64),
        imu_bias=(float(bias[0]), float(bias[1])),
        radius_error={"tach": r_tach / cfg.wheel_radius_m - 1.0,
                      "encoder": r_enc / cfg.wheel_radius_m - 1.0},
    )


def pose_config_for(cfg: SyntheticRunConfig, **overrides: object) -> PoseEstimatorConfig:
    """Our estimator's configuration from the sensor data sheet figures of ``cfg``."""
    base = {
        "wheel_radius_m": cfg.wheel_radius_m,
        "encoder_counts_per_rev": cfg.encoder_counts_per_rev,
        "strip_spacing_m": cfg.strip_spacing_m,
        "track_length_m": cfg.track_length_m,
        "imu_sigma_mps2": cfg.imu_noise_mps2,
        "imu_lsb_mps2": cfg.imu_lsb_mps2,
        "imu_bias_sigma_mps2": cfg.imu_bias_sigma_mps2,
        "tach_sigma_frac": cfg.tach_noise_frac,
        "tach_min_omega_radps": 2.0 * math.pi / (cfg.tach_ppr * cfg.tach_timeout_s),
        "encoder_scale_sigma": cfg.radius_error_sigma,
        "tach_scale_sigma": cfg.radius_error_sigma,
        "strip_time_sigma_s": cfg.strip_time_jitter_s,
        "strip_sigma_m": max(cfg.strip_placement_sigma_m, 1e-4),
    }
    base.update(overrides)
    return PoseEstimatorConfig(**base)  # type: ignore[arg-type]


def paper_config_for(cfg: SyntheticRunConfig, **overrides: object) -> PaperKFConfig:
    """The paper filter's configuration for the sensors of ``cfg`` (constant noise figures)."""
    base = {
        "wheel_radius_m": cfg.wheel_radius_m,
        "encoder_counts_per_rev": cfg.encoder_counts_per_rev,
        "strip_spacing_m": cfg.strip_spacing_m,
        "track_length_m": cfg.track_length_m,
        "accel_meas_sigma_mps2": float(np.mean(cfg.imu_noise_mps2)),
        "vel_meas_sigma_mps": cfg.tach_noise_frac * cfg.top_speed_mps,
    }
    base.update(overrides)
    return PaperKFConfig(**base)  # type: ignore[arg-type]
