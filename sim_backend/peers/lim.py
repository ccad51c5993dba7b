"""Averaged linear induction motor (LIM): thrust from slip, limited by the inverter.

A double-sided LIM's primaries ride on the pod and the rail is the secondary (system paper,
"DC to AC Inverter Model"). The travelling field moves at the synchronous speed

    v_s = 2 * pole_pitch * f                                (f: inverter output frequency)

and the slip is s = (v_s - v) / v_s for a pod speed v. Thrust follows the Kloss form of the
induction machine's torque-slip curve

    F = F_b * k_flux * 2 s s_m / (s^2 + s_m^2)

with breakdown thrust F_b at the breakdown slip s_m. Under constant volts-per-hertz (constant
air-gap flux, stator resistance neglected) the breakdown *slip frequency* f_sm = s_m * f is a
constant of the machine, so with the slip frequency f_sl = s * f = f - v / (2 * pole_pitch)

    F = F_b * k_flux * 2 x / (1 + x^2),      x = f_sl / f_sm

which is zero at synchronous speed, positive below it (motoring), negative above it
(generating / plugging), peaks at x = +-1 (breakdown) and falls beyond (the unstable side).

Inverter limits
    - voltage: the machine wants V = v_per_hz * |f| (peak phase volts); the inverter gives at
      most ``AveragedInverter.max_fundamental_peak_v(Vdc)`` = m_max * Vdc / 2. Above that base
      frequency the flux falls as V_avail / V_req and k_flux = (V_avail / V_req)^2 (field
      weakening), so a sagging pack lowers the top thrust at speed.
    - current: |F| <= ``max_thrust_n`` (the thrust at the inverter's current limit).
    - DC power: the inverter draws P_dc = P_airgap / eta (motoring) or P_airgap * eta
      (generating) plus ``idle_w``, with P_airgap = F * v_s (air-gap power: mechanical power
      F * v plus the secondary's slip loss F * (v_s - v)); P_dc <= Vdc * ``max_dc_current_a``.
      The overall efficiency is therefore eta * (1 - s) = eta * v / v_s: P_mech / efficiency,
      as a LIM at low speed mostly heats its rail.

Defaults (``DEFAULTS``), sized for a 250 kg pod to reach ~8 m/s^2 (2000 N) with margin for
drag and rolling resistance: pole pitch 0.1 m (v_s = 55.6 m/s at the paper's 277.77 Hz, i.e.
the 50 m/s planned top speed at ~10 % slip), F_b = 3000 N, f_sm = 20 Hz (4 m/s of slip
velocity at breakdown), 2600 N current limit, eta = 0.90, base frequency 300 Hz at 350 V (so
277.77 Hz is still at full flux), 400 A DC limit (140 kW: 2000 N at 50 m/s needs ~115 kW).
"""

from __future__ import annotations

import math

from sim_backend.peers.inverter import AveragedInverter

DEFAULTS: dict[str, float] = {
    "pole_pitch_m": 0.1,
    "breakdown_thrust_n": 3000.0,
    "breakdown_slip_hz": 20.0,
    "max_thrust_n": 2600.0,
    "efficiency": 0.90,
    "base_freq_hz": 300.0,
    "nominal_vdc_v": 350.0,
    "max_dc_current_a": 400.0,
    "idle_w": 60.0,
}


class LinearInductionMotor:
    """Averaged LIM plus the inverter limits. Pure Python floats (called every sub-step)."""

    def __init__(self, params: dict | None = None, inverter: AveragedInverter | None = None
                 ) -> None:
        p = {**DEFAULTS, **(params or {})}
        self.params = p
        self.inverter = inverter if inverter is not None else AveragedInverter()
        self.pole_pitch_m = float(p["pole_pitch_m"])
        self.f_b = float(p["breakdown_thrust_n"])
        self.f_sm = float(p["breakdown_slip_hz"])
        self.max_thrust_n = float(p["max_thrust_n"])
        self.eta = float(p["efficiency"])
        self.max_dc_current_a = float(p["max_dc_current_a"])
        self.idle_w = float(p["idle_w"])
        # V/f law: full inverter voltage at the base frequency with the nominal DC link
        v_base = self.inverter.max_fundamental_peak_v(float(p["nominal_vdc_v"]))
        self.v_per_hz = v_base / float(p["base_freq_hz"])

    # ---------------------------------------------------------------- curve
    def sync_speed_mps(self, f_hz: float) -> float:
        return 2.0 * self.pole_pitch_m * f_hz

    def flux_factor(self, f_hz: float, vdc_v: float) -> float:
        """k_flux: 1 at or below the base frequency, (V_avail / V_req)^2 above it."""
        v_req = self.v_per_hz * abs(f_hz)
        v_avail = self.inverter.max_fundamental_peak_v(vdc_v)
        if v_req <= v_avail:
            return 1.0
        if v_avail <= 0.0:
            return 0.0
        r = v_avail / v_req
        return r * r

    def thrust_n(self, f_hz: float, v_mps: float, vdc_v: float) -> float:
        """Thrust at inverter frequency ``f_hz`` (sign = field direction) and pod speed."""
        if f_hz == 0.0 or vdc_v <= 0.0:
            return 0.0
        x = (f_hz - v_mps / (2.0 * self.pole_pitch_m)) / self.f_sm
        return self.f_b * self.flux_factor(f_hz, vdc_v) * 2.0 * x / (1.0 + x * x)

    def thrust_from_slip(self, s: float, f_hz: float, vdc_v: float) -> float:
        """Kloss form in slip: F_b k 2 s s_m / (s^2 + s_m^2), s_m = f_sm / f."""
        s_m = self.f_sm / abs(f_hz)
        return self.f_b * self.flux_factor(f_hz, vdc_v) * 2.0 * s * s_m / (s * s + s_m * s_m)

    # ---------------------------------------------------------------- control
    def _x_for(self, ratio: float) -> float:
        """Stable-branch solution of 2x / (1 + x^2) = ratio, |ratio| clamped to 1."""
        if ratio >= 1.0:
            return 1.0
        if ratio <= -1.0:
            return -1.0
        if ratio == 0.0:
            return 0.0
        return (1.0 - math.sqrt(1.0 - ratio * ratio)) / ratio

    def frequency_for(self, thrust_n: float, v_mps: float, vdc_v: float) -> float:
        """Inverter frequency (slip control) that gives ``thrust_n`` at speed ``v_mps``."""
        f_v = v_mps / (2.0 * self.pole_pitch_m)
        if thrust_n == 0.0:
            return f_v
        # full flux first: the analytic stable-branch solution
        f = f_v + self._x_for(thrust_n / self.f_b) * self.f_sm
        for _ in range(4):  # field weakening makes it implicit; converges in a few passes
            k = self.flux_factor(f, vdc_v)
            if k >= 1.0:
                return f
            if k <= 0.0:
                return f_v
            f_new = f_v + self._x_for(thrust_n / (self.f_b * k)) * self.f_sm
            if abs(f_new - f) < 1e-3:
                return f_new
            f = f_new
        return f

    def dc_power_w(self, thrust_n: float, f_hz: float) -> float:
        p_gap = thrust_n * self.sync_speed_mps(f_hz)
        return (p_gap / self.eta if p_gap >= 0.0 else p_gap * self.eta) + self.idle_w

    def operating_point(self, thrust_demand_n: float, v_mps: float, vdc_v: float
                        ) -> tuple[float, float, float, bool]:
        """Limit a thrust demand by the inverter and find the frequency.

        Returns ``(thrust_n, f_hz, p_dc_w, limited)``; ``limited`` is True when the current,
        voltage (field weakening) or DC power limit cut the demand. (Called every sub-step:
        the full-flux case is solved inline, field weakening falls back to the iteration.)
        """
        lim = self.max_thrust_n
        demand = thrust_demand_n
        limited = False
        if demand > lim:
            demand, limited = lim, True
        elif demand < -lim:
            demand, limited = -lim, True
        if vdc_v <= 0.0:
            return 0.0, 0.0, 0.0, demand != 0.0
        two_tau = 2.0 * self.pole_pitch_m
        f_v = v_mps / two_tau
        r = demand / self.f_b
        if r >= 1.0 or r <= -1.0:
            x = 1.0 if r > 0.0 else -1.0
        elif r == 0.0:
            x = 0.0
        else:
            x = (1.0 - math.sqrt(1.0 - r * r)) / r
        f = f_v + x * self.f_sm
        if self.v_per_hz * abs(f) <= self.inverter.m_max * vdc_v * 0.5:
            thrust = self.f_b * 2.0 * x / (1.0 + x * x)
        else:
            f = self.frequency_for(demand, v_mps, vdc_v)
            thrust = self.thrust_n(f, v_mps, vdc_v)
        if abs(thrust) < abs(demand) - 1e-6:
            limited = True
        p_gap = thrust * two_tau * f
        p_dc = (p_gap / self.eta if p_gap >= 0.0 else p_gap * self.eta) + self.idle_w
        p_max = vdc_v * self.max_dc_current_a
        if p_dc > p_max:
            v_s = two_tau * f
            if v_s > 0.0:
                demand = max(0.0, (p_max - self.idle_w) * self.eta / v_s)
                f = self.frequency_for(demand, v_mps, vdc_v)
                thrust = self.thrust_n(f, v_mps, vdc_v)
                p_dc = self.dc_power_w(thrust, f)
            limited = True
        return thrust, f, p_dc, limited
