"""DC-AC inverter of the linear induction motor: a switching waveform model and an averaged one.

The system paper ("DC to AC Inverter Model" and the inverter paragraph of "Results") builds an
IGBT inverter in Simulink that takes the HV pack's 350 V DC, outputs 277.77 Hz (the frequency
the EPFL LIM work quotes for practical LIMs), and removes the unwanted harmonics with an RC
low-pass output filter of R = 1 kOhm and C = 40 nF (cut-off 1 / (2 pi R C) = 3.98 kHz). The
paper's output still carries a DC component ("the output DC voltage can further be clipped off
or eliminated using a high pass filter"), i.e. it is a pole (leg) voltage measured against the
negative DC rail. This module restates that model in numpy.

Switching model (``simulate``)
    Three-phase two-level voltage-source inverter (three half-bridge legs, phases 120 degrees
    apart), sinusoidal PWM: each leg's reference ``m sin(2 pi f t - 2 pi p / 3)`` is compared
    with a triangular carrier. The reference is *regular sampled* as a DSP-based controller does
    it: asymmetric (sampled at every carrier peak and trough, the default) or symmetric (once
    per carrier period). With a held reference the switching instants are analytic, so the PWM
    is exact (no time-grid quantisation of the edges). Leg output = Vdc when the upper IGBT
    conducts, 0 when the lower one does (ideal switches, no dead time).

    Each leg voltage drives its own RC filter (unloaded, as the paper's Simulink model). The
    filter is solved *exactly* for the piecewise-constant PWM input: between two switching
    instants the capacitor voltage relaxes exponentially towards the leg voltage, so one
    recursion over the switching instants gives the capacitor voltage at each edge, and the
    waveform on any sample grid follows in closed form (vectorised). ``filtered_output`` returns
    the paper's single-ended output (phase A capacitor voltage, DC offset Vdc/2 included);
    ``InverterWaveform.line_filtered`` is the filtered line-to-line voltage A-B (no DC, and the
    carrier's triplen harmonics cancel when the carrier ratio is a multiple of 3).

    Default carrier: synchronous PWM at 72 x f_out (19.9994 kHz for 277.77 Hz), i.e. ~20 kHz,
    a multiple of 3 so the line-to-line voltage loses the carrier's triplen bands, and an
    integer multiple of f_out so every spectral line is a harmonic of f_out (THD by harmonics
    then accounts for all of the distortion).

    Measured on this model (m = 0.9, Vdc = 350 V, 277.77 Hz, 20 periods at 2 MHz, harmonics up
    to the Nyquist frequency): THD of the leg voltage 120 % raw -> 18 % filtered; line-to-line
    79 % raw -> 9.5 % filtered. A first-order 3.98 kHz filter cannot do much better at a
    20 kHz carrier (it attenuates 20 kHz only by 5x); the paper's claim is that the
    fundamental dominates the filtered spectrum, which holds (see tests/peers/test_inverter.py).

    Note: a 1 kOhm series resistor cannot carry motor current; the paper's RC is a signal-level
    output filter. The power path to the LIM is modelled by the averaged model below, without
    the RC (``AveragedInverter.filter_gain`` gives it if wanted).

Averaged model (``AveragedInverter``)
    What the motor controller uses every 1 ms sub-step (pure Python floats): for SPWM in its
    linear range the fundamental of each leg voltage has peak amplitude ``m * Vdc / 2`` at the
    commanded frequency (phase voltage against the star point of a balanced load; line-to-line
    ``sqrt(3)`` times that). ``m_max`` (default 1.0, linear SPWM; 1.155 with third-harmonic
    injection or SVPWM) bounds the voltage the motor can get: the LIM model uses it for field
    weakening.

``spectrum(waveform, fs)`` and ``thd(waveform, fs, f0)`` are the analysis helpers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: the paper's output filter: 1 kOhm, 40 nF ("Results", inverter paragraph)
PAPER_R_OHM = 1.0e3
PAPER_C_F = 40.0e-9
#: the paper's DC input (HV pack) and output frequency
PAPER_VDC_V = 350.0
PAPER_F_OUT_HZ = 277.77


@dataclass(frozen=True)
class InverterParams:
    vdc_v: float = PAPER_VDC_V
    f_out_hz: float = PAPER_F_OUT_HZ
    #: modulation index (peak reference / peak carrier), linear SPWM for m <= 1
    m: float = 0.9
    #: carrier frequency; None = ``carrier_ratio`` x ``f_out_hz`` (synchronous PWM)
    carrier_hz: float | None = None
    carrier_ratio: int = 72
    phases: int = 3
    r_ohm: float = PAPER_R_OHM
    c_f: float = PAPER_C_F
    #: "asymmetric" (reference sampled at carrier peaks and troughs) or "symmetric"
    sampling: str = "asymmetric"

    @property
    def fc_hz(self) -> float:
        if self.carrier_hz is not None:
            return self.carrier_hz
        return self.carrier_ratio * self.f_out_hz

    @property
    def tau_s(self) -> float:
        return self.r_ohm * self.c_f

    @property
    def cutoff_hz(self) -> float:
        return 1.0 / (2.0 * math.pi * self.tau_s)


@dataclass(frozen=True)
class InverterWaveform:
    """Sampled result of ``simulate``: rows are phases A, B, C."""

    t_s: np.ndarray
    fs_hz: float
    leg_raw: np.ndarray  # PWM leg voltages against the negative rail, shape (phases, N)
    leg_filtered: np.ndarray  # RC capacitor voltages, shape (phases, N)
    params: InverterParams

    @property
    def line_raw(self) -> np.ndarray:
        return self.leg_raw[0] - self.leg_raw[1]

    @property
    def line_filtered(self) -> np.ndarray:
        return self.leg_filtered[0] - self.leg_filtered[1]


def _pwm_segments(p: InverterParams, phase_rad: float, t_end_s: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints ``b`` and leg levels ``u`` (u[j] holds on [b[j], b[j+1])) up to t_end.

    Carrier: triangle from -1 at k*Tc up to +1 at k*Tc + Tc/2 and back. With the reference held
    at r1 on the rising half and r2 on the falling half, the leg is high on
    [k Tc, k Tc + (1 + r1) Tc / 4) and on [k Tc + Tc/2 + (1 - r2) Tc / 4, (k + 1) Tc).
    """
    tc = 1.0 / p.fc_hz
    n = int(math.ceil(t_end_s / tc)) + 1
    t0 = np.arange(n) * tc
    w = 2.0 * math.pi * p.f_out_hz
    r1 = np.clip(p.m * np.sin(w * t0 - phase_rad), -1.0, 1.0)
    if p.sampling == "asymmetric":
        r2 = np.clip(p.m * np.sin(w * (t0 + 0.5 * tc) - phase_rad), -1.0, 1.0)
    elif p.sampling == "symmetric":
        r2 = r1
    else:
        raise ValueError(f"unknown PWM sampling {p.sampling!r}")
    t_fall = t0 + (1.0 + r1) * tc / 4.0
    t_rise = t0 + 0.5 * tc + (1.0 - r2) * tc / 4.0
    b = np.stack([t0, t_fall, t_rise], axis=1).ravel()
    u = np.tile(np.array([p.vdc_v, 0.0, p.vdc_v]), n)
    return b, u


def _rc_at_breakpoints(b: np.ndarray, u: np.ndarray, tau_s: float, y0: float) -> np.ndarray:
    """Exact capacitor voltage at each breakpoint: y[j+1] = u[j] + (y[j] - u[j]) e^{-dt/tau}."""
    decay = np.exp(-np.diff(b) / tau_s).tolist()
    levels = u.tolist()
    out = [0.0] * len(levels)
    y = y0
    for j, a in enumerate(decay):
        out[j] = y
        y = levels[j] + (y - levels[j]) * a
    out[-1] = y
    return np.asarray(out)


def simulate(params: InverterParams | None = None, n_periods: int = 20, fs_hz: float = 2.0e6,
             settle_periods: int = 2) -> InverterWaveform:
    """Run the switching inverter for ``n_periods`` output periods, sampled at ~``fs_hz``.

    The window is an exact whole number of output periods and ``fs`` is adjusted so that it
    holds an integer number of samples (coherent sampling: the FFT bins fall on the harmonics).
    ``settle_periods`` are simulated first and dropped, so the RC filter has forgotten its
    initial state (it starts at Vdc/2).
    """
    p = params or InverterParams()
    window_s = n_periods / p.f_out_hz
    n = int(round(window_s * fs_hz))
    fs = n / window_s
    t_skip = settle_periods / p.f_out_hz
    t = np.arange(n) / fs
    tq = t + t_skip
    raw = np.empty((p.phases, n))
    filt = np.empty((p.phases, n))
    for ph in range(p.phases):
        b, u = _pwm_segments(p, 2.0 * math.pi * ph / p.phases, t_skip + window_s)
        yb = _rc_at_breakpoints(b, u, p.tau_s, 0.5 * p.vdc_v)
        j = np.searchsorted(b, tq, side="right") - 1
        raw[ph] = u[j]
        filt[ph] = u[j] + (yb[j] - u[j]) * np.exp(-(tq - b[j]) / p.tau_s)
    return InverterWaveform(t_s=t, fs_hz=fs, leg_raw=raw, leg_filtered=filt, params=p)


def filtered_output(params: InverterParams | None = None, n_periods: int = 20,
                    fs_hz: float = 2.0e6) -> tuple[np.ndarray, np.ndarray, float]:
    """The paper's output: phase A after the RC filter (DC offset Vdc/2 included).

    Returns ``(t_s, v_out, fs_hz)``.
    """
    w = simulate(params, n_periods=n_periods, fs_hz=fs_hz)
    return w.t_s, w.leg_filtered[0], w.fs_hz


# ----------------------------------------------------------------------------- analysis
def spectrum(waveform: np.ndarray, fs: float, window: str = "rect"
             ) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum: ``(freqs_hz, peak_amplitude)``.

    With ``window="rect"`` and coherent sampling a sinusoid of amplitude A shows as A in its
    bin (DC shows as the mean). ``window="hann"`` is amplitude-corrected (coherent gain 0.5).
    """
    x = np.asarray(waveform, dtype=float)
    n = len(x)
    if window == "rect":
        w = np.ones(n)
    elif window == "hann":
        w = np.hanning(n)
    else:
        raise ValueError(f"unknown window {window!r}")
    mag = np.abs(np.fft.rfft(x * w)) / w.sum()
    mag[1:] *= 2.0
    if n % 2 == 0:
        mag[-1] /= 2.0
    return np.fft.rfftfreq(n, 1.0 / fs), mag


def thd(waveform: np.ndarray, fs: float, f0: float, n_harmonics: int | None = None) -> float:
    """Total harmonic distortion sqrt(sum_{k>=2} P_k) / sqrt(P_1) (a ratio, not %).

    Harmonics k = 2 .. ``n_harmonics`` (default: every harmonic below the Nyquist frequency).
    The mean is removed (DC is not a harmonic); a Hann window is applied and each line's power
    is summed over +-2 bins around k*f0, so the result is right for coherent and for
    non-coherent records alike. Needs at least 5 periods of f0 in the record.
    """
    x = np.asarray(waveform, dtype=float)
    x = x - x.mean()
    n = len(x)
    df = fs / n
    if f0 / df < 5.0:
        raise ValueError(f"record too short: {n / fs * f0:.1f} periods of {f0} Hz (need >= 5)")
    power = np.abs(np.fft.rfft(x * np.hanning(n))) ** 2
    k_max = int((fs / 2.0 - 3.0 * df) // f0)
    if n_harmonics is not None:
        k_max = min(k_max, int(n_harmonics))
    csum = np.concatenate([[0.0], np.cumsum(power)])

    def band(f: np.ndarray) -> np.ndarray:
        c = np.rint(f / df).astype(int)
        lo = np.clip(c - 2, 0, len(power))
        hi = np.clip(c + 3, 0, len(power))
        return csum[hi] - csum[lo]

    p1 = float(band(np.array([f0]))[0])
    if k_max < 2:
        return 0.0
    ph = float(band(f0 * np.arange(2, k_max + 1)).sum())
    return math.sqrt(ph / p1)


def peak_frequency(waveform: np.ndarray, fs: float) -> float:
    """Frequency of the largest non-DC line of the amplitude spectrum."""
    f, a = spectrum(np.asarray(waveform, dtype=float) - np.mean(waveform), fs)
    return float(f[1 + int(np.argmax(a[1:]))])


# ----------------------------------------------------------------------------- averaged
class AveragedInverter:
    """Fundamental-frequency (averaged) model of the SPWM inverter, for the 1 ms loop.

    params: ``m_max`` (1.0 linear SPWM; 1.155 for SVPWM / third-harmonic injection),
    ``r_ohm`` / ``c_f`` (the paper's RC, used only by ``filter_gain``).
    """

    def __init__(self, params: dict | None = None) -> None:
        p = dict(params or {})
        self.m_max = float(p.get("m_max", 1.0))
        self.tau_s = float(p.get("r_ohm", PAPER_R_OHM)) * float(p.get("c_f", PAPER_C_F))
        self.frequency_hz = 0.0
        self.m = 0.0

    @staticmethod
    def fundamental_peak_v(m: float, vdc_v: float) -> float:
        """Peak phase fundamental of linear SPWM: m * Vdc / 2."""
        return m * vdc_v * 0.5

    def max_fundamental_peak_v(self, vdc_v: float) -> float:
        return self.m_max * vdc_v * 0.5

    def modulation_for(self, v_peak: float, vdc_v: float) -> float:
        """Modulation index for a wanted peak phase fundamental, clamped to ``m_max``."""
        if vdc_v <= 0.0:
            return self.m_max
        return min(self.m_max, 2.0 * v_peak / vdc_v)

    def set_output(self, frequency_hz: float, m: float) -> None:
        self.frequency_hz = frequency_hz
        self.m = min(max(m, 0.0), self.m_max)

    def filter_gain(self, f_hz: float) -> float:
        """|H(j 2 pi f)| of the paper's RC low-pass."""
        x = 2.0 * math.pi * f_hz * self.tau_s
        return 1.0 / math.sqrt(1.0 + x * x)
