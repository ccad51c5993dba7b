"""The firmware's own cell models: what the team measured on a sample cell, frozen.

The numbers below are not the simulation's: they came out of the characterisation
procedure ``bench/cell_characterisation.py`` (an OCV test, a slow C/5 discharge in 2.5-5 %
steps with 1 h rests, and a pulse test at 90/70/50/30 % SOC, both through a lab cycler's
measurement noise, on one sample cell drawn from the production spread) and were copied
here as it printed them. ``tests/bms/test_cell_model.py`` re-runs the procedure and fails
when these figures no longer match what it gives, so they cannot drift silently.

* ``capacity_ah``: charge from full (CC-CV to the upper cut-off, C/20 end) to the lower
  cut-off at C/5; 100 % and 0 % SOC are where those cut-offs put the cell.
* ``ocv_points``: the relaxed voltage at the end of each 1 h rest of the OCV test against
  the SOC counted from full (made non-decreasing); the firmware interpolates it with a
  monotone cubic (``firmware.bms.ocv_lfp.OcvCurve``). The sample points are where the test
  put them, not on a round grid.
* ``r0_ohm``, ``r1_ohm``/``tau1_s``, ``r2_ohm``/``tau2_s``: the two-RC Thevenin model fitted to
  the pulse responses, the median over the four SOCs.

The sample cell's test differs from any one pack cell by the production spread (capacity
2 %, resistances 5 %, time constants 5 %) and from the truth of its own cell by the
cycler's noise: the SOC filter estimates R0, R1 (and capacity, see ``firmware.bms.soh``)
per cell online and carries a per-cell voltage-bias state for the rest.

To refit (a new cell lot): ``python -m bench.cell_characterisation --cell hv`` (and
``--cell lv``), paste the printed literal below, and say in the commit which cell it was.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CellModel:
    """One cell type as the firmware models it (per cell, + = discharge)."""

    name: str
    capacity_ah: float
    r0_ohm: float
    r1_ohm: float
    tau1_s: float
    r2_ohm: float
    tau2_s: float
    #: (SOC fraction, relaxed open-circuit volts), ascending
    ocv_points: tuple[tuple[float, float], ...]
    #: where the numbers came from
    source: str


# -- copied from `python -m bench.cell_characterisation --cell hv`
HV_CELL = CellModel(
    name="plant HV cell (sim_backend CellParams)",
    capacity_ah=25.5608,
    r0_ohm=1.3336e-03,
    r1_ohm=6.8998e-04,
    tau1_s=5.520,
    r2_ohm=7.9171e-04,
    tau2_s=89.81,
    ocv_points=(
        (0.0000, 2.8134), (0.0226, 2.9947), (0.0470, 3.1208), (0.0714, 3.1566),
        (0.0959, 3.1743), (0.1203, 3.1826), (0.1447, 3.1879), (0.1692, 3.1977),
        (0.2180, 3.2178), (0.2669, 3.2304), (0.3158, 3.2438), (0.3647, 3.2553),
        (0.4135, 3.2627), (0.4624, 3.2642), (0.5112, 3.2655), (0.5601, 3.2686),
        (0.6090, 3.2716), (0.6579, 3.2759), (0.7067, 3.2846), (0.7556, 3.2972),
        (0.8045, 3.3046), (0.8534, 3.3082), (0.9023, 3.3091), (0.9267, 3.3109),
        (0.9511, 3.3147), (0.9756, 3.3432), (1.0000, 3.3953),
    ),  # fmt: skip
    source="bench/cell_characterisation.py on the plant's HV sample cell (seed 101): OCV "
    "test and pulse test through LabChannel()",
)

# -- copied from `python -m bench.cell_characterisation --cell lv`
LV_CELL = CellModel(
    name="plant LV cell (sim_backend LV_CELL)",
    capacity_ah=10.0791,
    r0_ohm=3.2754e-03,
    r1_ohm=1.8435e-03,
    tau1_s=6.202,
    r2_ohm=2.0368e-03,
    tau2_s=94.20,
    ocv_points=(
        (0.0000, 2.8131), (0.0082, 2.8823), (0.0330, 3.0606), (0.0577, 3.1404),
        (0.0825, 3.1662), (0.1073, 3.1791), (0.1321, 3.1852), (0.1569, 3.1920),
        (0.2065, 3.2147), (0.2561, 3.2274), (0.3057, 3.2413), (0.3553, 3.2531),
        (0.4049, 3.2624), (0.4545, 3.2642), (0.5041, 3.2653), (0.5537, 3.2684),
        (0.6033, 3.2714), (0.6529, 3.2755), (0.7024, 3.2837), (0.7520, 3.2966),
        (0.8016, 3.3044), (0.8512, 3.3082), (0.9008, 3.3092), (0.9256, 3.3108),
        (0.9504, 3.3145), (0.9752, 3.3425), (1.0000, 3.3953),
    ),  # fmt: skip
    source="bench/cell_characterisation.py on the plant's LV sample cell (seed 102): OCV "
    "test and pulse test through LabChannel()",
)
