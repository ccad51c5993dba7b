"""Cell characterisation: the tests a team runs on a sample cell, and the fit of the
firmware's cell model (``firmware/bms/cell_model.py``) from what the tests measured.

Run from the repository root::

    python -m bench.cell_characterisation [--cell hv|lv] [--quick]

It prints the fitted model next to the cell's truth and the literal that is frozen into
``firmware/bms/cell_model.py``. ``tests/bms/test_cell_model.py`` runs the same procedure and
checks that the frozen numbers are still what it gives.

The procedure sees the cell only through a lab cycler's channel (``LabChannel``: a static
voltage offset, white voltage and current noise, a current gain error; seeded), never its
internal state, so it can run on the simulation's plant cell (``PlantCell``: one
``sim_backend.battery.BatteryPack`` cell drawn from the production spread) and on a cell no one
here wrote (``bench/bms_pybamm.py``: a PyBaMM Prada2013 cell) alike.

1. **OCV test** (slow discharge with rests, GITT-like): charge CC at C/2 to the datasheet's
   upper cut-off, hold CV there until C/20, rest 2 h; then discharge at C/5 in steps of
   2.5 % of the nominal capacity near the ends (above 90 %, below 15 %) and 5 % between,
   each followed by a 1 h rest, until the lower cut-off; rest 2 h. The relaxed voltage is
   the mean of the last 60 s of each rest. The capacity is the charge discharged from full
   to the lower cut-off (measured current, rectangle rule); the SOC of each rest is
   1 - (charge so far) / capacity, so 100 % and 0 % are where the test's cut-offs put them.
   The table is the rest voltages at those SOCs, made non-decreasing by pooling adjacent
   violators (measurement noise on the plateau can reorder two neighbours).
2. **Pulse test** (HPPC-like): from empty, charge to full as above and rest 1 h; then at
   each of 90, 70, 50, 30 % SOC (reached at C/2 by counted charge, 1 h rest): a discharge
   pulse at ``pulse_c_rate`` for 20 s, 10 min rest, a charge pulse at half that rate for
   20 s, 10 min rest, logged at 10 Hz during the pulses and 5 Hz in the rests after them.
   Each window is fitted to the model the firmware runs (``SocDekf``'s two RC branches in
   their exact discrete form) on the overpotential eta = OCV_fit(SOC(t)) - v(t), SOC(t) by
   counted charge: eta = c + R0 i + V1 + V2. For each (tau1, tau2) on a log grid the rest is
   linear least squares; the best pair is refined on a finer grid. The cell model takes the
   median of each parameter over the four SOCs.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

# ---------------------------------------------------------------------------- the test


@dataclass(frozen=True)
class Datasheet:
    """What the team knows of the cell before testing it."""

    name: str
    nominal_capacity_ah: float
    #: charge (CC-CV) and discharge cut-off voltages
    v_max_v: float
    v_min_v: float
    #: discharge pulse of the pulse test (C-rate); the charge pulse is half of it
    pulse_c_rate: float = 6.0


@dataclass(frozen=True)
class LabChannel:
    """A cell cycler's voltage and current measurement (1 sigma)."""

    voltage_noise_v: float = 1.0e-4
    voltage_offset_std_v: float = 1.0e-4
    current_noise_a_per_ah: float = 4.0e-4  # scales with the cell size (the channel's range)
    current_gain_std: float = 5.0e-4


@dataclass(frozen=True)
class Step:
    """One step of a test schedule. ``cc``: constant current (A, + = discharge) for at most
    ``duration_s`` or until the voltage crosses ``v_limit_v``; ``cv``: hold ``voltage_v``
    until |current| falls below ``i_cutoff_a`` (or ``duration_s``); ``rest``: 0 A."""

    kind: str
    duration_s: float
    current_a: float = 0.0
    voltage_v: float = 0.0
    v_limit_v: float | None = None
    i_cutoff_a: float | None = None
    period_s: float = 2.0
    tag: str = ""


@dataclass
class Log:
    """Samples of a test: at ``t_s[k]`` the voltage after the interval ending there, during
    which ``current_a[k]`` flowed; ``step[k]`` is the schedule's step index."""

    t_s: np.ndarray
    current_a: np.ndarray
    voltage_v: np.ndarray
    step: np.ndarray

    def dt_s(self) -> np.ndarray:
        return np.diff(self.t_s, prepend=self.t_s[0] - (self.t_s[1] - self.t_s[0]))


class Cell(Protocol):
    """A cell under test: runs a schedule and returns what really happened (truth)."""

    def run(self, steps: Sequence[Step]) -> Log: ...


class _LogBuilder:
    def __init__(self) -> None:
        self.t: list[float] = []
        self.i: list[float] = []
        self.v: list[float] = []
        self.k: list[int] = []

    def add(self, t: float, i: float, v: float, k: int) -> None:
        self.t.append(t)
        self.i.append(i)
        self.v.append(v)
        self.k.append(k)

    def build(self) -> Log:
        return Log(np.array(self.t), np.array(self.i), np.array(self.v), np.array(self.k))


class PlantCell:
    """One cell of the simulation's plant (``BatteryPack`` with a single cell, drawn from the
    production spread by ``rng``), driven as a cycler drives it. The CV step is the cycler's
    own control loop on the measured terminal voltage (it does not know the cell's R0)."""

    #: the cycler's CV loop: current correction per volt of error (A/V) = 1 / this
    CV_LOOP_OHM = 2.5e-3

    def __init__(self, pack: object) -> None:
        self.pack = pack
        self.t_s = 0.0
        self.i_a = 0.0

    def _v(self) -> float:
        return float(self.pack.cell_voltages_v()[0])  # type: ignore[attr-defined]

    def run(self, steps: Sequence[Step]) -> Log:
        out = _LogBuilder()
        pack = self.pack
        for k, st in enumerate(steps):
            n = max(1, int(round(st.duration_s / st.period_s)))
            dt = st.period_s
            loop = self.CV_LOOP_OHM
            i = st.current_a if st.kind == "cc" else 0.0
            if st.kind == "cv":
                i = self.i_a
            for _ in range(n):
                pack.step(dt, i)  # type: ignore[attr-defined]
                self.t_s += dt
                v = self._v()
                out.add(self.t_s, i, v, k)
                if st.kind == "cc" and st.v_limit_v is not None:
                    if (i > 0 and v <= st.v_limit_v) or (i < 0 and v >= st.v_limit_v):
                        break
                if st.kind == "cv":
                    if st.i_cutoff_a is not None and abs(i) < st.i_cutoff_a:
                        break
                    i = i + (v - st.voltage_v) / loop
            self.i_a = i
        return out.build()


def measure(log: Log, lab: LabChannel, capacity_ah: float, rng: np.random.Generator) -> Log:
    """The log as the cycler's channel records it (static offset and gain drawn first)."""
    offset = lab.voltage_offset_std_v * rng.standard_normal()
    gain = 1.0 + lab.current_gain_std * rng.standard_normal()
    n = len(log.t_s)
    v = log.voltage_v + offset + lab.voltage_noise_v * rng.standard_normal(n)
    i_noise = lab.current_noise_a_per_ah * capacity_ah
    i = log.current_a * gain + i_noise * rng.standard_normal(n)
    return Log(log.t_s.copy(), i, v, log.step.copy())


# ---------------------------------------------------------------------------- schedules


def charge_full(ds: Datasheet, rest_s: float) -> list[Step]:
    c = ds.nominal_capacity_ah
    return [
        Step("cc", 6 * 3600.0, current_a=-0.5 * c, v_limit_v=ds.v_max_v, period_s=2.0),
        Step("cv", 4 * 3600.0, voltage_v=ds.v_max_v, i_cutoff_a=c / 20.0, period_s=2.0),
        Step("rest", rest_s, period_s=2.0, tag="full_rest"),
    ]


def ocv_fractions(quick: bool) -> list[float]:
    """Discharge step sizes of the OCV test (fractions of the nominal capacity)."""
    if quick:
        return [0.05] * 30
    top = [0.025] * 4  # 100 -> 90 %
    mid = [0.05] * 15  # 90 -> 15 %
    low = [0.025] * 12  # 15 % -> the cut-off (the last step ends there)
    return top + mid + low


PULSE_SOCS = (0.9, 0.7, 0.5, 0.3)


def pulse_test(ds: Datasheet, capacity_ah: float, quick: bool = False) -> list[Step]:
    """From an empty cell: full charge, then the pulses at ``PULSE_SOCS`` (reached by the
    charge counted against the capacity the OCV test measured)."""
    c = ds.nominal_capacity_ah
    steps = charge_full(ds, 3600.0)
    soc = 1.0
    i_move = 0.5 * c
    i_pulse = ds.pulse_c_rate * c
    for target in PULSE_SOCS[::2] if quick else PULSE_SOCS:
        steps.append(Step("cc", (soc - target) * capacity_ah / i_move * 3600.0,
                          current_a=i_move, v_limit_v=ds.v_min_v, period_s=2.0))
        steps.append(Step("rest", 1800.0 if quick else 3600.0, period_s=2.0,
                          tag=f"pre_pulse:{target}"))
        steps.append(Step("cc", 20.0, current_a=i_pulse, v_limit_v=ds.v_min_v, period_s=0.1,
                          tag=f"pulse:{target}"))
        steps.append(Step("rest", 600.0, period_s=0.2, tag=f"pulse:{target}"))
        steps.append(Step("cc", 20.0, current_a=-0.5 * i_pulse, v_limit_v=ds.v_max_v,
                          period_s=0.1, tag=f"pulse:{target}"))
        steps.append(Step("rest", 600.0, period_s=0.2, tag=f"pulse:{target}"))
        soc = target - (20.0 * i_pulse * 0.5) / (3600.0 * capacity_ah)
    return steps


# ---------------------------------------------------------------------------- the fits


def _pool_adjacent_violators(y: np.ndarray) -> np.ndarray:
    """The non-decreasing sequence closest to ``y`` in least squares."""
    blocks: list[list[float]] = []  # [mean, count]
    for v in y:
        blocks.append([float(v), 1.0])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            m2, n2 = blocks.pop()
            m1, n1 = blocks.pop()
            blocks.append([(m1 * n1 + m2 * n2) / (n1 + n2), n1 + n2])
    return np.concatenate([np.full(int(n), m) for m, n in blocks])


def _rest_end_v(log: Log, k: int, last_s: float = 60.0) -> float:
    sel = np.flatnonzero(log.step == k)
    t = log.t_s[sel]
    keep = sel[t >= t[-1] - last_s + 1e-9]
    return float(np.mean(log.voltage_v[keep]))


def _charge_ah(log: Log, lo_step: int, hi_step: int) -> float:
    """Charge discharged (Ah, + = out) in steps lo_step < k <= hi_step."""
    sel = (log.step > lo_step) & (log.step <= hi_step)
    return float(np.sum(log.current_a[sel] * log.dt_s()[sel]) / 3600.0)


@dataclass
class OcvFit:
    capacity_ah: float
    points: tuple[tuple[float, float], ...]


def fit_ocv(log: Log, steps: Sequence[Step]) -> OcvFit:
    """Capacity and OCV table from an OCV test's measured log."""
    full = next(k for k, s in enumerate(steps) if s.tag == "full_rest")
    rests = [k for k, s in enumerate(steps) if s.tag == "ocv_rest"]
    last = rests[-1]  # after the discharge that reached the cut-off
    capacity = _charge_ah(log, full, last)
    socs = [1.0] + [1.0 - _charge_ah(log, full, k) / capacity for k in rests]
    volts = [_rest_end_v(log, full)] + [_rest_end_v(log, k) for k in rests]
    socs[-1] = 0.0
    order = np.argsort(socs)
    s = np.array(socs)[order]
    v = _pool_adjacent_violators(np.array(volts)[order])
    pts = tuple((round(float(a), 4), round(float(b), 4)) for a, b in zip(s, v, strict=True))
    return OcvFit(capacity, pts)


def rc_response(i_a: np.ndarray, dt_s: np.ndarray, tau_s: float) -> np.ndarray:
    """V of a unit-resistance RC branch (R = 1) to the logged current, in the discrete form
    the firmware's filter and the plant use: v_k = a v_{k-1} + (1 - a) i_k."""
    a = np.exp(-dt_s / tau_s)
    out = np.empty_like(i_a)
    v = 0.0
    for k in range(len(i_a)):
        v = a[k] * v + (1.0 - a[k]) * i_a[k]
        out[k] = v
    return out


@dataclass
class PulseFit:
    soc: float
    r0_ohm: float
    r1_ohm: float
    tau1_s: float
    r2_ohm: float
    tau2_s: float
    rms_residual_v: float


def _lsq(cols: list[np.ndarray], y: np.ndarray) -> tuple[np.ndarray, float]:
    a = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    return coef, float(r @ r)


def fit_pulse(i_a: np.ndarray, dt_s: np.ndarray, eta_v: np.ndarray, soc: float) -> PulseFit:
    """Fit eta = c + R0 i + R1 u(tau1) + R2 u(tau2) to one pulse window."""
    def search(t1s: np.ndarray, t2s: np.ndarray) -> tuple[float, tuple[float, float], np.ndarray]:
        u1 = {t: rc_response(i_a, dt_s, t) for t in t1s}
        u2 = {t: rc_response(i_a, dt_s, t) for t in t2s}
        best = (math.inf, (0.0, 0.0), np.zeros(4))
        ones = np.ones_like(i_a)
        for t1 in t1s:
            for t2 in t2s:
                if t2 < 3.0 * t1:
                    continue
                coef, sse = _lsq([ones, i_a, u1[t1], u2[t2]], eta_v)
                if np.any(coef[1:] <= 0.0):
                    continue
                if sse < best[0]:
                    best = (sse, (float(t1), float(t2)), coef)
        return best

    sse, (t1, t2), coef = search(np.geomspace(0.3, 40.0, 36), np.geomspace(10.0, 1500.0, 36))
    r1 = math.log(40.0 / 0.3) / 35
    r2 = math.log(1500.0 / 10.0) / 35
    sse, (t1, t2), coef = search(t1 * np.exp(np.linspace(-r1, r1, 13)),
                                 t2 * np.exp(np.linspace(-r2, r2, 13)))
    return PulseFit(soc, float(coef[1]), float(coef[2]), t1, float(coef[3]), t2,
                    math.sqrt(sse / len(eta_v)))


def fit_pulses(log: Log, steps: Sequence[Step], ocv_points: Sequence[tuple[float, float]],
               capacity_ah: float) -> list[PulseFit]:
    from firmware.bms.ocv_lfp import OcvCurve

    ocv = OcvCurve(ocv_points)
    full = next(k for k, s in enumerate(steps) if s.tag == "full_rest")
    dt = log.dt_s()
    fits = []
    for k, st in enumerate(steps):
        if not st.tag.startswith("pre_pulse:"):
            continue
        target = float(st.tag.split(":")[1])
        window = [j for j, s in enumerate(steps) if s.tag == f"pulse:{target}"]
        sel_pre = np.flatnonzero(log.step == k)
        sel = np.flatnonzero((log.step >= window[0]) & (log.step <= window[-1]))
        if sel.size == 0:
            continue
        # start 20 s into the relaxed end of the rest: the window opens at rest
        lead = sel_pre[log.t_s[sel_pre] >= log.t_s[sel_pre[-1]] - 20.0]
        sel = np.concatenate([lead, sel])
        soc0 = 1.0 - _charge_ah(log, full, k) / capacity_ah
        i = log.current_a[sel]
        d = dt[sel]
        soc_t = soc0 - np.cumsum(i * d) / (3600.0 * capacity_ah)
        eta = ocv.ocv_v(soc_t) - log.voltage_v[sel]
        fits.append(fit_pulse(i, d, eta, soc0))
    return fits


@dataclass
class CellFit:
    """The fitted cell model and how it was obtained."""

    name: str
    capacity_ah: float
    r0_ohm: float
    r1_ohm: float
    tau1_s: float
    r2_ohm: float
    tau2_s: float
    ocv_points: tuple[tuple[float, float], ...]
    pulses: list[PulseFit] = field(default_factory=list)
    test_hours: float = 0.0

    def render(self, var: str, source: str) -> str:
        """The ``CellModel`` literal for ``firmware/bms/cell_model.py``."""
        rows = []
        pts = list(self.ocv_points)
        for j in range(0, len(pts), 4):
            rows.append("        " + " ".join(f"({s:.4f}, {v:.4f})," for s, v in pts[j:j + 4]))
        return (
            f"{var} = CellModel(\n"
            f"    name={self.name!r},\n"
            f"    capacity_ah={self.capacity_ah:.4f},\n"
            f"    r0_ohm={self.r0_ohm:.4e},\n"
            f"    r1_ohm={self.r1_ohm:.4e},\n"
            f"    tau1_s={self.tau1_s:.3f},\n"
            f"    r2_ohm={self.r2_ohm:.4e},\n"
            f"    tau2_s={self.tau2_s:.2f},\n"
            f"    ocv_points=(\n" + "\n".join(rows) + "\n    ),  # fmt: skip\n"
            f"    source={source!r},\n"
            ")\n"
        )


class Session:
    """A cycler session on one cell: steps run one chunk at a time (a script that looks at
    what happened before it decides the next step), the truth log kept whole."""

    def __init__(self, cell: Cell) -> None:
        self.cell = cell
        self.steps: list[Step] = []
        self._logs: list[Log] = []
        self._t0 = 0.0

    def run(self, steps: Sequence[Step]) -> Log:
        log = self.cell.run(steps)
        base = len(self.steps)
        self.steps.extend(steps)
        out = Log(log.t_s, log.current_a, log.voltage_v, log.step + base)
        self._logs.append(out)
        return out

    def ended_on_limit(self, log: Log, k_local: int, steps: Sequence[Step]) -> bool:
        """Whether step ``k_local`` of the chunk just run stopped before its duration."""
        k = len(self.steps) - len(steps) + k_local
        n = int(np.count_nonzero(log.step == k))
        return n < int(round(steps[k_local].duration_s / steps[k_local].period_s))

    def log(self) -> Log:
        return Log(*(np.concatenate([getattr(lg, f) for lg in self._logs])
                     for f in ("t_s", "current_a", "voltage_v", "step")))


def run_ocv_test(cell: Cell, ds: Datasheet, quick: bool = False) -> tuple[Log, list[Step]]:
    """The OCV test (module docstring): it ends with the 2 h rest after the discharge step
    that reached the lower cut-off."""
    ses = Session(cell)
    c = ds.nominal_capacity_ah
    i = 0.2 * c
    rest_s = 1800.0 if quick else 3600.0
    final_rest_s = 3600.0 if quick else 7200.0
    ses.run(charge_full(ds, final_rest_s))
    fracs = [*ocv_fractions(quick), 1.0]  # the last step runs to the cut-off
    for frac in fracs:
        step = Step("cc", frac * c / i * 3600.0, current_a=i, v_limit_v=ds.v_min_v,
                    period_s=2.0, tag="ocv_discharge")
        log = ses.run([step])
        empty = ses.ended_on_limit(log, 0, [step])
        ses.run([Step("rest", final_rest_s if empty else rest_s, period_s=2.0,
                      tag="ocv_rest")])
        if empty:
            break
    return ses.log(), ses.steps


def characterise(cell: Cell, ds: Datasheet, lab: LabChannel, rng: np.random.Generator,
                 quick: bool = False) -> CellFit:
    """OCV test, then the pulse test on the same cell; fit everything from the measured
    logs. ``rng`` draws the channel's errors (the OCV test's first, then the pulse test's)."""
    truth, steps = run_ocv_test(cell, ds, quick)
    meas = measure(truth, lab, ds.nominal_capacity_ah, rng)
    ocv = fit_ocv(meas, steps)
    p_steps = pulse_test(ds, ocv.capacity_ah, quick)
    p_truth = cell.run(p_steps)
    p_meas = measure(p_truth, lab, ds.nominal_capacity_ah, rng)
    pulses = fit_pulses(p_meas, p_steps, ocv.points, ocv.capacity_ah)
    med = {k: float(np.median([getattr(p, k) for p in pulses]))
           for k in ("r0_ohm", "r1_ohm", "tau1_s", "r2_ohm", "tau2_s")}
    hours = (truth.t_s[-1] - truth.t_s[0] + p_truth.t_s[-1] - p_truth.t_s[0]) / 3600.0
    return CellFit(ds.name, ocv.capacity_ah, ocv_points=ocv.points, pulses=pulses,
                   test_hours=hours, **med)


# ---------------------------------------------------------------------------- the plant cells

#: the datasheets of the plant's cells: the voltage window is where the cell's OCV table
#: puts 0 % and 100 % (its table ends at 2.833 V and 3.392 V), a little outside them
PLANT_HV = Datasheet("plant HV cell (sim_backend CellParams)", 25.0, 3.40, 2.80)
PLANT_LV = Datasheet("plant LV cell (sim_backend LV_CELL)", 10.0, 3.40, 2.80)
#: the seeds of the sample cells and of the lab channels (fixed: the frozen numbers
#: in firmware/bms/cell_model.py came from exactly these)
SAMPLE_SEED = {"hv": 101, "lv": 102}


def plant_sample(kind: str) -> tuple[PlantCell, Datasheet, object]:
    """The sample cell of the plant's production (one cell drawn with the plant's spread)."""
    from sim_backend.battery.pack import LV_CELL, BatteryPack, CellParams

    seed = SAMPLE_SEED[kind]
    params = CellParams() if kind == "hv" else LV_CELL
    pack = BatteryPack(1, np.random.default_rng([seed, 1]), cell=params, initial_soc=0.5)
    return PlantCell(pack), PLANT_HV if kind == "hv" else PLANT_LV, pack


def characterise_plant(kind: str, quick: bool = False) -> CellFit:
    cell, ds, _ = plant_sample(kind)
    return characterise(cell, ds, LabChannel(), np.random.default_rng([SAMPLE_SEED[kind], 2]),
                        quick)


def _truth_of(pack: object) -> dict[str, float]:
    p = pack
    return {"capacity_ah": float(p.capacity_ah[0]), "r0_ohm": float(p._r0_base[0]),  # type: ignore[attr-defined]
            "r1_ohm": float(p._r1_base[0]), "tau1_s": float(p.tau1_s[0]),  # type: ignore[attr-defined]
            "r2_ohm": float(p._r2_base[0]), "tau2_s": float(p.tau2_s[0])}  # type: ignore[attr-defined]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell", choices=("hv", "lv"), default="hv")
    ap.add_argument("--quick", action="store_true", help="coarser OCV steps, shorter rests")
    args = ap.parse_args(argv)
    cell, ds, pack = plant_sample(args.cell)
    fit = characterise(cell, ds, LabChannel(),
                       np.random.default_rng([SAMPLE_SEED[args.cell], 2]), args.quick)
    truth = _truth_of(pack)
    print(f"{ds.name}: sample seed {SAMPLE_SEED[args.cell]}, {fit.test_hours:.1f} h of tests")
    print(f"{'':10s} {'fitted':>11s} {'sample truth':>13s}")
    for k in ("capacity_ah", "r0_ohm", "r1_ohm", "tau1_s", "r2_ohm", "tau2_s"):
        print(f"{k:10s} {getattr(fit, k):11.5g} {truth[k]:13.5g}")
    for p in fit.pulses:
        print(f"  pulse at {p.soc:.3f}: R0 {p.r0_ohm:.4e} R1 {p.r1_ohm:.4e} tau1 {p.tau1_s:.2f} "
              f"R2 {p.r2_ohm:.4e} tau2 {p.tau2_s:.1f} rms {p.rms_residual_v * 1e3:.3f} mV")
    var = "HV_CELL" if args.cell == "hv" else "LV_CELL"
    src = (f"bench/cell_characterisation.py on the plant's {args.cell.upper()} sample cell "
           f"(seed {SAMPLE_SEED[args.cell]}): OCV test and pulse test through LabChannel()")
    print()
    print(fit.render(var, src))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
