"""filterpy as the reference oracle: same F, B, H, Q, R, P0 and measurements -> same estimates."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from firmware.nav.paper_kf import PaperHierarchicalKF
from firmware.nav.pose_ekf import N_STATES, PoseEstimator
from firmware.nav.types import NavInputs
from harness.nav.paper_trajectory import PaperTrajectoryConfig, paper_kf_config, paper_trajectory
from harness.nav.synthetic_run import (
    SyntheticRunConfig,
    generate_run,
    paper_config_for,
    pose_config_for,
)

RTOL = 1e-9


def _scalar_kf(f: float, q: float, h: float, r: float, p0: float, dim_u: int) -> KalmanFilter:
    kf = KalmanFilter(dim_x=1, dim_z=1, dim_u=dim_u)
    kf.F = np.array([[f]])
    kf.Q = np.array([[q]])
    kf.H = np.array([[h]])
    kf.R = np.array([[r]])
    kf.P = np.array([[p0]])
    return kf


def _paper_reference(kf: PaperHierarchicalKF, inputs: list[NavInputs]) -> list[tuple]:
    """The paper's three filters rebuilt with filterpy, fed the same inputs."""
    cfg = kf.config
    m = kf.matrices(0.0)
    ra_single = m["accel"]["R"]
    acc = _scalar_kf(0.0, m["accel"]["Q"], 1.0, ra_single, m["accel"]["Q"], 1)
    vel = _scalar_kf(1.0, m["vel"]["Q"], m["vel"]["H"], m["vel"]["R"], cfg.v0_sigma_mps**2, 1)
    pos = _scalar_kf(1.0, m["pos"]["Q"], m["pos"]["H"], m["pos"]["R"], cfg.x0_sigma_m**2, 2)
    vel.x[0, 0] = cfg.v0_mps
    pos.x[0, 0] = cfg.x0_m
    offset = -m["pos"]["H"] * cfg.x0_m
    out = []
    t_prev = None
    for inp in inputs:
        dt = 0.0 if t_prev is None else (inp.t_ns - t_prev) * 1e-9
        acc.B = np.array([[1.0]])
        acc.predict(u=np.array([[inp.planned_accel_mps2]]))
        zs = [z for z in inp.imu_accel_mps2 if z is not None]
        if zs:
            acc.update(np.array([[sum(zs) / len(zs)]]), R=np.array([[ra_single / len(zs)]]))
        a = acc.x[0, 0]
        v_prev = vel.x[0, 0]
        if t_prev is not None:
            vel.predict(u=np.array([[a]]), B=np.array([[dt]]))
            pos.predict(u=np.array([[v_prev], [a]]), B=np.array([[dt, 0.5 * dt * dt]]))
        if inp.wheel_omega_radps is not None:
            vel.update(np.array([[inp.wheel_omega_radps]]))
        if inp.encoder_counts is not None:
            pos.update(np.array([[inp.encoder_counts - offset]]))
        out.append((a, acc.P[0, 0], vel.x[0, 0], vel.P[0, 0], pos.x[0, 0], pos.P[0, 0]))
        t_prev = inp.t_ns
    return out


def _assert_paper_matches(kf: PaperHierarchicalKF, inputs: list[NavInputs]) -> None:
    ref = _paper_reference(PaperHierarchicalKF(kf.config), inputs)
    for inp, r in zip(inputs, ref, strict=True):
        e = kf.step(inp)
        got = (e.accel_mps2, kf.pa, e.velocity_mps, e.velocity_var, e.position_m, e.position_var)
        np.testing.assert_allclose(got, r, rtol=RTOL, atol=1e-12)


def test_paper_filters_match_filterpy_on_paper_trajectory() -> None:
    cfg = PaperTrajectoryConfig(seed=3)
    tr = paper_trajectory(cfg)
    _assert_paper_matches(PaperHierarchicalKF(paper_kf_config(cfg)), tr.inputs)


def test_paper_filters_match_filterpy_with_two_imus_and_dropouts() -> None:
    run_cfg = SyntheticRunConfig(
        seed=5,
        drop=frozenset({"strips"}),
        dropouts=(("imu1", 1.0, 2.0), ("imu2", 1.5, 2.5), ("tach", 3.0, 3.5),
                  ("encoder", 4.0, 4.3)),
    )
    run = generate_run(run_cfg)
    _assert_paper_matches(PaperHierarchicalKF(paper_config_for(run_cfg)), run.inputs[:700])


# ---------------------------------------------------------------------- joint filter
def _linear_config(run_cfg: SyntheticRunConfig, **kw: object):
    """Our filter with gating, manoeuvres, slip logic and the bilinear scale states disabled."""
    return pose_config_for(
        run_cfg,
        gate_chi2=None,
        maneuver_detection=False,
        slip_detection=False,
        encoder_scale_sigma=0.0,
        tach_scale_sigma=0.0,
        imu_diff_decimation=1,
        tach_fusion="always",
        **kw,
    )


def _row(**entries: float) -> np.ndarray:
    idx = {"x": 0, "v": 1, "a": 2, "b1": 3, "b2": 4}
    h = np.zeros((1, N_STATES))
    for k, c in entries.items():
        h[0, idx[k]] = c
    return h


def _joint_reference_step(kf: KalmanFilter, est_cfg_probe: PoseEstimator, inp: NavInputs,
                          dt: float | None, plan_r: float) -> None:
    """One tick of the filterpy reference, in our fixed measurement order."""
    z1, z2 = inp.imu_accel_mps2
    if dt is not None and dt > 0.0:
        f, q = est_cfg_probe.process_matrices(dt, no_imu=z1 is None and z2 is None)
        kf.predict(F=f, Q=q)
    cfg = est_cfg_probe.config
    use_plan = cfg.plan_mode == "always" or (
        cfg.plan_mode == "fallback" and z1 is None and z2 is None
    )
    r1, r2 = est_cfg_probe.imu_variances
    if use_plan:
        kf.update(np.array([[inp.planned_accel_mps2]]), R=np.array([[plan_r]]), H=_row(a=1.0))
    if z1 is not None:
        kf.update(np.array([[z1]]), R=np.array([[r1]]), H=_row(a=1.0, b1=1.0))
    if z2 is not None:
        kf.update(np.array([[z2]]), R=np.array([[r2]]), H=_row(a=1.0, b2=1.0))
    if inp.encoder_counts is not None:
        z = est_cfg_probe.encoder_position_m(inp.encoder_counts)
        kf.update(np.array([[z]]), R=np.array([[est_cfg_probe.encoder_variance]]), H=_row(x=1.0))
    if inp.wheel_omega_radps is not None:
        w = inp.wheel_omega_radps
        r = est_cfg_probe.tach_variance(w)
        kf.update(np.array([[w]]), R=np.array([[r]]), H=_row(v=1.0 / cfg.wheel_radius_m))
    for ts in sorted(inp.strip_t_ns):
        tau = (inp.t_ns - ts) * 1e-9
        v = kf.x[1, 0]
        x_edge = kf.x[0, 0] - tau * v - 0.5 * tau * tau * kf.x[2, 0]
        first = cfg.first_strip_m if cfg.first_strip_m is not None else cfg.strip_spacing_m
        j = round((x_edge - first) / cfg.strip_spacing_m)
        r = cfg.strip_sigma_m**2 + v * v * cfg.strip_time_sigma_s**2
        kf.update(np.array([[first + j * cfg.strip_spacing_m]]), R=np.array([[r]]),
                  H=_row(x=1.0, v=-tau, a=-0.5 * tau * tau))


@pytest.mark.parametrize("plan_mode", ["fallback", "always"])
def test_joint_linear_core_matches_filterpy(plan_mode: str) -> None:
    run_cfg = SyntheticRunConfig(
        seed=11,
        radius_error_sigma=0.0,  # the linear core has no wheel-scale states
        dropouts=(("imu1", 2.0, 2.6), ("imu2", 2.3, 3.0), ("tach", 4.0, 4.5),
                  ("encoder", 5.0, 5.5), ("imu1", 6.0, 6.4), ("imu2", 6.0, 6.4)),
    )
    run = generate_run(run_cfg)
    cfg = _linear_config(run_cfg, plan_mode=plan_mode, plan_corr_s=0.0)
    est = PoseEstimator(cfg)
    probe = PoseEstimator(cfg)
    kf = KalmanFilter(dim_x=N_STATES, dim_z=1)
    kf.x = est.state.reshape(-1, 1)
    kf.P = est.covariance
    plan_r = cfg.plan_sigma_mps2**2
    t_prev = None
    n_strips = 0
    for inp in run.inputs[:900]:
        dt = None if t_prev is None else (inp.t_ns - t_prev) * 1e-9
        _joint_reference_step(kf, probe, inp, dt, plan_r)
        e = est.step(inp)
        n_strips += len(inp.strip_t_ns)
        np.testing.assert_allclose(est.state[:5], kf.x[:5, 0], rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(e.position_var, kf.P[0, 0], rtol=1e-6)
        np.testing.assert_allclose(e.velocity_var, kf.P[1, 1], rtol=1e-6)
        t_prev = inp.t_ns
    assert n_strips >= 3  # strips were part of the comparison
    assert est.strip_log and len(est.strip_log) == n_strips


def test_imu_combination_equals_sequential_updates() -> None:
    """Fusing the inverse-variance mean and the difference equals fusing z1 then z2."""
    run_cfg = SyntheticRunConfig(seed=2, radius_error_sigma=0.0)
    run = generate_run(run_cfg)
    base = _linear_config(run_cfg)
    a = PoseEstimator(base)  # decimation 1: exactly equivalent
    b = PoseEstimator(replace(base, imu_diff_decimation=10))
    for inp in run.inputs[:600]:
        ea = a.step(inp)
        eb = b.step(inp)
    assert math.isclose(ea.position_m, eb.position_m, rel_tol=1e-7)
    assert abs(a.state[3] - b.state[3]) < 1e-3  # b1 - b2 is slow: decimation changes little
