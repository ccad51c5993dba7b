"""The system paper's pose-estimation test trajectory (section "Results"), regenerated.

What the paper states, and how each statement is turned into numbers here:

* "approximately 120 discrete time-steps" -> ``n_steps = 120``; the paper gives no step length, we
  use ``dt_s = 0.05`` s (6 s of motion, about 260 m/s peak speed and 890 m, inside a 1250 m tube).
* acceleration truth "approximated by scaling down a base-10 logarithmic curve followed by scaled
  step-functions for the negative acceleration period", "the peak occurs at the beginning at
  260 m/s2" -> a_k = 260 (1 - log10(1 + 9 k / K)) for k < K = 60 (260 at k = 0, decaying to 0),
  then three equal-length negative steps with the shape (1, 2/3, 1/3), scaled so that the pod ends
  at rest.
* acceleration "measurement noise ... standard deviation of 10", "process noise ... standard
  deviation of 5" -> the IMU reads a_k + N(0, 10^2); the prediction source, the planned A-t
  curve, reads a_k + N(0, 5^2).  This is the reading that reproduces the paper's filtered figure:
  the paper's memoryless acceleration filter then has RMSE sqrt(1 / (1/25 + 1/100)) = 4.47
  (paper: 4.44).  The paper's raw figure (53.84) cannot come from a sigma-10 sensor; we report
  our raw RMSE (about 10) next to it.
* velocity "process and measurement noise ... standard deviations of 35 and 10" -> we take
  **measurement 35, process 10**: the paper's raw velocity RMSE 35.97 is what a sigma-35 sensor
  gives, and the paper's filtered 11.73 matches a filter with Q = 10^2, R = 35^2 (steady-state
  RMSE about 13 here); the reverse order (sensor sigma 10) could not give a raw RMSE of 36.
* position: the paper gives no figures; we use an encoder noise of 10 m and a process noise of
  5 m per step (the acceleration figures' ratio), and no strips (the paper's simulation has none).
* The truth is exact kinematics with a_k constant over (t_{k-1}, t_k]: v_k = v_{k-1} + a_k dt,
  x_k = x_{k-1} + v_{k-1} dt + a_k dt^2 / 2, starting from rest at x = 0.
* The paper's RMSE formula has no square inside the root; :func:`rmse` is the true RMSE.

Sensors are expressed in their native units (tach rad/s, encoder counts) with the nominal wheel
radius 0.1 m and 4096 counts/rev, and packed into :class:`NavInputs` so both estimators run on
exactly what the paper's setup provides (the planned curve and the measurements, never the truth).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware.nav.types import NavInputs, PaperKFConfig, PoseEstimatorConfig

PAPER_FIGURES = {
    "acceleration": {"raw_rmse": 53.84, "kf_rmse": 4.44},
    "velocity": {"raw_rmse": 35.97, "kf_rmse": 11.73},
}
"""RMSE values printed in the paper's Results section (position: none given)."""


@dataclass(frozen=True, slots=True)
class PaperTrajectoryConfig:
    """Parameters of :func:`paper_trajectory` (SI units)."""

    seed: int = 0
    n_steps: int = 120
    dt_s: float = 0.05
    peak_accel_mps2: float = 260.0
    accel_steps: int = 60
    decel_shape: tuple[float, ...] = (1.0, 2.0 / 3.0, 1.0 / 3.0)
    accel_meas_sigma_mps2: float = 10.0
    accel_process_sigma_mps2: float = 5.0
    vel_meas_sigma_mps: float = 35.0
    vel_process_sigma_mps: float = 10.0
    pos_meas_sigma_m: float = 10.0
    pos_process_sigma_m: float = 5.0
    wheel_radius_m: float = 0.1
    encoder_counts_per_rev: int = 4096


@dataclass(slots=True)
class PaperTrajectory:
    """Truth, raw sensor values and firmware inputs of one seeded paper trajectory."""

    config: PaperTrajectoryConfig
    t_ns: np.ndarray
    a: np.ndarray
    v: np.ndarray
    x: np.ndarray
    plan: np.ndarray
    imu: np.ndarray
    tach_omega: np.ndarray
    encoder_counts: np.ndarray
    inputs: list[NavInputs]

    @property
    def raw_velocity(self) -> np.ndarray:
        """Velocity read straight off the tachometer, m/s."""
        return self.tach_omega * self.config.wheel_radius_m

    @property
    def raw_position(self) -> np.ndarray:
        """Position read straight off the encoder, m."""
        c = self.config
        return self.encoder_counts * (2.0 * math.pi * c.wheel_radius_m / c.encoder_counts_per_rev)


def rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    """True root-mean-square error sqrt(mean((estimate - truth)^2))."""
    e = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    return float(np.sqrt(np.mean(e * e)))


def accel_truth(cfg: PaperTrajectoryConfig) -> np.ndarray:
    """Acceleration truth a_k (m/s^2): log-decay then scaled negative steps ending at rest."""
    n, k_acc = cfg.n_steps, cfg.accel_steps
    a = np.zeros(n)
    k = np.arange(k_acc)
    a[:k_acc] = cfg.peak_accel_mps2 * (1.0 - np.log10(1.0 + 9.0 * k / k_acc))
    v_peak = float(np.sum(a[1:k_acc])) * cfg.dt_s  # a_0 is the value at t = 0 (not integrated)
    n_dec = n - k_acc
    edges = np.linspace(0, n_dec, len(cfg.decel_shape) + 1).round().astype(int)
    shape = np.zeros(n_dec)
    for i, level in enumerate(cfg.decel_shape):
        shape[edges[i]:edges[i + 1]] = level
    scale = v_peak / (float(np.sum(shape)) * cfg.dt_s)
    a[k_acc:] = -scale * shape
    return a


def paper_trajectory(cfg: PaperTrajectoryConfig | None = None) -> PaperTrajectory:
    """Generate truth and noisy measurements for one seed."""
    cfg = cfg if cfg is not None else PaperTrajectoryConfig()
    rng = np.random.Generator(np.random.PCG64(cfg.seed))
    n, dt = cfg.n_steps, cfg.dt_s
    a = accel_truth(cfg)
    v = np.zeros(n)
    x = np.zeros(n)
    for k in range(1, n):
        v[k] = v[k - 1] + a[k] * dt
        x[k] = x[k - 1] + v[k - 1] * dt + 0.5 * a[k] * dt * dt
    plan = a + cfg.accel_process_sigma_mps2 * rng.standard_normal(n)
    imu = a + cfg.accel_meas_sigma_mps2 * rng.standard_normal(n)
    r = cfg.wheel_radius_m
    tach = (v + cfg.vel_meas_sigma_mps * rng.standard_normal(n)) / r
    per_m = cfg.encoder_counts_per_rev / (2.0 * math.pi * r)
    counts = np.round((x + cfg.pos_meas_sigma_m * rng.standard_normal(n)) * per_m).astype(np.int64)
    t_ns = np.round(np.arange(n) * dt * 1e9).astype(np.int64)
    inputs = [
        NavInputs(
            t_ns=int(t_ns[k]),
            imu_accel_mps2=(float(imu[k]), None),
            imu_quat=(None, None),
            wheel_omega_radps=float(tach[k]),
            encoder_counts=int(counts[k]),
            strip_t_ns=(),
            planned_accel_mps2=float(plan[k]),
        )
        for k in range(n)
    ]
    return PaperTrajectory(cfg, t_ns, a, v, x, plan, imu, tach, counts, inputs)


def paper_kf_config(cfg: PaperTrajectoryConfig | None = None) -> PaperKFConfig:
    """The paper filter with the paper's noise figures (per step)."""
    cfg = cfg if cfg is not None else PaperTrajectoryConfig()
    return PaperKFConfig(
        wheel_radius_m=cfg.wheel_radius_m,
        encoder_counts_per_rev=cfg.encoder_counts_per_rev,
        track_length_m=0.0,
        accel_process_sigma_mps2=cfg.accel_process_sigma_mps2,
        accel_meas_sigma_mps2=cfg.accel_meas_sigma_mps2,
        vel_process_sigma_mps=cfg.vel_process_sigma_mps,
        vel_meas_sigma_mps=cfg.vel_meas_sigma_mps,
        pos_process_sigma_m=cfg.pos_process_sigma_m,
        pos_meas_sigma_m=cfg.pos_meas_sigma_m,
        x0_sigma_m=0.01,
        v0_sigma_mps=0.01,
    )


def pose_config(cfg: PaperTrajectoryConfig | None = None) -> PoseEstimatorConfig:
    """Our estimator configured with the same sensor figures as the paper filter.

    Only information the paper's setup has is used: the sensor noise figures, the planned curve as
    a sigma-5 measurement of a, the start at rest.  The acceleration model is a random walk with
    piecewise-constant increments (the truth is piecewise constant per step); its size is a design
    choice fixed once (20 m/s^2/sqrt(s), i.e. sigma 4.5 m/s^2 per step), not fitted per seed.
    """
    cfg = cfg if cfg is not None else PaperTrajectoryConfig()
    per_m = cfg.encoder_counts_per_rev / (2.0 * math.pi * cfg.wheel_radius_m)
    return PoseEstimatorConfig(
        wheel_radius_m=cfg.wheel_radius_m,
        encoder_counts_per_rev=cfg.encoder_counts_per_rev,
        track_length_m=0.0,  # no strips in the paper's simulation
        accel_rw_sigma=20.0,
        accel_noise_model="piecewise",
        imu_sigma_mps2=(cfg.accel_meas_sigma_mps2, cfg.accel_meas_sigma_mps2),
        imu_lsb_mps2=0.0,
        imu_bias_sigma_mps2=0.0,
        imu_bias_rw=0.0,
        plan_sigma_mps2=cfg.accel_process_sigma_mps2,
        plan_mode="always",
        plan_corr_s=0.0,  # the paper's plan error is white per step
        tach_sigma_frac=0.0,
        tach_sigma_abs_radps=cfg.vel_meas_sigma_mps / cfg.wheel_radius_m,
        tach_min_omega_radps=0.0,
        tach_fusion="always",
        encoder_sigma_counts=cfg.pos_meas_sigma_m * per_m,
        encoder_half_count=False,
        encoder_scale_sigma=0.0,
        tach_scale_sigma=0.0,
        x0_sigma_m=0.01,
        v0_sigma_mps=0.01,
        a0_sigma_mps2=300.0,
    )
