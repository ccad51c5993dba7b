"""DC-AC inverter: the paper's 350 V / 277.77 Hz SPWM inverter with the 1 kOhm / 40 nF filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_backend.peers.inverter import (
    AveragedInverter,
    InverterParams,
    _rc_at_breakpoints,
    filtered_output,
    peak_frequency,
    simulate,
    spectrum,
    thd,
)

F0 = 277.77


@pytest.fixture(scope="module")
def wave():
    return simulate(InverterParams(), n_periods=20, fs_hz=2.0e6)


def test_paper_filter_cutoff() -> None:
    p = InverterParams()
    assert p.cutoff_hz == pytest.approx(3978.9, abs=0.5)  # 1 / (2 pi 1k 40n)
    assert p.fc_hz == pytest.approx(72 * F0)  # ~20 kHz synchronous carrier


def test_filtered_output_peaks_at_the_commanded_frequency(wave) -> None:
    t, v, fs = filtered_output(n_periods=20, fs_hz=2.0e6)
    f, amp = spectrum(v, fs)
    df = f[1] - f[0]
    assert df == pytest.approx(F0 / 20)
    # DC is the paper's Vdc/2 offset; the largest AC line is the fundamental
    assert amp[0] == pytest.approx(175.0, abs=0.5)
    assert abs(peak_frequency(v, fs) - F0) <= df
    k0 = int(round(F0 / df))
    assert amp[k0] > 5 * np.max(np.delete(amp[1:], k0 - 1))
    # the same waveform as the multi-phase run
    np.testing.assert_allclose(v, wave.leg_filtered[0])


def test_thd_filtered_below_bound_and_lower_than_unfiltered(wave) -> None:
    fs = wave.fs_hz
    thd_leg_raw = thd(wave.leg_raw[0], fs, F0)
    thd_leg_filt = thd(wave.leg_filtered[0], fs, F0)
    thd_ll_raw = thd(wave.line_raw, fs, F0)
    thd_ll_filt = thd(wave.line_filtered, fs, F0)
    thd50_leg_raw = thd(wave.leg_raw[0], fs, F0, n_harmonics=50)
    print(f"\nTHD (harmonics to Nyquist): leg raw {thd_leg_raw:.1%}, leg filtered "
          f"{thd_leg_filt:.1%}; line-line raw {thd_ll_raw:.1%}, filtered {thd_ll_filt:.1%}; "
          f"leg raw to 50th {thd50_leg_raw:.2%}")
    # measured: 120 % -> 18.4 % (leg), 79 % -> 9.5 % (line-to-line)
    assert thd_leg_filt < 0.22
    assert thd_ll_filt < 0.11
    assert thd_leg_filt < thd_leg_raw / 4
    assert thd_ll_filt < thd_ll_raw / 4
    # square-ish PWM leg: ~1.2 (sqrt(Vdc^2/4 - a1^2/2) / (a1/sqrt2) for a1 = 0.9 Vdc/2)
    assert thd_leg_raw == pytest.approx(math.sqrt(1 / (0.9**2 / 2) - 1), rel=0.02)
    # the ~20 kHz carrier sits above the 50th harmonic: the baseband is clean
    assert thd50_leg_raw < 0.01


def test_thd_helper_on_a_known_signal() -> None:
    fs, n = 100_000.0, 100_000
    t = np.arange(n) / fs
    x = 3 + np.sin(2 * np.pi * 50 * t) + 0.1 * np.sin(2 * np.pi * 150 * t) \
        + 0.05 * np.sin(2 * np.pi * 250 * t + 1.0)
    assert thd(x, fs, 50.0) == pytest.approx(math.sqrt(0.1**2 + 0.05**2), rel=1e-3)
    # non-coherent record (fractional number of periods) still right within a few %
    assert thd(x[:97_531], fs, 50.0) == pytest.approx(math.sqrt(0.0125), rel=0.03)
    assert thd(x, fs, 50.0, n_harmonics=3) == pytest.approx(0.1, rel=1e-3)
    with pytest.raises(ValueError):
        thd(x[:100], fs, 50.0)


def test_averaged_model_matches_switching_fundamental(wave) -> None:
    f, amp = spectrum(wave.leg_raw[0], wave.fs_hz)
    k0 = int(round(F0 / (f[1] - f[0])))
    inv = AveragedInverter()
    # SPWM fundamental m Vdc / 2 (regular sampling shifts it by well under 1 %)
    assert amp[k0] == pytest.approx(inv.fundamental_peak_v(0.9, 350.0), rel=0.01)
    # line-to-line fundamental sqrt(3) times the phase one
    fl, al = spectrum(wave.line_raw, wave.fs_hz)
    assert al[k0] == pytest.approx(math.sqrt(3) * 157.5, rel=0.01)
    # the RC passes the fundamental with |H(f0)| = 0.9976
    ff, af = spectrum(wave.leg_filtered[0], wave.fs_hz)
    assert af[k0] / amp[k0] == pytest.approx(inv.filter_gain(F0), rel=2e-3)
    assert inv.max_fundamental_peak_v(350.0) == 175.0
    assert inv.modulation_for(157.5, 350.0) == pytest.approx(0.9)
    assert inv.modulation_for(500.0, 350.0) == 1.0  # clamped to linear SPWM


def test_rc_filter_is_exact_for_a_step() -> None:
    tau = 40e-6
    b = np.array([0.0, 1e-4, 3e-4])
    u = np.array([350.0, 0.0, 0.0])
    y = _rc_at_breakpoints(b, u, tau, 0.0)
    assert y[1] == pytest.approx(350.0 * (1 - math.exp(-1e-4 / tau)))
    assert y[2] == pytest.approx(y[1] * math.exp(-2e-4 / tau))


def test_pwm_duty_follows_the_reference() -> None:
    # m = 0: 50 % duty at every carrier period, mean Vdc / 2
    w = simulate(InverterParams(m=0.0), n_periods=5, fs_hz=2.0e6)
    assert w.leg_raw[0].mean() == pytest.approx(175.0, rel=1e-3)
    assert set(np.unique(w.leg_raw[0])) == {0.0, 350.0}
    sym = simulate(InverterParams(sampling="symmetric"), n_periods=10, fs_hz=1.0e6)
    assert abs(peak_frequency(sym.leg_filtered[0], sym.fs_hz) - F0) < F0 / 10
    with pytest.raises(ValueError):
        simulate(InverterParams(sampling="natural"), n_periods=5)
