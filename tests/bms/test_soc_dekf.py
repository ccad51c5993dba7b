"""Dual EKF SOC estimator: agreement with filterpy, vectorisation, convergence."""

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from firmware.bms.ocv_lfp import LFP_OCV, OcvCurve
from firmware.bms.soc_dekf import DekfConfig, SocDekf
from sim_backend.battery import LFP_OCV_TABLE, BatteryPack, CellSpread

#: the textbook DEKF: no robustness additions (no bias state either), so filterpy can
#: reproduce it exactly
PLAIN = dict(
    adaptive_soc=False,
    state_update_iterations=1,
    model_error_ohm=0.0,
    transient_error_ohm=0.0,
    param_uncertainty_in_state=False,
    param_update_min_current_a=0.0,
    voltage_bias_std_v=0.0,
    current_offset_std_a=0.0,
    capacity_uncertainty_rel=0.0,
    meas_noise_v=5e-3,  # R1 stays inside its bounds on this data (a clip is no EKF step)
)


def _drive_data(n: int, dt: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Voltages of one simulated cell under a varying load, plus noise."""
    rng = np.random.default_rng(seed)
    pack = BatteryPack(1, np.random.default_rng(seed + 1), initial_soc=0.93)
    cur = 80.0 * np.sin(np.arange(n) * 0.07) + 40.0 * (np.arange(n) % 60 < 20)
    volts = np.empty(n)
    for k in range(n):
        pack.step(dt, float(cur[k]))
        volts[k] = pack.cell_voltages_v()[0] + 0.002 * rng.standard_normal()
    return volts, cur


def _filterpy_state_ekf(cfg: DekfConfig, soc0: float, dt: float) -> ExtendedKalmanFilter:
    ekf = ExtendedKalmanFilter(dim_x=3, dim_z=1, dim_u=1)
    ekf.x = np.array([[soc0], [0.0], [0.0]])
    ekf.P = np.diag([cfg.soc_std0**2, cfg.v_rc_std0_v**2, cfg.v_rc_std0_v**2])
    ekf.R = np.array([[cfg.meas_noise_v**2]])
    a1 = np.exp(-dt / cfg.tau1_s)
    a2 = np.exp(-dt / cfg.tau2_s)
    ekf.F = np.diag([1.0, a1, a2])  # linear transition: F is its own Jacobian
    q_soc = (cfg.current_noise_a * dt / (3600.0 * cfg.capacity_ah)) ** 2
    q_soc += cfg.soc_random_walk_per_sqrt_s**2 * dt
    q_rc = cfg.v_rc_random_walk_v_per_sqrt_s**2 * dt
    ekf.Q = np.diag([q_soc, q_rc, q_rc])
    return ekf


def _h_jac(x: np.ndarray) -> np.ndarray:
    return np.array([[float(LFP_OCV.docv_dsoc(x[0, 0])), -1.0, -1.0]])


def _hx(x: np.ndarray, r0: float, i_a: float) -> np.ndarray:
    return np.array([[float(LFP_OCV.ocv_v(x[0, 0])) - x[1, 0] - x[2, 0] - r0 * i_a]])


def test_state_filter_matches_filterpy_on_one_cell():
    dt = 0.25
    cfg = DekfConfig(estimate_params=False, **PLAIN)
    volts, cur = _drive_data(600, dt)
    soc0 = 0.85
    ours = SocDekf(1, cfg, initial_soc=soc0)
    ekf = _filterpy_state_ekf(cfg, soc0, dt)
    a1, a2 = np.exp(-dt / cfg.tau1_s), np.exp(-dt / cfg.tau2_s)
    ekf.B = np.array(
        [[-dt / (3600.0 * cfg.capacity_ah)], [cfg.r1_ohm * (1 - a1)], [cfg.r2_ohm * (1 - a2)]]
    )
    for k in range(len(volts)):
        ours.step(np.array([volts[k]]), cur[k], dt)
        ekf.predict(u=np.array([[cur[k]]]))
        ekf.update(np.array([[volts[k]]]), _h_jac, _hx, hx_args=(cfg.r0_ohm, cur[k]))
        np.testing.assert_allclose(ours.state[0], ekf.x[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(ours.state_covariance[0], ekf.P, rtol=1e-7, atol=1e-13)


def test_dual_filter_matches_two_filterpy_ekfs():
    """State EKF and parameter EKF (random walk, total-derivative H_theta) in lockstep,
    the sensitivity recursion written out independently here."""
    dt = 0.25
    cfg = DekfConfig(capacity_std0_ah=0.5, capacity_random_walk_ah_per_sqrt_s=1e-5, **PLAIN)
    volts, cur = _drive_data(500, dt, seed=3)
    soc0 = 0.9
    ours = SocDekf(1, cfg, initial_soc=soc0)
    kx = _filterpy_state_ekf(cfg, soc0, dt)
    kth = ExtendedKalmanFilter(dim_x=3, dim_z=1)
    kth.x = np.array([[cfg.r0_ohm], [cfg.r1_ohm], [cfg.capacity_ah]])
    kth.P = np.diag([cfg.r0_std0_ohm**2, cfg.r1_std0_ohm**2, cfg.capacity_std0_ah**2])
    kth.F = np.eye(3)
    kth.Q = (
        np.diag(
            [
                cfg.r0_random_walk_ohm_per_sqrt_s**2,
                cfg.r1_random_walk_ohm_per_sqrt_s**2,
                cfg.capacity_random_walk_ah_per_sqrt_s**2,
            ]
        )
        * dt
    )
    kth.R = np.array([[cfg.meas_noise_v**2]])
    a = np.array([1.0, np.exp(-dt / cfg.tau1_s), np.exp(-dt / cfg.tau2_s)])
    sens = np.zeros((3, 3))  # d x+ / d theta
    for k in range(len(volts)):
        i_a, z = float(cur[k]), float(volts[k])
        ours.step(np.array([z]), i_a, dt)
        kth.predict()
        r0, r1, q_ah = kth.x[:, 0]
        kx.B = np.array([[-dt / (3600.0 * q_ah)], [r1 * (1 - a[1])], [cfg.r2_ohm * (1 - a[2])]])
        kx.predict(u=np.array([[i_a]]))
        # prior sensitivity: df/dtheta + A * sens
        df = np.zeros((3, 3))
        df[0, 2] = dt * i_a / (3600.0 * q_ah**2)
        df[1, 1] = (1 - a[1]) * i_a
        sens = df + a[:, None] * sens
        hx_prior = _h_jac(kx.x)
        y_prior = _hx(kx.x, r0, i_a)[0, 0]
        h_theta = np.array([[-i_a, 0.0, 0.0]]) + hx_prior @ sens
        kx.update(np.array([[z]]), _h_jac, _hx, hx_args=(r0, i_a))
        kth.update(np.array([[z]]), lambda th, h=h_theta: h, lambda th, y=y_prior: np.array([[y]]))
        sens = sens - kx.K @ h_theta
        np.testing.assert_allclose(ours.state[0], kx.x[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(ours.params[0], kth.x[:, 0], rtol=1e-9, atol=1e-12)


def test_cells_are_independent_and_vectorised():
    """N cells in one filter equal N one-cell filters (no cross-talk between cells)."""
    dt = 0.25
    cfg = DekfConfig()
    rng = np.random.default_rng(9)
    n = 5
    soc0 = rng.uniform(0.3, 0.95, n)
    volts = 3.28 + 0.02 * rng.standard_normal((200, n))
    cur = 100.0 * np.sin(np.arange(200) * 0.1)
    big = SocDekf(n, cfg, initial_soc=soc0)
    small = [SocDekf(1, cfg, initial_soc=soc0[j]) for j in range(n)]
    for k in range(200):
        big.step(volts[k], cur[k], dt)
        for j in range(n):
            small[j].step(volts[k, j : j + 1], cur[k], dt)
    np.testing.assert_allclose(big.soc, [s.soc[0] for s in small], rtol=0, atol=1e-12)
    np.testing.assert_allclose(big.params, np.vstack([s.params for s in small]), rtol=1e-12)


@pytest.mark.parametrize("true_soc", [0.97, 0.08])
def test_converges_from_a_wrong_soc_at_a_knee(true_soc: float):
    """20 % wrong start where the OCV is steep (top knee, bottom knee): under 2 % quickly."""
    rng = np.random.default_rng(2)
    pack = BatteryPack(8, np.random.default_rng(21), initial_soc=true_soc)
    est = SocDekf(
        8, DekfConfig(), initial_soc=np.clip(true_soc - 0.2 * np.sign(true_soc - 0.5), 0, 1)
    )
    est.reset_soc(est.soc, 0.2)
    assert np.all(np.abs(est.soc - pack.true_soc()) > 0.17)
    dt = 0.25
    err = []
    for k in range(int(240 / dt)):
        i_a = 0.0 if k * dt < 20.0 else 40.0 * np.sin(0.05 * k) * (true_soc > 0.5)
        pack.step(dt, i_a)
        v = pack.cell_voltages_v() + 0.002 * rng.standard_normal(8)
        est.step(v, i_a + 0.3 * rng.standard_normal(), dt)
        err.append(np.abs(est.soc - pack.true_soc()))
    err = np.array(err)
    assert err[int(60 / dt) :].max() < 0.02


def test_coulomb_counting_holds_the_plateau():
    """Exact model, no noise, correct start on the plateau: the estimate follows truth."""
    spread = CellSpread(capacity_rel=0, resistance_rel=0, tau_rel=0, soc_abs=0)
    pack = BatteryPack(3, np.random.default_rng(1), spread=spread, initial_soc=0.55)
    c = pack.cell  # the exact model: the plant's own cell and table
    cfg = DekfConfig(capacity_ah=c.capacity_ah, r0_ohm=c.r0_ohm, r1_ohm=c.r1_ohm,
                     r2_ohm=c.r2_ohm, tau1_s=c.tau1_s, tau2_s=c.tau2_s)
    est = SocDekf(3, cfg, initial_soc=0.55, ocv=OcvCurve(LFP_OCV_TABLE))
    est.reset_soc(0.55, 0.01)
    dt = 0.25
    for k in range(4000):
        i_a = 60.0 * (np.sin(0.01 * k) > 0)
        pack.step(dt, i_a)
        est.step(pack.cell_voltages_v(), i_a, dt)
    np.testing.assert_allclose(est.soc, pack.true_soc(), atol=2e-3)
    np.testing.assert_allclose(est.r0_ohm, pack.resistances_ohm()[0], rtol=0.02)


def test_init_from_rest_voltages_and_outputs():
    est = SocDekf(4, DekfConfig())
    soc = np.array([0.02, 0.3, 0.5, 0.98])
    est.init_from_rest_voltages(LFP_OCV.ocv_v(soc))
    np.testing.assert_allclose(est.soc, soc, atol=1e-6)
    assert est.soc_std[2] > est.soc_std[3]  # the plateau is uncertain, the knee is not
    assert est.state.shape == (4, 4) and est.state_covariance.shape == (4, 4, 4)  # + bias
    assert est.params.shape == (4, 3) and est.param_covariance.shape == (4, 3, 3)


def test_missing_readings_do_not_poison_the_filter():
    est = SocDekf(3, DekfConfig(), initial_soc=0.6)
    v = np.array([3.27, np.nan, 3.27])
    for _ in range(20):
        est.step(v, 50.0, 0.25)
    assert np.all(np.isfinite(est.soc)) and np.all(np.isfinite(est.params))
    assert np.all(np.isfinite(est.state_covariance))
    # the cell without readings only coulomb-counts, its SOC uncertainty grows
    q = DekfConfig().capacity_ah
    assert est.soc[1] == pytest.approx(0.6 - 20 * 50.0 * 0.25 / 3600.0 / q, abs=1e-12)
    assert est.soc_std[1] >= DekfConfig().soc_std0


# --------------------------------------------------------------------------- the pod's bias


def _pod_rest_run(filter_cls, cfg, i_offset_a: float, offset_v: float = 1.0e-3, seed: int = 4,
                  n: int = 16):
    """A pack resting at 90 % SOC (the flat top of the plateau) with a 0.17 A idle draw, one
    6 s launch ramp to 80 A at 2 s, then rest to 80 s, as the nominal pod run; the monitor
    reads each cell with a static offset (sigma ``offset_v``) and 0.38 mV noise, the current
    sensor with a
    zero error ``i_offset_a``. The filter starts from the mean of the first four readings.
    Returns (reported weakest - true weakest, central mean error) per step (fractions)."""
    rng = np.random.default_rng(seed)
    pack = BatteryPack(n, np.random.default_rng(seed + 1), initial_soc=0.9)
    offset = offset_v * rng.standard_normal(n)
    dt = 0.25
    est = filter_cls(n, cfg)
    readings, over, mean_err = [], [], []
    for k in range(int(80 / dt)):
        t = k * dt
        i_true = 0.17 + (80.0 * min(1.0, (t - 2.0) / 6.0) if 2.0 <= t < 8.0 else 0.0)
        pack.step(dt, i_true)
        v = pack.cell_voltages_v() + offset + 0.38e-3 * rng.standard_normal(n)
        i_meas = i_true + i_offset_a + 0.05 * rng.standard_normal()
        if k < 4:
            readings.append(v)
            if k == 3:
                try:
                    est.init_from_rest_voltages(np.mean(readings, axis=0), readings=4)
                except TypeError:  # the filter before the bias state took one reading
                    est.init_from_rest_voltages(np.mean(readings, axis=0))
            continue
        est.step(v, i_meas, dt)
        truth = pack.true_soc()
        low = est.soc_lower() if hasattr(est, "soc_lower") else est.soc
        over.append(low.min() - truth.min())
        mean_err.append(np.mean(est.soc - truth))
    return np.array(over), np.array(mean_err)


@pytest.mark.parametrize("i_offset_a", [0.8, -0.8, 0.0])
@pytest.mark.parametrize("offset_v", [0.0, 1.0e-3])
def test_a_current_zero_error_does_not_make_the_pack_read_high(i_offset_a: float,
                                                               offset_v: float) -> None:
    """The nominal run's bias: a Hall sensor's +0.8 A zero error, read through the cells'
    resistance on the flat plateau, walked the old filter's SOC up by 2-3 % (the old filter
    gives +4.1 % for the weakest cell and +2.9 % on average on this run). The pack SOC
    reported (the weakest cell's lower bound) must stay below the true weakest cell, the
    central estimate must not drift high, nor run away low."""
    over, mean_err = _pod_rest_run(SocDekf, DekfConfig(), i_offset_a, offset_v)
    assert over.max() <= 0.01
    assert mean_err.max() < 0.01
    assert mean_err.min() > -0.03


def test_without_the_bias_state_the_pack_reads_high() -> None:
    """The same run with the filter set up as before this change (no bias state, the old
    noise and model-error settings, the central estimate reported) reads the pack high:
    the test above tests the fix."""
    cfg = DekfConfig(voltage_bias_std_v=0.0, current_offset_std_a=0.0, report_sigmas=0.0,
                     table_soc_std=0.0,
                     meas_noise_v=5e-3, model_error_ohm=1e-4, model_error_decay_s=30.0,
                     param_sees_model_error=False)
    over, mean_err = _pod_rest_run(SocDekf, cfg, 0.8, offset_v=0.0)
    assert over.max() > 0.01 and mean_err.max() > 0.02


def test_init_on_the_plateau_spans_the_interval_the_voltage_allows() -> None:
    est = SocDekf(3, DekfConfig())
    soc = np.array([0.5, 0.9, 0.985])
    v = LFP_OCV.ocv_v(soc)
    est.init_from_rest_voltages(v, readings=4)
    u = np.hypot(est.bias_std_v, DekfConfig().meas_noise_v / 2.0)
    half = 0.5 * (LFP_OCV.soc_from_ocv(v + u) - LFP_OCV.soc_from_ocv(v - u))
    np.testing.assert_allclose(est.soc_std, np.clip(half, 0.005, 0.3), rtol=1e-9)
    assert est.soc_std[0] > est.soc_std[1] > est.soc_std[2]  # mid plateau, top, knee
    # SOC and bias start correlated as one reading makes them (SOC high <-> bias low)
    assert np.all(est.state_covariance[:, 0, est.ib] < 0.0)
    table = DekfConfig().table_soc_std
    np.testing.assert_allclose(est.soc_lower(),
                               np.clip(est.soc - np.hypot(est.soc_std, table), 0, 1))
    assert est.pack_soc_conservative() == pytest.approx(est.soc_lower().min())


def test_config_for_scales_a_small_cell() -> None:
    from firmware.bms.cell_model import HV_CELL, LV_CELL
    from firmware.bms.soc_dekf import config_for

    hv = config_for(HV_CELL)
    base = DekfConfig()
    assert hv.model_error_ohm == pytest.approx(base.model_error_ohm)
    lv = config_for(LV_CELL)
    k_r = (LV_CELL.r0_ohm + LV_CELL.r1_ohm + LV_CELL.r2_ohm) / (
        HV_CELL.r0_ohm + HV_CELL.r1_ohm + HV_CELL.r2_ohm)
    assert lv.capacity_ah == LV_CELL.capacity_ah and lv.tau2_s == LV_CELL.tau2_s
    assert lv.model_error_ohm == pytest.approx(base.model_error_ohm * k_r)
    assert lv.current_offset_std_a == pytest.approx(
        base.current_offset_std_a * LV_CELL.capacity_ah / HV_CELL.capacity_ah)
